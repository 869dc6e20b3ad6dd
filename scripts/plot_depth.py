#!/usr/bin/env python3
"""A MIP coloured by depth, beside its grey image: near samples warm, far ones cool, brightness from the MIP.

    mipcast render INPUT [view] -o mip.png --depth depth.npy
    /usr/bin/python3 scripts/plot_depth.py mip.png depth.npy out.png [TITLE]
"""
import sys

import numpy as np
from PIL import Image, ImageDraw


def main():
    if len(sys.argv) not in (4, 5):
        sys.exit(__doc__)
    grey = np.asarray(Image.open(sys.argv[1]).convert("L"), dtype=np.float32) / 255.0
    depth = np.load(sys.argv[2])
    if depth.shape != grey.shape:
        sys.exit(f"{sys.argv[2]}: shape {depth.shape} is not the image's {grey.shape}")
    seen = ~np.isnan(depth)
    lo, hi = np.percentile(depth[seen], [1, 99]) if seen.any() else (0.0, 1.0)
    t = np.clip((np.nan_to_num(depth, nan=hi) - lo) / max(hi - lo, 1e-6), 0, 1)
    # near (t = 0): orange; middle: white-green; far (t = 1): blue
    stops = np.array([[1.0, 0.55, 0.1], [0.75, 1.0, 0.6], [0.25, 0.5, 1.0]], dtype=np.float32)
    x = t * 2
    i = np.minimum(x.astype(int), 1)
    f = (x - i)[..., None]
    colour = stops[i] * (1 - f) + stops[i + 1] * f
    rgb = np.clip(colour * grey[..., None] * 1.15, 0, 1)
    rgb[~seen] = 0
    h, w = grey.shape
    canvas = Image.new("RGB", (2 * w + 30, h + 40), (28, 28, 28))
    canvas.paste(Image.fromarray((grey * 255).astype(np.uint8)).convert("RGB"), (10, 30))
    canvas.paste(Image.fromarray((rgb * 255).astype(np.uint8)), (w + 20, 30))
    draw = ImageDraw.Draw(canvas)
    title = sys.argv[4] if len(sys.argv) == 5 else sys.argv[1]
    draw.text((10, 8), title, fill=(230, 230, 230))
    draw.text((w + 20, 8), f"by depth: orange {lo:.0f} mm .. blue {hi:.0f} mm from the viewer", fill=(230, 230, 230))
    canvas.save(sys.argv[3])


if __name__ == "__main__":
    main()

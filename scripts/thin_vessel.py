#!/usr/bin/env python3
"""How much of a thin vessel's peak each sampling keeps (docs/quality.md).

Writes synthetic raw volumes (uint16, 1 mm isotropic voxels) holding one straight vessel with a Gaussian profile
of sub-voxel width sigma and an exactly known peak (background B, peak B + A on the axis), at several orientations,
renders each with cell-border sampling and trilinear x1, x2, x4 (`mipcast render --values`), and measures along
the vessel the per-position maximum of the image: for each point of the axis, the largest pixel within 1.5 mm of
its projection. Prints, per case and sampling, the min and mean over the positions of (maximum - B) / A.

    /usr/bin/python3 scripts/thin_vessel.py [--mipcast build/release/mipcast] [--json out.json]
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np

N = 96  # voxels along each axis
B, A = 100, 4000  # background and peak height above it
OFFSET = np.array([0.27, 0.41, 0.13])  # the axis passes off the voxel centres
ORIENTATIONS = {
    "along x": (1, 0, 0),
    "diagonal in-plane": (1, 1, 0),
    "oblique 3-D": (1, 1, 1),
}
VIEWS = [(0, 0), (30, 20)]  # azimuth, elevation (degrees)
SIGMAS = [0.3, 0.5]  # voxels
SAMPLINGS = [("cell", []), ("trilinear x1", ["--sampling", "trilinear", "--oversample", "1"]),
             ("trilinear x2", ["--sampling", "trilinear", "--oversample", "2"]),
             ("trilinear x4", ["--sampling", "trilinear", "--oversample", "4"])]
PIXEL = 0.2  # mm: fine across the vessel; with an even SIZE, pixel centres lie on voxel centres at axis views
SIZE = 400  # pixels (80 mm)
HALF_LENGTH = 30.0  # mm of the axis measured on each side of the centre
REACH = 1.5  # mm around the projected axis point


def centre():
    return (N - 1) / 2.0 + OFFSET  # voxel index of the axis' centre point


def vessel_volume(direction, sigma):
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    k, j, i = np.meshgrid(np.arange(N), np.arange(N), np.arange(N), indexing="ij")
    rel = np.stack([i, j, k], axis=-1) - centre()
    along = rel @ d
    dist2 = np.einsum("...a,...a->...", rel, rel) - along ** 2
    v = B + A * np.exp(-dist2 / (2 * sigma ** 2))
    return np.rint(v).astype("<u2"), d  # [k, j, i]: x fastest on disk


def camera(azimuth, elevation):
    t, e = math.radians(azimuth), math.radians(elevation)
    r = np.array([math.cos(t), math.sin(t), 0.0])
    u = np.array([-math.sin(t) * math.sin(e), math.cos(t) * math.sin(e), math.cos(e)])
    return r, u


def per_position_maximum(img, d, azimuth, elevation):
    """The image's largest value within REACH mm of each projected axis point (docs/geometry.md's camera)."""
    r, u = camera(azimuth, elevation)
    h, w = img.shape
    ys, xs = np.mgrid[0:h, 0:w]
    a_pix = (xs + 0.5 - w / 2) * PIXEL  # image coordinates of pixel centres, mm
    b_pix = (h / 2 - ys - 0.5) * PIXEL
    c0 = centre() - (N - 1) / 2.0  # the axis' centre point, mm from the volume centre (1 mm voxels)
    out = []
    for t in np.arange(-HALF_LENGTH, HALF_LENGTH + 1e-9, 0.5):
        p = c0 + t * d
        a, b = p @ r, p @ u
        near = (a_pix - a) ** 2 + (b_pix - b) ** 2 <= REACH ** 2
        out.append(img[near].max())
    return np.array(out, float)


def render(mipcast, raw, work, azimuth, elevation, args):
    npy = os.path.join(work, "out.npy")
    cmd = [mipcast, "render", raw, "--raw-dims", f"{N},{N},{N}", "--raw-type", "u16le", "--spacing", "1,1,1",
           "--azimuth", str(azimuth), "--elevation", str(elevation), "--size", f"{SIZE}x{SIZE}",
           "--pixel-size", str(PIXEL), "-q", "-o", os.path.join(work, "out.png"), "--values", npy] + args
    subprocess.run(cmd, check=True)
    return np.load(npy).astype(float)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--mipcast", default=os.path.join(here, "..", "build", "release", "mipcast"))
    ap.add_argument("--json", help="also write the results here")
    opt = ap.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as work:
        raw = os.path.join(work, "vessel.raw")
        for sigma in SIGMAS:
            for name, direction in ORIENTATIONS.items():
                vol, d = vessel_volume(direction, sigma)
                vol.tofile(raw)
                voxel_peak = (int(vol.max()) - B) / A
                for azimuth, elevation in VIEWS:
                    row = {"sigma": sigma, "orientation": name, "direction": list(direction), "azimuth": azimuth,
                           "elevation": elevation, "voxel_peak": voxel_peak, "samplings": {}}
                    for label, args in SAMPLINGS:
                        m = (per_position_maximum(render(opt.mipcast, raw, work, azimuth, elevation, args), d,
                                                  azimuth, elevation) - B) / A
                        row["samplings"][label] = {"min": float(m.min()), "mean": float(m.mean())}
                    results.append(row)
    head = "| sigma (voxel) | vessel | view (az, el) | largest voxel | " + " | ".join(
        s for s, _ in SAMPLINGS) + " |"
    print(head)
    print("|" + "---|" * (4 + len(SAMPLINGS)))
    for row in results:
        cells = [f"{row['samplings'][s]['min']:.3f} / {row['samplings'][s]['mean']:.3f}" for s, _ in SAMPLINGS]
        print(f"| {row['sigma']} | {row['orientation']} | {row['azimuth']}, {row['elevation']} | "
              f"{row['voxel_peak']:.3f} | " + " | ".join(cells) + " |")
    print(f"\nmin / mean over {int(2 * HALF_LENGTH / 0.5) + 1} positions along the vessel of the largest pixel within "
          f"{REACH} mm of the projected axis, minus the background, over the true peak height ({A})")
    if opt.json:
        with open(opt.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())

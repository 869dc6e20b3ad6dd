#!/usr/bin/python3
"""Plots the CSV of scripts/linear-cost.sh: time to first image (generate and brick, or a brick file) and the
median frame against the volume's size, on log-log axes with a line of slope 1 for reference.

Usage: /usr/bin/python3 scripts/plot_linear_cost.py linear-cost.csv linear-cost.png
Needs Debian's python3-matplotlib (hence /usr/bin/python3).
"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main() -> int:
    if len(sys.argv) != 3:
        print("usage: plot_linear_cost.py IN.csv OUT.png", file=sys.stderr)
        return 2
    rows = list(csv.DictReader(open(sys.argv[1], newline="")))
    if not rows:
        print(f"{sys.argv[1]}: no rows", file=sys.stderr)
        return 1
    gb = [int(r["volume_bytes"]) / 1e9 for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.loglog(gb, [float(r["first_image_s"]) for r in rows], "o-", label="first image: generate, brick, render (s)")
    ax.loglog(gb, [float(r["brick_s"]) for r in rows], "v-", label="mipcast brick to a .mipc (s)")
    ax.loglog(gb, [float(r["mipc_first_image_s"]) for r in rows], "s-", label="first image from the .mipc (s)")
    ax.loglog(gb, [float(r["frame_median_ms"]) / 1e3 for r in rows], "^-", label="median frame (s)")
    ref = float(rows[-1]["first_image_s"])
    ax.loglog([gb[0], gb[-1]], [ref * gb[0] / gb[-1], ref], "k:", label="slope 1 (linear)")
    ax.set_xlabel("volume (GB of 16-bit voxels)")
    ax.set_ylabel("seconds")
    ax.set_title("mipcast: cost against volume size (phantoms, image max(dims) square)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(sys.argv[2], dpi=100)
    return 0


if __name__ == "__main__":
    sys.exit(main())

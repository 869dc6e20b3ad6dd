#!/usr/bin/python3
"""Plots the CSV of `mipcast bench --block-sizes` (min / avg / max ms per frame against block size) to PNG.

Usage: /usr/bin/python3 scripts/plot_block_sizes.py block-sizes.csv block-sizes.png
Needs Debian's python3-matplotlib (hence /usr/bin/python3).
"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main() -> int:
    if len(sys.argv) != 3:
        print("usage: plot_block_sizes.py IN.csv OUT.png", file=sys.stderr)
        return 2
    rows = list(csv.DictReader(open(sys.argv[1], newline="")))
    if not rows:
        print(f"{sys.argv[1]}: no rows", file=sys.stderr)
        return 1
    b = [int(r["block"]) for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(b, [float(r["min_ms"]) for r in rows], "o-", label="min over rotation")
    ax.plot(b, [float(r["avg_ms"]) for r in rows], "s-", label="average")
    ax.plot(b, [float(r["max_ms"]) for r in rows], "^-", label="max over rotation")
    ax.set_xlabel("block edge (voxels)")
    ax.set_ylabel("ms per frame")
    ax.set_title("mipcast: render time against block size")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(sys.argv[2], dpi=100)
    return 0


if __name__ == "__main__":
    sys.exit(main())

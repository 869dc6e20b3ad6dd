#!/usr/bin/env bash
# Cost against volume size: for phantoms from 16 MB to 8 GB of 16-bit voxels, the time to first image of
# `mipcast render` (load or generate, brick, render, PNG) with its peak resident memory, the time to brick into
# a brick file, the time to first image from that file (checksum pass, mapping, render) and the median frame of
# a rotation about z from it (`bench --elevations 0`). Images are max(nx, ny, nz) pixels square, so a frame's
# samples grow with the voxels. Writes CSV to stdout; plot it with scripts/plot_linear_cost.py.
#   scripts/linear-cost.sh [MIPCAST [WORKDIR [SIZES...]]]
set -euo pipefail
cd "$(dirname "$0")/.."
M=${1:-build/release/mipcast}
W=${2:-${TMPDIR:-/tmp}/mipcast-linear-cost}
shift $(( $# > 2 ? 2 : $# ))
sizes=("$@")
[ ${#sizes[@]} -gt 0 ] || sizes=(256x256x128 256x256x256 512x512x256 512x512x512 1024x1024x512 1024x1024x1024
                                  2048x1024x1024 2048x2048x1024)
mkdir -p "$W"
echo "dims,voxels,volume_bytes,first_image_s,first_image_peak_mb,brick_s,brick_peak_mb,mipc_first_image_s,frame_median_ms,frame_min_ms,frame_max_ms"
for s in "${sizes[@]}"; do
  IFS=x read -r nx ny nz <<<"$s"
  n=$((nx * ny * nz))
  big=$(( nx > ny ? nx : ny )); big=$(( big > nz ? big : nz ))
  size="${big}x${big}"
  r1=$( { /usr/bin/time -f "%e %M" "$M" render "phantom:$s" --size "$size" -o "$W/a.png" -q; } 2>&1 | tail -1)
  r2=$( { /usr/bin/time -f "%e %M" "$M" brick "phantom:$s" -o "$W/v.mipc" -q; } 2>&1 | tail -1)
  r3=$( { /usr/bin/time -f "%e %M" "$M" render "$W/v.mipc" --size "$size" -o "$W/b.png" -q; } 2>&1 | tail -1)
  cmp -s "$W/a.png" "$W/b.png" || { echo "linear-cost: $s: the brick file's image differs" >&2; exit 1; }
  "$M" bench "$W/v.mipc" --size "$size" --frames 8 --elevations 0 --json "$W/b.json" -q >/dev/null
  f=$(/usr/bin/python3 -c "import json; v = json.load(open('$W/b.json'))['variants'][0]; print(v['median_ms'], v['min_ms'], v['max_ms'], sep=',')")
  rm -f "$W/v.mipc"
  echo "$s,$n,$((2 * n)),${r1% *},$(( ${r1#* } / 1000 )),${r2% *},$(( ${r2#* } / 1000 )),${r3% *},$f"
done

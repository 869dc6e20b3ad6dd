#!/usr/bin/env bash
# Time to first image and peak memory per input path: one 512x512 render of the same 512x512x376 int16 volume
# (the phantom, 197 MB) read from each format, a brick file of it, and a real DICOM series when
# ../shared/datasets is there. /usr/bin/time gives the wall time and the peak resident set of the largest
# process (the reader child, for the ITK formats). Each input runs RUNS times (default 3), alternating with its peer
# where the issue names one (numpy.fromfile for the raw file, dcm2niix -z n for the DICOM series). Prints a Markdown
# table.
#   [RUNS=N] scripts/first-image.sh [MIPCAST [WORKDIR]]
set -euo pipefail
cd "$(dirname "$0")/.."
M=${1:-build/release/mipcast}
W=${2:-$(mktemp -d)}
mkdir -p "$W"
"$M" export phantom:512x512x376 -o "$W/ph.nrrd" -q >/dev/null
/usr/bin/python3 - "$W" <<'PY'
import struct, sys
w = sys.argv[1]
d = open(f"{w}/ph.nrrd", "rb").read()
raw = d[d.index(b"\n\n") + 2:]
open(f"{w}/ph.raw", "wb").write(raw)
open(f"{w}/ph.mhd", "w").write("ObjectType = Image\nNDims = 3\nDimSize = 512 512 376\nElementSpacing = 1 1 1\n"
                               "ElementType = MET_SHORT\nElementByteOrderMSB = False\nElementDataFile = ph.raw\n")
h = bytearray(348)  # NIfTI-1, int16, unit spacing, no rescale
struct.pack_into("<i", h, 0, 348)
struct.pack_into("<8h", h, 40, 3, 512, 512, 376, 1, 1, 1, 1)
struct.pack_into("<hh", h, 70, 4, 16)
struct.pack_into("<8f", h, 76, 1, 1, 1, 1, 1, 1, 1, 1)
struct.pack_into("<f", h, 108, 352.0)
h[123] = 2
h[344:348] = b"n+1\0"
open(f"{w}/ph.nii", "wb").write(bytes(h) + bytes(4) + raw)
PY
"$M" brick phantom:512x512x376 -o "$W/ph.mipc" -q >/dev/null
lidc=../shared/datasets/lidc-idri-0001-ct-contrast/dicom
inputs=("phantom:512x512x376" "$W/ph.raw --raw-dims 512,512,376 --raw-type i16le --spacing 1,1,1" "$W/ph.nii"
        "$W/ph.mhd" "$W/ph.nrrd" "$W/ph.mipc")
[ -d "$lidc" ] && inputs+=("$lidc")
runs=${RUNS:-3}
# One timed command: "wall_s peak_kB".
timed() {
  /usr/bin/time -f "%e %M" -o "$W/time.txt" "$@" >/dev/null 2>&1 || { echo "failed: $*" >&2; exit 1; }
  cat "$W/time.txt"
}
# The median and range of a list of numbers.
stats() { sort -g | awk '{ v[NR] = $1 } END { printf "%.2f (%.2f..%.2f)", v[int((NR + 1) / 2)], v[1], v[NR] }'; }
peer_dir=$(mktemp -d)
echo "| input | first image s, median (min..max) of $runs | peak resident MB | x the 16-bit volume | peer | peer s | x the peer |"
echo "|---|---|---|---|---|---|---|"
for args in "${inputs[@]}"; do
  vol=197132288
  peer=""
  case "$args" in
    "$lidc") vol=69730304; command -v dcm2niix >/dev/null && peer="dcm2niix -z n" ;;
    "$W/ph.raw"*) peer="numpy.fromfile" ;;
  esac
  ours=() theirs=() kb=0
  for _ in $(seq "$runs"); do  # alternating, so both see the same state of the machine
    # shellcheck disable=SC2086
    r=$(timed "$M" render $args --size 512x512 -o "$W/out.png" -q)
    ours+=("${r% *}")
    kb=$((${r#* } > kb ? ${r#* } : kb))
    case "$peer" in
      numpy.fromfile) theirs+=("$(timed /usr/bin/python3 -c "import numpy; numpy.fromfile('$W/ph.raw', dtype='<i2')" | cut -d' ' -f1)") ;;
      dcm2niix*) rm -f "$peer_dir"/*; theirs+=("$(timed dcm2niix -z n -o "$peer_dir" "$lidc" | cut -d' ' -f1)") ;;
    esac
  done
  o=$(printf '%s\n' "${ours[@]}" | stats)
  p="-" ratio="-"
  if [ -n "$peer" ]; then
    p=$(printf '%s\n' "${theirs[@]}" | stats)
    ratio=$(awk -v a="${o%% *}" -v b="${p%% *}" 'BEGIN { printf "%.2f", a / b }')
  fi
  awk -v a="${args%% *}" -v o="$o" -v kb="$kb" -v vol="$vol" -v peer="${peer:--}" -v p="$p" -v x="$ratio" \
    'BEGIN { printf "| %s | %s | %.0f | %.2f | %s | %s | %s |\n", a, o, kb * 1024 / 1e6, kb * 1024 / vol, peer, p, x }'
done
rm -rf "$peer_dir"

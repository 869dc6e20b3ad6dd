#!/usr/bin/env bash
# Time to first image and peak memory per input path: one 512x512 render of the same 512x512x376 int16 volume
# (the phantom, 197 MB) read from each format, a brick file of it, and a real DICOM series when
# ../shared/datasets is there. /usr/bin/time gives the wall time and the peak resident set of the largest
# process (the reader child, for the ITK formats). Prints a Markdown table.
#   scripts/first-image.sh [MIPCAST [WORKDIR]]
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
echo "| input | wall s (first image) | peak resident MB | x the 16-bit volume |"
echo "|---|---|---|---|"
for args in "${inputs[@]}"; do
  # shellcheck disable=SC2086
  r=$( { /usr/bin/time -f "%e %M" "$M" render $args --size 512x512 -o "$W/out.png" -q; } 2>&1 | tail -1)
  s=${r% *}
  kb=${r#* }
  vol=197132288
  case "$args" in "$lidc") vol=69730304 ;; esac
  awk -v a="${args%% *}" -v s="$s" -v kb="$kb" -v vol="$vol" \
    'BEGIN { printf "| %s | %s | %.0f | %.2f |\n", a, s, kb * 1024 / 1e6, kb * 1024 / vol }'
done

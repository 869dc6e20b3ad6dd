#!/usr/bin/env bash
# The measurements of docs/quality.md, into build/quality/ (and the pictures' half-size copies into
# docs/images/quality/):
#   scripts/quality-report.sh            the reports (compare, about 10 min on 2 cores), the thin vessel, the timings
#   scripts/quality-report.sh --timing   the render timings only (bench, a few minutes)
# Needs the release build (cmake --preset release && cmake --build --preset release) and ../shared/datasets.
set -euo pipefail
cd "$(dirname "$0")/.."
M=build/release/mipcast
OUT=build/quality
DATA=../shared/datasets
CT=$DATA/lidc-idri-0001-ct-contrast/dicom
MR=$DATA/vs-seg-mr-t1/dicom
mkdir -p "$OUT"

timing() {
  for name in ct mr; do
    input=$CT
    [ $name = mr ] && input=$MR
    for s in cell trilinear:1 trilinear:2 trilinear:4; do
      args=()
      [ $s != cell ] && args=(--sampling trilinear --oversample "${s#trilinear:}")
      echo "== bench $name $s"
      $M bench "$input" --size 512x512 --frames 12 --elevations 0 "${args[@]}" -q --json "$OUT/bench-$name-${s/:/}.json"
    done
  done 2>&1 | tee "$OUT/bench.txt"
}

if [ "${1:-}" = "--timing" ]; then
  timing
  exit 0
fi

mkdir -p docs/images/quality
for name in ct mr; do
  input=$CT
  [ $name = mr ] && input=$MR
  for az in 0 45; do
    for n in 4 2 1; do
      base=$OUT/$name-az$az-x$n
      echo "== compare $name azimuth $az against trilinear:$n"
      $M compare "$input" --azimuth $az --elevation 0 --size 512x512 --against trilinear:$n -q \
        -o "$base.png" --json "$base.json" | tee "$base.txt"
    done
    # The report against trilinear x4, at half size for the docs.
    /usr/bin/python3 -c "
import sys
from PIL import Image
im = Image.open(sys.argv[1])
im.resize((im.width // 2, im.height // 2), Image.LANCZOS).quantize(256, dither=Image.Dither.NONE).save(sys.argv[2], optimize=True)
" "$OUT/$name-az$az-x4.png" "docs/images/quality/$name-az$az.png"
  done
done
/usr/bin/python3 scripts/thin_vessel.py --mipcast "$M" --json "$OUT/thin-vessel.json" | tee "$OUT/thin-vessel.txt"
timing

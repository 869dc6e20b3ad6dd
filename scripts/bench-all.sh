#!/usr/bin/env bash
# Runs every benchmark behind docs/performance.md, one after the other, into build/bench/:
# the level tables (phantom 512x512x376 at 512, phantom 256 at 256, the real CT at 512), the block-size
# sweep (CSV and PNG), the kernel microbenchmarks, peak memory, and (with VTK installed) the VTK comparison.
# Run it on a quiet machine; it takes about 10 minutes.
set -euo pipefail
cd "$(dirname "$0")/.."
exe=build/release/mipcast
out=build/bench
mkdir -p "$out"
ct=../shared/datasets/lidc-idri-0001-ct-contrast/dicom
run() { echo "== $*" | tee -a "$out/log.txt"; "$@" 2>&1 | tee -a "$out/log.txt"; }
: >"$out/log.txt"
cat /proc/cpuinfo | grep -m1 "model name" | tee -a "$out/log.txt"
run $exe bench phantom:512x512x376 --size 512x512 --frames 36 --repeats 12 --json "$out/phantom512.json"
run $exe bench phantom:256 --size 256x256 --frames 36 --json "$out/phantom256.json"
[ -d "$ct" ] && run $exe bench "$ct" --size 512x512 --frames 36 --repeats 12 --json "$out/ct.json"
run $exe bench phantom:512x512x376 --size 512x512 --frames 36 --engine skipping \
  --block-sizes 16,24,32,40,48,56,64,80,96,128 --csv "$out/block-sizes.csv"
[ -x /usr/bin/python3 ] && /usr/bin/python3 -c "import matplotlib" 2>/dev/null &&
  /usr/bin/python3 scripts/plot_block_sizes.py "$out/block-sizes.csv" "$out/block-sizes.png"
run build/release/mipcast_kernel_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
for input in phantom:512x512x376 "$ct"; do
  [ -e "${input#phantom:*}" ] || [[ $input == phantom:* ]] || continue
  echo "== peak memory: rotate $input" | tee -a "$out/log.txt"
  /usr/bin/time -v $exe rotate "$input" --frames 4 --size 512x512 -o "$out/frames" 2>&1 |
    grep -E "Maximum resident|frames written|loaded" | tee -a "$out/log.txt"
done
if /usr/bin/python3 -c "import vtk" 2>/dev/null && command -v xvfb-run >/dev/null; then
  run xvfb-run -a /usr/bin/python3 bench/compare_vtk.py --input phantom:512x512x376 --size 512 --frames 36
fi

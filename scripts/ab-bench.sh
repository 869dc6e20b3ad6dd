#!/usr/bin/env bash
# A/B of two mipcast builds in one run: `bench INPUT --size 512x512 --frames 36 --elevations 0,30,75` with 1 and 2
# threads, the two builds alternating, ROUNDS rounds each; prints per input, threads and elevation the median of the
# rounds' median frame times of each build and the median (min..max) of the rounds' ratios after / before.
#   scripts/ab-bench.sh BEFORE_BIN AFTER_BIN [ROUNDS] [INPUT...]
set -euo pipefail
before=${1:?before binary}
after=${2:?after binary}
rounds=${3:-3}
shift $(($# < 3 ? $# : 3))
here=$(cd "$(dirname "$0")/.." && pwd)
lidc="$here/../shared/datasets/lidc-idri-0001-ct-contrast/dicom"
inputs=("$@")
if [ ${#inputs[@]} -eq 0 ]; then
  inputs=(phantom:512x512x376)
  [ -d "$lidc" ] && inputs+=("$lidc")
fi
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for input in "${inputs[@]}"; do
  for threads in 1 2; do
    for ((r = 0; r < rounds; r++)); do
      for build in before after; do
        bin=$before
        [ $build = after ] && bin=$after
        "$bin" bench "$input" --size 512x512 --frames 36 --elevations 0,30,75 --threads "$threads" --quiet \
          --json "$tmp/$build.$threads.$r.$(basename "$input").json" > /dev/null
      done
    done
  done
done
/usr/bin/python3 - "$tmp" "$rounds" "${inputs[@]}" <<'EOF'
import glob, json, os, statistics, sys
tmp, rounds, inputs = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
print("| input | threads | elevation | before ms | after ms | after / before (min..max) | paths |")
print("|---|---|---|---|---|---|---|")
for inp in inputs:
    name = os.path.basename(inp)
    label = "LIDC-IDRI-0001" if "lidc" in inp else inp
    for threads in (1, 2):
        runs = {b: [json.load(open(f"{tmp}/{b}.{threads}.{r}.{name}.json")) for r in range(rounds)]
                for b in ("before", "after")}
        for i, v in enumerate(runs["after"][0]["variants"]):
            med = {b: [run["variants"][i]["median_ms"] for run in runs[b]] for b in runs}
            ratios = [a / b for a, b in zip(med["after"], med["before"])]
            paths = ", ".join(f"{k} {n}" for k, n in v.get("paths", {}).items())
            print(f"| {label} | {threads} | {v['variant'].split()[-1]} | {statistics.median(med['before']):.2f} | "
                  f"{statistics.median(med['after']):.2f} | {statistics.median(ratios):.3f} "
                  f"({min(ratios):.3f}..{max(ratios):.3f}) | {paths} |")
EOF

#!/usr/bin/env bash
# Groups a fuzz target's findings (build/fuzz/findings/TARGET) by where they stop: the failed assertion, or
# the sanitizer report with its first frame outside the sanitizer and libFuzzer. Prints one line per group
# (count, signature, one example). With -k, copies one example per group into fuzz/regressions/TARGET/,
# which the test suite replays.
#   scripts/fuzz-triage.sh [-k] TARGET
set -euo pipefail
cd "$(dirname "$0")/.."
keep=0
[ "${1:-}" = "-k" ] && { keep=1; shift; }
t=${1:?usage: $0 [-k] TARGET}
bin=build/fuzz/fuzz/fuzz_$t
dir=build/fuzz/findings/$t
[ -x "$bin" ] || { echo "fuzz-triage: no $bin (run scripts/fuzz.sh first)" >&2; exit 2; }
declare -A count example
export ASAN_OPTIONS=detect_leaks=1 LSAN_OPTIONS=suppressions=$PWD/fuzz/lsan.supp
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 MIPCAST_FUZZ_TMP=${MIPCAST_FUZZ_TMP:-${TMPDIR:-/tmp}}
for f in "$dir"/*; do
  [ -f "$f" ] || continue
  log=$("$bin" -rss_limit_mb=2560 -malloc_limit_mb=1024 -timeout=20 "$f" 2>&1 || true)
  sig=$(grep -m1 -oE "Assertion \`.*' failed" <<<"$log" | head -1 || true)
  if [ -n "$sig" ]; then
    sig="$(grep -m1 -oE '[A-Za-z]+\.cxx:[0-9]+' <<<"$log" || true): $sig"
  else
    kind=$(grep -m1 -oE "ERROR: (AddressSanitizer|LeakSanitizer|libFuzzer): [a-z-]+|runtime error: .*" <<<"$log" || true)
    frame=$(grep -E '^ +#[0-9]+ ' <<<"$log" | grep -vE 'sanitizer|fuzzer::|libc\.so|__interceptor|operator new|malloc|calloc|std::terminate|__cxa|abort|raise|libstdc\+\+' |
      head -1 | sed -E 's/^ +#[0-9]+ 0x[0-9a-f]+ in //; s/\(.*//; s/ \/.*//' || true)
    sig="${kind:-no crash when replayed} at ${frame:-?}"
  fi
  count[$sig]=$(( ${count[$sig]:-0} + 1 ))
  example[$sig]=${example[$sig]:-$f}
done
for s in "${!count[@]}"; do
  printf '%5d  %s  (%s)\n' "${count[$s]}" "$s" "$(basename "${example[$s]}")"
  if [ $keep = 1 ]; then
    mkdir -p "fuzz/regressions/$t"
    cp "${example[$s]}" "fuzz/regressions/$t/"
  fi
done | sort -rn

#!/usr/bin/env bash
# Runs mipcast's libFuzzer targets (ASan + UBSan, clang) for a given time each.
#   scripts/fuzz.sh [-t SECONDS_PER_TARGET] [-j PARALLEL_TARGETS] [TARGET...]
# Targets: dicom dicom_series dicom_native nifti nrrd metaimage raw brick cli request tf (default: all). Each target
# starts from the seeds (written by mipcast_fuzz_seeds), its committed regressions (fuzz/regressions/TARGET) and its
# working corpus (build/fuzz/corpus/TARGET, kept between runs). Crashing inputs land in build/fuzz/findings/TARGET/.
# Prints one line per target (seconds, executions, corpus size, findings) and writes build/fuzz/report.tsv.
# Exits non-zero when any target found a crash, leak, timeout or out-of-memory that mipcast itself (which
# parses the ITK formats in a child process) would suffer; every finding of dicom_native (the DICOM element walk
# and native reader, which run in the rendering process) counts.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=60
par=1
while getopts "t:j:" o; do
  case $o in
    t) secs=$OPTARG ;;
    j) par=$OPTARG ;;
    *) echo "usage: $0 [-t SECONDS] [-j PARALLEL] [TARGET...]" >&2; exit 2 ;;
  esac
done
shift $((OPTIND - 1))
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(dicom dicom_series dicom_native nifti nrrd metaimage raw brick cli request tf)

[ -f build/fuzz/CMakeCache.txt ] || cmake --preset fuzz >/dev/null
cmake --build --preset fuzz >/dev/null
out=build/fuzz
rm -rf "$out/seeds"
"$out/fuzz/mipcast_fuzz_seeds" "$out/seeds" >/dev/null 2>&1
# Each input's files go to a RAM-backed folder when there is one.
[ -n "${MIPCAST_FUZZ_TMP:-}" ] || { [ -d /dev/shm ] && [ -w /dev/shm ] && MIPCAST_FUZZ_TMP=/dev/shm; } ||
  MIPCAST_FUZZ_TMP=${TMPDIR:-/tmp}
export MIPCAST_FUZZ_TMP
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1}
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$PWD/fuzz/lsan.supp}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}

run_one() {
  local t=$1
  mkdir -p "$out/corpus/$t" "$out/findings/$t" "$out/logs"
  local extra=() opts=()
  [ -d "fuzz/regressions/$t" ] && extra+=("fuzz/regressions/$t")
  case $t in dicom*) opts+=(-dict=fuzz/dicom.dict) ;; esac
  local rc=0
  # Fork mode: a finding is saved and fuzzing goes on, so one run reports all it finds.
  "$out/fuzz/fuzz_$t" -fork=1 -ignore_crashes=1 -ignore_ooms=1 -ignore_timeouts=1 \
    -max_total_time="$secs" -timeout=20 -rss_limit_mb=2560 -malloc_limit_mb=1024 \
    -close_fd_mask=1 -print_final_stats=1 -artifact_prefix="$out/findings/$t/" "${opts[@]}" \
    "$out/corpus/$t" "$out/seeds/$t" "${extra[@]}" >"$out/logs/$t.log" 2>&1 || rc=$?
  local execs corpus found
  execs=$(grep -oE '^#[0-9]+:' "$out/logs/$t.log" | tail -1 | tr -dc 0-9)
  corpus=$(find "$out/corpus/$t" -type f | wc -l)
  found=$(find "$out/findings/$t" -type f | wc -l)
  # The targets parse in-process to see the parsers' coverage; mipcast itself parses the ITK formats in a
  # child process.
  # A finding that replays cleanly that way (the parser's abort becomes an error message) is contained.
  # dicom_native runs no reader child: nothing it finds is contained.
  local contained=0
  for f in "$out/findings/$t"/*; do
    [ -f "$f" ] && [ "$t" != dicom_native ] || continue
    MIPCAST_FUZZ_ISOLATE=1 "$out/fuzz/fuzz_$t" -rss_limit_mb=2560 -malloc_limit_mb=1024 "$f" >/dev/null 2>&1 &&
      contained=$((contained + 1))
  done
  # Failed: a finding that is not contained, or the fuzzer itself stopped with nothing to show for it.
  if [ "$found" -ne "$contained" ] || { [ "$rc" -ne 0 ] && [ "$found" -eq 0 ]; }; then rc=1; else rc=0; fi
  printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$t" "$secs" "${execs:-0}" "$corpus" "$found" "$contained" "$rc" \
    >"$out/logs/$t.tsv"
  local held=$contained
  [ "$t" != dicom_native ] || held="n/a, no reader child"
  printf 'fuzz %-13s %6ss %10s execs  corpus %5s  findings %s (contained by the reader child process: %s)%s\n' \
    "$t" "$secs" "${execs:-0}" "$corpus" "$found" "$held" \
    "$([ "$rc" -ne 0 ] && echo "  FAILED: see $out/logs/$t.log and $out/findings/$t")"
}

pids=()
for t in "${targets[@]}"; do
  [ -x "$out/fuzz/fuzz_$t" ] || { echo "fuzz: unknown target '$t'" >&2; exit 2; }
  run_one "$t" &
  pids+=($!)
  if [ ${#pids[@]} -ge "$par" ]; then wait "${pids[0]}"; pids=("${pids[@]:1}"); fi
done
wait
printf 'target\tseconds\texecutions\tcorpus\tfindings\tcontained\tstatus\n' >"$out/report.tsv"
status=0
for t in "${targets[@]}"; do
  cat "$out/logs/$t.tsv" >>"$out/report.tsv"
  [ "$(cut -f7 "$out/logs/$t.tsv")" = 0 ] || status=1
done
exit $status

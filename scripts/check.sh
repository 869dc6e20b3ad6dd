#!/usr/bin/env bash
# Every test of mipcast, as CI runs them:
#   1. the release build and its test suite;
#   2. the whole suite again under AddressSanitizer + UndefinedBehaviorSanitizer;
#   3. the threaded engine tests under ThreadSanitizer;
#   4. every libFuzzer target for FUZZ_SECONDS (default 30) on its seeds, regressions and corpus.
# scripts/check.sh --quick runs step 1 only.
set -euo pipefail
cd "$(dirname "$0")/.."
step() { echo "== check: $*"; }
step "release build and tests"
cmake --preset release >/dev/null && cmake --build --preset release && ctest --preset release -j2
[ "${1:-}" = "--quick" ] && exit 0
step "ASan + UBSan: all tests"
cmake --preset asan >/dev/null && cmake --build --preset asan && ctest --preset asan -j2
step "TSan: threaded engine tests"
cmake --preset tsan >/dev/null && cmake --build --preset tsan && ctest --preset tsan -j2
step "fuzzers, ${FUZZ_SECONDS:-30} s each"
bash scripts/fuzz.sh -t "${FUZZ_SECONDS:-30}" -j 2

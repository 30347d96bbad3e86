#!/usr/bin/env bash
# Builds and runs the tests under a sanitizer: `asan` (AddressSanitizer + UndefinedBehaviorSanitizer,
# the debug-sanitize preset) or `tsan` (ThreadSanitizer). With --quick, only the subset that
# scripts/test.sh runs in CI: the readers of outside data, and every reader's fuzz seeds and past
# findings (dse_fuzz_replay_tests), under ASan+UBSan built by Clang; the thread pool and the sampler
# under TSan. Without it, the whole suite (tens of minutes on 2 cores). Extra arguments go to ctest.
set -euo pipefail
cd "$(dirname "$0")/.."

usage() {
  echo "usage: scripts/sanitize.sh asan|tsan [--quick] [ctest arguments...]"
}
[ $# -ge 1 ] || { usage >&2; exit 2; }
sanitizer="$1"
case "$sanitizer" in
  -h|--help) usage; exit 0 ;;
  asan) preset=debug-sanitize; quick_targets=(dse_data_tests dse_fuzz_replay_tests) ;;
  tsan) preset=tsan; quick_targets=(dse_core_tests) ;;
  *) echo "scripts/sanitize.sh: unknown sanitizer '$1'" >&2; usage >&2; exit 2 ;;
esac
shift
quick=0
if [ "${1:-}" = "--quick" ]; then quick=1; shift; fi
case "${1:-}" in -*) [ "$1" = "--" ] || { echo "scripts/sanitize.sh: unknown option '$1'" >&2; usage >&2; exit 2; } ;; esac

scripts/setup.sh
cmake --preset "$preset" >/dev/null
# Sanitizer reports fail the run; leaks are errors; TSan without a suppression file.
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:strict_string_checks=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
export TSAN_OPTIONS="halt_on_error=1:second_deadlock_stack=1"
if [ "$quick" -eq 1 ]; then
  cmake --build --preset "$preset" --target "${quick_targets[@]}"
  for target in "${quick_targets[@]}"; do
    binary="build/$preset/tests/$target"
    [ -x "$binary" ] || { echo "scripts/sanitize.sh: $target was not built" >&2; exit 1; }
    echo "sanitize: $target under $sanitizer"
    DSE_NUM_THREADS=2 "$binary" --gtest_brief=1
  done
else
  cmake --build --preset "$preset" --target dse_tests
  DSE_NUM_THREADS=2 ctest --preset "$preset" "$@"
fi

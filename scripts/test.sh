#!/usr/bin/env bash
# The test command: installs what is missing, builds the tests, runs the whole suite with ctest,
# then the sanitizer subset (scripts/sanitize.sh --quick): the readers of outside data under
# AddressSanitizer + UndefinedBehaviorSanitizer, the thread pool and the sampler under
# ThreadSanitizer. Arguments go to the release ctest run. The whole suite under each sanitizer:
# scripts/sanitize.sh asan, scripts/sanitize.sh tsan (docs/reliability.md).
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in
  -h|--help) echo "usage: scripts/test.sh [ctest arguments...]"; exit 0 ;;
esac
scripts/setup.sh
scripts/build.sh --target dse_tests
ctest --preset release "$@"
scripts/sanitize.sh asan --quick
scripts/sanitize.sh tsan --quick

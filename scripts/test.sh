#!/usr/bin/env bash
# The test command: installs what is missing, builds the tests, and runs the whole suite with ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/build.sh --target dse_tests
ctest --preset release "$@"

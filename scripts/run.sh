#!/usr/bin/env bash
# The main job: installs what is missing, builds, installs the Python package dse for python3
# (scripts/install_python.sh), and runs the few-shot reproduction on the bundled Franka Research 3
# model (tools/few_shot). Arguments are passed to it.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/build.sh --target few_shot
scripts/install_python.sh
exec build/release/tools/few_shot/few_shot "$@"

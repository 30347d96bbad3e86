#!/usr/bin/env bash
# Configures and builds dse with the release preset (incremental: quick when up to date).
set -euo pipefail
cd "$(dirname "$0")/.."
cmake --preset release >/dev/null
cmake --build --preset release "$@"

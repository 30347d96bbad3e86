#!/usr/bin/env bash
# Builds the Python package dse (release preset) and installs it for the system's python3: into
# /usr/local/lib/python3.X/dist-packages/dse, which Debian's /usr/bin/python3 imports from. Runs
# the install as root, or through sudo when not root. Incremental: quick when up to date.
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in
  -h|--help) echo "usage: scripts/install_python.sh   (then: python3 -c 'import dse')"; exit 0 ;;
  "") ;;
  *) echo "install_python.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
esac
scripts/build.sh --target dse_python
if [ "$(id -u)" -eq 0 ]; then sudo=(); else sudo=(sudo); fi
"${sudo[@]}" cmake --install build/release --component python

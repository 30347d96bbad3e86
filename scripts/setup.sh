#!/usr/bin/env bash
# Installs the Debian packages dse needs, only those missing: quick when all are there.
# Runs apt-get as root, or through sudo when not root.
#
#     scripts/setup.sh            what the build, the tests and the examples need
#     scripts/setup.sh --bench    also PyTorch, SciPy and perf, for benchmarks/compare/
set -euo pipefail

bench=0
for arg in "$@"; do
  case "$arg" in
    --bench) bench=1 ;;
    -h | --help)
      sed -n '2,6p' "$0" | sed 's/^# \{0,1\}//'
      exit 0
      ;;
    *)
      echo "setup: unknown option '$arg' (see --help)" >&2
      exit 2
      ;;
  esac
done

packages=(
  g++ cmake make pkg-config
  libeigen3-dev libceres-dev liburdfdom-dev libconsole-bridge-dev libtinyxml-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  liborocos-kdl-dev libkdl-parser-dev   # test-only: the independent forward-kinematics oracle
  libcli11-dev                          # the command-line tools' argument parser
  gnuplot-nox                           # the examples' plots
  clang-format                          # tests: the sources match .clang-format
  clang libclang-rt-14-dev              # the ASan + UBSan preset and the fuzzers (Clang's sanitizers, libFuzzer)
  pybind11-dev python3-dev python3-numpy python3-pytest   # the Python package dse (python/)
  python3-hypothesis                    # tests: property tests of the Python bindings
  python3-h5py python3-zarr             # dse.read_episodes: robomimic HDF5, Diffusion Policy zarr
  libhdf5-dev                           # dse::hdf5: robomimic HDF5 episode files in C++ (dse-fewshot --demos/--prior FILE.hdf5)
  python3-onnx                          # dse.export_onnx (tests run the graphs in tests/onnx's onnxruntime-node)
  chromium                              # tests: the viewer page in a real browser (tests/browser, headless)
  openmpi-bin libopenmpi-dev            # mpirun -n N few_shot: training spread over processes
)
# Node.js and npm bundle the viewer's page at build time (cmake/dseViewer.cmake) and run the browser
# and ONNX Runtime tests; the machine may have them already (then Debian's are not put over them).
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
  packages+=(nodejs npm)
fi
if ((bench)); then
  packages+=(python3-torch python3-scipy linux-perf)  # the PyTorch and SciPy sides of the comparisons; perf for the clock
fi

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} Debian packages present"
else
  if [ "$(id -u)" -eq 0 ]; then sudo=(); else sudo=(sudo); fi
  echo "setup: installing ${missing[*]}"
  "${sudo[@]}" apt-get update -qq
  DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# onnxruntime-node (CPU; its native library ships inside the npm package) for tests/python/test_onnx.py,
# at the version tests/onnx/package-lock.json pins, only when that version is not there yet.
# tests/onnx/.npmrc skips the package's install script, which would fetch CUDA libraries from
# outside the npm registry.
onnx_runner="$(cd "$(dirname "$0")/../tests/onnx" && pwd)"
if command -v npm >/dev/null && ! node -e "const d = process.argv[1];
    process.exit(require(d + '/node_modules/onnxruntime-node/package.json').version ===
                 require(d + '/package.json').dependencies['onnxruntime-node'] ? 0 : 1)" "$onnx_runner" 2>/dev/null; then
  echo "setup: npm ci --prefix tests/onnx (onnxruntime-node)"
  npm ci --prefix "$onnx_runner" --no-audit --no-fund --loglevel=error
fi

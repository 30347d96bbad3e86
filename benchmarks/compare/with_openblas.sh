#!/usr/bin/env bash
# Runs one command with Debian's OpenMP OpenBLAS in front of the system BLAS, for comparisons with
# PyTorch on the BLAS its users have (shared/bench/reference.json, notes):
#
#     benchmarks/compare/with_openblas.sh [--] COMMAND [ARGS...]
#     benchmarks/compare/with_openblas.sh /usr/bin/python3 benchmarks/compare/torch_composed_reference.py
#
# The first run fetches libopenblas0-openmp with `apt-get download` (into a temporary folder) and
# unpacks it with `dpkg -x` into out/openblas/ of the repository; later runs reuse it. Nothing is
# installed: installing the package would switch libblas.so.3 for every program on the machine
# (Ceres too), whereas here only COMMAND sees it, through LD_LIBRARY_PATH (prepended).
# OMP_NUM_THREADS defaults to 2 (the benchmarks' thread count) unless already set; torch's
# set_num_threads overrides it for OpenBLAS too (both use libgomp). OPENBLAS_CORETYPE is removed
# from COMMAND's environment unless --keep-coretype is given, so that OpenBLAS runs the kernels it
# detects for this CPU, as dse's -march=native build does: a machine-wide OPENBLAS_CORETYPE=Haswell
# on an AVX-512 CPU halves its sgemm rate. The kernels chosen are in the OpenBLAS line the compare
# scripts print.
#
# apt-get download needs the package lists; it runs as is when root, through `sudo -n` when that is
# available, and otherwise unprivileged (which works when the lists are readable) with a clear
# message if it fails.
set -euo pipefail

usage() {
  cat <<'EOF'
usage: benchmarks/compare/with_openblas.sh [--help] [--keep-coretype] [--] COMMAND [ARGS...]

Run COMMAND with LD_LIBRARY_PATH=<repo>/out/openblas/usr/lib/x86_64-linux-gnu/openblas-openmp
prepended (fetched once with `apt-get download libopenblas0-openmp` and unpacked with `dpkg -x`),
OMP_NUM_THREADS=2 unless it is set, and without OPENBLAS_CORETYPE, so that OpenBLAS picks the
kernels of this CPU. Nothing is installed system-wide.

  --keep-coretype  leave OPENBLAS_CORETYPE as it is in the environment
  -h, --help       print this help and exit
  --               end of options: what follows is COMMAND
EOF
}

keep_coretype=0
while (($# > 0)); do
  case "$1" in
    -h | --help)
      usage
      exit 0
      ;;
    --keep-coretype)
      keep_coretype=1
      shift
      ;;
    --)
      shift
      break
      ;;
    -*)
      echo "with_openblas.sh: unknown option '$1' (see --help)" >&2
      exit 2
      ;;
    *) break ;;
  esac
done
if (($# == 0)); then
  echo "with_openblas.sh: no COMMAND given (see --help)" >&2
  exit 2
fi

package=libopenblas0-openmp
repo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
root="$repo_root/out/openblas"
libdir="$root/usr/lib/x86_64-linux-gnu/openblas-openmp"

if [[ ! -e "$libdir/libblas.so.3" ]]; then
  for tool in apt-get dpkg; do
    if ! command -v "$tool" >/dev/null; then
      echo "with_openblas.sh: '$tool' not found: this script needs Debian's apt-get and dpkg" >&2
      exit 1
    fi
  done
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' EXIT
  if ((EUID == 0)); then
    download=(apt-get download "$package")
  elif command -v sudo >/dev/null && sudo -n true 2>/dev/null; then
    download=(sudo -n apt-get download "$package")
  else
    download=(apt-get download "$package")
  fi
  echo "with_openblas.sh: fetching $package (${download[*]}) into $root" >&2
  if ! (cd "$tmp" && "${download[@]}" >&2); then
    if ((EUID != 0)); then
      echo "with_openblas.sh: '${download[*]}' failed and this is not root (no passwordless sudo either):" \
        "run it once as root, or download $package's .deb by hand and 'dpkg -x' it into $root" >&2
    else
      echo "with_openblas.sh: '${download[*]}' failed (try 'apt-get update' first)" >&2
    fi
    exit 1
  fi
  debs=("$tmp"/"$package"_*.deb)
  if [[ ! -f "${debs[0]}" ]]; then
    echo "with_openblas.sh: apt-get download left no $package .deb in $tmp" >&2
    exit 1
  fi
  # Unpack beside the target and move it into place, so an interrupted run leaves no half tree.
  mkdir -p "$repo_root/out"
  staging="$(mktemp -d "$repo_root/out/openblas.XXXXXX")"
  dpkg -x "${debs[0]}" "$staging"
  if [[ ! -e "$staging/usr/lib/x86_64-linux-gnu/openblas-openmp/libblas.so.3" ]]; then
    rm -rf "$staging"
    echo "with_openblas.sh: ${debs[0]##*/} has no usr/lib/x86_64-linux-gnu/openblas-openmp/libblas.so.3" >&2
    exit 1
  fi
  rm -rf "$root"
  mv "$staging" "$root"
  rm -rf "$tmp"
  trap - EXIT
fi

export LD_LIBRARY_PATH="$libdir${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-2}"
coretype="OpenBLAS detects the CPU"
if [[ -n "${OPENBLAS_CORETYPE+set}" ]]; then
  if ((keep_coretype)); then
    coretype="OPENBLAS_CORETYPE=$OPENBLAS_CORETYPE kept"
  else
    coretype="OPENBLAS_CORETYPE=$OPENBLAS_CORETYPE removed (--keep-coretype keeps it), OpenBLAS detects the CPU"
    unset OPENBLAS_CORETYPE
  fi
fi
echo "with_openblas.sh: LD_LIBRARY_PATH starts with $libdir, OMP_NUM_THREADS=$OMP_NUM_THREADS; $coretype" >&2
exec "$@"

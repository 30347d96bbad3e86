#!/usr/bin/env bash
# A pipeline benchmark, the code of an earlier revision against this checkout's, in many short
# adjacent pairs: the way to see a change of a few per cent on a host whose speed drifts by a third
# within minutes (docs/performance.md). The measuring instrument is this checkout's
# benchmarks/pipeline.cpp in both builds; only the library's headers differ.
#
#   benchmarks/compare/bench_before_after.sh BASE_REV FILTER [PAIRS=24] [WORK_DIR=/tmp/dse-bench-ab]
#
# BASE_REV is checked out in a worktree under WORK_DIR, this checkout's benchmarks/pipeline.cpp is
# copied into it, and its dse_bench_pipeline is built; this checkout's build/release must hold a
# current one (scripts/build.sh --target dse_bench_pipeline). Each pair runs both binaries on FILTER
# for 0.15 s each, the order swapped every pair; paired_rounds.py prints, per benchmark, both
# medians and the median of the paired ratios base / new with its 95 % interval.
set -euo pipefail
case "${1:-}" in
  -h | --help)
    sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'
    exit 0
    ;;
  -*)
    echo "bench_before_after.sh: unknown option '$1'" >&2
    exit 2
    ;;
esac
cd "$(dirname "$0")/../.."
base_rev=${1:?usage: bench_before_after.sh BASE_REV FILTER [PAIRS] [WORK_DIR]}
filter=${2:?usage: bench_before_after.sh BASE_REV FILTER [PAIRS] [WORK_DIR]}
pairs=${3:-24}
work=${4:-/tmp/dse-bench-ab}
new_bin=$PWD/build/release/benchmarks/dse_bench_pipeline
[ -x "$new_bin" ] || { echo "bench_before_after.sh: build dse_bench_pipeline first ($new_bin)" >&2; exit 1; }
mkdir -p "$work"
if [ ! -d "$work/base" ]; then git worktree add --detach "$work/base" "$base_rev" >/dev/null; fi
cp benchmarks/pipeline.cpp "$work/base/benchmarks/pipeline.cpp"
(cd "$work/base" && cmake --preset release -DDSE_BUILD_PYTHON=OFF -DDSE_BUILD_TESTS=OFF >/dev/null &&
  cmake --build build/release -j2 --target dse_bench_pipeline >/dev/null)
python3 benchmarks/compare/paired_rounds.py --pairs "$pairs" --filter "$filter" \
  "$work/base/build/release/benchmarks/dse_bench_pipeline" "$new_bin"

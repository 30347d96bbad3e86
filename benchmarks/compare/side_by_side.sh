#!/usr/bin/env bash
# dse against PyTorch at the few-shot pipeline's own shapes, on the machine at hand, in one command:
#
#     benchmarks/compare/side_by_side.sh [--rounds N] [--out DIR] [--quick]
#
# Builds what it runs (the release preset: dse_bench_pipeline, dse_bench_kinematics, the Python
# module), then runs N (default 3) rounds, each one after the other: dse's C++ benchmarks
# (benchmarks/pipeline.cpp with FTZ/DAZ set, the FK rows of benchmarks/kinematics.cpp), dse's
# Python API at 1 and 2 threads (dse_python_pipeline.py) and PyTorch at 1 and 2 threads on Debian's
# OpenMP OpenBLAS (torch_pipeline_reference.py through with_openblas.sh, which refuses ATLAS;
# denormals flushed). After the rounds, one more run of dse and of torch without flushing shows
# whether subnormal numbers matter. side_by_side_table.py then writes DIR/table.md: every figure's
# median and range over the rounds, each ratio paired within its round, executed FLOPs and
# fractions of the FMA peak measured in the same round; a last run of BM_PipelineScaling gives
# DIR/scaling.png (members 1-50, batch 1-256, horizon 16-128, threads 1-2) and its table.
#
# Needs python3-torch and python3-numpy for /usr/bin/python3 (scripts/setup.sh --bench installs
# them). Run it on an otherwise idle machine: the 1-minute load average is recorded in every torch
# record and printed in the table.
set -euo pipefail

usage() {
  cat <<'EOF'
usage: benchmarks/compare/side_by_side.sh [--help] [--rounds N] [--out DIR] [--quick]

  --rounds N  alternating rounds of dse (C++ and Python) and torch (default 3)
  --out DIR   where the raw results and table.md go (default out/side-by-side/<UTC time>)
  --quick     short runs (a smoke test of the command; its figures are not figures)
  -h, --help  print this help and exit
EOF
}

rounds=3
out=""
quick=0
while (($# > 0)); do
  case "$1" in
    -h | --help)
      usage
      exit 0
      ;;
    --rounds)
      [[ $# -ge 2 && "$2" =~ ^[1-9][0-9]*$ ]] || {
        echo "side_by_side.sh: --rounds needs a positive integer" >&2
        exit 2
      }
      rounds="$2"
      shift 2
      ;;
    --out)
      [[ $# -ge 2 ]] || {
        echo "side_by_side.sh: --out needs a folder" >&2
        exit 2
      }
      out="$2"
      shift 2
      ;;
    --quick)
      quick=1
      shift
      ;;
    *)
      echo "side_by_side.sh: unknown option '$1' (see --help)" >&2
      exit 2
      ;;
  esac
done

here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
cd "$repo"
python=/usr/bin/python3
"$python" -c 'import numpy, torch' 2>/dev/null || {
  echo "side_by_side.sh: $python cannot import numpy and torch (apt-get install python3-numpy python3-torch)" >&2
  exit 1
}
[[ -n "$out" ]] || out="out/side-by-side/$(date -u +%Y-%m-%dT%H%M%SZ)"
mkdir -p "$out"

echo "side_by_side.sh: building (release preset)" >&2
cmake --preset release >/dev/null
cmake --build --preset release --target dse_bench_pipeline dse_bench_kinematics dse_python >"$out/build.log" 2>&1 || {
  echo "side_by_side.sh: the build failed, see $out/build.log" >&2
  exit 1
}
bench=build/release/benchmarks

{
  lscpu
  echo
  grep -m1 'cpu MHz' /proc/cpuinfo || true
  echo "perf: $(perf stat -e cycles true 2>&1 | grep -o 'not supported' | head -1 || true)"
  echo "git: $(git rev-parse --short HEAD)$(git diff --quiet HEAD -- include benchmarks python || echo ' (modified)')"
  echo "date: $(date -u +%Y-%m-%dT%H:%M:%SZ)"
  echo "busiest other processes:"
  ps -eo pcpu,comm --sort=-pcpu | head -6
} >"$out/machine.txt" 2>&1

min_time=0.5
torch_args=()
python_args=()
if ((quick)); then
  min_time=0.05
  torch_args=(--quick)
  python_args=(--quick)
fi

run_dse_cpp() {  # $1: output stem, $2...: extra flags
  local stem="$1"
  shift
  "$bench/dse_bench_pipeline" --benchmark_min_time="$min_time" --benchmark_format=json \
    --benchmark_filter='^BM_(FmaPeak|Bf16Peak|PipelineComposed|PipelineReplan|PipelineTrainingStep|PipelineMmdFk|ReadBandwidth)' \
    --benchmark_out="$stem-pipeline.json" --benchmark_out_format=json "$@" >/dev/null 2>"$stem-pipeline.log"
}

run_torch() {  # $1: output stem, $2...: extra flags
  local stem="$1"
  shift
  "$here/with_openblas.sh" "$python" "$here/torch_pipeline_reference.py" --threads 1,2 "${torch_args[@]}" "$@" \
    >"$stem-torch.jsonl" 2>"$stem-torch.log"
}

for ((r = 1; r <= rounds; ++r)); do
  stem="$out/round$r"
  echo "side_by_side.sh: round $r of $rounds: dse C++" >&2
  run_dse_cpp "$stem" --flush_denormals
  "$bench/dse_bench_kinematics" --benchmark_min_time="$min_time" --benchmark_filter='ControlPoints(Batched)?/' \
    --benchmark_format=json --benchmark_out="$stem-kinematics.json" --benchmark_out_format=json \
    >/dev/null 2>"$stem-kinematics.log"
  echo "side_by_side.sh: round $r of $rounds: dse Python" >&2
  for threads in 1 2; do
    DSE_NUM_THREADS=$threads PYTHONPATH="$repo/build/release/python" "$python" "$here/dse_python_pipeline.py" \
      "${python_args[@]}" >"$stem-python$threads.jsonl" 2>"$stem-python$threads.log"
  done
  echo "side_by_side.sh: round $r of $rounds: torch" >&2
  run_torch "$stem"
done
echo "side_by_side.sh: without flushing denormals: dse C++, torch" >&2
run_dse_cpp "$out/noflush"
run_torch "$out/noflush" --no-flush-denormal

echo "side_by_side.sh: the scaling of the fused composition (members, batch, horizon, threads)" >&2
"$bench/dse_bench_pipeline" --benchmark_min_time="$min_time" --benchmark_filter='^BM_(PipelineScaling|FmaPeak)' \
  --benchmark_repetitions=3 --flush_denormals --benchmark_format=json --benchmark_out="$out/scaling.json" --benchmark_out_format=json \
  >/dev/null 2>"$out/scaling.log"

"$python" "$here/side_by_side_table.py" "$out" >"$out/table.md"
{
  echo
  echo "## Scaling (after the rounds: medians of 3 repetitions)"
  echo
  "$python" "$here/scaling_plot.py" "$out/scaling.json" "$out/scaling.png" 2>/dev/null
  echo
  echo "![The fused composition's executed GFLOP/s over members, batch and horizon](scaling.png)"
} >>"$out/table.md"
echo "side_by_side.sh: wrote $out/table.md" >&2
cat "$out/table.md"

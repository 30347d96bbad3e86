#!/usr/bin/env bash
# `mpirun -n 2 few_shot ...` trains the same models, bit for bit, as one process, each model once
# and on both ranks, and rank 0 writes the same results (issue 29). A tiny configuration: seconds.
# Usage: same_models_as_one_process.sh FEW_SHOT MPIEXEC
set -euo pipefail
few_shot=$1 mpiexec=$2
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1  # CI runs as root
# One machine: shared memory only, and no cross-process memory access (containers often forbid it).
export OMPI_MCA_btl=self,vader OMPI_MCA_btl_vader_single_copy_mechanism=none
args=(--skill SpiralX --demos 2 3 --seeds 2 --prior-steps 40 --width 32 --depth 1 --trained-steps 30
      --fine-tune-steps 0 10 20)
fail() { echo "FAIL: $*"; exit 1; }
# A machine where the launcher itself cannot start two processes skips (77), with its words.
if ! "$mpiexec" -n 2 --oversubscribe true > "$dir/launch.log" 2>&1; then
  echo "SKIP: $mpiexec cannot start 2 processes here:"; head -5 "$dir/launch.log"; exit 77
fi

"$few_shot" "${args[@]}" --cache "$dir/one/cache" --out "$dir/one/out" > "$dir/one.log"
"$mpiexec" -n 2 --oversubscribe --tag-output "$few_shot" "${args[@]}" --cache "$dir/two/cache" \
  --out "$dir/two/out" > "$dir/two.log"

diff <(cd "$dir/one/cache" && ls) <(cd "$dir/two/cache" && ls) || fail "the caches hold different models"
models=0
for f in "$dir"/one/cache/*.dsepol; do
  cmp -s "$f" "$dir/two/cache/${f##*/}" || fail "${f##*/} differs between one process and two ranks"
  models=$((models + 1))
done
[ "$models" -gt 20 ] || fail "only $models models trained"
stores=$(grep -c -- ' -> ' "$dir/two.log" || true)
[ "$stores" -eq "$models" ] || fail "$stores stores for $models models: a model was trained twice or not by a rank"
for rank in 0 1; do
  grep -q "^\[[0-9]*,$rank\]<stdout>:.* -> " "$dir/two.log" || fail "rank $rank trained nothing"
done
# Every column but the search's wall time.
strip() { cut -d, -f1-16,18- "$1"; }
head -1 "$dir/one/out/runs.csv" | cut -d, -f17 | grep -qx search_seconds || fail "runs.csv's column 17 moved"
diff <(strip "$dir/one/out/runs.csv") <(strip "$dir/two/out/runs.csv") || fail "rank 0's runs.csv differs"
echo "mpirun -n 2: $models models bit for bit as one process, each trained once; runs.csv the same"

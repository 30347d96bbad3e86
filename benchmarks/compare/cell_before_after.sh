#!/usr/bin/env bash
# One few-shot cell's wall time, the code of an earlier revision against this checkout's, in
# alternating rounds: few_shot --skill SpiralX --demos 5 --seeds 1 on 2 threads, its two priors
# cached and the cell's own models not (a fresh copy of a priors-only cache each run). Prints every
# round, the paired ratios' median, whether results.md is identical, and the last round's phases:
# the cell's trainings side by side (from the cell's first line to the final fine-tune's) and the
# rest (that fine-tune, the searches, the scoring), from the log's lines stamped as they arrive.
#
#   benchmarks/compare/cell_before_after.sh BASE_REV [ROUNDS=3] [WORK_DIR=/tmp/dse-cell-ab]
#
# BASE_REV is built in a worktree under WORK_DIR (its few_shot target only); this checkout's
# build/release must hold a current few_shot (scripts/build.sh --target few_shot). NEW_ARGS, when
# set, are extra few_shot options of this checkout's runs and of the priors they start from (e.g.
# NEW_ARGS="--products bf16": other models, so results.md then differs by design).
set -euo pipefail
case "${1:-}" in
  -h | --help)
    sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'
    exit 0
    ;;
  -*)
    echo "cell_before_after.sh: unknown option '$1'" >&2
    exit 2
    ;;
esac
cd "$(dirname "$0")/../.."
base_rev=${1:?usage: cell_before_after.sh BASE_REV [ROUNDS] [WORK_DIR]}
rounds=${2:-3}
work=${3:-/tmp/dse-cell-ab}
new_bin=$PWD/build/release/tools/few_shot/few_shot
[ -x "$new_bin" ] || { echo "cell_before_after.sh: build few_shot first ($new_bin)" >&2; exit 1; }
mkdir -p "$work"
if [ ! -d "$work/base" ]; then git worktree add --detach "$work/base" "$base_rev" >/dev/null; fi
base_bin=$(find "$work/base/build/release" -name few_shot -type f -perm -u+x 2>/dev/null | head -n 1 || true)
if [ -z "$base_bin" ]; then
  (cd "$work/base" && cmake --preset release -DDSE_BUILD_PYTHON=OFF -DDSE_BUILD_TESTS=OFF >/dev/null &&
    cmake --build build/release -j2 --target few_shot >/dev/null)
  base_bin=$(find "$work/base/build/release" -name few_shot -type f -perm -u+x | head -n 1)
fi
read -r -a new_args <<<"${NEW_ARGS:-}"
priors_new=$work/priors${NEW_ARGS:+-$(echo "$NEW_ARGS" | tr -c 'A-Za-z0-9' _)}
run() {  # run SIDE BIN PRIORS [OPTION...] -> seconds
  rm -rf "$work/cache-$1" "$work/out-$1"
  cp -r "$3" "$work/cache-$1"
  local s e side=$1 bin=$2
  shift 3
  s=$(date +%s.%N)
  stdbuf -oL -eL "$bin" --skill SpiralX --demos 5 --seeds 1 "$@" --cache "$work/cache-$side" --out "$work/out-$side" 2>&1 |
    python3 -u -c 'import sys, time
t0 = time.time()
for line in sys.stdin: print("%.3f %s" % (time.time() - t0, line), end="")' >"$work/$side.log"
  e=$(date +%s.%N)
  echo "$e - $s" | bc
}
for priors in "$work/priors" "$priors_new"; do  # the two priors, trained once by this checkout
  [ -d "$priors" ] && continue
  options=()
  [ "$priors" = "$priors_new" ] && options=("${new_args[@]}")
  "$new_bin" --skill SpiralX --demos 5 --seeds 1 "${options[@]}" --cache "$priors" --out "$work/out-priors" >/dev/null 2>&1
  find "$priors" -name 'fewshot-*' -delete
done
ratios=()
for r in $(seq "$rounds"); do
  b=$(run base "$base_bin" "$work/priors")
  n=$(run new "$new_bin" "$priors_new" "${new_args[@]}")
  ratio=$(echo "scale=4; $b / $n" | bc)
  ratios+=("$ratio")
  echo "round $r: base $b s, new $n s, base / new $ratio"
done
printf '%s\n' "${ratios[@]}" | sort -n | awk '{a[NR]=$1} END {print "median paired ratio: " a[int((NR+1)/2)]}'
if cmp -s "$work/out-base/results.md" "$work/out-new/results.md"; then
  echo "results.md: identical"
else
  echo "results.md: differs"
fi
for side in base new; do
  awk -v side="$side" '/ == / && !c { c = $1 } /-fine-tuned, up to/ && !f { f = $1 } { last = $1 }
    END { printf "last %s run: trainings side by side %.2f s, the rest %.2f s (from %.2f s to %.2f s)\n",
          side, f - c, last - f, c, last }' "$work/$side.log"
done

#!/usr/bin/env bash
# Fuzzes every reader of outside data with libFuzzer (tests/fuzz): builds the `fuzz` preset
# (CMakePresets.json: Clang, libFuzzer + ASan + UBSan, -O1 with assertions) into build/fuzz, runs each
# fuzzer in turn and prints one summary line per fuzzer. Findings go to out/fuzz/<reader>/ (crash-*, oom-*, timeout-*, leak-*);
# exits 1 if there is any. Inputs are at most 16 KiB (-max_len): the larger regression inputs run
# whole in the replay tests.
set -euo pipefail
cd "$(dirname "$0")/.."

readers=(npy npz csv urdf stl policy composed_policy model_cache)

usage() {
  cat <<EOF
usage: scripts/fuzz.sh [--only READER[,READER...]] [SECONDS]

Runs each fuzzer for SECONDS (default 60) with -max_total_time, one after another, under nice.
  --only LIST   run only these readers (of: ${readers[*]})
  -h, --help    print this help
Seeds: tests/fuzz/corpus/<reader>/ and tests/fuzz/regressions/<reader>/; the growing corpus and
the findings: out/fuzz/<reader>/. Build jobs: DSE_FUZZ_JOBS (default 1).
EOF
}

seconds=60
selected=("${readers[@]}")
while [ $# -gt 0 ]; do
  case "$1" in
    -h|--help) usage; exit 0 ;;
    --only)
      [ $# -ge 2 ] || { echo "fuzz.sh: --only needs a list of readers" >&2; exit 2; }
      IFS=, read -r -a selected <<<"$2"
      for r in "${selected[@]}"; do
        [[ " ${readers[*]} " == *" $r "* ]] || { echo "fuzz.sh: unknown reader '$r' (of: ${readers[*]})" >&2; exit 2; }
      done
      shift 2 ;;
    -*) echo "fuzz.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
    *)
      [[ "$1" =~ ^[0-9]+$ && "$1" -gt 0 ]] || { echo "fuzz.sh: SECONDS must be a positive integer, got '$1'" >&2; exit 2; }
      seconds="$1"; shift ;;
  esac
done

# clang and libFuzzer's runtime come with the project's packages.
scripts/setup.sh
cmake --preset fuzz >/dev/null
cmake --build --preset fuzz -j "${DSE_FUZZ_JOBS:-1}" --target "${selected[@]/%/_fuzzer}"

status=0
summary=()
for r in "${selected[@]}"; do
  out="out/fuzz/$r"
  mkdir -p "$out/corpus"
  rm -f "$out"/crash-* "$out"/oom-* "$out"/timeout-* "$out"/leak-* "$out"/slow-unit-*
  seeds=("tests/fuzz/corpus/$r")
  [ -d "tests/fuzz/regressions/$r" ] && seeds+=("tests/fuzz/regressions/$r")
  dict=()
  [ -f "tests/fuzz/dict/$r.dict" ] && dict=(-dict="tests/fuzz/dict/$r.dict")
  echo "fuzz: $r for ${seconds} s (log: $out/fuzz.log)"
  start=$(date +%s)
  set +e
  nice -n 10 "build/fuzz/tests/fuzz/${r}_fuzzer" "$out/corpus" "${seeds[@]}" "${dict[@]}" \
    -max_total_time="$seconds" -max_len=16384 -rss_limit_mb=2048 -malloc_limit_mb=512 -timeout=10 \
    -artifact_prefix="$out/" -print_final_stats=1 >"$out/fuzz.log" 2>&1
  rc=$?
  set -e
  elapsed=$(( $(date +%s) - start ))
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$out/fuzz.log" | tail -1)
  findings=$(find "$out" -maxdepth 1 \( -name 'crash-*' -o -name 'oom-*' -o -name 'timeout-*' -o -name 'leak-*' \) | wc -l)
  corpus=$(find "$out/corpus" -type f | wc -l)
  if [ "$rc" -ne 0 ] && [ "$findings" -eq 0 ]; then findings=1; fi  # died without an artifact
  [ "$findings" -eq 0 ] || status=1
  summary+=("$(printf '%-16s execs %10s  time %5s s  corpus %5s  findings %s%s' "$r" "${execs:-?}" "$elapsed" \
    "$corpus" "$findings" "$([ "$findings" -eq 0 ] || echo "  (see $out/)")")")
done
echo
printf 'fuzz: %s\n' "${summary[@]}"
exit "$status"

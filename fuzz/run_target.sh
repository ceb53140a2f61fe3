#!/usr/bin/env bash
# Usage: fuzz/run_target.sh TARGET SECONDS [extra libFuzzer flags...]
# Runs one libFuzzer process at a time (-jobs=1 -workers=1) for SECONDS wall-clock in total,
# restarting after each crash / timeout / OOM (libFuzzer stops at the first one) and keeping
# the grown corpus in $WORK/TARGET, the seeds in fuzz/corpus/TARGET untouched.
set -u
T=$1; SECS=$2; shift 2
cd "$(dirname "$0")/.."
WORK=${WORK:-/work/scratch/fuzzwork}; LOGS=${LOGS:-/work/scratch/fuzzlogs}
mkdir -p "$WORK/$T" "$LOGS"
end=$(( $(date +%s) + SECS )); i=0
while :; do
  left=$(( end - $(date +%s) )); [ "$left" -le 5 ] && break
  i=$((i+1))
  RUSTC_BOOTSTRAP=1 cargo fuzz run "$T" "$WORK/$T" "fuzz/corpus/$T" -- \
    -jobs=1 -workers=1 -rss_limit_mb=2048 -timeout=5 -max_total_time="$left" \
    -print_final_stats=1 "$@" > "$LOGS/$T.$i.driver.log" 2>&1
  mv fuzz-0.log "$LOGS/$T.$i.log" 2>/dev/null
  echo "segment $i done: $(grep -E '^SUMMARY|Done [0-9]+ runs' "$LOGS/$T.$i.log" | tail -1)"
done

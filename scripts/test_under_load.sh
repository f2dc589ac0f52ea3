#!/usr/bin/env bash
# The test suite N times in a row while BUSY processes keep the cores busy (default 5 runs, 2 busy loops).
#
#   scripts/test_under_load.sh [RUNS] [BUSY]
#   TEST_CMD='.venv/bin/python -m pytest' scripts/test_under_load.sh   # another command than make test
#
# Prints each run's result and wall time; exits non-zero if any run failed. The busy loops are
# stopped on exit, whatever happens.
set -u
runs=${1:-5}
busy=${2:-2}
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null; done; }
trap cleanup EXIT
trap 'exit 130' INT TERM  # stop here (the EXIT trap stops the busy loops), not at the next run
for _ in $(seq "$busy"); do
  python3 -c 'while True: pass' &
  pids+=($!)
done
echo "busy loops: ${pids[*]} on $(nproc) cores"
failed=0
for i in $(seq "$runs"); do
  start=$(date +%s)
  if ${TEST_CMD:-make test} > "/tmp/test_under_load.$i.log" 2>&1; then result=passed; else result=FAILED; failed=$((failed + 1)); fi
  echo "run $i: $result in $(( $(date +%s) - start )) s ($(tail -1 "/tmp/test_under_load.$i.log"))"
done
echo "$((runs - failed)) of $runs runs passed"
exit $((failed > 0))

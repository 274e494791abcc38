#!/usr/bin/env bash
# Stops every training run of a study right after its next evaluation: SIGTERM as soon as the
# run's metrics.csv grows (its evaluation's checkpoint is written with that row), so that it
# saves no update after its last checkpoint and its resume repeats an uninterrupted run.
# Returns once every run it watched was signalled. Check with check_checkpoints.py.
# Only for code that holds a SIGTERM back until its checkpoint is written (the team study's
# ec11904): a run of 9e118df (the paper sweep's) dies on it mid-write and keeps the
# checkpoint of the evaluation before; stop those with a plain SIGTERM between evaluations.
#
#   bash docs/results/tools/stop_after_evaluation.sh STUDY_DIR
set -euo pipefail
study=${1:?usage: stop_after_evaluation.sh STUDY_DIR}
declare -A size pid
for run in "$study"/*_seed*; do
    p=$(pgrep -f "ccrl-train .*hydra.run.dir=$run\$") || continue
    pid[$run]=$p
    size[$run]=$(stat -c %s "$run/metrics.csv" 2> /dev/null || echo 0)
    echo "$(date +%T) watching $run (pid $p)"
done
while [ ${#pid[@]} -gt 0 ]; do
    for run in "${!pid[@]}"; do
        now=$(stat -c %s "$run/metrics.csv" 2> /dev/null || echo 0)
        if [ "$now" != "${size[$run]}" ]; then
            kill -TERM "${pid[$run]}" 2> /dev/null || true
            echo "$(date +%T) SIGTERM to $run (metrics.csv now $now bytes)"
            unset "pid[$run]"
        fi
    done
    sleep 0.02  # the checkpoint follows the row within milliseconds; the next rollout, seconds
done

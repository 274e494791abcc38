#!/usr/bin/env bash
# Stops every training run of a study right after its next evaluation, so that its checkpoint
# is that evaluation's and its resume repeats an uninterrupted run: once the run's metrics.csv
# has grown and its checkpoints/last.pt has been written after that row (newer than
# metrics.csv, no last.pt.partial left), SIGTERM, before the next rollout ends.
# Waiting for the checkpoint matters for code that dies on a SIGTERM at once (the paper
# sweep's 9e118df): signalled while it wrote the checkpoint, it would keep the one before.
# Code that holds a SIGTERM back until its checkpoint is written (the team study's ec11904)
# is stopped the same way. A run whose checkpoint has not followed its row within
# CHECKPOINT_WAIT seconds (60) is signalled anyway, with a warning.
# Returns once every run it watched was signalled. Check with check_checkpoints.py.
#
#   bash docs/results/tools/stop_after_evaluation.sh STUDY_DIR [STUDY_DIR ...]
set -euo pipefail
[ $# -gt 0 ] || { echo "usage: stop_after_evaluation.sh STUDY_DIR [STUDY_DIR ...]" >&2; exit 2; }
CHECKPOINT_WAIT=${CHECKPOINT_WAIT:-60}
POLL=${POLL:-0.2}  # seconds between looks at every run
declare -A size pid grown
for study in "$@"; do
    while IFS= read -r metrics; do
        run=$(dirname "$metrics")
        p=$(pgrep -f "ccrl-train .*hydra.run.dir=$run\$") || continue
        pid[$run]=$p
        size[$run]=$(stat -c %s "$metrics")
        echo "$(date +%T) watching $run (pid $p)"
    done < <(find "$study" -name metrics.csv -path '*_seed*' | sort)
done

checkpointed() {  # the run's checkpoint was written after its last metrics row
    local run=$1
    [ ! -e "$run/checkpoints/last.pt.partial" ] && [ -f "$run/checkpoints/last.pt" ] \
        && [ "$(stat -c %.9Y "$run/checkpoints/last.pt")" \> "$(stat -c %.9Y "$run/metrics.csv")" ]
}

while [ ${#pid[@]} -gt 0 ]; do
    for run in "${!pid[@]}"; do
        if [ -z "${grown[$run]:-}" ]; then
            [ "$(stat -c %s "$run/metrics.csv")" != "${size[$run]}" ] || continue
            grown[$run]=$(date +%s)
        fi
        if checkpointed "$run"; then
            kill -TERM "${pid[$run]}" 2> /dev/null || true
            echo "$(date +%T) SIGTERM to $run (checkpoint written after its evaluation)"
        elif [ $(( $(date +%s) - ${grown[$run]} )) -ge "$CHECKPOINT_WAIT" ]; then
            kill -TERM "${pid[$run]}" 2> /dev/null || true
            echo "$(date +%T) SIGTERM to $run: WARNING no checkpoint newer than its" \
                 "evaluation after ${CHECKPOINT_WAIT} s; see check_checkpoints.py"
        else
            continue
        fi
        unset "pid[$run]"
    done
    # the checkpoint follows the row within a second, the next rollout's end takes seconds
    # or more; a shorter poll costs a core's worth of stat calls over a whole study
    sleep "$POLL"
done

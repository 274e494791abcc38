#!/usr/bin/env bash
# Trains the one-change CCPPO runs of docs/REPRODUCE.md ("The training differences to test")
# JOBS at a time (default 2, one per core), from the install of 9e118df that phase 2 of the
# paper sweep uses, each to the paper's budget. A run with a checkpoint resumes from it; a run
# with a summary.json is done and skipped; a run that trains already is left alone. Order:
# the step limit as terminal, then seed luck, then the switch rule, so that each ablation's
# three seeds finish close together. Counting every ccrl-train job, it waits while the paper
# sweep's queue.sh keeps its runs going, so the two queues can run one after the other:
#
#   nohup bash -c 'bash /tmp/sweep_scripts/queue.sh; bash /tmp/sweep_scripts/ablations_queue.sh' &
#
# It returns when the last run has started. Run it from the repository root, from a copy
# outside the work tree (bash reads a script as it runs); kill it before stopping the jobs
# with docs/results/tools/stop_after_evaluation.sh docs/results/generalization_gap/ablations.
set -euo pipefail
JOBS=${JOBS:-2}
TRAIN=${TRAIN:-/tmp/venv_sweep/bin/ccrl-train}
LOGS=${LOGS:-/tmp/sweeplogs}
SETTLE=${SETTLE:-60}  # seconds for a started job to show up in pgrep
A=docs/results/generalization_gap/ablations
COMMON=(train.num_threads=1 progress=false logger=none preset=paper algorithm=ccppo
        curriculum.stop_when_converged=false)
mkdir -p "$LOGS"

start() {  # ablation seed the one change (empty for seed luck)
    local run=$A/$1/ccppo_seed$2 resume=()
    [ -f "$run/summary.json" ] && return 0
    if pgrep -f "ccrl-train .*hydra.run.dir=$run\$" > /dev/null; then
        echo "already training: $run"
        return 0
    fi
    while [ "$(pgrep -fc 'bin/ccrl-train ')" -ge "$JOBS" ]; do sleep 30; done
    [ -f "$run/checkpoints/last.pt" ] && resume=("resume=$run")
    echo "$(date +%T) start $run"
    # shellcheck disable=SC2086  # $3 is one override or none
    nohup nice -n 19 "$TRAIN" "${COMMON[@]}" "seed=$2" $3 "${resume[@]}" "hydra.run.dir=$run" \
        > "$LOGS/ablation_$1_seed$2.log" 2>&1 &
    sleep "$SETTLE"
}

# loss.bootstrap_truncation is 9e118df's name for algorithm.learner.bootstrap_truncation
for seed in 1 11 30; do start terminal "$seed" loss.bootstrap_truncation=false; done
for seed in 2 3 4; do start seeds "$seed" ""; done
for seed in 1 11 30; do start threshold_0.99 "$seed" curriculum.threshold=0.99; done

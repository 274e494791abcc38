#!/usr/bin/env bash
# Evaluates every done run of the paper sweep (both phases, see continue.sh) and of the
# generalisation ablations (docs/results/generalization_gap/ablations/queue.sh) that has no
# evaluation yet, with evaluate_command.txt's protocol, from the same install of 9e118df.
# With --watch it looks again every two minutes until killed. Run from the repository root
# (copy it outside the work tree first if you may edit it while it watches: bash reads a
# script as it runs).
set -euo pipefail
EVALUATE=${EVALUATE:-/tmp/venv_sweep/bin/ccrl-evaluate}
MAPS='maps.test=[paper/t1,paper/t2,paper/t3,paper/t4,paper/t5,test/t1_small_office,test/t2_warehouse,test/t3_maze,test/t4_large_hall,test/t5_irregular]'

evaluate_done() {
    for run in docs/results/paper_sweep/*_seed* docs/results/paper_sweep_budget/*_seed* \
               docs/results/generalization_gap/ablations/*/*_seed*; do
        [ -f "$run/summary.json" ] && [ ! -f "$run/evaluation.csv" ] || continue
        sleep 30  # let the job's process exit
        echo "$(date +%H:%M:%S) evaluating $run"
        # At the shell's niceness, ahead of the training jobs (nice 10 and 19): a minute
        # or two. hydra.run.dir keeps Hydra's own log out of the tree.
        "$EVALUATE" preset=paper "checkpoint=$run" "$MAPS" "out_dir=$run" \
            "hydra.run.dir=/tmp/evalruns/$(basename "$(dirname "$run")")_$(basename "$run")" \
            || echo "$(date +%H:%M:%S) $run: ccrl-evaluate failed; rerun this script"
    done
}

evaluate_done
while [ "${1:-}" = "--watch" ]; do
    sleep 120
    evaluate_done
done

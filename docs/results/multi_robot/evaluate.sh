#!/usr/bin/env bash
# Evaluates the team study (run.sh) from the same install: each done run that has no
# evaluation yet, then the frontier planner and the random policy alone and as a team of
# two (once), on the paper's five test maps, 20 episodes each, eval seed 0, in the paper's
# setting: the protocol of the paper sweep (docs/results/paper_sweep/evaluate_command.txt).
# The rows go into each run's directory and baselines/, where ccrl-report finds them.
# With --watch it looks again every two minutes until killed. Run from the repository root.
set -euo pipefail
EVALUATE=${EVALUATE:-/tmp/venv_team/bin/ccrl-evaluate}
STUDY=docs/results/multi_robot
MAPS='maps.test=[paper/t1,paper/t2,paper/t3,paper/t4,paper/t5]'

evaluate() {  # out_dir overrides... (hydra.run.dir keeps Hydra's own log out of the tree)
    local out=$1
    shift
    "$EVALUATE" preset=paper "$MAPS" "$@" "out_dir=$out" \
        "hydra.run.dir=/tmp/evalruns/multi_robot_$(basename "$out")_$$" \
        || echo "$(date +%H:%M:%S) $out $*: ccrl-evaluate failed; rerun this script"
}

baselines() {
    [ -f "$STUDY/baselines/evaluation.csv" ] && return
    for robots in 1 2; do
        for policy in frontier random; do
            echo "$(date +%H:%M:%S) evaluating $policy env.num_robots=$robots"
            evaluate "$STUDY/baselines" "policy=$policy" "env.num_robots=$robots"
        done
    done
}

evaluate_done() {
    for run in "$STUDY"/*_seed*; do
        # done: ended at its budget (a run stopped by a signal names the signal there)
        grep -qE '"ended": "(budget|converged)"' "$run/summary.json" 2> /dev/null \
            && [ ! -f "$run/evaluation.csv" ] || continue
        sleep 30  # let the job's process exit
        echo "$(date +%H:%M:%S) evaluating $run"
        evaluate "$run" "checkpoint=$run"  # a team checkpoint evaluates with its own team
    done
}

baselines
evaluate_done
while [ "${1:-}" = "--watch" ]; do
    sleep 120
    evaluate_done
done

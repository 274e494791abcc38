#!/usr/bin/env bash
# The team study (docs/MULTI_ROBOT.md): CCPPO in the paper's setting, seeds 1, 11 and 30, one
# robot (PPO + DrAC) against a team of two (MAPPO), each run to the same 150,000 vectorised
# steps with the same env copies per stage, so every robot of either arm trains on the same
# number of transitions. Every run comes from one install of commit ec11904, outside the
# work tree. Run from the repository root; it starts the jobs in the background and returns.
# A run is done when its summary.json says it ended at its budget (one stopped by a signal
# says the signal's name there); a run stopped by a signal resumes from its
# checkpoint when this script is run again. Stop the jobs with SIGTERM; a run stopped
# between two evaluations keeps the updates since the last one, and resumed from there it
# starts new episodes rather than repeating the uninterrupted run exactly (RUNLOG.md says
# where each run stood at each stop); `bash docs/results/tools/stop_after_evaluation.sh
# docs/results/multi_robot` stops each one right after its next evaluation instead.
#
# Install first (about 3 minutes):
#   mkdir -p /tmp/ccrl_ec11904 && git archive ec11904 | tar -x -C /tmp/ccrl_ec11904
#   python3 -m venv /tmp/venv_team && /tmp/venv_team/bin/pip install torch==2.13.0 /tmp/ccrl_ec11904
set -euo pipefail
COMMIT=ec11904
TRAIN=${TRAIN:-/tmp/venv_team/bin/ccrl-train}
STUDY=docs/results/multi_robot
LOGS=${LOGS:-/tmp/teamlogs}
NICENESS=${NICENESS:-10}  # the paper sweep's Table I jobs run at nice 10 too
mkdir -p "$LOGS"
if [ ! -x "$TRAIN" ]; then
    echo "no install of $COMMIT at $TRAIN: see the install lines at the top of $0" >&2
    exit 1
fi

done_run() {  # ended at its budget, not stopped by a signal
    grep -qE '"ended": "(budget|converged)"' "$1/summary.json" 2> /dev/null
}

start() {  # run_dir seed overrides...
    local run=$1 seed=$2
    shift 2
    done_run "$run" && { echo "done: $run"; return; }
    if pgrep -f "ccrl-train .*hydra.run.dir=$run\$" > /dev/null; then
        echo "already training: $run"
        return
    fi
    local resume=()
    [ -f "$run/checkpoints/last.pt" ] && resume=("resume=$run")
    echo "start $run (nice $NICENESS)"
    nohup nice -n "$NICENESS" "$TRAIN" train.num_threads=1 progress=false logger=none \
        preset=paper algorithm=ccppo train.max_steps=150000 \
        curriculum.stop_when_converged=false "seed=$seed" "$@" "${resume[@]}" \
        "hydra.run.dir=$run" > "$LOGS/$(basename "$run").log" 2>&1 &
}

for seed in 1 11 30; do
    start "$STUDY/one_robot_seed$seed" "$seed"
    start "$STUDY/two_robots_seed$seed" "$seed" env.num_robots=2 algorithm/learner=mappo
done

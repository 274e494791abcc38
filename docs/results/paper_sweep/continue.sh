#!/usr/bin/env bash
# Continues the paper sweep (docs/REPRODUCE.md) where its committed checkpoints stand, from an install
# of commit 9e118df outside the work tree, so that every run stays one version of the code.
# Run from the repository root; it starts the jobs in the background and returns.
#
#   phase 1 (docs/results/paper_sweep):        every run until it converges on its last stage
#                                               or reaches 300,000 vectorised steps; nice 10
#   phase 2 (docs/results/paper_sweep_budget): a copy of each finished phase-1 run, continued
#                                               to 300,000 vectorised steps; CCPPO and PPO
#                                               (Table I) at nice 10, CPPO at nice 19
#
# A run is done when its summary.json exists (9e118df writes it only when the training loop
# ends). A run stopped by a signal resumes from the checkpoint of its last evaluation. A done
# phase-1 run is never resumed: 9e118df would train a converged run for one more evaluation
# interval before stopping again.
#
# ONLY=RUN_DIR starts that run alone (queue.sh's way to run a few at a time).
#
# Install first (about 3 minutes):
#   mkdir -p /tmp/ccrl_9e118df && git archive 9e118df | tar -x -C /tmp/ccrl_9e118df
#   python3 -m venv /tmp/venv_sweep && /tmp/venv_sweep/bin/pip install torch==2.13.0 /tmp/ccrl_9e118df
set -euo pipefail
TRAIN=${TRAIN:-/tmp/venv_sweep/bin/ccrl-train}
SWEEP=docs/results/paper_sweep
BUDGET=docs/results/paper_sweep_budget
LOGS=${LOGS:-/tmp/sweeplogs}
ONLY=${ONLY:-}
mkdir -p "$LOGS" "$BUDGET"

start() {  # run_dir algorithm seed stop_when_converged niceness
    [ -z "$ONLY" ] || [ "$ONLY" = "$1" ] || return 0
    # 9e118df has no run-directory lock: never start a second job on a run that trains.
    if pgrep -f "ccrl-train .*hydra.run.dir=$1\$" > /dev/null; then
        echo "already training: $1"
        return
    fi
    local resume=()
    [ -f "$1/checkpoints/last.pt" ] && resume=("resume=$1")
    echo "start $1 (stop_when_converged=$4, nice $5)"
    nohup nice -n "$5" "$TRAIN" train.num_threads=1 progress=false logger=none preset=paper \
        "curriculum.stop_when_converged=$4" "seed=$3" "algorithm=$2" "${resume[@]}" \
        "hydra.run.dir=$1" > "$LOGS/$(basename "$(dirname "$1")")_$(basename "$1").log" 2>&1 &
}

for algorithm in ccppo cppo ppo; do
    for seed in 1 11 30 80 90; do
        run=${algorithm}_seed${seed}
        if [ ! -f "$SWEEP/$run/summary.json" ]; then
            start "$SWEEP/$run" "$algorithm" "$seed" true 10
        elif [ ! -f "$BUDGET/$run/summary.json" ]; then
            if [ ! -d "$BUDGET/$run" ]; then
                cp -r "$SWEEP/$run" "$BUDGET/$run"
                rm -f "$BUDGET/$run"/evaluation* "$BUDGET/$run/summary.json" "$BUDGET/$run/train.log"
            fi
            niceness=10
            [ "$algorithm" = cppo ] && niceness=19  # Table I's two rows first
            start "$BUDGET/$run" "$algorithm" "$seed" false "$niceness"
        fi
    done
done

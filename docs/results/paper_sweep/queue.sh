#!/usr/bin/env bash
# Runs phase 2's unfinished runs (see continue.sh) JOBS at a time, default 2: one job per core
# samples about 1.11x what five side by side do (docs/PERFORMANCE.md, "Sweeps"). Table I's
# runs first: PPO, then CPPO (CCPPO's are done). It returns when the last run has started;
# start it with nohup, from a copy outside the work tree beside a copy of continue.sh (bash
# reads a script as it runs). Kill it before stopping the jobs with stop_after_evaluation.sh,
# or it starts the next run as each one stops.
set -euo pipefail
JOBS=${JOBS:-2}
BUDGET=docs/results/paper_sweep_budget
for run in "$BUDGET"/ppo_seed* "$BUDGET"/cppo_seed*; do
    [ -f "$run/summary.json" ] && continue
    while [ "$(pgrep -fc 'bin/ccrl-train ')" -ge "$JOBS" ]; do sleep 30; done
    ONLY=$run bash "$(dirname "$0")/continue.sh"
    sleep 60  # let the job show up in pgrep before counting again
done

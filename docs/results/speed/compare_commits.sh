#!/usr/bin/env bash
# One ccrl-train command from two versions of the code, alternating in fresh processes:
# BASE (a commit, checked out into a temporary worktree and run through PYTHONPATH) and the
# working tree (the installed editable ccrl), after one untimed round of each. Prints each run's transitions_per_s and the
# seconds of summary.json; run from the repository root with its venv's python.
#
#   docs/results/speed/compare_commits.sh BASE [ROUNDS] [ccrl-train overrides...]
#   docs/results/speed/compare_commits.sh 41aebef 2 algorithm=ccppo seed=1 train.max_steps=4000
set -euo pipefail
BASE=$1; ROUNDS=${2:-2}; shift 2 || shift $#
OVERRIDES=("$@")
[ ${#OVERRIDES[@]} -gt 0 ] || OVERRIDES=(algorithm=ccppo seed=1 train.max_steps=4000)
PYTHON=${PYTHON:-$(pwd)/.venv/bin/python}
WORK=$(mktemp -d)
trap 'git worktree remove --force "$WORK/base" > /dev/null 2>&1 || true; rm -rf "$WORK"' EXIT
git worktree add --detach -q "$WORK/base" "$BASE"
for round in $(seq 0 "$ROUNDS"); do  # round 0 warms numba's and inductor's caches, untimed
    for code in base work; do
        run=$WORK/${code}_$round
        # Outside the repository, so that `python -m ccrl...` imports the version asked for.
        (cd "$WORK" && if [ "$code" = base ]; then export PYTHONPATH=$WORK/base; fi
         "$PYTHON" -m ccrl.cli.train "${OVERRIDES[@]}" progress=false logger=none \
             "hydra.run.dir=$run" > "$run.log" 2>&1)
        [ "$round" = 0 ] && continue
        "$PYTHON" - "$code" "$round" "$run/summary.json" <<'PY'
import json, sys
code, round_, path = sys.argv[1:]
summary = json.load(open(path))
seconds = {key: round(value, 1) for key, value in summary["seconds"].items()}
print(f"{code} round {round_}: {summary['transitions_per_s']} transitions/s, seconds {seconds}")
PY
    done
done

#!/bin/bash
# first_update seconds of ccrl-train runs with algorithm.learner.compile=true: a cold inductor cache,
# a warm one (the second run), and the second run with torch's caches switched off.
B=${CCRL_TRAIN:-ccrl-train}
ARGS="maps.train=[tiny/box] train.max_steps=8 env.num_envs_per_map=1 train.rollout_steps=8 eval.every=8 eval.episodes=1 env.max_episode_steps=10 progress=false logger=none algorithm.learner.compile=true"
run() { # name, env...
  local name=$1; shift
  env "$@" $B $ARGS hydra.run.dir=$W/$name >/dev/null 2>&1
  python3 -c "import json;print('$LOAD', '$name', json.load(open('$W/$name/summary.json'))['seconds']['first_update'])"
}
for LOAD in idle loaded; do
  W=$(mktemp -d /tmp/cachebench.XXXX); C=$W/cache
  pids=""
  if [ $LOAD = loaded ]; then
    for i in 1 2; do python3 -c 'while 1: pass' & pids="$pids $!"; done
  fi
  run cold TORCHINDUCTOR_CACHE_DIR=$C
  run warm TORCHINDUCTOR_CACHE_DIR=$C
  run nocache TORCHINDUCTOR_CACHE_DIR=$C TORCHINDUCTOR_FX_GRAPH_CACHE=0 TORCHINDUCTOR_AUTOGRAD_CACHE=0
  run warm2 TORCHINDUCTOR_CACHE_DIR=$C
  [ -n "$pids" ] && kill $pids
done

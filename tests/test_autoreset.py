"""TorchRL's native auto-reset route (``native_autoreset=True``): the same rollouts as the
masked-reset protocol, the true final observation in ``"next"``, the new episode's first
observation at the root of the following step."""

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from ccrl.agent.losses import make_advantage
from ccrl.agent.models import make_agent
from ccrl.env.builders import (
    NativeAutoResetEnv,
    NativeAutoResetSerialEnv,
    make_env,
    make_parallel_env,
)
from ccrl.env.maps import UNKNOWN
from ccrl.env.simulator import ExplorationEnv
from ccrl.env.transforms import SizeAdaptiveState

BACKENDS = ["numba", "torch"]
# Short episodes: truncations as well as collisions (terminations) within a short rollout.
SHORT = {"max_steps": 25}


def _rollout(env, steps=120, seed=0):
    """Step outputs and the roots handed to the next step, both stacked along time."""
    generator = torch.Generator().manual_seed(seed)
    td = env.reset()
    outputs, roots = [], []
    for _ in range(steps):
        td["action"] = torch.randint(0, 3, env.batch_size, generator=generator)
        output, td = env.step_and_maybe_reset(td)
        outputs.append(output)
        # The root's leftover action is not an observation (the policy overwrites it):
        # TorchRL's masked reset zeroes it on reset copies, the native route leaves it.
        roots.append(td.exclude("action"))
    return torch.stack(outputs, -1), torch.stack(roots, -1)


def assert_identical(first, second):
    keys = set(first.keys(True, True))
    assert keys == set(second.keys(True, True))
    different = sorted(str(key) for key in keys if not torch.equal(first[key], second[key]))
    assert not different, f"entries differ: {different}"


def _both_protocols(make, **kwargs):
    old = _rollout(make(native_autoreset=False), **kwargs)
    new = _rollout(make(native_autoreset=True), **kwargs)
    assert old[0]["next", "truncated"].any() and old[0]["next", "terminated"].any()
    return old, new


# -- the same rollouts as the masked-reset protocol ---------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_simulator_rollouts_match_the_masked_reset_protocol(backend):
    def make(**kwargs):
        return ExplorationEnv("train/l2_corridor", 6, backend=backend, seed=2, **SHORT, **kwargs)

    (old_steps, old_roots), (new_steps, new_roots) = _both_protocols(make)
    assert_identical(old_steps, new_steps)
    assert_identical(old_roots, new_roots)


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("options", [{}, {"rotation": True}, {"keep_raw": True}])
def test_make_env_rollouts_match_the_masked_reset_protocol(backend, options):
    def make(**kwargs):
        return make_env("train/l2_corridor", 6, backend=backend, seed=2, **SHORT, **options,
                        **kwargs)

    (old_steps, old_roots), (new_steps, new_roots) = _both_protocols(make)
    assert_identical(old_steps, new_steps)
    assert_identical(old_roots, new_roots)


@pytest.mark.slow
def test_serial_env_rollouts_match_the_masked_reset_protocol():
    def make(**kwargs):
        return make_parallel_env(["train/l1_loop", "train/l2_corridor"], 3, num_workers=0,
                                 seed=2, **SHORT, **kwargs)

    assert isinstance(make(native_autoreset=True), NativeAutoResetSerialEnv)
    (old_steps, old_roots), (new_steps, new_roots) = _both_protocols(make)
    assert_identical(old_steps, new_steps)
    assert_identical(old_roots, new_roots)


@pytest.mark.slow
def test_parallel_env_rollouts_match_the_masked_reset_protocol():
    rollouts = []
    for native in (False, True):
        env = make_parallel_env(["tiny/box", "train/l2_corridor"], 2, num_workers=2, seed=2,
                                native_autoreset=native, **SHORT)
        try:
            rollouts.append(_rollout(env, steps=60))
        finally:
            env.close()
    (old_steps, old_roots), (new_steps, new_roots) = rollouts
    assert old_steps["next", "done"].any()
    assert_identical(old_steps, new_steps)
    assert_identical(old_roots, new_roots)


@pytest.mark.slow
def test_backends_agree_under_native_autoreset():
    numba_run = _rollout(make_env("train/l2_corridor", 6, backend="numba", seed=3, **SHORT))
    torch_run = _rollout(make_env("train/l2_corridor", 6, backend="torch", seed=3, **SHORT))
    assert_identical(numba_run[0], torch_run[0])
    assert_identical(numba_run[1], torch_run[1])


# -- episode boundaries -------------------------------------------------------------------
def test_next_holds_the_final_observation_and_the_root_the_new_episode():
    env = make_env("train/l2_corridor", 6, seed=2, keep_raw=True, **SHORT)
    steps, roots = _rollout(env)
    state = SizeAdaptiveState()
    final = steps["next"]
    # "next" is the observation the step produced, also where an episode ended: the state
    # of that known map (not blanked to NaN / 0 as TorchRL's own native route would).
    assert torch.isfinite(final["aux_obs"]).all()
    assert torch.equal(state.build(final.clone())["map_obs"], final["map_obs"])
    known = (final["known_map"] != UNKNOWN).flatten(-2).sum(-1)
    assert torch.allclose(final["explore_rate"], known / env.base_env.num_cells)
    done = final["done"].squeeze(-1)
    terminated, truncated = final["terminated"].squeeze(-1), final["truncated"].squeeze(-1)
    assert torch.equal(done, terminated | truncated) and not (terminated & truncated).any()
    # A collision leaves the agent where it stood.
    collided = final["collision"].squeeze(-1)
    assert collided.any()
    assert torch.equal(final["position"][collided], steps["position"][collided])
    # An episode is truncated exactly when it reaches the step limit.
    for copy in range(6):
        ends = done[copy].nonzero().squeeze(-1)
        lengths = torch.diff(ends, prepend=torch.tensor([-1]))
        assert torch.equal(truncated[copy][ends], lengths == SHORT["max_steps"])
    # The root after an episode end is a new episode: not done, its own known map and
    # state, and the next step continues from it.
    copy, t = done[:, :-1].nonzero()[0].tolist()
    after = roots[copy, t]
    assert not after["done"].any() and not after["truncated"].any()
    assert not torch.equal(after["known_map"], final[copy, t]["known_map"])
    assert torch.equal(state.build(after.clone())["map_obs"], after["map_obs"])
    assert not after["collision"].any()
    assert (steps[copy, t + 1]["position"] == after["position"]).all()
    assert (final[copy, t + 1]["position"] - after["position"]).abs().sum() <= 1


def test_torchrls_own_transformed_env_would_blank_the_final_observation():
    # Why ccrl.env.builders.NativeAutoResetEnv exists: TorchRL assumes "next" of a finished copy
    # already holds the next episode and overwrites it with NaN / 0.
    env = TransformedEnv(ExplorationEnv("train/l2_corridor", 6, seed=2, native_autoreset=True,
                                        **SHORT), SizeAdaptiveState())
    steps, _ = _rollout(env, steps=60)
    done = steps["next", "done"].squeeze(-1)
    assert done.any() and steps["next", "aux_obs"][done].isnan().all()


def test_a_plain_step_never_restarts_a_copy():
    env = make_env("train/l3_rooms", 2, seed=0, max_steps=3)
    td = env.reset()
    for _ in range(3):
        td["action"] = torch.zeros(2, dtype=torch.long)  # turning: no collision
        td = env.step(td)["next"]
    assert td["truncated"].all() and env.base_env.step_count.tolist() == [3, 3]


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_masked_reset_still_restarts_only_the_masked_copies(backend):
    env = make_env("train/l3_rooms", 4, backend=backend, seed=0)
    td = env.reset()
    for _ in range(5):
        td["action"] = torch.full((4,), 2)
        _, td = env.step_and_maybe_reset(td)
    before = td["map_obs"].clone()
    td.set("_reset", torch.tensor([[False], [True], [False], [False]]))
    after = env.reset(td)
    assert torch.equal(after["map_obs"][[0, 2, 3]], before[[0, 2, 3]])
    assert not torch.equal(after["map_obs"][1], before[1])
    assert env.base_env.step_count.tolist() == [5, 0, 5, 5]


# -- collectors and GAE -------------------------------------------------------------------
def _collect(native: bool) -> tuple:
    torch.manual_seed(0)
    agent = make_agent()
    env = make_parallel_env(["tiny/box", "train/l2_corridor"], 3, num_workers=0, seed=4,
                            native_autoreset=native, **SHORT)
    collector = Collector(env, agent.get_policy_operator(), frames_per_batch=2 * 3 * 80,
                          total_frames=-1, auto_register_policy_transforms=False)
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    with torch.no_grad():
        make_advantage(agent, gamma=0.99, lmbda=0.95)(batch)
    return batch


@pytest.mark.slow
def test_collector_batches_and_gae_match_the_masked_reset_protocol():
    old, new = _collect(False), _collect(True)
    assert old["next", "truncated"].any() and old["next", "terminated"].any()
    assert_identical(old, new)
    assert torch.isfinite(new["advantage"]).all()
    assert torch.equal(old["advantage"], new["advantage"])


def test_make_env_uses_the_native_route_and_passes_torchrl_checks():
    env = make_env("train/l1_loop", 3, seed=0)
    assert isinstance(env, NativeAutoResetEnv) and env.base_env.native_autoreset
    check_env_specs(env)
    assert type(make_env("train/l1_loop", 3, native_autoreset=False)) is TransformedEnv

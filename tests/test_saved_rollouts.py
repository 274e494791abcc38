"""Saved rollouts: today's one-robot env reproduces, bit for bit, the rollouts stored in
``tests/data/rollouts_r1.pt.xz``.

Each case is a raw :class:`~ccrl.env.simulator.ExplorationEnv` or a
:func:`~ccrl.env.builders.make_env` env (the paper's state, ``map_obs`` / ``aux_obs``) on a
train map, a paper map, a tiny map or a pool of two, on both backends, stepped with a fixed
action sequence through ``step_and_maybe_reset`` (collisions, truncations and the
auto-resets after them included). The file holds, per case, every entry of the stacked step
outputs, keyed ``"next/known_map"`` and the like (the actions are the ``"action"`` entry).

The file is regenerated, only when the dynamics are meant to change, with::

    python tests/test_saved_rollouts.py
"""

import lzma
from pathlib import Path

import pytest
import torch

from ccrl.env.builders import make_env
from ccrl.env.simulator import ExplorationEnv

FIXTURE = Path(__file__).parent / "data" / "rollouts_r1.pt.xz"
BACKENDS = ("numba", "torch")
#: name -> (builder, map, number of copies, steps, seed, keyword arguments).
CASES = {
    "loop": (ExplorationEnv, "train/l1_loop", 3, 60, 0, {"max_steps": 15}),
    "corridor_sampled": (ExplorationEnv, "paper/l2_corridor", 2, 60, 1,
                         {"lidar": {"model": "sampled"}, "max_steps": 15}),
    "box_noisy_slip": (ExplorationEnv, "tiny/box", 3, 50, 2,
                       {"lidar": {"range_noise": 0.05, "dropout": 0.1},
                        "odometry_slip": 0.3, "max_steps": 20, "success_threshold": 0.9}),
    "pool_native": (ExplorationEnv, ("tiny/box", "tiny/corridor"), 3, 50, 3,
                    {"native_autoreset": True, "max_steps": 12}),
    "state_loop": (make_env, "train/l1_loop", 3, 50, 4, {"max_steps": 15}),
    "state_corridor": (make_env, "paper/l2_corridor", 2, 50, 5,
                       {"max_steps": 15, "native_autoreset": False}),
}


def _env(name: str, backend: str):
    build, map_spec, num_envs, _, seed, kwargs = CASES[name]
    map_spec = list(map_spec) if isinstance(map_spec, tuple) else map_spec
    return build(map_spec, num_envs, backend=backend, seed=seed, **kwargs)


def _actions(name: str) -> torch.Tensor:
    """The case's actions, long [steps, copies]: forward every other step on average, so
    that robots reach walls and collide as well as run out of steps."""
    _, _, num_envs, steps, seed, _ = CASES[name]
    generator = torch.Generator().manual_seed(1000 + seed)
    turn = torch.randint(0, 2, (steps, num_envs), generator=generator) * 2  # left 0, right 2
    forward = torch.rand(steps, num_envs, generator=generator) < 0.5
    return torch.where(forward, 1, turn)


def rollout(name: str, backend: str) -> dict[str, torch.Tensor]:
    """Every entry of the case's stacked step outputs, long key ``"next/known_map"``."""
    env = _env(name, backend)
    td = env.reset()
    outputs = []
    for action in _actions(name):
        td["action"] = action
        output, td = env.step_and_maybe_reset(td)
        outputs.append(output)
    stacked = torch.stack(outputs)
    return {"/".join((key,) if isinstance(key, str) else key): stacked.get(key).clone()
            for key in stacked.keys(True, True)}


def load_fixture() -> dict:
    with lzma.open(FIXTURE, "rb") as file:
        return torch.load(file, weights_only=True)


def save_fixture() -> None:
    saved = {f"{name}/{backend}": rollout(name, backend) for name in CASES for backend in BACKENDS}
    for case, entries in saved.items():
        done = entries["next/done"]
        # The rollouts are only worth keeping if they end episodes and restart them.
        assert entries["next/collision"].any() and done.sum() > done.shape[1], case
    FIXTURE.parent.mkdir(exist_ok=True)
    with lzma.open(FIXTURE, "wb", preset=9) as file:
        torch.save(saved, file)
    print(f"{FIXTURE}: {len(saved)} rollouts, {FIXTURE.stat().st_size / 1e3:.0f} kB")


@pytest.fixture(scope="module")
def saved():
    return load_fixture()


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", CASES)
def test_rollouts_equal_the_saved_ones(saved, name, backend):
    expected = saved[f"{name}/{backend}"]
    actual = rollout(name, backend)
    assert sorted(actual) == sorted(expected)
    different = [key for key in expected if not (
        actual[key].dtype == expected[key].dtype and torch.equal(actual[key], expected[key]))]
    assert not different, f"{name}/{backend}: entries differ: {different}"


def test_the_saved_rollouts_collide_truncate_and_restart(saved):
    for case, entries in saved.items():
        done = entries["next/done"]
        assert entries["next/collision"].any(), case
        assert done.sum() > done.shape[1], case  # more episode ends than copies: restarts
    assert any(entries["next/truncated"].any() for entries in saved.values())


if __name__ == "__main__":
    save_fixture()

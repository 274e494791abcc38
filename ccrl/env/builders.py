"""Ready-made environments: the simulator with the paper's state, alone or one worker per map.

Example:
    >>> from ccrl.env.builders import make_env
    >>> env = make_env("train/l1_loop", num_envs=4, seed=0)
    >>> sorted(env.reset().keys())  # doctest: +NORMALIZE_WHITESPACE
    ['aux_obs', 'collision', 'done', 'explore_rate', 'map_obs', 'position', 'terminated',
     'truncated']
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

import torch
from tensordict import TensorDictBase
from torchrl.envs import (
    EnvBase,
    ExcludeTransform,
    ParallelEnv,
    SerialEnv,
    TransformedEnv,
)

from ccrl.env.maps import GridMap
from ccrl.env.simulator import ExplorationEnv
from ccrl.env.transforms import RandomRotation, SizeAdaptiveState

#: Simulator keys only the state transform reads; dropped so rollouts stay small.
RAW_STATE_KEYS = ("known_map", "lidar", "orientation", "explored_box")


class NativeAutoResetEnv(TransformedEnv):
    """A ``TransformedEnv`` of an ``ExplorationEnv(native_autoreset=True)`` that keeps the final
    observation in ``"next"`` and gives the restarted copies their first observation
    through the transforms.

    TorchRL's own ``TransformedEnv`` would blank the ``"next"`` observation of finished
    copies and leave the root to the base env; here, after each step, the simulator
    restarts the finished copies (:meth:`~ccrl.env.simulator.ExplorationEnv.restart`), the
    transforms' ``_reset_on_native_autoreset`` hooks turn those copies' first observation
    into the env's (``tensordict`` is the root with ``"_reset"``, ``tensordict_reset`` the
    restarted copies only), and the result replaces those rows of the root. Every transform
    that writes an observation needs that hook (:mod:`ccrl.env.transforms` ones have it).
    """

    _native_autoreset_set_invalid_next_observation = (
        ExplorationEnv._native_autoreset_set_invalid_next_observation
    )

    def _reset_on_native_autoreset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self.base_env.restart_finished(tensordict_reset, self._observation_keys_step_mdp,
                                              self.transform._reset_on_native_autoreset)


class NativeAutoResetSerialEnv(SerialEnv):
    """A ``SerialEnv`` whose ``step_and_maybe_reset`` runs each worker's own, as
    ``ParallelEnv`` does in its worker processes: the workers restart their finished
    copies themselves (:class:`NativeAutoResetEnv`) rather than through a masked ``reset``
    of the batch.
    """

    def step_and_maybe_reset(
        self, tensordict: TensorDictBase
    ) -> tuple[TensorDictBase, TensorDictBase]:
        if self.is_closed:
            self.start()
        results = [env.step_and_maybe_reset(part)
                   for env, part in zip(self._envs, tensordict.unbind(0))]
        steps, roots = zip(*results)
        return torch.stack(steps), torch.stack(roots)


def make_env(
    map: GridMap | str,
    num_envs: int = 1,
    *,
    seed: int | None = None,
    state_size: tuple[int, int] = (24, 24),
    mark_size: int = 3,
    resize: str = "floor",
    agent_mark: str = "centre",
    rotation: bool = False,
    keep_raw: bool = False,
    native_autoreset: bool = True,
    **simulator_kwargs,
) -> TransformedEnv:
    """:class:`~ccrl.env.simulator.ExplorationEnv` with ``map_obs`` / ``aux_obs`` from
    :class:`~ccrl.env.transforms.SizeAdaptiveState`.

    ``rotation`` adds :class:`~ccrl.env.transforms.RandomRotation` on every observation;
    ``keep_raw`` keeps the known map, lidar and orientation in the output (for pictures and
    planners). ``native_autoreset`` restarts finished copies through TorchRL's native auto-reset
    route (a :class:`NativeAutoResetEnv`; same rollouts, less time per step under
    ``step_and_maybe_reset``), else through TorchRL's masked ``reset``. Other keyword
    arguments go to the simulator (``success_threshold``, ``max_steps``,
    ``num_obstacles``, ``lidar``, ``backend``, ``device``).
    """
    simulator = ExplorationEnv(map, num_envs, seed=seed, native_autoreset=native_autoreset,
                               **simulator_kwargs)
    transforms = [SizeAdaptiveState(state_size, mark_size, resize, agent_mark=agent_mark)]
    if rotation:
        transforms.append(RandomRotation(seed=seed))
    env = (NativeAutoResetEnv if native_autoreset else TransformedEnv)(simulator, transforms[0])
    for transform in transforms[1:]:
        env.append_transform(transform)
    if not keep_raw:
        env.append_transform(ExcludeTransform(*RAW_STATE_KEYS))
    return env


def make_parallel_env(
    maps: Sequence[GridMap | str],
    num_envs_per_map: int,
    *,
    num_workers: int | None = None,
    seed: int | None = None,
    native_autoreset: bool = False,
    **env_kwargs,
) -> EnvBase:
    """One worker per map, each simulating ``num_envs_per_map`` copies with the state
    transforms inside the worker (:func:`make_env`, which ``env_kwargs`` go to);
    batch size ``[len(maps), num_envs_per_map]``.

    ``native_autoreset`` is off by default here: with a few copies per worker, as training
    has, an episode ends in few steps, so TorchRL's masked reset is seldom paid, while the
    native route stacks the workers' results at every step; a stage-1 collector rollout
    (4 copies, 256 steps) took 1.45 to 2.02 s with the masked reset and 1.73 to 2.38 s with
    the native route (docs/PERFORMANCE.md). The native route pays with many copies per env.

    Workers are processes (:class:`~torchrl.envs.ParallelEnv`, one per map) unless
    ``num_workers`` is 0 or 1, which keeps them in this process (:class:`~torchrl.envs.SerialEnv`): on a 2-core
    machine the batched simulator is fast enough that processes mostly add overhead.
    Outputs stack whatever the map sizes, since the state has a fixed shape.
    """
    if not maps:
        raise ValueError("make_parallel_env needs at least one map")
    makers = [partial(make_env, m, num_envs_per_map, native_autoreset=native_autoreset,
                      **env_kwargs) for m in maps]
    if num_workers not in (0, 1):
        batched = ParallelEnv  # its workers run their own step_and_maybe_reset
    else:
        batched = NativeAutoResetSerialEnv if native_autoreset else SerialEnv
    env = batched(len(maps), makers)
    if seed is not None:
        env.set_seed(seed)  # worker i gets seed + i: different episodes on every map
    return env

"""Ready-made environments: the simulator with the paper's state, alone or one worker per map.

Example:
    >>> from ccrl.envs import make_env
    >>> env = make_env("train/l1_loop", num_envs=4, seed=0)
    >>> sorted(env.reset().keys())  # doctest: +NORMALIZE_WHITESPACE
    ['aux_obs', 'collision', 'done', 'explore_rate', 'map_obs', 'position', 'terminated',
     'truncated']
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

from torchrl.envs import EnvBase, ExcludeTransform, ParallelEnv, SerialEnv, TransformedEnv

from ccrl.maps import GridMap
from ccrl.simulator import ExplorationEnv
from ccrl.transforms import RandomRotation, SizeAdaptiveState

#: Simulator keys only the state transform reads; dropped so rollouts stay small.
RAW_STATE_KEYS = ("known_map", "lidar", "orientation", "explored_box")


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
    **simulator_kwargs,
) -> TransformedEnv:
    """:class:`~ccrl.simulator.ExplorationEnv` with ``map_obs`` / ``aux_obs`` from
    :class:`~ccrl.transforms.SizeAdaptiveState`.

    ``rotation`` adds :class:`~ccrl.transforms.RandomRotation` on every observation;
    ``keep_raw`` keeps the known map, lidar and orientation in the output (for pictures and
    planners). Other keyword arguments go to the simulator (``success_threshold``,
    ``max_steps``, ``num_obstacles``, ``lidar``, ``backend``, ``device``).
    """
    simulator = ExplorationEnv(map, num_envs, seed=seed, **simulator_kwargs)
    transforms = [SizeAdaptiveState(state_size, mark_size, resize, agent_mark=agent_mark)]
    if rotation:
        transforms.append(RandomRotation(seed=seed))
    env = TransformedEnv(simulator, transforms[0])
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
    **env_kwargs,
) -> EnvBase:
    """One worker per map, each simulating ``num_envs_per_map`` copies with the state
    transforms inside the worker; batch size ``[len(maps), num_envs_per_map]``.

    Workers are processes (:class:`~torchrl.envs.ParallelEnv`, one per map) unless
    ``num_workers`` is 0 or 1, which keeps them in this process (:class:`~torchrl.envs.SerialEnv`): on a 2-core
    machine the batched simulator is fast enough that processes mostly add overhead.
    Outputs stack whatever the map sizes, since the state has a fixed shape.
    """
    if not maps:
        raise ValueError("make_parallel_env needs at least one map")
    makers = [partial(make_env, m, num_envs_per_map, **env_kwargs) for m in maps]
    batched = SerialEnv if num_workers in (0, 1) else ParallelEnv
    env = batched(len(maps), makers)
    if seed is not None:
        env.set_seed(seed)  # worker i gets seed + i: different episodes on every map
    return env

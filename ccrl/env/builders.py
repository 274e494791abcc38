"""The one place environments are built: the simulator with the paper's state, on one map or
a pool of maps, alone or one worker per map, from one :class:`~ccrl.env.settings.EnvSettings`.

Training, evaluation, the benchmarks, the demo and the Gymnasium entry point all build
their envs here, from settings declared once (:mod:`ccrl.env.settings`).

Example:
    >>> from ccrl.env.builders import make_env
    >>> from ccrl.env.settings import EnvSettings
    >>> env = make_env("train/l1_loop", num_envs=4, settings=EnvSettings(max_steps=200), seed=0)
    >>> sorted(env.reset().keys())  # doctest: +NORMALIZE_WHITESPACE
    ['aux_obs', 'collision', 'done', 'explore_rate', 'map_index', 'map_obs', 'position',
     'terminated', 'truncated']
"""

from __future__ import annotations

import os
import signal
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

from ccrl.env.map_pool import MapPool, MapSource, MapSpec
from ccrl.env.settings import EnvSettings
from ccrl.env.simulator import AGENTS, ExplorationEnv
from ccrl.env.transforms import RandomRotation, SizeAdaptiveState

#: Simulator keys only the state transform reads; dropped so rollouts stay small.
RAW_STATE_KEYS = ("known_map", "lidar", "orientation", "explored_box")
#: A team's (``num_robots`` > 1): its robots' under ``"agents"``.
TEAM_RAW_STATE_KEYS = ("known_map", (AGENTS, "lidar"), (AGENTS, "orientation"), "explored_box")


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
    map: MapSpec | Sequence[MapSpec] | MapPool | MapSource,
    num_envs: int = 1,
    settings: EnvSettings | None = None,
    *,
    seed: int | None = None,
    rotation: bool = False,
    keep_raw: bool = False,
    native_autoreset: bool = True,
    **changes,
) -> TransformedEnv:
    """:class:`~ccrl.env.simulator.ExplorationEnv` with ``map_obs`` / ``aux_obs`` from
    :class:`~ccrl.env.transforms.SizeAdaptiveState`, as ``settings`` say; with
    ``settings.num_robots`` > 1 a team, each robot's state ``("agents", "map_obs")`` /
    ``("agents", "aux_obs")``.

    ``map`` is one map or a pool of them (a sequence of maps, or a
    :class:`~ccrl.env.map_pool.MapPool`): one batch whose copies each play a map of the
    pool per episode, ``map_index`` saying which.

    Keyword ``changes`` replace fields of ``settings`` (``make_env(m, 4, max_steps=100)``).
    ``rotation`` adds :class:`~ccrl.env.transforms.RandomRotation` on every observation;
    ``keep_raw`` keeps the known map, lidar and orientation in the output (for pictures and
    planners). ``native_autoreset`` restarts finished copies through TorchRL's native
    auto-reset route (a :class:`NativeAutoResetEnv`; same rollouts, less time per step under
    ``step_and_maybe_reset``), else through TorchRL's masked ``reset``.
    """
    settings = (settings or EnvSettings()).replace(**changes)
    simulator = ExplorationEnv(map, num_envs, settings, seed=seed,
                               native_autoreset=native_autoreset)
    transforms = [SizeAdaptiveState(settings.state_size, settings.mark_size, settings.resize,
                                    agent_mark=settings.agent_mark.value)]
    if rotation:
        transforms.append(RandomRotation(seed=seed))
    env = (NativeAutoResetEnv if native_autoreset else TransformedEnv)(simulator, transforms[0])
    for transform in transforms[1:]:
        env.append_transform(transform)
    if not keep_raw:
        env.append_transform(ExcludeTransform(
            *(RAW_STATE_KEYS if settings.num_robots == 1 else TEAM_RAW_STATE_KEYS)))
    return env


def _in_worker_ignoring_stop_signals(maker, parent_pid: int) -> EnvBase:
    """``maker()``, which in a worker process first ignores SIGINT and SIGTERM: a
    terminal's Ctrl-C and a scheduler's SIGTERM reach the whole process group (or every
    process of the job), and the parent alone handles them (it finishes its update,
    saves and closes the workers with TorchRL's ``close`` message). A worker that does not
    close is still ended: TorchRL follows its SIGTERM with SIGKILL. TorchRL also calls the
    maker in the parent for the specs, where the handlers stay as they are."""
    if os.getpid() != parent_pid:
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)
    return maker()


def make_parallel_env(
    maps: Sequence[MapSpec],
    num_envs_per_map: int,
    settings: EnvSettings | None = None,
    *,
    num_workers: int | None = None,
    seed: int | None = None,
    native_autoreset: bool = False,
    **env_kwargs,
) -> EnvBase:
    """One worker per map, each simulating ``num_envs_per_map`` copies with the state
    transforms inside the worker (:func:`make_env` with ``settings``; ``env_kwargs`` go to it too);
    batch size ``[len(maps), num_envs_per_map]``.

    ``native_autoreset`` is off by default here: with a few copies per worker, as training
    has, an episode ends in few steps, so TorchRL's masked reset is seldom paid, while the
    native route stacks the workers' results at every step; a stage-1 collector rollout
    (4 copies, 256 steps) took 1.45 to 2.02 s with the masked reset and 1.73 to 2.38 s with
    the native route (docs/PERFORMANCE.md). The native route pays with many copies per env.

    Workers are processes (:class:`~torchrl.envs.ParallelEnv`, one per map) unless
    ``num_workers`` is 0 or 1, which keeps them in this process (:class:`~torchrl.envs.SerialEnv`): on a 2-core
    machine the batched simulator is fast enough that processes mostly add overhead.
    Outputs stack whatever the map sizes, since the state has a fixed shape. To play many
    maps in one batch instead, give :func:`make_env` a pool of them.
    """
    if not maps:
        raise ValueError("make_parallel_env needs at least one map")
    makers = [partial(make_env, m, num_envs_per_map, settings,
                      native_autoreset=native_autoreset, **env_kwargs) for m in maps]
    if num_workers not in (0, 1):
        # Its workers run their own step_and_maybe_reset. They spawn whatever start method
        # the process has (importing ccrl leaves it as it was): spawn is what they are
        # tested with, and fork in a process running torch threads can hang.
        batched = partial(ParallelEnv, mp_start_method="spawn")
        makers = [partial(_in_worker_ignoring_stop_signals, maker, os.getpid())
                  for maker in makers]
    else:
        batched = NativeAutoResetSerialEnv if native_autoreset else SerialEnv
    env = batched(len(maps), makers)
    if seed is not None:
        env.set_seed(seed)  # worker i gets seed + i: different episodes on every map
    return env

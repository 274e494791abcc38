"""One curriculum stage's envs: the training collector and the evaluation env, each
with the transforms the learner's policy needs, and a dead env worker reported in one line.

The loop (:mod:`ccrl.training.loop`) opens a :class:`StageEnvs` when a stage starts and
closes it at the switch, so each stage builds its vectorised envs anew (CPPO's stage ``i``
has ``N * i`` copies of level ``i``, CCPPO's ``N`` of each level met so far).
"""

from __future__ import annotations

import re
import time
from contextlib import contextmanager

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase

from ccrl.agent.learner import Learner, with_transforms
from ccrl.env.builders import make_env, make_parallel_env
from ccrl.env.map_pool import MapPool
from ccrl.env.maps import GridMap
from ccrl.training.config import Config, ConfigError
from ccrl.training.curriculum import Stage
from ccrl.training.levels import Level
from ccrl.training.rundir import TrainingError

REAP_SECONDS = 5.0  # the longest wait for a worker whose pipe broke to show as dead


class StageEnvs:
    """The training collector and the evaluation env of one stage."""

    def __init__(self, config: Config, maps: list[Level], stage: Stage, learner: Learner,
                 policy, seed: int):
        # Building envs must not move the global generator, or a resumed run would drift.
        with torch.random.fork_rng(devices=[]):
            self.collector = make_collector(config, maps, stage, learner, policy, seed)
            self.eval_env = make_eval_env(config, maps, stage, learner)
        self.rollouts = iter(self.collector)
        self.restart_seed: int | None = None
        self.map_names = [maps[level].name for level in stage.levels]

    def collect(self) -> TensorDictBase:
        """The next rollout; it starts fresh episodes if :meth:`restart` came before."""
        with self._workers_checked():
            if self.restart_seed is not None:
                self.collector.set_seed(self.restart_seed)
                self.collector.reset()
                self.restart_seed = None
            return next(self.rollouts)

    @contextmanager
    def _workers_checked(self):
        """A worker process that died (killed, out of memory) becomes one line naming it
        and its map, instead of the pipe's bare EOFError."""
        try:
            yield
        # ValueError: TorchRL's own check met the dead worker before it was reaped, and
        # failed to close it ("Cannot close a process while it is still running").
        except (EOFError, BrokenPipeError, ConnectionError, RuntimeError, ValueError) as error:
            dead = self._dead_worker(error)
            if dead is None:
                raise
            index, exit_code = dead
            self.end_workers()
            raise TrainingError(
                f"env worker {index} (map {self.map_names[index]}) died with exit code "
                f"{exit_code}; resume= continues from the last checkpoint") from error

    def _dead_worker(self, error: BaseException) -> tuple[int, int | None] | None:
        """(index, exit code) of a worker process that died, or None if none did. TorchRL
        may have seen it first: then it has closed the workers and names the one in its
        message."""
        named = re.search(r"worker (\d+) \(exit code (-?\d+)\)", str(error))
        if named:
            return int(named.group(1)), int(named.group(2))
        # A broken pipe means its far end is going: the kernel closes a dying process's
        # files before its parent can reap it, so give the reaping a moment.
        patience = REAP_SECONDS if isinstance(error, (EOFError, OSError)) else 0.0
        deadline = time.monotonic() + patience
        while True:
            for index, process in enumerate(getattr(self.collector.env, "_workers", [])):
                try:
                    if not process.is_alive():
                        return index, process.exitcode
                except ValueError:  # closed by TorchRL after a fault it did not name
                    return index, None
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.05)

    def end_workers(self) -> None:
        """Ends the workers that are still alive, now, without a word to them: the run
        stops on a dead one or on an error of its own. The others ignore SIGTERM
        (:func:`ccrl.env.builders.make_parallel_env`): Python, which joins every child
        process at exit, would wait on them forever, and TorchRL's shutdown would first
        close their pipes and leave each to print an EOFError before its SIGKILL."""
        for process in getattr(self.collector.env, "_workers", []):
            try:
                if process.is_alive():
                    process.kill()
                    process.join(timeout=5)
            except ValueError:  # closed by TorchRL already
                pass

    def restart(self, seed: int) -> None:
        """Fresh training episodes, seeded with ``seed``, from the next rollout on (none
        are started if the run ends first)."""
        self.restart_seed = seed

    def close(self) -> None:
        with self._workers_checked():
            self.collector.shutdown()
        # The eval env never started if no evaluation fell in the stage.
        self.eval_env.close(raise_if_closed=False)


def make_training_env(config: Config, maps: list[Level], stage: Stage, seed: int) -> EnvBase:
    """The stage's training envs: ``stage.copies`` of each trained level, one worker per
    level (batch ``[levels, copies]``; processes with ``env.num_workers`` above 1) or, with
    ``env.one_batch``, one batched simulator whose copy ``i`` always plays level
    ``i % levels`` (batch ``[levels * copies]``; one random stream for every copy, so other
    episodes than the workers'). A stage of one level is its one simulator (batch
    ``[copies]``) unless workers are processes: the same episodes as its one worker's."""
    levels = [maps[level] for level in stage.levels]
    if config.env.num_workers > 1:
        return make_parallel_env(levels, stage.copies, config.env.settings(),
                                 num_workers=config.env.num_workers, seed=seed)
    if len(levels) == 1:
        # The env that one in-process worker would wrap, seeded alike: the same steps,
        # without the SerialEnv around it (docs/PERFORMANCE.md, "One batched simulator").
        return make_env(levels[0], stage.copies, config.env.settings(), seed=seed)
    if not config.env.one_batch:
        return make_parallel_env(levels, stage.copies, config.env.settings(), num_workers=0,
                                 seed=seed)
    return make_env(MapPool(levels, assignment="cyclic"), stage.copies * len(levels),
                    config.env.settings(), seed=seed)


def check_one_batch(config: Config, maps: list[Level]) -> None:
    """A :class:`ConfigError` where ``env.one_batch`` is set and a level is not one fixed
    map (a pool of buildings cannot join another pool)."""
    pooled = [level for level in maps if not isinstance(level, GridMap)]
    if config.env.one_batch and pooled:
        raise ConfigError(f"env.one_batch=true batches fixed maps only, and the level "
                          f"{pooled[0].name} of maps.train is a pool of buildings")


def make_collector(config: Config, maps: list[Level], stage: Stage, learner: Learner, policy,
                   seed: int):
    """A collector of ``train.rollout_steps`` vectorised steps on the stage's envs
    (:func:`make_training_env`), with the transforms the learner's policy needs."""
    env = with_transforms(make_training_env(config, maps, stage, seed),
                          learner.env_transforms(learner.agent))
    return Collector(
        env,
        policy,
        frames_per_batch=config.train.rollout_steps * env.batch_size.numel(),
        total_frames=-1,
        policy_device=config.device,
        env_device="cpu",
        storing_device=config.device,
        auto_register_policy_transforms=False,
    )


def make_eval_env(config: Config, maps: list[Level], stage: Stage, learner: Learner
                  ) -> EnvBase:
    """``eval.episodes`` copies of every level the stage evaluates, batch [levels, copies],
    with the transforms the learner's policy needs."""
    return with_transforms(
        make_parallel_env([maps[level] for level in stage.evaluated], config.eval.episodes,
                          config.env.settings(config.eval.success_threshold), num_workers=0),
        learner.env_transforms(learner.agent))

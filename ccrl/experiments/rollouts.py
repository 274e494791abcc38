"""Evaluation episodes: one batched env per policy and map, one episode in every copy,
and the metrics of each episode (:mod:`ccrl.experiments.metrics`). The episodes themselves
(obstacles, start poses) are drawn by the env's generator, :mod:`ccrl.env.episodes`.

Example:
    >>> from ccrl.experiments.evaluation_config import EpisodesConfig, PolicyKind
    >>> from ccrl.experiments.subjects import baseline
    >>> metrics, rollout, env = evaluate_on_map(baseline(PolicyKind.frontier), "tiny/box",
    ...                                         EpisodesConfig(episodes=2, max_steps=60), seed=0)
    >>> metrics["explore_rate"].tolist()
    [1.0, 1.0]
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

from ccrl.agent.learner import with_transforms
from ccrl.env.builders import make_env
from ccrl.env.map_pool import MapPool
from ccrl.env.maps import UNKNOWN
from ccrl.env.settings import EnvSettings
from ccrl.env.simulator import AGENTS
from ccrl.env.video import FrameRecorder
from ccrl.experiments.evaluation_config import EpisodesConfig, test_setting
from ccrl.experiments.metrics import episode_metrics, team_episode_metrics
from ccrl.experiments.subjects import Subject
from ccrl.settings import settings_fields


def make_eval_env(map_spec: str | MapPool, config: EpisodesConfig, seed: int,
                  sensing: EnvSettings = EnvSettings()) -> EnvBase:
    """The batched evaluation env: ``sensing`` (the policy's sensor, state and team size)
    with the episodes of ``config``, plus the raw keys planners read. A pool (a generated set) gets
    ``config.episodes`` copies per map, which a cyclic pool shares out evenly."""
    settings = sensing.replace(**{
        spec.name: getattr(config, spec.name) for spec in settings_fields(type(sensing))
        if test_setting(spec)})
    copies = config.episodes * (len(map_spec) if isinstance(map_spec, MapPool) else 1)
    return make_env(map_spec, copies, settings, seed=seed, keep_raw=True)


def run_episodes(env: EnvBase, policy: Callable, max_steps: int,
                 recorder: FrameRecorder | None = None) -> TensorDictBase:
    """One episode in every copy of ``env``: the rollout, ``[copies, T]``; ``recorder``
    takes the frames of its copies (the same reset and steps as without it).

    TorchRL's rollout with ``break_when_all_done`` freezes a copy's entries at its first
    ``done`` (later ones repeat that step) and ends when every copy is done, so no copy
    starts a second episode. The simulator still steps the finished copies (its state
    moves on), so a picture of a final state needs a one-copy env, as ``ccrl-report`` uses.
    """
    with torch.no_grad():
        recording = {} if recorder is None else recorder.rollout_kwargs(env)
        rollout = env.rollout(max_steps, policy, break_when_any_done=False,
                              break_when_all_done=True, auto_cast_to_device=True, **recording)
        if recorder is not None:
            recorder(env)  # the frame after the last step
        return rollout


def rollout_metrics(rollout: TensorDictBase) -> dict[str, np.ndarray]:
    """:func:`ccrl.experiments.metrics.episode_metrics` of a :func:`run_episodes` rollout,
    :func:`~ccrl.experiments.metrics.team_episode_metrics` of a team's (its robots' entries
    under ``"agents"``; the known map kept, ``make_eval_env`` keeps it)."""
    following = rollout["next"]
    if AGENTS in rollout.keys():
        return team_episode_metrics(
            initial_rate=rollout["explore_rate"][:, 0].numpy(),
            rates=following["explore_rate"].numpy(),
            actions=rollout[AGENTS, "action"].numpy(),
            collision=following[AGENTS, "collision"].squeeze(-1).numpy(),
            teammate_collision=following[AGENTS, "teammate_collision"].squeeze(-1).numpy(),
            overlap_cells=following["overlap_cells"].numpy(),
            known_cells=(following["known_map"] != UNKNOWN).flatten(-2).sum(-1).numpy(),
            done=following["done"].squeeze(-1).numpy(),
        )
    return episode_metrics(
        initial_rate=rollout["explore_rate"][:, 0].numpy(),
        rates=following["explore_rate"].numpy(),
        actions=rollout["action"].numpy(),
        collision=following["collision"].squeeze(-1).numpy(),
        done=following["done"].squeeze(-1).numpy(),
    )


def team_size(rollout: TensorDictBase) -> int:
    """Robots per copy of a :func:`run_episodes` rollout: R of a team's (its entries under
    ``"agents"``), else 1."""
    return rollout[AGENTS, "action"].shape[-1] if AGENTS in rollout.keys() else 1


def evaluate_on_map(subject: Subject, map_spec: str | MapPool, config: EpisodesConfig,
                    seed: int, recorder: FrameRecorder | None = None
                    ) -> tuple[dict[str, np.ndarray], TensorDictBase, EnvBase]:
    """Per-episode metrics of one policy on one map or one pool, with the rollout and its
    env; the rollout's ``map_index`` says which map of a pool each copy played. A
    ``recorder`` takes the frames of its first copies' episodes."""
    env = with_transforms(make_eval_env(map_spec, config, seed, subject.sensing),
                          subject.env_transforms())
    torch.manual_seed(seed)  # sampled and random actions: the same whatever ran before
    exploration = ExplorationType.DETERMINISTIC if config.greedy else ExplorationType.RANDOM
    with set_exploration_type(exploration):
        rollout = run_episodes(env, subject.make_policy(env), config.max_steps, recorder)
    return rollout_metrics(rollout), rollout, env

"""Step rewards: what a step earns, and whether it ends the episode with success.

A reward is any object the env calls after every step as
``reward(previous_rate, rate, collision, env) -> (reward, success)``: the exploration rates
before and after the step (float64 [N], known cells / free and occupied cells, in [0, 1];
``docs/DESIGN.md``), the collision flags (bool [N]) and the env itself, whose state
tensors (``position``, ``known``, ``step_count``, ...) a richer rule may read. It returns
the reward (float [N]) and the success flags (bool [N]); the env ends an episode on a
collision or a success. :class:`PaperReward` is the paper's rule and the env's default.
In an env of a team (``num_robots`` > 1) the rates are the shared map's, the collision
flag is the team's (any robot collided), and every robot is given the returned reward.

Example:
    >>> import torch
    >>> reward, success = PaperReward(0.99)(torch.tensor([0.5]), torch.tensor([0.5]),
    ...                                     torch.tensor([False]), env=None)
    >>> round(reward.item(), 3), success.item()
    (-0.005, False)
"""

from __future__ import annotations

import torch


class Reward:
    """The interface of a step reward (see the module docstring); subclass and implement
    :meth:`__call__`. A plain function with the same signature works too."""

    def __call__(self, previous_rate: torch.Tensor, rate: torch.Tensor,
                 collision: torch.Tensor, env) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError


class PaperReward(Reward):
    """The paper's reward (:func:`step_reward`), success when the exploration rate reaches
    ``success_threshold`` (0.99 in training, 1.0 in evaluation)."""

    def __init__(self, success_threshold: float = 0.99):
        if not 0.0 < success_threshold <= 1.0:
            raise ValueError(f"success_threshold must be in (0, 1], got {success_threshold}")
        self.success_threshold = success_threshold

    def __call__(self, previous_rate, rate, collision, env=None):
        return step_reward(previous_rate, rate, collision, self.success_threshold)

    def __repr__(self) -> str:
        return f"PaperReward(success_threshold={self.success_threshold})"


def step_reward(
    previous_rate: torch.Tensor,
    rate: torch.Tensor,
    collision: torch.Tensor,
    success_threshold: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The paper's reward and the success flag, per copy.

    ``clip(10 * (rate^2 - previous^2), 0, 1)`` when the exploration rate grew, else
    -0.005; -1 for a collision instead; +1 on top when the rate reaches the success
    threshold without a collision.
    """
    gain = (10.0 * (rate.square() - previous_rate.square())).clamp(0.0, 1.0)
    reward = torch.where(rate > previous_rate, gain, torch.full_like(gain, -0.005))
    success = ~collision & (rate >= success_threshold)
    reward = torch.where(collision, torch.full_like(gain, -1.0), reward) + success.to(gain.dtype)
    return reward, success

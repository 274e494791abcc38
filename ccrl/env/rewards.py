"""Step rewards: what a step earns, and whether it ends the episode with success.

A reward is any object the env calls after every step as
``reward(previous_rate, rate, collision, env) -> (reward, success)``: the exploration rates
before and after the step (float64 [N], known cells / free and occupied cells, in [0, 1];
``docs/DESIGN.md``), the collision flags (bool [N]) and the env itself, whose state
tensors (``position``, ``known``, ``step_count``, ...) a richer rule may read. It returns
the reward (float [N]) and the success flags (bool [N]); the env ends an episode on a
collision or a success. :class:`PaperReward` is the paper's rule and the env's default.
In an env of a team (``num_robots`` > 1) the rates are the shared map's and the collision
flag is the team's (any robot collided); a reward of shape [N] is the team's, given to
every robot, one of shape [N, R] each robot's. A rule per robot reads the team's state
tensors of the env: ``new_cells`` long [N, R] (the cells each robot's beams revealed this
step) and ``collision`` bool [N, R] (who collided), as :class:`PaperReward` does with
``robot_reward="own"``.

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
    ``success_threshold`` (0.99 in training, 1.0 in evaluation).

    ``robot_reward`` (:class:`~ccrl.env.settings.RobotReward`) says what a team's robots
    get: ``"team"`` the team's reward, each; ``"own"`` each robot the reward of
    :func:`own_rewards`. One robot's cells are the team's, so for one robot both are the
    paper's reward.
    """

    def __init__(self, success_threshold: float = 0.99, robot_reward: str = "team"):
        if not 0.0 < success_threshold <= 1.0:
            raise ValueError(f"success_threshold must be in (0, 1], got {success_threshold}")
        if robot_reward not in ("team", "own"):
            raise ValueError(f"robot_reward must be 'team' or 'own', got {robot_reward!r}")
        self.success_threshold = success_threshold
        self.robot_reward = str(getattr(robot_reward, "value", robot_reward))

    def __call__(self, previous_rate, rate, collision, env=None):
        reward, success = step_reward(previous_rate, rate, collision, self.success_threshold)
        if self.robot_reward == "own" and env is not None and env.num_robots > 1:
            cells = env.maps.num_cells[env.map_index].to(previous_rate.dtype)
            own_rate = previous_rate[:, None] + env.new_cells / cells[:, None]
            reward = own_rewards(previous_rate, own_rate, env.collision, success)
        return reward, success

    def __repr__(self) -> str:
        return (f"PaperReward(success_threshold={self.success_threshold}, "
                f"robot_reward={self.robot_reward!r})")


def paper_shaping(previous_rate: torch.Tensor, rate: torch.Tensor) -> torch.Tensor:
    """``clip(10 * (rate^2 - previous^2), 0, 1)`` where the exploration rate grew, else
    -0.005."""
    gain = (10.0 * (rate.square() - previous_rate.square())).clamp(0.0, 1.0)
    return torch.where(rate > previous_rate, gain, torch.full_like(gain, -0.005))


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
    reward = paper_shaping(previous_rate, rate)
    success = ~collision & (rate >= success_threshold)
    reward = torch.where(collision, torch.full_like(reward, -1.0), reward)
    reward = reward + success.to(reward.dtype)
    return reward, success


def own_rewards(previous_rate: torch.Tensor, own_rate: torch.Tensor,
                collision: torch.Tensor, success: torch.Tensor) -> torch.Tensor:
    """Each robot's reward, float [N, R]: :func:`paper_shaping` from the team's
    ``previous_rate`` [N] to ``own_rate`` [N, R] (the previous rate plus the cells the
    robot's own beams newly revealed, as a fraction of the map's cells: a cell two robots
    reveal at once counts for both), -1 instead for a robot that collided (``collision``
    bool [N, R]), +1 on top for every robot when the team succeeded (``success`` bool
    [N])."""
    reward = paper_shaping(previous_rate[:, None], own_rate)
    reward = torch.where(collision, torch.full_like(reward, -1.0), reward)
    return reward + success[:, None].to(reward.dtype)

"""What an env is built from besides its maps, copies and seed: :class:`EnvSettings`, each
setting declared once, and the config keys made from it.

Every setting is a field declared with :func:`~ccrl.settings.described` or
:func:`~ccrl.settings.bounded`, whose tags tell the commands what to do with it:

* ``resume=True``: a resumed training run must have the checkpoint's value
  (``ccrl.training.resume.RESUME_KEYS``);
* ``evaluation``: what ``ccrl-evaluate`` does with it (:class:`Evaluation`): the test's
  own, set under ``eval.*`` alike for every policy, or the policy's own, kept as trained
  unless an ``env.*`` key overrides it; each row's protocol records both kinds;
* ``key``: its name among the ``env.*`` keys where the field's own would mislead.

So a new setting is one field here: :data:`EnvKeys` (``ccrl-train``'s ``env.*``), the
simulator, ``ccrl-evaluate``'s keys and protocol and the resume check all take it from
its declaration. Units and conventions: docs/DESIGN.md.

Example:
    >>> from ccrl.settings import describe_keys
    >>> EnvSettings(lidar={"model": "sampled"}).lidar.model, EnvSettings().agent_mark.value
    ('sampled', 'centre')
    >>> [key for key, _, _ in describe_keys(EnvKeys)][:3]
    ['max_episode_steps', 'success_threshold', 'num_obstacles']
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import Enum

import numpy as np

from ccrl.env.episodes import EpisodeGenerator
from ccrl.env.lidar import LidarConfig
from ccrl.env.odometry import check_slip
from ccrl.env.rewards import Reward
from ccrl.settings import bounded, described, key_fields, keys_class


class AgentMark(str, Enum):
    """Where the GEM marks the agent (:func:`ccrl.env.transforms.global_exploration_map`);
    a member equals its name as text (``AgentMark.paper == "paper"``)."""

    centre = "centre"
    paper = "paper"


class RobotReward(str, Enum):
    """What each robot of a team is rewarded for (:class:`~ccrl.env.rewards.PaperReward`);
    a member equals its name as text."""

    #: The team's reward, the paper's on the shared map's rate, to every robot.
    team = "team"
    #: The paper's shaping on the cells the robot's own beams revealed; the success bonus
    #: to every robot, the collision penalty to those that collided.
    own = "own"


class Evaluation(Enum):
    """What ``ccrl-evaluate`` does with a setting (its ``evaluation`` tag)."""

    #: What an episode of the test is: ``eval.*`` sets it, the same for every policy.
    EPISODE = "episode"
    #: What the policy senses: each keeps its training value unless ``env.*`` sets one.
    SENSING = "sensing"


@dataclass(frozen=True)
class EnvSettings:
    """What an episode is and what the agent senses, besides the map, the number of copies
    and the seed: the settings, then what else builds an env.

    :class:`~ccrl.env.simulator.ExplorationEnv` reads all but ``agent_mark``,
    ``state_size``, ``mark_size`` and ``resize``, which
    :class:`~ccrl.env.transforms.SizeAdaptiveState` reads. ``lidar`` may be given as a
    dict of its fields, ``agent_mark`` and ``robot_reward`` as their names.
    """

    # Under env.* beside ccrl-train's train.max_steps (the run's budget) a bare
    # max_steps would read as the budget: its key says whose steps it counts.
    max_steps: int = bounded(300, ge=1, help="Step limit of an episode (it truncates)",
                             key="max_episode_steps", resume=True,
                             evaluation=Evaluation.EPISODE)
    success_threshold: float = bounded(0.99, gt=0.0, le=1.0, help="Exploration rate that "
                                       "ends an episode with success (+1)",
                                       resume=True, evaluation=Evaluation.EPISODE)
    num_obstacles: int = bounded(4, ge=0, help="Random single-cell obstacles per episode",
                                 resume=True, evaluation=Evaluation.EPISODE)
    # A ready LidarModel works too (the simulator uses it as it is); no config holds one.
    lidar: LidarConfig = described(LidarConfig(), "The lidar model and its beams",
                                   resume=True, evaluation=Evaluation.SENSING)
    agent_mark: AgentMark = described(
        AgentMark.centre, "GEM agent mark: centre (under the agent's cell centre) or "
                          "paper (the authors' formula, their states pixel for pixel)",
        resume=True, evaluation=Evaluation.SENSING)
    odometry_slip: float = bounded(
        0.0, ge=0.0, le=1.0, help="Probability that a forward move is miscounted by a "
                                  "cell: the believed pose and map drift (0: exact pose)",
        resume=True, evaluation=Evaluation.SENSING)
    num_robots: int = bounded(1, ge=1, help="Robots per env copy, sharing its known map "
                                            "(1: the paper's robot; more: a team)",
                              resume=True, evaluation=Evaluation.EPISODE)
    robot_reward: RobotReward = described(
        RobotReward.team, "A team's rewards: team (the team's to every robot) or own (each "
                          "robot's shaping on the cells its own beams revealed)",
        resume=True, evaluation=Evaluation.EPISODE)

    # Not settings, so no command has them as keys: objects no config file can hold (the
    # episode generator, the reward), the machine's choices, which leave every number as
    # it is (backend, device), and the state's layout, which the networks are built for.
    #: The episode generator (:mod:`ccrl.env.episodes`); None: random obstacles.
    episodes: EpisodeGenerator | None = None
    #: The reward (:mod:`ccrl.env.rewards`); None: the paper's, at ``success_threshold``.
    reward: Reward | None = None
    #: "numba", "torch" or "auto" (numba on the CPU).
    backend: str = "auto"
    device: str = "cpu"
    #: Shape of the LEM and GEM maps.
    state_size: tuple[int, int] = (24, 24)
    #: Width in cells of the agent's mark in the GEM.
    mark_size: int = 3
    #: How the GEM crop is resized: "floor" or "centred".
    resize: str = "floor"

    def __post_init__(self):
        if isinstance(self.lidar, dict):
            object.__setattr__(self, "lidar", LidarConfig(**self.lidar))
        if self.agent_mark not in tuple(AgentMark):
            raise ValueError(f"agent_mark must be one of {[mark.value for mark in AgentMark]}, "
                             f"got {self.agent_mark!r}")
        object.__setattr__(self, "agent_mark", AgentMark(self.agent_mark))
        check_slip(self.odometry_slip)
        robots = self.num_robots
        if not isinstance(robots, (int, np.integer)) or isinstance(robots, bool) or robots < 1:
            raise ValueError(f"env.num_robots must be an integer >= 1, got {robots!r}")
        if robots > 1 and self.odometry_slip > 0:
            raise ValueError(f"odometry_slip={self.odometry_slip} models one robot's odometry; "
                             f"it needs env.num_robots=1, got env.num_robots={robots}")
        if self.robot_reward not in tuple(RobotReward):
            raise ValueError(f"env.robot_reward must be one of "
                             f"{[reward.value for reward in RobotReward]}, "
                             f"got {self.robot_reward!r}")
        object.__setattr__(self, "robot_reward", RobotReward(self.robot_reward))

    def replace(self, **changes) -> EnvSettings:
        """These settings with some fields changed; an unknown name is a one-line error."""
        names = {spec.name for spec in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise TypeError(f"unknown env setting(s) {unknown}; EnvSettings has {sorted(names)}")
        return dataclasses.replace(self, **changes)


LidarKeys = keys_class("LidarKeys", __name__, key_fields(LidarConfig),
                       doc="The fields of :class:`~ccrl.env.lidar.LidarConfig` as config keys.")


def env_keys(settings: type = EnvSettings, name: str = "EnvKeys", module: str = __name__
             ) -> type:
    """The settings of ``settings`` (:class:`EnvSettings` or a subclass) as a plain
    dataclass of config keys, named by their ``key`` tags, ``lidar`` a group of
    :data:`LidarKeys`; :func:`ccrl.settings.from_keys` turns a config of it back."""
    return keys_class(name, module, key_fields(settings, nested={"lidar": LidarKeys}),
                      doc="The env's settings as config keys (Hydra makes the frozen "
                          ":class:`EnvSettings` read-only).")


#: ``env.*``: every setting of :class:`EnvSettings` as a key.
EnvKeys = env_keys()


def evaluated_as(kind: Evaluation):
    """Whether a setting's field is tagged ``evaluation=kind`` (a predicate for
    :func:`ccrl.settings.key_fields`)."""
    return lambda spec: spec.metadata.get("evaluation") is kind

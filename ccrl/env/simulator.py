"""The batched grid-world exploration simulator, a TorchRL ``EnvBase``.

One :class:`ExplorationEnv` steps ``N`` independent copies of one map, or of a pool of maps
(each episode of each copy on one of them, :mod:`ccrl.env.map_pool`), at once. A robot is
one cell with a 2-D lidar (:mod:`ccrl.env.lidar`); the known map grows as it scans. Each
copy holds one robot, or a team of ``num_robots`` that share the copy's known map.

Conventions (``docs/DESIGN.md``): cells free 0 / unknown 128 / occupied 255; positions are
``(row, col)``; orientations and actions as in :mod:`ccrl.env.actions` (0 = +col, 1 = +row,
2 = -col, 3 = -row; turn left, forward, turn right).

Its parts are replaceable without editing it: the backend (:mod:`ccrl.env.dynamics`), the
episodes (:mod:`ccrl.env.episodes`), the reward (:mod:`ccrl.env.rewards`) and the lidar
model (:mod:`ccrl.env.lidar`, also by import path).

Example:
    >>> from ccrl.env.simulator import ExplorationEnv
    >>> env = ExplorationEnv("train/l1_loop", num_envs=4, seed=0)
    >>> td = env.rollout(50, break_when_any_done=False)
    >>> td["next", "explore_rate"].shape
    torch.Size([4, 50])
    >>> pool = ExplorationEnv(["tiny/box", "tiny/corridor"], num_envs=4, seed=0)
    >>> pool.reset()["map_index"].tolist(), pool.maps.names
    ([0, 1, 1, 0], ('tiny/box', 'tiny/corridor'))
    >>> team = ExplorationEnv("train/l1_loop", num_envs=4, num_robots=2, seed=0)
    >>> td = team.rollout(10, break_when_any_done=False)
    >>> td["next", "agents", "position"].shape, td["next", "explore_rate"].shape
    (torch.Size([4, 10, 2, 2]), torch.Size([4, 10]))
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ccrl.env.actions import FORWARD, NUM_ACTIONS
from ccrl.env.dynamics import DYNAMICS
from ccrl.env.episodes import RandomObstacles
from ccrl.env.lidar import LidarModel, make_lidar
from ccrl.env.map_pool import MapPool, MapSource, MapSpec
from ccrl.env.maps import UNKNOWN
from ccrl.env.odometry import Odometry
from ccrl.env.rendering import render_exploration
from ccrl.env.rewards import PaperReward
from ccrl.env.settings import EnvSettings


def _checked_actions(action: torch.Tensor, num_envs: int, num_robots: int) -> torch.Tensor:
    """``action`` as ``[num_envs, num_robots]`` (the backends' shape, a robot axis for one
    robot too) if it holds one integer in 0..2 per robot, else a one-line ValueError: both
    backends would otherwise act on garbage, each in its own way."""
    if action.numel() != num_envs * num_robots:
        per, shape = (("env copy", [num_envs]) if num_robots == 1
                      else ("robot of every env copy", [num_envs, num_robots]))
        raise ValueError(f"action must hold one index in 0..{NUM_ACTIONS - 1} per {per} "
                         f"(shape {shape}), got shape {list(action.shape)}"
                         + (" (one-hot? pass its argmax)" if action.shape[-1:] == (NUM_ACTIONS,)
                            else ""))
    action = action.reshape(num_envs, num_robots)
    if action.is_floating_point() or action.is_complex() or action.dtype == torch.bool:
        raise ValueError(f"action must hold integers in 0..{NUM_ACTIONS - 1} "
                         f"(0 left, 1 forward, 2 right), got dtype {action.dtype}")
    outside = (action < 0) | (action >= NUM_ACTIONS)
    if outside.any():
        raise ValueError(f"action must hold integers in 0..{NUM_ACTIONS - 1} "
                         f"(0 left, 1 forward, 2 right), got {action[outside][0].item()} "
                         f"for copy {outside.nonzero()[0][0].item()}")
    return action


def restarted_copies(tensordict: TensorDictBase) -> torch.Tensor:
    """Indices of the copies TorchRL flags in ``"_reset"``, in copy order."""
    return tensordict.get("_reset").reshape(-1).nonzero().squeeze(-1)


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def check_device(device: torch.device | str) -> torch.device:
    """``device`` as a :class:`torch.device` if this machine has it, else a one-line
    ValueError saying what it has (a torch without CUDA fails later, deep in a kernel)."""
    try:
        device = torch.device(device)
    except (RuntimeError, TypeError) as error:
        raise ValueError(f"device: {str(error).splitlines()[0]}") from None
    if device.type == "cpu":
        return device
    backend = getattr(torch, device.type, None)
    available = backend is not None and hasattr(backend, "is_available") and backend.is_available()
    count = backend.device_count() if available and hasattr(backend, "device_count") else 0
    if not available or (device.index is not None and device.index >= count):
        have = f"{count} {device.type} device(s)" if available else f"no {device.type}"
        raise ValueError(f"device={device}: this machine has {have}")
    return device


def replace_rows(
    tensordict: TensorDictBase, rows: torch.Tensor, values: TensorDictBase, keys
) -> TensorDictBase:
    """``tensordict`` with the given rows of entries ``keys`` taken from ``values``.

    Out of place: the root of the next step shares its tensors with the ``"next"`` entries
    of the step just taken (``step_mdp`` does not copy), which must keep the final values.
    """
    for key in keys:
        tensordict.set(key, tensordict.get(key).index_copy(0, rows, values.get(key)))
    return tensordict


#: What an env of one map has besides its pool: that map, and its tensors unstacked.
ONE_MAP_ATTRIBUTES = ("grid_map", "base_grid", "num_cells", "free_cells", "obstacle_cells")
#: The entries of each robot, which an env of a team keeps under ``("agents", key)``.
ROBOT_KEYS = ("position", "orientation", "lidar", "collision", "reward", "action",
              "new_cells", "teammate_collision")
#: The group of a team's per-robot entries (TorchRL's multi-agent convention).
AGENTS = "agents"


class ExplorationEnv(EnvBase):
    """N copies of one map or of a pool of maps, one robot or a team of R in each; by
    default each episode places random obstacles and a random start pose per robot.

    Args:
        map: a :class:`~ccrl.env.maps.GridMap`, a bundled map name or a map file path; or
            a pool: a sequence of those, or a :class:`~ccrl.env.map_pool.MapPool`. Every
            episode of every copy plays one map of the pool, drawn uniformly from the
            env's generator; smaller maps are padded with outside cells, which changes
            nothing about their episodes (:mod:`ccrl.env.map_pool`). Or a
            :class:`~ccrl.env.map_pool.MapSource`, which makes the env its own pool
            (:class:`~ccrl.env.building_stream.FreshBuildings`: a new building every
            episode).
        num_envs: copies simulated in one batch (``batch_size=[num_envs]``).
        settings: what an episode is and what the agent senses, an
            :class:`~ccrl.env.settings.EnvSettings` (default: its defaults); keyword
            ``changes`` replace its fields (``ExplorationEnv(m, 4, max_steps=100)``), as
            in :func:`ccrl.env.builders.make_env`. The simulator reads:

            * ``success_threshold``: exploration rate that ends an episode with success
              (+1 reward); 0.99 for training, 1.0 for evaluation. Builds the default
              ``reward``.
            * ``max_steps``: step limit; reaching it truncates (``truncated``), it does not
              terminate.
            * ``num_obstacles``: single-cell obstacles per episode, each on a free cell
              whose 3x3 neighbourhood is free. Builds the default ``episodes``.
            * ``lidar``: the lidar model and its beams, a
              :class:`~ccrl.env.lidar.LidarConfig` (``LidarConfig(model="sampled")`` for
              the paper's sampled beams, or ``model="package.module:ClassName"`` for a
              model of one's own) or a ready :class:`~ccrl.env.lidar.LidarModel`.
            * ``odometry_slip``: probability that a forward move is miscounted by a cell,
              so that the believed pose, and the map built from it, drift from the truth
              (:mod:`ccrl.env.odometry`); 0: the pose is known exactly.
            * ``backend``: ``"numba"`` (compiled CPU kernels), ``"torch"`` (batched tensor
              code, any device) or ``"auto"`` (numba on the CPU, torch elsewhere); see
              :mod:`ccrl.env.dynamics`. ``device``: where the state lives.
            * ``episodes``: draws each new episode's obstacles and start pose, an
              :class:`~ccrl.env.episodes.EpisodeGenerator`; default
              ``RandomObstacles(num_obstacles)``.
            * ``reward``: the step reward and success rule, a
              :class:`~ccrl.env.rewards.Reward` or a function of the same signature;
              default ``PaperReward(success_threshold, robot_reward)``.
            * ``num_robots``: robots per copy, R; 1 (default) is the paper's robot and
              keeps every key, shape and spec of a one-robot env. A team (R > 1) follows
              TorchRL's multi-agent convention, below.
            * ``robot_reward``: what a team's robots earn, ``"team"`` (default: each the
              team's reward) or ``"own"`` (each the paper's shaping on the cells its own
              beams revealed, :func:`~ccrl.env.rewards.own_rewards`). Builds the default
              ``reward``; with one robot both are the paper's reward.
        seed: the seed of the env's generators (default 0).
        native_autoreset: use TorchRL's native auto-reset route: ``step_and_maybe_reset`` (and
            so ``rollout`` and collectors) restarts the finished copies through
            :meth:`_reset_on_native_autoreset` instead of a masked ``reset`` call. ``"next"``
            keeps the episode's true final observation (TorchRL would blank it for a native
            auto-reset env: this env does not let it), the root of the next step holds the
            new episode's first one, and the new episodes draw the same random numbers as
            the masked reset would, so rollouts are identical either way. A plain ``step``
            never restarts a copy. Wrappers must keep the final observation too: use
            :func:`ccrl.env.builders.make_env`, whose :class:`~ccrl.env.builders.NativeAutoResetEnv` does; a plain
            ``TransformedEnv`` inherits the flag and blanks ``"next"`` of finished copies.

    Output keys: ``known_map`` uint8 [N, H, W], ``position`` long [N, 2], ``orientation``
    long [N], ``lidar`` float32 [N, B] in [0, 1], ``explored_box`` long [N, 4] (top, left,
    bottom, right of the known cells, inclusive), ``explore_rate`` float32 [N] (of the
    copy's own map), ``map_index`` long [N] (the copy's map: ``maps.names[i]``; 0 for one
    map), ``collision`` bool [N, 1], plus ``reward``, ``done``, ``terminated``,
    ``truncated``; the input key is ``action`` long [N]. ``H, W`` are the pool's largest
    height and width. With odometry slip, ``known_map``, ``position`` and ``explored_box``
    are what the robot believes (``env.odometry``), the rest is true. The state tensors
    behind them (``ground_truth``, ``known``, ``position``, ...; listed in
    :mod:`ccrl.env.dynamics`) are attributes, allocated once and updated in place.

    A team (R > 1): each robot's entries move under ``"agents"``, a sub-tensordict of
    batch ``[N, R]``: ``("agents", "action")`` long [N, R] in, ``("agents", "position")``
    long [N, R, 2], ``("agents", "orientation")`` long [N, R], ``("agents", "lidar")``
    float32 [N, R, B], ``("agents", "collision")`` bool [N, R, 1] and
    ``("agents", "reward")`` float32 [N, R, 1] out. The rest stays at the root and is the
    team's: the shared ``known_map`` (every robot's beams mark it; ``explored_box`` is its
    box), ``explore_rate`` (of the shared map), ``map_index``, and ``done``,
    ``terminated``, ``truncated`` [N, 1]. The robots move at once: a forward move collides
    when its target cell is not free, when a teammate stands on it before the step, or when
    a teammate moves into it too; a colliding robot stays where it is, and any robot's
    collision ends the episode for the whole team, as one robot's does for it. Beams see
    the building only, not the teammates. With ``robot_reward="team"`` every robot gets
    the team's reward, ``reward`` computed on the shared rate with the team's collision
    (any robot's); with ``"own"`` each robot its own (a custom ``reward`` that returns [N]
    gives the team's to every robot, one that returns [N, R] each robot's). Start cells
    are distinct free cells. Per-robot attributes gain the robot axis (``position`` long
    [N, R, 2], ``orientation`` and ``trail`` [N, R, ...], ``readings`` [N, R, B]);
    ``step_count`` stays [N], as the robots step together. Odometry slip is one robot's.

    A team has outputs of its own. ``("agents", "new_cells")`` long [N, R, 1]: the cells
    of the shared map first revealed in this step (at a reset: by the first scans) that
    the robot's beams marked, a cell two robots reveal at once counting for both;
    ``("agents", "teammate_collision")`` bool [N, R, 1]: the robot's collision was with a
    teammate (it moved into a teammate's cell, or two robots moved into one cell);
    ``overlap_cells`` long [N] (root): the cells of the episode that the beams of two or
    more robots marked, counted from the episode's first scans on. Their state tensors
    are attributes: ``seen_by`` bool [N, R, H, W] (the cells each robot's beams marked
    this episode), ``new_cells`` [N, R], ``overlap_cells`` [N], ``collision`` and
    ``teammate_collision`` bool [N, R] (of the last step), which a reward per robot reads.

    ``settings`` is the :class:`~ccrl.env.settings.EnvSettings` it was built from; ``maps``
    is the pool (:class:`~ccrl.env.map_pool.MapPool`: names, sources, stacked tensors).
    An env of one map also has ``grid_map`` and that map's ``base_grid``,
    ``num_cells``, ``free_cells`` and ``obstacle_cells``, as episode generators written
    for one map read them.
    """

    batch_locked = True

    def __init__(
        self,
        map: MapSpec | Sequence[MapSpec] | MapPool | MapSource,
        num_envs: int = 1,
        settings: EnvSettings | None = None,
        *,
        seed: int | None = None,
        native_autoreset: bool = False,
        **changes,
    ):
        # Every setting's default is EnvSettings' (which checks the team's); the seed and
        # the reset route are the env's.
        settings = (settings or EnvSettings()).replace(**changes)
        max_steps, backend, num_robots = settings.max_steps, settings.backend, settings.num_robots
        if not _is_int(num_envs) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if not _is_int(max_steps) or max_steps < 1:
            raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        device = check_device(settings.device)
        if backend not in ("auto", *DYNAMICS):
            raise ValueError(f"backend must be 'auto', 'numba' or 'torch', got {backend!r}")
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.settings = settings
        # EnvBase's own is_closed starts True and is TorchRL's to manage; this one is ours.
        self._closed = False
        if isinstance(map, MapSource):
            self.maps = map.pool(num_envs, self.device)
        else:
            self.maps = map if isinstance(map, MapPool) else MapPool(map, self.device)
        if self.maps.device != self.device:
            raise ValueError(f"the map pool is on {self.maps.device}, the env on {self.device}")
        self.episodes = (RandomObstacles(settings.num_obstacles) if settings.episodes is None
                         else settings.episodes)
        self.num_robots = num_robots
        # Per-robot entries' batch: [N], or [N, R] for a team.
        self.robot_shape = torch.Size([num_envs] if num_robots == 1 else [num_envs, num_robots])
        self._action_key = "action" if num_robots == 1 else (AGENTS, "action")
        # The episode generator checks the room it needs (none for num_obstacles=0); the
        # team size goes only to a team's, so one-robot generators keep check(grid_map).
        team = {} if num_robots == 1 else {"num_robots": num_robots}
        for grid_map in self.maps.grid_maps:
            self.episodes.check(grid_map, **team)
        if len(self.maps) == 1:
            self._init_one_map_tensors()
        self.reward = (PaperReward(settings.success_threshold, settings.robot_reward.value)
                       if settings.reward is None else settings.reward)
        if backend == "auto":
            backend = "numba" if self.device.type == "cpu" else "torch"
        self.backend = backend
        self.num_envs = num_envs
        self.max_steps = max_steps
        self.lidar = make_lidar(settings.lidar, self.device)
        # The identity hook costs a gather and a scatter per step: skipped when it is one.
        self._observes = (type(self.lidar).observe is not LidarModel.observe
                          or self.lidar.config.noisy)
        self._init_state()
        # None without slip: nothing is drawn or kept, and every rollout is as it was.
        self.odometry = (Odometry(settings.odometry_slip, num_envs, self.maps.shape, self.device)
                         if settings.odometry_slip > 0 else None)
        self.dynamics = DYNAMICS[backend](self)
        self._make_spec()
        self.set_seed(0 if seed is None else seed)
        self.native_autoreset = native_autoreset
        if native_autoreset:
            # The flag TorchRL reads (from the instance dict, and copies into wrappers).
            self._torchrl_native_autoreset = True

    def close(self, *, raise_if_closed: bool = True):
        """Ends the env: a later ``reset`` or ``step`` is a one-line RuntimeError."""
        self._closed = True
        super().close(raise_if_closed=raise_if_closed)

    # -- set-up -----------------------------------------------------------------------
    def _init_one_map_tensors(self):
        """The only map of the pool, unstacked: ``grid_map``, ``base_grid`` uint8 [H, W],
        ``num_cells`` (int), ``free_cells`` and ``obstacle_cells`` (free cells with a free
        3x3 neighbourhood) long [K, 2] (row, col)."""
        pool = self.maps
        self.grid_map = pool.grid_maps[0]
        self.base_grid = pool.base_grid[0]
        self.num_cells = self.grid_map.num_cells
        self.free_cells = pool.free_cells[0]
        self.obstacle_cells = pool.obstacle_cells[0]

    def __getattr__(self, name: str):
        # Only reached when normal lookup fails: says why a pool has no single map.
        if name in ONE_MAP_ATTRIBUTES and "maps" in self.__dict__:
            raise AttributeError(
                f"{name} belongs to an env of one map; this env plays a pool of "
                f"{len(self.maps)} maps: read env.maps (stacked per map) at "
                f"env.map_index (per copy)")
        return super().__getattr__(name)

    def _init_state(self):
        n, (height, width) = self.num_envs, self.maps.shape
        robots, device = self.robot_shape, self.device
        self.ground_truth = self.maps.base_grid[0].expand(n, height, width).clone()
        self.known = torch.full((n, height, width), UNKNOWN, dtype=torch.uint8, device=device)
        self.position = torch.zeros(*robots, 2, dtype=torch.long, device=device)
        self.orientation = torch.zeros(robots, dtype=torch.long, device=device)
        self.readings = torch.zeros(*robots, self.lidar.num_beams, device=device)
        self.known_cells = torch.zeros(n, dtype=torch.long, device=device)
        self.step_count = torch.zeros(n, dtype=torch.long, device=device)
        # Bounding box of known cells (top, left, bottom, right; inclusive): the GEM's crop.
        self.explored_box = torch.zeros(n, 4, dtype=torch.long, device=device)
        # Positions of the current episode, for render() and mapping figures.
        self.trail = torch.zeros(*robots, self.max_steps + 1, 2, dtype=torch.long,
                                 device=device)
        self.map_index = torch.zeros(n, dtype=torch.long, device=device)
        if self.num_robots > 1:
            self._init_team_state()

    def _init_team_state(self):
        """What only a team keeps: each robot's marks of the episode and of the last scan,
        and its collisions of the last step (``docs/DESIGN.md``, "Grid and robot")."""
        (n, robots), (height, width) = self.robot_shape, self.maps.shape
        device = self.device
        self.seen_by = torch.zeros(n, robots, height, width, dtype=torch.bool, device=device)
        self.new_cells = torch.zeros(n, robots, dtype=torch.long, device=device)
        self.overlap_cells = torch.zeros(n, dtype=torch.long, device=device)
        self.collision = torch.zeros(n, robots, dtype=torch.bool, device=device)
        self.teammate_collision = torch.zeros(n, robots, dtype=torch.bool, device=device)

    def _make_spec(self):
        n, (height, width) = self.num_envs, self.maps.shape
        shape, robots, device = self.batch_size, self.robot_shape, self.device

        def group(specs: dict) -> Composite:
            return Composite(specs, shape=robots, device=device)

        self.observation_spec = Composite(self._robots_grouped({
            "known_map": Bounded(0, 255, shape=(n, height, width), dtype=torch.uint8,
                                 device=device),
            "position": Bounded(
                torch.zeros(*robots, 2, dtype=torch.long),
                torch.tensor([height - 1, width - 1]).expand(*robots, 2),
                shape=(*robots, 2),
                dtype=torch.long,
                device=device,
            ),
            "orientation": Bounded(0, 3, shape=robots, dtype=torch.long, device=device),
            "explored_box": Bounded(
                torch.zeros(n, 4, dtype=torch.long),
                torch.tensor([height - 1, width - 1] * 2).expand(n, 4),
                shape=(n, 4),
                dtype=torch.long,
                device=device,
            ),
            "lidar": Bounded(0.0, 1.0, shape=(*robots, self.lidar.num_beams), device=device),
            "explore_rate": Bounded(0.0, 1.0, shape=shape, device=device),
            "map_index": Categorical(len(self.maps), shape=shape, dtype=torch.long,
                                     device=device),
            "collision": Categorical(2, shape=(*robots, 1), dtype=torch.bool, device=device),
            **({} if self.num_robots == 1 else {
                "new_cells": Bounded(0, height * width, shape=(*robots, 1), dtype=torch.long,
                                     device=device),
                "teammate_collision": Categorical(2, shape=(*robots, 1), dtype=torch.bool,
                                                  device=device),
                "overlap_cells": Bounded(0, height * width, shape=shape, dtype=torch.long,
                                         device=device),
            }),
        }, group), shape=shape, device=device)
        action = Categorical(NUM_ACTIONS, shape=robots, device=device)
        reward = Unbounded(shape=(*robots, 1), device=device)
        if self.num_robots == 1:
            self.action_spec, self.reward_spec = action, reward
        else:
            self.full_action_spec = Composite({AGENTS: group({"action": action})}, shape=shape,
                                              device=device)
            self.full_reward_spec = Composite({AGENTS: group({"reward": reward})}, shape=shape,
                                              device=device)
        self.done_spec = Composite(
            done=Categorical(2, shape=(n, 1), dtype=torch.bool, device=device),
            terminated=Categorical(2, shape=(n, 1), dtype=torch.bool, device=device),
            truncated=Categorical(2, shape=(n, 1), dtype=torch.bool, device=device),
            shape=shape,
            device=device,
        )

    def _set_seed(self, seed: int | None):
        seed = int(seed) if seed is not None else 0
        # Two streams, so that a noisy lidar leaves the episodes as they were.
        self.rng = torch.Generator(device=self.device).manual_seed(seed)
        sensor_seed = int(np.random.SeedSequence((seed, 1)).generate_state(1, np.uint64)[0])
        self.sensor_rng = torch.Generator(device=self.device).manual_seed(sensor_seed)
        odometry_seed = int(np.random.SeedSequence((seed, 3)).generate_state(1, np.uint64)[0])
        self.odometry_rng = torch.Generator(device=self.device).manual_seed(odometry_seed)
        self.maps.reseed(seed)

    # -- reset and step ---------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if self._closed:
            raise RuntimeError("reset() on a closed ExplorationEnv: make a new env")
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            copies = torch.arange(self.num_envs, device=self.device)
        else:
            if reset.numel() != self.num_envs:
                raise ValueError(f"_reset must hold one flag per env copy (shape "
                                 f"[{self.num_envs}, 1]), got shape {list(reset.shape)}")
            copies = reset.reshape(self.num_envs).nonzero().squeeze(-1)
        if copies.numel():
            self._start_episodes(copies)
        no = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        no_collision = torch.zeros(*self.robot_shape, 1, dtype=torch.bool, device=self.device)
        teammate = None if self.num_robots == 1 else no_collision.clone()
        return self._tensordict(
            {**self._observation(no_collision, self._explore_rate(), teammate), "done": no,
             "terminated": no, "truncated": no.clone()}
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._closed:
            raise RuntimeError("step() on a closed ExplorationEnv: make a new env")
        action = _checked_actions(tensordict.get(self._action_key), self.num_envs,
                                  self.num_robots)
        previous_rate = self._explore_rate()
        known_before = self.known.clone() if self.odometry is not None else None

        collision = self.dynamics.advance(action)  # [N, R]
        if self.num_robots > 1:
            self.collision.copy_(collision)
        if self._observes:
            self.readings.copy_(self._observed(self.readings))
        # One robot's [N, 1] flags are already the output's shape.
        team_collision = collision.squeeze(1) if self.num_robots == 1 else collision.any(-1)
        if self.odometry is not None:  # one robot's
            self.odometry.advance((action.squeeze(1) == FORWARD) & ~team_collision,
                                  self.orientation, known_before, self.known,
                                  self.odometry_rng)

        rate = self._explore_rate()
        reward, success = self.reward(previous_rate, rate, team_collision, self)
        terminated = team_collision | success
        truncated = ~terminated & (self.step_count >= self.max_steps)
        reward, teammate = reward.float(), None
        if self.num_robots > 1:
            reward = self._robots_rewards(reward)
            collision = collision.unsqueeze(-1)
            teammate = self.teammate_collision.unsqueeze(-1).clone()
        return self._tensordict(
            {
                **self._observation(collision, rate, teammate),
                "reward": reward.unsqueeze(-1),
                "done": (terminated | truncated).unsqueeze(-1),
                "terminated": terminated.unsqueeze(-1),
                "truncated": truncated.unsqueeze(-1),
            }
        )

    def _robots_rewards(self, reward: torch.Tensor) -> torch.Tensor:
        """A team's reward as each robot's, [N, R]: a reward of shape [N] is the team's,
        to every robot."""
        if reward.shape == self.batch_size:
            return reward.unsqueeze(1).repeat(1, self.num_robots)
        if reward.shape != self.robot_shape:
            raise ValueError(f"{type(self.reward).__name__} gave a reward of shape "
                             f"{list(reward.shape)}; a team's is the team's [{self.num_envs}] "
                             f"or each robot's {list(self.robot_shape)}")
        return reward

    def _start_episodes(self, copies: torch.Tensor):
        """New episodes for the listed copies (long [n]): a map each from the pool, then
        obstacles and start pose on it, drawn by ``self.episodes``."""
        if self.num_robots > 1:  # the marks are the episode's
            self.seen_by[copies] = False
            self.overlap_cells[copies] = 0
        maps = self.maps.draw(copies, self.rng)
        if self.maps.refills:
            self.dynamics.maps_changed()
        self.map_index[copies] = maps
        self.dynamics.start_episodes(copies, self.episodes, self.rng)
        if self._observes:
            self.readings[copies] = self._observed(self.readings[copies])
        if self.odometry is not None:
            self.odometry.start(copies, self.known, self.explored_box)

    def _observed(self, readings: torch.Tensor) -> torch.Tensor:
        """What the lidar model's hook reads of ``readings`` (float32 [n, B], or
        [n, R, B] for a team, handed to it as one row of beams per robot)."""
        rows = readings.reshape(-1, readings.shape[-1])
        return self.lidar.observe(rows, self.sensor_rng).reshape(readings.shape)

    def _explore_rate(self) -> torch.Tensor:
        # Over the free plus occupied cells of each copy's own map.
        return self.known_cells.double() / self.maps.num_cells[self.map_index]

    def _state_entries(self) -> dict:
        """The observed state tensors themselves (no copies), by output key: with odometry
        slip, the believed map, position and box."""
        entries = {
            "known_map": self.known,
            "position": self.position,
            "orientation": self.orientation,
            "lidar": self.readings,
            "explored_box": self.explored_box,
            "map_index": self.map_index,
        }
        if self.num_robots > 1:
            entries.update(new_cells=self.new_cells.unsqueeze(-1),
                           overlap_cells=self.overlap_cells)
        if self.odometry is not None:
            entries.update(known_map=self.odometry.known,
                           position=self.odometry.believed(self.position),
                           explored_box=self.odometry.explored_box)
        return entries

    def _observation(self, collision: torch.Tensor, rate: torch.Tensor,
                     teammate_collision: torch.Tensor | None = None) -> dict:
        state = {key: value.clone() for key, value in self._state_entries().items()}
        if teammate_collision is not None:
            state["teammate_collision"] = teammate_collision
        return {**state, "explore_rate": rate.float(), "collision": collision}

    def _robots_grouped(self, entries: dict, group) -> dict:
        """``entries`` by output key, as they are for one robot; for a team, the per-robot
        ones (:data:`ROBOT_KEYS`) moved into ``entries["agents"] = group(those)``."""
        if self.num_robots == 1:
            return entries
        shared = {key: value for key, value in entries.items() if key not in ROBOT_KEYS}
        shared[AGENTS] = group({key: value for key, value in entries.items()
                                if key in ROBOT_KEYS})
        return shared

    def _tensordict(self, entries: dict, batch_size: torch.Size | None = None) -> TensorDict:
        # Every entry is built here with the batch shape and device, so the per-entry
        # validation of the public constructor (a tenth of a step) is skipped, as TorchRL's
        # own gym wrapper does.
        batch_size = self.batch_size if batch_size is None else batch_size
        if self.num_robots > 1:
            robots = torch.Size([*batch_size, self.num_robots])
            entries = self._robots_grouped(entries, lambda robot_entries: TensorDict._new_unsafe(
                robot_entries, batch_size=robots, device=self.device))
        return TensorDict._new_unsafe(entries, batch_size=batch_size, device=self.device)

    def restart(self, copies: torch.Tensor) -> TensorDict:
        """New episodes for the listed copies; their first observation, batch ``[count]``.

        The episodes are drawn exactly as a ``_reset`` masked to the same copies draws them.
        """
        self._start_episodes(copies)
        state = {key: value[copies] for key, value in self._state_entries().items()}
        no = torch.zeros(copies.numel(), *self.robot_shape[1:], 1, dtype=torch.bool,
                         device=self.device)
        entries = {**state, "explore_rate": self._explore_rate()[copies].float(), "collision": no}
        if self.num_robots > 1:
            entries["teammate_collision"] = no.clone()
        return self._tensordict(entries, copies.shape)

    # -- TorchRL's native auto-reset (native_autoreset=True) ----------------------------------
    def _native_autoreset_set_invalid_next_observation(self, tensordict: TensorDictBase) -> dict:
        # TorchRL assumes a native auto-reset env put the new episode's observation in
        # "next", blanks it there and moves it to the root. Here "next" holds the true
        # final observation (GAE bootstraps from it at a truncation) and the copies restart
        # afterwards, in _reset_on_native_autoreset: nothing to blank or move.
        return {}

    def _reset_on_native_autoreset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        # Called by step_and_maybe_reset after every step, with "_reset" marking the
        # finished copies, in place of a masked reset.
        return self.restart_finished(tensordict_reset, self._observation_keys_step_mdp)

    def restart_finished(self, tensordict: TensorDictBase, keys, observe=None
                         ) -> TensorDictBase:
        """Restarts the copies ``tensordict["_reset"]`` flags and writes their first
        observation into those rows of ``keys``; ``observe(tensordict, first)`` turns it
        into the wrapper's observation first (a transform's native auto-reset hook)."""
        copies = restarted_copies(tensordict)
        if not copies.numel():
            return tensordict
        first = self.restart(copies)
        if observe is not None:
            first = observe(tensordict, first)
        return replace_rows(tensordict, copies, first, keys)

    # -- pictures ---------------------------------------------------------------------
    def render(self, index: int = 0, scale: int = 8) -> np.ndarray:
        """RGB picture (uint8 [H*scale, W*scale, 3]) of copy ``index``.

        Known free cells white, known occupied black, cells still unknown to the agent in
        pale versions of their true colour, random obstacles blue, the trajectory of the
        current episode red and the agent dark red with a tick towards its heading (every
        robot of a team).
        """
        steps = int(self.step_count[index].clamp(max=self.max_steps))
        return render_exploration(
            base_grid=self.maps.base_grid[self.map_index[index]].cpu().numpy(),
            ground_truth=self.ground_truth[index].cpu().numpy(),
            known=self.known[index].cpu().numpy(),
            trail=self.trail[index][..., : steps + 1, :].cpu().numpy(),
            orientation=self.orientation[index].tolist(),
            scale=scale,
        )

"""Episode generators: the ground truth and the start pose of every new episode.

The env calls ``generator.draw(env, copies, rng)`` whenever copies restart (``reset``, a
masked reset, the native auto-reset). ``env`` is the :class:`~ccrl.env.simulator.ExplorationEnv`,
``copies`` the long [n] indices of the restarting copies and ``rng`` the env's
``torch.Generator`` (reseeded by ``set_seed``; draw every random number from it and
episodes are reproducible). It returns an :class:`EpisodeStart`. Which map each copy plays
is settled before: ``env.map_index[copies]`` indexes the env's pool, ``env.maps``
(:class:`~ccrl.env.map_pool.MapPool`: ``base_grid`` uint8 [M, H, W], ``free_cells`` and
``obstacle_cells`` long [M, K, 2] ``(row, col)`` with their counts). An env of one map also
has that map's own tensors, ``base_grid`` uint8 [H, W] and ``free_cells`` /
``obstacle_cells`` long [K, 2], and ``grid_map``. Cells are free 0 / unknown 128 / occupied
255 and orientations 0..3 as in :mod:`ccrl.env.actions` (``docs/DESIGN.md``). An env of
a team (``env.num_robots`` R > 1) needs a start for every robot, on distinct free cells
(the env checks the shapes and that the cells differ). A generator in plain torch runs on
both backends; :class:`RandomObstacles`, the default, also has a compiled path on the
numba one.

Example:
    >>> from ccrl.env.simulator import ExplorationEnv
    >>> env = ExplorationEnv("tiny/box", 2, episodes=RandomObstacles(num_obstacles=0))
    >>> td = env.reset()
    >>> bool((env.ground_truth == env.base_grid).all())
    True
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from ccrl.env.maps import FREE, OCCUPIED, GridMap, MapError, check_room


class EpisodeStart(NamedTuple):
    """New episodes for ``n`` copies: ``ground_truth`` uint8 [n, H, W] (the copy's map with
    this episode's obstacles, in the pool's shape ``env.maps.shape``), ``position`` long
    [n, 2] (row, col; a free cell) and ``orientation`` long [n] (0..3); for a team of R
    robots ``position`` long [n, R, 2] (distinct free cells) and ``orientation`` [n, R]."""

    ground_truth: torch.Tensor
    position: torch.Tensor
    orientation: torch.Tensor


class EpisodeGenerator:
    """The interface of an episode generator (see the module docstring)."""

    def check(self, grid_map: GridMap) -> None:
        """Raise a one-line :class:`~ccrl.env.maps.grid.MapError` or ``ValueError`` naming the
        map when it cannot host these episodes; the env calls it once per map of its pool,
        when it is built. An env of a team calls ``check(grid_map, num_robots=R)``: a
        generator for teams takes that keyword."""

    def draw(self, env, copies: torch.Tensor, generator: torch.Generator) -> EpisodeStart:
        raise NotImplementedError


class RandomObstacles(EpisodeGenerator):
    """The paper's episodes: ``num_obstacles`` single-cell obstacles placed one after the
    other, each on a free cell whose 3x3 neighbourhood is still free, then the robot on a
    random free cell with a random heading (a team's robots one after the other, each on a
    free cell no robot before it took).

    Every choice takes one uniform draw ``u`` per copy (:meth:`uniforms`) and picks the
    ``floor(u * allowed)``-th allowed cell (:func:`pick_allowed`): uniform over the allowed
    cells with a handful of random numbers per copy, no Python loop over copies, and the
    same draws for the torch code here and the numba kernel
    (:func:`ccrl.env.kernels.start_episodes`), which the numba backend runs instead.
    """

    def __init__(self, num_obstacles: int = 4):
        if num_obstacles < 0:
            raise ValueError(f"num_obstacles must be >= 0, got {num_obstacles}")
        self.num_obstacles = num_obstacles

    def __repr__(self) -> str:
        return f"RandomObstacles(num_obstacles={self.num_obstacles})"

    def check(self, grid_map: GridMap, num_robots: int = 1) -> None:
        check_room(grid_map.grid, self.num_obstacles, grid_map.source)
        room = int((grid_map.grid == FREE).sum()) - self.num_obstacles
        if room < num_robots:
            raise MapError(f"{grid_map.source}: too small: {room} free cells left after "
                           f"{self.num_obstacles} obstacles, {num_robots} robots need one each")

    def uniforms(self, count: int, generator: torch.Generator,
                 num_robots: int = 1) -> torch.Tensor:
        """float64 [count, num_obstacles + 2 * num_robots]: one draw per obstacle, then
        the start cell and the heading of each robot. Float64 keeps ``u * allowed`` below
        ``allowed``."""
        return torch.rand(count, self.num_obstacles + 2 * num_robots, generator=generator,
                          dtype=torch.float64, device=generator.device)

    def draw(self, env, copies: torch.Tensor, generator: torch.Generator) -> EpisodeStart:
        draws = self.uniforms(copies.numel(), generator, env.num_robots)
        pool, maps = env.maps, env.map_index[copies]
        truth = pool.base_grid[maps]
        candidates, allowed = pool.listed(pool.obstacle_cells, pool.obstacle_counts, maps)
        self._place_obstacles(truth, candidates, allowed, draws[:, : self.num_obstacles])
        free, real = pool.listed(pool.free_cells, pool.free_counts, maps)
        rows = torch.arange(len(truth), device=truth.device)
        still_free = real & (truth[rows[:, None], free[..., 0], free[..., 1]] == FREE)
        starts = draws[:, self.num_obstacles:].reshape(len(truth), env.num_robots, 2)
        position, orientation = [], []
        for robot in range(env.num_robots):  # a handful of robots: one pass each
            chosen = pick_allowed(still_free, starts[:, robot, 0])
            still_free[rows, chosen] = False  # taken: the next robot starts elsewhere
            position.append(free[rows, chosen])
            orientation.append((starts[:, robot, 1] * 4).long())
        if env.num_robots == 1:
            return EpisodeStart(truth, position[0], orientation[0])
        return EpisodeStart(truth, torch.stack(position, 1), torch.stack(orientation, 1))

    def _place_obstacles(self, truth: torch.Tensor, cells: torch.Tensor, allowed: torch.Tensor,
                         draws: torch.Tensor):
        """Obstacles into ``truth`` (uint8 [n, H, W], in place), each on an ``allowed``
        entry (bool [n, K]) of the copy's candidate ``cells`` (long [n, K, 2])."""
        rows = torch.arange(len(truth), device=truth.device)
        for j in range(self.num_obstacles):
            chosen = cells[rows, pick_allowed(allowed, draws[:, j])]  # [count, 2]
            truth[rows, chosen[:, 0], chosen[:, 1]] = OCCUPIED
            # A later obstacle needs a free 3x3 neighbourhood: drop candidates next to this one.
            allowed = allowed & ((cells - chosen[:, None]).abs().amax(-1) > 1)


def pick_allowed(allowed: torch.Tensor, draw: torch.Tensor) -> torch.Tensor:
    """Index of the ``floor(draw * count)``-th True entry of each row of ``allowed``
    (bool [n, K]; ``draw`` float64 [n] in [0, 1))."""
    count = allowed.sum(-1)
    rank = (draw * count).long().clamp(max=count - 1)
    return (allowed.cumsum(-1) > rank.unsqueeze(-1)).byte().argmax(-1)


def in_first_episode(done: torch.Tensor) -> torch.Tensor:
    """The steps of each copy's first episode in a rollout, the step that ends it
    included: bool ``[..., T]`` from ``done`` bool ``[..., T]``.

    The one rule by which training's evaluations and ``ccrl-evaluate`` count a copy's
    episode: a batched env restarts a finished copy while the others run on, and those
    later steps belong to no evaluated episode. A copy with no ``done`` ran the whole
    rollout.
    """
    done = done.to(torch.long)
    return (done.cumsum(-1) - done) == 0

"""The simulator's backends: how a batch of copies starts, moves and scans.

One :class:`Dynamics` subclass per backend, chosen once by the env
(:data:`DYNAMICS`): :class:`NumbaDynamics` runs the compiled CPU kernels of
:mod:`ccrl.env.kernels`, :class:`TorchDynamics` batched tensor code on any device. Both give
the same result bit for bit (the tests compare them). A backend reads and writes, in place,
the env's state tensors (``docs/DESIGN.md`` for the conventions):

``ground_truth`` uint8 [N, H, W], ``known`` uint8 [N, H, W], ``position`` long [N, 2]
(row, col), ``orientation`` long [N] (0..3, :mod:`ccrl.env.actions`), ``readings`` float32
[N, B] (distance / range), ``known_cells`` long [N], ``explored_box`` long [N, 4] (top,
left, bottom, right of the known cells, inclusive), ``step_count`` long [N] and ``trail``
long [N, max_steps + 1, 2] (the episode's positions), and ``map_index`` long [N] (the map of
the env's pool, :class:`~ccrl.env.map_pool.MapPool`, that each copy plays; the env sets it
before an episode starts). A beam ends at the edge of its own map's array
(``env.maps.extent``), not of the stack the pool padded it into.

The env allocates them once and never rebinds them, so a backend may keep views of them
(the numba one keeps numpy views). The readings written here are what the beams measured;
the env applies the lidar's :meth:`~ccrl.env.lidar.LidarModel.observe` hook afterwards.
"""

from __future__ import annotations

import torch

from ccrl.env import kernels
from ccrl.env.actions import HEADINGS, Action, turned
from ccrl.env.episodes import EpisodeGenerator, EpisodeStart, RandomObstacles
from ccrl.env.maps import FREE, UNKNOWN, explored_box


class Dynamics:
    """The interface of a backend, bound to one env (its state tensors, lidar and map
    tensors): :meth:`start_episodes`, :meth:`advance` and :meth:`scan`."""

    def __init__(self, env):
        self.env = env

    def start_episodes(self, copies: torch.Tensor, episodes: EpisodeGenerator,
                       generator: torch.Generator) -> None:
        """New episodes for ``copies`` (long [n]) drawn by ``episodes``, then a first scan."""
        self.begin(copies, episodes.draw(self.env, copies, generator))
        self.scan(copies)

    def maps_changed(self) -> None:
        """The pool's tensors were rewritten in place (a refilled slot): update anything
        derived from them."""

    def begin(self, copies: torch.Tensor, start: EpisodeStart) -> None:
        """Write the start of new episodes into the rows ``copies``: nothing known yet, the
        box on the start cell, step 0."""
        env = self.env
        env.ground_truth[copies] = start.ground_truth
        env.position[copies] = start.position
        env.orientation[copies] = start.orientation
        env.known[copies] = UNKNOWN
        env.known_cells[copies] = 0
        env.explored_box[copies] = start.position.repeat(1, 2)
        env.step_count[copies] = 0
        env.trail[copies, 0] = start.position

    def advance(self, action: torch.Tensor) -> torch.Tensor:
        """Turn or move every copy (``action`` long [N], :class:`~ccrl.env.actions.Action`),
        record the trail, then scan; returns the collision flags, bool [N]. A move into a
        cell that is not free is a collision and leaves the robot where it is."""
        raise NotImplementedError

    def scan(self, copies: torch.Tensor) -> None:
        """Scan from ``copies`` (long [n]): known map, readings, known-cell counts, boxes."""
        raise NotImplementedError


class TorchDynamics(Dynamics):
    """Batched tensor code on the env's device; the lidar's :meth:`~ccrl.env.lidar.LidarModel.scan`.

    The lidar's scan ends beams at the edge of the array it is given, so on a pool of maps
    of different sizes the copies are scanned in one batch per map size, each through a
    view of its map's own extent (``windows``).
    """

    def __init__(self, env):
        super().__init__(env)
        self.headings = torch.tensor(HEADINGS, dtype=torch.long, device=env.device)
        self.every_copy = torch.arange(env.num_envs, device=env.device)
        self.maps_changed()

    def maps_changed(self) -> None:
        extents = self.env.maps.extent
        sizes = torch.unique(extents, dim=0)
        fill_the_stack = len(sizes) == 1 and tuple(sizes[0].tolist()) == self.env.maps.shape
        # (height, width, bool [M]: the maps of that size); None when every map fills the stack.
        self.windows = None if fill_the_stack else [
            (int(height), int(width), (extents == sizes[i]).all(-1))
            for i, (height, width) in enumerate(sizes)]

    def advance(self, action: torch.Tensor) -> torch.Tensor:
        env, copy = self.env, self.every_copy
        forward = action == Action.FORWARD
        target = env.position + self.headings[env.orientation] * forward.unsqueeze(-1)
        collision = forward & (env.ground_truth[copy, target[:, 0], target[:, 1]] != FREE)
        env.position.copy_(torch.where(collision.unsqueeze(-1), env.position, target))
        env.orientation.copy_(turned(env.orientation, action))
        env.step_count += 1
        env.trail[copy, env.step_count.clamp(max=env.max_steps)] = env.position
        self.scan(copy)
        return collision

    def scan(self, copies: torch.Tensor) -> None:
        env = self.env
        if self.windows is not None:
            maps = env.map_index[copies]
            for height, width, of_this_size in self.windows:
                group = copies[of_this_size[maps]]
                if group.numel():
                    self._scan_within(group, height, width)
        elif copies.numel() == env.num_envs:  # every copy (a step): no gather and scatter back
            env.readings.copy_(env.lidar.scan(env.ground_truth, env.known, env.position,
                                              env.orientation))
            env.known_cells.copy_((env.known != UNKNOWN).flatten(1).sum(-1))
            env.explored_box.copy_(explored_box(env.known))
        else:
            self._scan_within(copies, *env.ground_truth.shape[1:])

    def _scan_within(self, copies: torch.Tensor, height: int, width: int) -> None:
        """Scan from ``copies`` through the top-left ``height`` x ``width`` of their arrays.
        The counts and boxes of the window are the copy's own: no cell beyond it is known."""
        env = self.env
        known = env.known[copies, :height, :width]
        env.readings[copies] = env.lidar.scan(env.ground_truth[copies, :height, :width], known,
                                              env.position[copies], env.orientation[copies])
        env.known[copies, :height, :width] = known
        env.known_cells[copies] = (known != UNKNOWN).flatten(1).sum(-1)
        env.explored_box[copies] = explored_box(known)


class NumbaDynamics(Dynamics):
    """The compiled CPU kernels of :mod:`ccrl.env.kernels`, one pass per copy per step.

    The default episodes (exactly :class:`~ccrl.env.episodes.RandomObstacles`) are drawn by
    a kernel too, from the same uniform draws as the torch code; any other generator's
    episodes are drawn in torch and written in, then scanned by the kernel.
    """

    def __init__(self, env):
        if env.device.type != "cpu":
            raise ValueError(f"backend 'numba' runs on the CPU only, got device {env.device}")
        super().__init__(env)
        # Views of the env's tensors, made once: the kernels update them in place.
        self.ground_truth, self.known = env.ground_truth.numpy(), env.known.numpy()
        self.position, self.orientation = env.position.numpy(), env.orientation.numpy()
        self.readings, self.known_cells = env.readings.numpy(), env.known_cells.numpy()
        self.box, self.step_count = env.explored_box.numpy(), env.step_count.numpy()
        self.trail, self.map_index = env.trail.numpy(), env.map_index.numpy()
        self.extents = env.maps.extent.numpy()
        self.rays = env.lidar.table.kernel_arguments()

    def start_episodes(self, copies: torch.Tensor, episodes: EpisodeGenerator,
                       generator: torch.Generator) -> None:
        # A subclass may change how episodes are drawn: only the class itself has a kernel.
        if type(episodes) is not RandomObstacles:
            return super().start_episodes(copies, episodes, generator)
        pool = self.env.maps
        draws = episodes.uniforms(copies.numel(), generator)
        kernels.start_episodes(
            copies.numpy(), self.map_index, pool.base_grid.numpy(), pool.obstacle_cells.numpy(),
            pool.obstacle_counts.numpy(), pool.free_cells.numpy(), pool.free_counts.numpy(),
            draws.numpy(), episodes.num_obstacles, self.ground_truth, self.known, self.position,
            self.orientation, self.step_count, self.trail, self.known_cells, self.box,
        )
        self.scan(copies)

    def advance(self, action: torch.Tensor) -> torch.Tensor:
        collision = torch.empty(self.env.num_envs, dtype=torch.bool)
        kernels.advance(
            action.numpy(), self.ground_truth, self.known, self.position, self.orientation,
            self.step_count, self.trail, self.rays, self.readings, self.known_cells, self.box,
            self.map_index, self.extents, collision.numpy(),
        )
        return collision

    def scan(self, copies: torch.Tensor) -> None:
        kernels.scan_copies(copies.numpy(), self.ground_truth, self.known, self.position,
                            self.orientation, self.rays, self.readings, self.known_cells,
                            self.box, self.map_index, self.extents)


#: The backends by the name ``ExplorationEnv(backend=...)`` takes.
DYNAMICS: dict[str, type[Dynamics]] = {"numba": NumbaDynamics, "torch": TorchDynamics}

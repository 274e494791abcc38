"""The simulator's backends: how a batch of copies starts, moves and scans.

One :class:`Dynamics` subclass per backend, chosen once by the env
(:data:`DYNAMICS`): :class:`NumbaDynamics` runs the compiled CPU kernels of
:mod:`ccrl.env.kernels`, :class:`TorchDynamics` batched tensor code on any device. Both give
the same result bit for bit (the tests compare them). A backend reads and writes, in place,
the env's state tensors (``docs/DESIGN.md`` for the conventions):

per copy, ``ground_truth`` uint8 [N, H, W], ``known`` uint8 [N, H, W] (the one known map
the copy's robots share), ``known_cells`` long [N], ``explored_box`` long [N, 4] (top,
left, bottom, right of the known cells, inclusive), ``step_count`` long [N] and
``map_index`` long [N] (the map of the env's pool, :class:`~ccrl.env.map_pool.MapPool`,
that each copy plays; the env sets it before an episode starts); per robot, ``position``
long [N, R, 2] (row, col), ``orientation`` long [N, R] (0..3, :mod:`ccrl.env.actions`),
``readings`` float32 [N, R, B] (distance / range) and ``trail`` long
[N, R, max_steps + 1, 2] (the episode's positions). A one-robot env's per-robot tensors
have no robot axis (``position`` [N, 2]); a backend works on views with ``R = 1``
(:func:`with_robot_axis`). A beam ends at the edge of its own map's array
(``env.maps.extent``), not of the stack the pool padded it into.

The robots of a copy move at once: every collision is decided from the poses before the
step, and a forward move collides when its target cell is not free, when a teammate stands
on it, or when a teammate moves into it too; a colliding robot stays where it is. Beams see
the building only: a teammate neither stops a beam nor shows in the known map. A team's
backend also writes the env's ``teammate_collision`` bool [N, R] (a collision into a free
cell: a teammate's) and each robot's marks, ``seen_by`` bool [N, R, H, W], ``new_cells``
long [N, R] (the cells of the scan unknown before it) and ``overlap_cells`` long [N]
(cells of the episode marked by two or more robots); the env clears the marks of the
copies it restarts.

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


def with_robot_axis(env, tensor: torch.Tensor) -> torch.Tensor:
    """A view of one of ``env``'s per-robot tensors (or of a slice of its copies) with the
    robot axis, ``[n, R, ...]``, also when a one-robot env keeps none."""
    return tensor if env.num_robots > 1 else tensor.unsqueeze(1)


class Dynamics:
    """The interface of a backend, bound to one env (its state tensors, lidar and map
    tensors): :meth:`start_episodes`, :meth:`advance` and :meth:`scan`.

    ``position``, ``orientation``, ``readings`` and ``trail`` are views of the env's
    per-robot tensors with the robot axis (:func:`with_robot_axis`).
    """

    def __init__(self, env):
        self.env = env
        self.position, self.orientation = (with_robot_axis(env, env.position),
                                           with_robot_axis(env, env.orientation))
        self.readings, self.trail = (with_robot_axis(env, env.readings),
                                     with_robot_axis(env, env.trail))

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
        box around the start cells, step 0."""
        env = self.env
        check_start(env, start, len(copies))
        env.ground_truth[copies] = start.ground_truth
        env.position[copies] = start.position
        env.orientation[copies] = start.orientation
        env.known[copies] = UNKNOWN
        env.known_cells[copies] = 0
        starts = with_robot_axis(env, start.position)
        env.explored_box[copies] = torch.cat([starts.amin(1), starts.amax(1)], dim=-1)
        env.step_count[copies] = 0
        self.trail[copies, :, 0] = starts

    def advance(self, action: torch.Tensor) -> torch.Tensor:
        """Turn or move every robot (``action`` long [N, R], :class:`~ccrl.env.actions.Action`),
        record the trails, then scan; returns the collision flags, bool [N, R]. A collision
        (the module docstring) leaves the robot where it is."""
        raise NotImplementedError

    def scan(self, copies: torch.Tensor) -> None:
        """Scan from every robot of ``copies`` (long [n]): known map, readings, known-cell
        counts, boxes."""
        raise NotImplementedError


def check_start(env, start: EpisodeStart, count: int) -> None:
    """A one-line ValueError unless ``start`` poses ``count`` copies' robots, a team's on
    distinct cells: an episode generator written for one robot would otherwise start
    every robot of a team on the same cell."""
    robots = () if env.num_robots == 1 else (env.num_robots,)
    shapes = {"position": (start.position, (count, *robots, 2)),
              "orientation": (start.orientation, (count, *robots))}
    for name, (value, shape) in shapes.items():
        if tuple(value.shape) != shape:
            raise ValueError(f"{type(env.episodes).__name__} gave start {name} of shape "
                             f"{list(value.shape)}; an env of {env.num_robots} robot(s) per "
                             f"copy needs {list(shape)}")
    if robots:
        pairs = (start.position[:, :, None] == start.position[:, None]).all(-1)
        pairs &= ~torch.eye(env.num_robots, dtype=torch.bool, device=pairs.device)
        if pairs.any():
            raise ValueError(f"{type(env.episodes).__name__} started two robots of a copy on "
                             f"one cell; a team's start cells must be distinct")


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
        position, orientation = self.position, self.orientation
        forward = action == Action.FORWARD
        target = position + self.headings[orientation] * forward.unsqueeze(-1)
        truth = env.ground_truth[copy[:, None], target[..., 0], target[..., 1]]
        collision = forward & (truth != FREE)
        if env.num_robots > 1:
            # Into a free cell: a teammate's.
            env.teammate_collision.copy_(teammate_collisions(position, target, forward)
                                         & (truth == FREE))
            collision |= env.teammate_collision
        position.copy_(torch.where(collision.unsqueeze(-1), position, target))
        orientation.copy_(turned(orientation, action))
        env.step_count += 1
        self.trail[copy, :, env.step_count.clamp(max=env.max_steps)] = position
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
        elif copies.numel() == env.num_envs and env.num_robots == 1:
            # Every copy (a step): no gather and scatter back.
            self.readings.copy_(env.lidar.scan(env.ground_truth, env.known, self.position,
                                               self.orientation))
            env.known_cells.copy_((env.known != UNKNOWN).flatten(1).sum(-1))
            env.explored_box.copy_(explored_box(env.known))
        else:
            self._scan_within(copies, *env.ground_truth.shape[1:])

    def _scan_within(self, copies: torch.Tensor, height: int, width: int) -> None:
        """Scan from ``copies`` through the top-left ``height`` x ``width`` of their arrays.
        The counts and boxes of the window are the copy's own: no cell beyond it is known."""
        env = self.env
        known = env.known[copies, :height, :width]
        marks = None
        if env.num_robots > 1:
            marks = torch.zeros(len(copies), env.num_robots, height, width, dtype=torch.bool,
                                device=env.device)
            unknown_before = known == UNKNOWN
        self.readings[copies] = env.lidar.scan(env.ground_truth[copies, :height, :width], known,
                                               self.position[copies], self.orientation[copies],
                                               marks)
        env.known[copies, :height, :width] = known
        env.known_cells[copies] = (known != UNKNOWN).flatten(1).sum(-1)
        env.explored_box[copies] = explored_box(known)
        if marks is not None:
            self._record_marks(copies, marks, unknown_before)

    def _record_marks(self, copies: torch.Tensor, marks: torch.Tensor,
                      unknown_before: torch.Tensor) -> None:
        """A team's marks of one scan of ``copies`` (``marks`` bool [n, R, h, w], the
        cells each robot's beams met in the top-left ``h`` x ``w``; ``unknown_before`` bool
        [n, h, w]) into ``new_cells``, ``overlap_cells`` and ``seen_by``."""
        env = self.env
        height, width = marks.shape[-2:]
        seen = env.seen_by[copies, :, :height, :width]
        env.new_cells[copies] = (marks & unknown_before[:, None]).flatten(2).sum(-1)
        robots = seen.sum(1)
        now = robots + (marks & ~seen).sum(1)
        env.overlap_cells[copies] += ((robots < 2) & (now >= 2)).flatten(1).sum(-1)
        env.seen_by[copies, :, :height, :width] = seen | marks


def teammate_collisions(position: torch.Tensor, target: torch.Tensor,
                        forward: torch.Tensor) -> torch.Tensor:
    """bool [N, R]: the forward moves (``forward`` bool [N, R], to ``target`` long
    [N, R, 2] from ``position``) into a cell a teammate stands on or moves into too."""
    onto = (target[:, :, None] == position[:, None]).all(-1)  # [N, i, j]: i's target is j's cell
    into = (target[:, :, None] == target[:, None]).all(-1) & forward[:, None]
    teammates = ~torch.eye(position.shape[1], dtype=torch.bool, device=position.device)
    return forward & ((onto | into) & teammates).any(-1)


class NumbaDynamics(Dynamics):
    """The compiled CPU kernels of :mod:`ccrl.env.kernels`, one pass per copy per step
    (its robots looped over inside the kernel).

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
        self.position, self.orientation = self.position.numpy(), self.orientation.numpy()
        self.readings, self.known_cells = self.readings.numpy(), env.known_cells.numpy()
        self.box, self.step_count = env.explored_box.numpy(), env.step_count.numpy()
        self.trail, self.map_index = self.trail.numpy(), env.map_index.numpy()
        self.extents = env.maps.extent.numpy()
        self.rays = env.lidar.table.kernel_arguments()
        if env.num_robots > 1:
            self.marks = (env.seen_by.numpy(), env.new_cells.numpy(), env.overlap_cells.numpy())
            self.teammate_collision = env.teammate_collision.numpy()
            self.pending = kernels.pending_cells(env.num_robots, self.rays)

    def start_episodes(self, copies: torch.Tensor, episodes: EpisodeGenerator,
                       generator: torch.Generator) -> None:
        # A subclass may change how episodes are drawn: only the class itself has a kernel.
        if type(episodes) is not RandomObstacles:
            return super().start_episodes(copies, episodes, generator)
        pool = self.env.maps
        draws = episodes.uniforms(copies.numel(), generator, self.env.num_robots)
        kernels.start_episodes(
            copies.numpy(), self.map_index, pool.base_grid.numpy(), pool.obstacle_cells.numpy(),
            pool.obstacle_counts.numpy(), pool.free_cells.numpy(), pool.free_counts.numpy(),
            draws.numpy(), episodes.num_obstacles, self.ground_truth, self.known, self.position,
            self.orientation, self.step_count, self.trail, self.known_cells, self.box,
        )
        self.scan(copies)

    def advance(self, action: torch.Tensor) -> torch.Tensor:
        collision = torch.empty(action.shape, dtype=torch.bool)
        arguments = (action.numpy(), self.ground_truth, self.known, self.position,
                     self.orientation, self.step_count, self.trail, self.rays, self.readings,
                     self.known_cells, self.box, self.map_index, self.extents, collision.numpy())
        if self.env.num_robots == 1:
            kernels.advance(*arguments)
        else:
            kernels.advance_team(*arguments, self.teammate_collision, self.marks, self.pending)
        return collision

    def scan(self, copies: torch.Tensor) -> None:
        arguments = (copies.numpy(), self.ground_truth, self.known, self.position,
                     self.orientation, self.rays, self.readings, self.known_cells, self.box,
                     self.map_index, self.extents)
        if self.env.num_robots == 1:
            kernels.scan_copies(*arguments)
        else:
            kernels.scan_team_copies(*arguments, self.marks, self.pending)


#: The backends by the name ``ExplorationEnv(backend=...)`` takes.
DYNAMICS: dict[str, type[Dynamics]] = {"numba": NumbaDynamics, "torch": TorchDynamics}

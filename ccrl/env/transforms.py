"""The paper's size-adaptive state as TorchRL transforms: LEM, GEM, auxiliary vector, rotation.

A known map of any size (uint8, free 0 / unknown 128 / occupied 255, indexed
``[..., row, col]``) becomes a fixed ``[2, H, W]`` uint8 picture — channel 0 the global
exploration map (GEM), channel 1 the local egocentric map (LEM) — plus a 32-float vector.
Maps stay uint8 (0..255) to keep rollouts four times smaller than float; the model divides
by 255. Every function works on any leading batch shape and any device, without a Python
loop over copies.

Example:
    >>> from torchrl.envs import TransformedEnv
    >>> from ccrl.env.simulator import ExplorationEnv
    >>> from ccrl.env.transforms import SizeAdaptiveState
    >>> env = TransformedEnv(ExplorationEnv("train/l1_loop", num_envs=4), SizeAdaptiveState())
    >>> td = env.reset()
    >>> td["map_obs"].shape, td["map_obs"].dtype, td["aux_obs"].shape
    (torch.Size([4, 2, 24, 24]), torch.uint8, torch.Size([4, 32]))
"""

from __future__ import annotations

import numbers

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite
from torchrl.envs.transforms import Transform

from ccrl.env.maps import UNKNOWN, explored_box
from ccrl.env.simulator import AGENTS, ExplorationEnv

EXPLORED, UNEXPLORED, AGENT_MARK = 255, 0, 128
#: Where a team's robot sees its teammates, in its GEM (a block as its own mark) and its
#: LEM (their cells): a value no map cell (0, 128, 255) and no own mark (128) takes.
TEAMMATE_MARK = 64
RESIZE_MODES = ("floor", "centred")
#: Where the GEM marks the agent: under its cell's centre, or the authors' formula.
AGENT_MARKS = ("centre", "paper")
#: Who builds the maps of :class:`SizeAdaptiveState` ("auto": the env's backend).
BACKENDS = ("auto", "numba", "torch")


# -- pure functions --------------------------------------------------------------------
def local_egocentric_map(
    known: torch.Tensor, position: torch.Tensor, size: tuple[int, int] = (24, 24)
) -> torch.Tensor:
    """Crop of the known map around the agent: rows ``[r - H//2, r - H//2 + H)``, likewise
    columns; values 255 / 128 / 0, no agent mark. Cells outside the array read unknown.

    ``known`` uint8 [..., Hm, Wm]; ``position`` long [..., 2] (row, col) -> uint8 [..., H, W].
    With the default even size the agent sits at index (12, 12) of the crop, as in the paper.
    """
    batch, (map_h, map_w) = known.shape[:-2], known.shape[-2:]
    flat = known.reshape(-1, map_h, map_w)
    copies = torch.arange(flat.shape[0], device=known.device)
    return _local_crop(flat, copies, position.reshape(-1, 2), size).reshape(*batch, *size)


def _local_crop(known: torch.Tensor, copies: torch.Tensor, position: torch.Tensor,
                size: tuple[int, int]) -> torch.Tensor:
    """uint8 [K, H, W]: the crops of ``known`` [M, Hm, Wm] at map ``copies[k]`` around
    ``position[k]`` (long [K] and [K, 2])."""
    height, width = size
    map_h, map_w = known.shape[-2:]
    rows = position[:, :1] - height // 2 + torch.arange(height, device=known.device)
    cols = position[:, 1:] - width // 2 + torch.arange(width, device=known.device)
    inside = ((rows >= 0) & (rows < map_h))[:, :, None] & ((cols >= 0) & (cols < map_w))[:, None]
    crop = known[copies[:, None, None], rows.clamp(0, map_h - 1)[:, :, None],
                 cols.clamp(0, map_w - 1)[:, None]]
    return torch.where(inside, crop, UNKNOWN)


def _resize_indices(start: torch.Tensor, extent: torch.Tensor, size: int, mode: str):
    """Source index of each of ``size`` output cells for boxes ``[start, start+extent)``.

    ``floor``: ``floor(i * extent / size)``, the authors' rule. ``centred``: the source cell
    under each output cell's centre, mirrored about the middle so that flipping the box
    flips the output exactly — which makes the GEM commute with 90-degree rotations.
    """
    i = torch.arange(size, device=start.device)
    if mode == "floor":
        offset = i * extent[:, None] // size
    else:
        from_nearer_end = torch.minimum(i, size - 1 - i)
        near = ((2 * from_nearer_end + 1) * extent[:, None]) // (2 * size)
        offset = torch.where(2 * i <= size - 1, near, extent[:, None] - 1 - near)
    return start[:, None] + offset


def _scaled_index(offset: torch.Tensor, extent: torch.Tensor, size: int) -> torch.Tensor:
    """Output cell holding source cell ``offset`` of a box ``extent`` cells long: the cell
    under its centre (mirror-symmetric, defined for a one-cell box too)."""
    doubled = 2 * offset + 1  # twice the centre, in source cells
    low = (doubled * size) // (2 * extent)
    high = size - 1 - ((2 * extent - doubled) * size) // (2 * extent)
    return torch.where(doubled < extent, low, high).clamp(0, size - 1)


def _paper_mark_index(offset: torch.Tensor, extent: torch.Tensor, size: int) -> torch.Tensor:
    """The authors' agent cell, ``int(offset * size / (extent - 1))`` (it can be ``size``,
    leaving only part of the mark inside); their formula divides by zero for a one-cell
    box, where the centre rule stands in."""
    paper = (offset * size) // (extent - 1).clamp(min=1)
    return torch.where(extent > 1, paper, _scaled_index(offset, extent, size))


def global_exploration_map(
    known: torch.Tensor,
    position: torch.Tensor,
    size: tuple[int, int] = (24, 24),
    mark: int = 3,
    resize: str = "floor",
    box: torch.Tensor | None = None,
    agent_mark: str = "centre",
) -> torch.Tensor:
    """The explored bounding box, nearest-neighbour resized to ``size``, agent marked.

    Explored (known free or occupied) cells become 255, unexplored 0; the agent's scaled
    cell is the centre of a ``mark`` x ``mark`` block of 128, cut at the edges. That cell is
    the output cell under the agent's cell centre (``agent_mark="centre"``, defined for a
    box one cell wide or tall too) or the authors' ``int((r - top) * H / (bottom - top))``
    per axis (``agent_mark="paper"``, the centre rule on an axis one cell long).
    ``known`` uint8 [..., Hm, Wm]; ``position`` long [..., 2]; ``box`` the simulator's
    ``explored_box`` if at hand (else computed) -> uint8 [..., H, W].
    """
    _check_choices(resize, agent_mark)
    batch = known.shape[:-2]
    gem, in_mark = _explored_crop_and_marks(known, position.reshape(-1, 1, 2), size, mark,
                                            resize, box, agent_mark)
    gem = gem.masked_fill(in_mark[:, 0], AGENT_MARK)
    return gem.reshape(*batch, *size)


def _explored_crop_and_marks(known: torch.Tensor, position: torch.Tensor,
                             size: tuple[int, int], mark: int, resize: str,
                             box: torch.Tensor | None, agent_mark: str
                             ) -> tuple[torch.Tensor, torch.Tensor]:
    """The GEM of ``known`` [..., Hm, Wm] before marking, uint8 [M, H, W] (M copies, the
    batch flattened), and where each of its robots' marks go, bool [M, R, H, W]
    (``position`` long [M, R, 2])."""
    height, width = size
    map_h, map_w = known.shape[-2:]
    explored = known.reshape(-1, map_h, map_w) != UNKNOWN
    box = (explored_box(known) if box is None else box).reshape(-1, 4)
    top, left = box[:, 0], box[:, 1]
    box_h, box_w = box[:, 2] - top + 1, box[:, 3] - left + 1

    rows = _resize_indices(top, box_h, height, resize)
    cols = _resize_indices(left, box_w, width, resize)
    copy = torch.arange(explored.shape[0], device=known.device)[:, None, None]
    gem = explored[copy, rows[:, :, None], cols[:, None, :]]
    gem = torch.where(gem, EXPLORED, UNEXPLORED).to(torch.uint8)

    mark_index = _paper_mark_index if agent_mark == "paper" else _scaled_index
    agent_row = mark_index(position[..., 0] - top[:, None], box_h[:, None], height)
    agent_col = mark_index(position[..., 1] - left[:, None], box_w[:, None], width)
    near_row = (torch.arange(height, device=known.device) - agent_row[..., None] + mark // 2)
    near_col = (torch.arange(width, device=known.device) - agent_col[..., None] + mark // 2)
    in_mark = ((near_row >= 0) & (near_row < mark))[..., :, None] & (
        (near_col >= 0) & (near_col < mark)
    )[..., None, :]
    return gem, in_mark


def team_exploration_maps(
    known: torch.Tensor,
    position: torch.Tensor,
    size: tuple[int, int] = (24, 24),
    mark: int = 3,
    resize: str = "floor",
    box: torch.Tensor | None = None,
    agent_mark: str = "centre",
) -> torch.Tensor:
    """Each robot's GEM of its team's shared map: :func:`global_exploration_map` with the
    robot's own mark (128) and, under it, every teammate's (:data:`TEAMMATE_MARK`).

    ``known`` uint8 [..., Hm, Wm]; ``position`` long [..., R, 2] -> uint8 [..., R, H, W].
    """
    _check_choices(resize, agent_mark)
    batch, robots = known.shape[:-2], position.shape[-2]
    gem, in_mark = _explored_crop_and_marks(known, position.reshape(-1, robots, 2), size,
                                            mark, resize, box, agent_mark)
    teammates = in_mark.sum(1, keepdim=True) > in_mark.long()  # another robot's block
    gem = gem[:, None].masked_fill(teammates, TEAMMATE_MARK).masked_fill(in_mark, AGENT_MARK)
    return gem.reshape(*batch, robots, *size)


def team_local_maps(known: torch.Tensor, position: torch.Tensor,
                    size: tuple[int, int] = (24, 24)) -> torch.Tensor:
    """Each robot's LEM of its team's shared map (:func:`local_egocentric_map` around the
    robot), its teammates' cells in it :data:`TEAMMATE_MARK`.

    ``known`` uint8 [..., Hm, Wm]; ``position`` long [..., R, 2] -> uint8 [..., R, H, W].
    """
    height, width = size
    batch, (map_h, map_w), robots = known.shape[:-2], known.shape[-2:], position.shape[-2]
    flat, pos = known.reshape(-1, map_h, map_w), position.reshape(-1, robots, 2)
    copies = torch.arange(flat.shape[0], device=known.device).repeat_interleave(robots)
    lem = _local_crop(flat, copies, pos.reshape(-1, 2), size).reshape(-1, robots, *size)
    # Teammate j in robot i's crop: [M, i, j, 2].
    seen = pos[:, None] - pos[:, :, None] + pos.new_tensor([height // 2, width // 2])
    inside = ((seen >= 0) & (seen < pos.new_tensor([height, width]))).all(-1)
    inside &= ~torch.eye(robots, dtype=torch.bool, device=known.device)
    copy, robot, teammate = inside.nonzero(as_tuple=True)
    lem[copy, robot, seen[copy, robot, teammate, 0], seen[copy, robot, teammate, 1]] = (
        TEAMMATE_MARK)
    return lem.reshape(*batch, robots, *size)


def _check_choices(resize: str, agent_mark: str) -> None:
    if resize not in RESIZE_MODES:
        raise ValueError(f"resize must be one of {RESIZE_MODES}, got {resize!r}")
    if agent_mark not in AGENT_MARKS:
        raise ValueError(f"agent_mark must be one of {AGENT_MARKS}, got {agent_mark!r}")


def auxiliary_vector(lidar: torch.Tensor, orientation: torch.Tensor) -> torch.Tensor:
    """Normalised lidar readings then orientation / 4: float32 [..., B + 1]."""
    return torch.cat([lidar.float(), orientation.unsqueeze(-1).float() / 4], dim=-1)


def rotate_state(
    map_obs: torch.Tensor, aux_obs: torch.Tensor, k: int | torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Rotate map channels by ``k * 90`` degrees clockwise (on screen: rows down) and set
    the orientation feature (last entry of ``aux_obs``) to ``(o/4 + k/4) mod 1``; lidar
    readings are relative to the heading and stay.

    ``k`` is an int (whole batch) or a long tensor of the batch shape (per sample).
    ``map_obs`` [..., C, H, W] with H == W (any shape for an even int k); ``aux_obs``
    [..., A]. Other shapes are a one-line ValueError.
    """
    square = map_obs.ndim >= 2 and map_obs.shape[-1] == map_obs.shape[-2]
    if not square and (torch.is_tensor(k) or k % 2):
        raise ValueError(f"rotate_state: map_obs must be square maps [..., C, H, H] to turn "
                         f"by {'k' if torch.is_tensor(k) else k} quarter turns, got shape "
                         f"{list(map_obs.shape)}")
    if not torch.is_tensor(k):
        rotated = torch.rot90(map_obs, k=-k, dims=(-2, -1))
        quarter = k / 4
    else:
        k = k.to(map_obs.device).long() % 4
        rotated = map_obs
        for turns in range(1, 4):  # four fixed rotations, selected per sample
            chosen = (k == turns).reshape(*k.shape, *([1] * (map_obs.ndim - k.ndim)))
            rotated = torch.where(chosen, torch.rot90(map_obs, k=-turns, dims=(-2, -1)), rotated)
        quarter = k.to(aux_obs.dtype).unsqueeze(-1) / 4
    heading = torch.remainder(aux_obs[..., -1:] + quarter, 1.0)
    return rotated, torch.cat([aux_obs[..., :-1], heading], dim=-1)


def _size_adaptive_state_numba(known, position, box, size, mark, resize, agent_mark
                               ) -> torch.Tensor:
    """The CPU fast path: the same state as the torch functions, from one compiled pass."""
    from ccrl.env import kernels  # numba loads only where this path runs

    batch, (map_h, map_w) = known.shape[:-2], known.shape[-2:]
    out = torch.empty(*batch, 2, *size, dtype=torch.uint8)
    kernels.size_adaptive_state(
        known.reshape(-1, map_h, map_w).numpy(), position.reshape(-1, 2).numpy(),
        box.reshape(-1, 4).numpy(), mark, resize == "centred", agent_mark == "paper",
        out.reshape(-1, 2, *size).numpy(),
    )
    return out


def _team_state_numba(known, position, box, size, mark, resize, agent_mark) -> torch.Tensor:
    """:func:`_size_adaptive_state_numba` for a team (``position`` [..., R, 2]): uint8
    [..., R, 2, H, W], as :func:`team_exploration_maps` and :func:`team_local_maps`."""
    from ccrl.env import kernels

    batch, (map_h, map_w), robots = known.shape[:-2], known.shape[-2:], position.shape[-2]
    out = torch.empty(*batch, robots, 2, *size, dtype=torch.uint8)
    kernels.size_adaptive_team_state(
        known.reshape(-1, map_h, map_w).numpy(), position.reshape(-1, robots, 2).numpy(),
        box.reshape(-1, 4).numpy(), mark, resize == "centred", agent_mark == "paper",
        TEAMMATE_MARK, out.reshape(-1, robots, 2, *size).numpy(),
    )
    return out


# -- transforms ------------------------------------------------------------------------
#: The simulator's keys the state is built from (``explored_box`` is optional).
RAW_KEYS = ("known_map", "position", "orientation", "lidar")


def _check_raw(known: torch.Tensor, position: torch.Tensor, orientation: torch.Tensor,
               lidar: torch.Tensor, robots: tuple[int, ...] = ()) -> None:
    """A one-line ValueError naming the first of the simulator's keys that does not fit
    the others: ``known_map`` uint8 [*B, Hm, Wm], ``position`` long [*B, *robots, 2]
    inside it, ``orientation`` long [*B, *robots] in 0..3, ``lidar`` [*B, *robots,
    beams] (``robots``: ``(R,)`` for a team). The map builders would otherwise read past
    the map, or mark the agent somewhere, without a word."""
    if known.ndim < 2 or known.dtype != torch.uint8:
        raise ValueError(f"known_map must be uint8 [..., rows, cols], got {known.dtype} "
                         f"of shape {list(known.shape)}")
    batch, (rows, cols) = (*known.shape[:-2], *robots), known.shape[-2:]
    expected = {"position": (position, (*batch, 2)), "orientation": (orientation, batch),
                "lidar": (lidar, (*batch, lidar.shape[-1] if lidar.ndim else 0))}
    for key, (value, shape) in expected.items():
        if value.shape != shape:
            raise ValueError(f"{key} must have shape {list(shape)} to fit known_map of shape "
                             f"{list(known.shape)}, got {list(value.shape)}")
    if position.is_floating_point() or orientation.is_floating_point():
        raise ValueError(f"position and orientation must be integers, got {position.dtype} "
                         f"and {orientation.dtype}")
    # One reduction and one sync in the common case: this runs at every step.
    off = ((position < 0) | (position >= position.new_tensor((rows, cols)))).any(-1)
    turned = (orientation & ~3) != 0  # outside 0..3, negatives included
    if not (off.any() | turned.any()):
        return
    if off.any():
        raise ValueError(f"position {position[off][0].tolist()} lies off the known_map of "
                         f"{rows} x {cols} cells")
    raise ValueError(f"orientation must be in 0..3 (quarter turns from +column), got "
                     f"{orientation[turned][0].item()}")


class SizeAdaptiveState(Transform):
    """Builds ``map_obs`` (uint8 [..., 2, H, W]: GEM, LEM) and ``aux_obs`` (float32
    [..., B + 1]: lidar, orientation / 4) from the simulator's ``known_map``,
    ``position``, ``orientation`` and ``lidar`` (and ``explored_box`` when present, which
    spares a pass over the map). ``mark`` is the agent mark's width in cells, ``resize`` and
    ``agent_mark`` the GEM's rules (see :func:`global_exploration_map`;
    ``agent_mark="paper"`` makes the state equal the authors' pixel for pixel).

    On a team's entries (``ExplorationEnv(num_robots=R > 1)``: ``position``,
    ``orientation`` and ``lidar`` under ``"agents"``) it builds each robot's state, under
    ``"agents"`` too: ``("agents", "map_obs")`` uint8 [..., R, 2, H, W] and
    ``("agents", "aux_obs")`` float32 [..., R, B + 1]. A robot's GEM is the shared map's
    with its own mark as one robot's and its teammates' marks (:data:`TEAMMATE_MARK`)
    under it (:func:`team_exploration_maps`); its LEM is the shared map around it, its
    teammates' cells :data:`TEAMMATE_MARK` (:func:`team_local_maps`).

    ``backend`` picks who builds the maps, with identical results: ``"numba"`` one compiled
    CPU pass, ``"torch"`` the functions of this module (any device), ``"auto"`` the
    backend of the env the transform sits on (its base env's ``backend``), and without such
    an env numba on the CPU when ``explored_box`` is present, torch otherwise.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from ccrl.env.simulator import ExplorationEnv
        >>> env = TransformedEnv(ExplorationEnv("tiny/box", num_envs=2), SizeAdaptiveState())
        >>> env.rollout(3, break_when_any_done=False)["map_obs"].shape
        torch.Size([2, 3, 2, 24, 24])
        >>> team = TransformedEnv(ExplorationEnv("tiny/box", 2, num_robots=3),
        ...                       SizeAdaptiveState())
        >>> team.reset()["agents", "map_obs"].shape
        torch.Size([2, 3, 2, 24, 24])
    """

    def __init__(
        self,
        size: tuple[int, int] = (24, 24),
        mark: int = 3,
        resize: str = "floor",
        map_key: str = "map_obs",
        aux_key: str = "aux_obs",
        agent_mark: str = "centre",
        backend: str = "auto",
    ):
        _check_choices(resize, agent_mark)
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if not (isinstance(size, (tuple, list)) and len(size) == 2
                and all(isinstance(side, numbers.Integral) and side >= 1 for side in size)):
            raise ValueError(f"SizeAdaptiveState size must be (height, width), two integers "
                             f">= 1, got size={size!r}")
        if not isinstance(mark, numbers.Integral) or mark < 1:
            raise ValueError(f"SizeAdaptiveState mark must be an integer >= 1, got mark={mark!r}")
        super().__init__(
            in_keys=list(RAW_KEYS),
            out_keys=[map_key, aux_key],
        )
        self.size, self.mark, self.resize = tuple(size), mark, resize
        self.agent_mark, self.backend = agent_mark, backend
        self.map_key, self.aux_key = map_key, aux_key

    def _chosen_backend(self, known: torch.Tensor, box: torch.Tensor | None) -> str:
        if self.backend != "auto":
            return self.backend
        env = getattr(self.container, "base_env", None)  # None when not in an env
        backend = getattr(env, "backend", None)
        if backend in ("numba", "torch"):
            return backend
        return "numba" if box is not None and known.device.type == "cpu" else "torch"

    def build(self, tensordict: TensorDictBase) -> TensorDictBase:
        # A team's robots' entries sit under "agents", the shared map at the root.
        team = AGENTS in tensordict.keys() and "position" not in tensordict.keys()
        robot = (lambda key: (AGENTS, key)) if team else (lambda key: key)
        raw = ["known_map", *(robot(key) for key in RAW_KEYS[1:])]
        missing = [key for key in raw if key not in tensordict.keys(include_nested=team)]
        if missing:
            raise KeyError(f"SizeAdaptiveState needs the simulator's {missing[0]!r} "
                           f"(it reads {', '.join(map(str, raw))}); the env gives "
                           f"{sorted(map(str, tensordict.keys(True)))}")
        known, position = tensordict.get("known_map"), tensordict.get(robot("position"))
        orientation, lidar = tensordict.get(robot("orientation")), tensordict.get(robot("lidar"))
        # The simulator's own state fits by construction; checking it cost ~2% of a step.
        if not isinstance(getattr(self.container, "base_env", None), ExplorationEnv):
            _check_raw(known, position, orientation, lidar,
                       tuple(position.shape[-2:-1]) if team else ())
        box = tensordict.get("explored_box", None)
        if self._chosen_backend(known, box) == "numba":
            if known.device.type != "cpu":
                raise ValueError(f"SizeAdaptiveState backend 'numba' runs on the CPU only, "
                                 f"got known_map on {known.device}")
            box = explored_box(known) if box is None else box
            build_maps = _team_state_numba if team else _size_adaptive_state_numba
            maps = build_maps(known, position, box, self.size, self.mark, self.resize,
                              self.agent_mark)
        else:
            exploration, local = ((team_exploration_maps, team_local_maps) if team
                                  else (global_exploration_map, local_egocentric_map))
            maps = torch.stack(
                [
                    exploration(known, position, self.size, self.mark, self.resize, box,
                                self.agent_mark),
                    local(known, position, self.size),
                ],
                dim=-3,
            )
        tensordict.set(robot(self.map_key), maps)
        tensordict.set(robot(self.aux_key), auxiliary_vector(lidar, orientation))
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self.build(next_tensordict)

    forward = build

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        return self.build(tensordict_reset)

    # The restarted copies of an auto-resetting env (ccrl.env.builders.NativeAutoResetEnv).
    _reset_on_native_autoreset = _reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        team = AGENTS in observation_spec.keys() and "position" not in observation_spec.keys()
        specs = observation_spec[AGENTS] if team else observation_spec
        if team:  # TorchRL checks the keys a transform declares against the specs
            self.in_keys = ["known_map", *((AGENTS, key) for key in RAW_KEYS[1:])]
            self.out_keys = [(AGENTS, self.map_key), (AGENTS, self.aux_key)]
        batch, device = specs.shape, specs.device
        num_beams = specs["lidar"].shape[-1]
        specs[self.map_key] = Bounded(
            0, 255, shape=(*batch, 2, *self.size), dtype=torch.uint8, device=device
        )
        specs[self.aux_key] = Bounded(
            0.0, 1.0, shape=(*batch, num_beams + 1), dtype=torch.float32, device=device
        )
        return observation_spec


class RandomRotation(Transform):
    """DrAC-style rotation augmentation of ``map_obs`` / ``aux_obs`` by k*90 deg clockwise.

    ``per="sample"`` draws k in ``{0, 1, 2, 3}`` for every element of the batch (every
    robot of a team: its state sits under ``("agents", map_key)``, found when the root has
    none), ``per="batch"`` one k for the whole call. Works as an env transform (observations
    rotated at every step and reset), on replay-buffer samples (``rb.append_transform``)
    or called directly on a TensorDict inside a loss; see :func:`rotate_state` for a fixed k.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"map_obs": torch.zeros(8, 2, 24, 24, dtype=torch.uint8),
        ...                  "aux_obs": torch.zeros(8, 32)}, batch_size=[8])
        >>> RandomRotation(per="sample", seed=0)(td)["aux_obs"][:, -1].unique().numel() > 1
        True
    """

    def __init__(
        self,
        per: str = "sample",
        map_key: str = "map_obs",
        aux_key: str = "aux_obs",
        seed: int | None = None,
    ):
        if per not in ("sample", "batch"):
            raise ValueError(f"per must be 'sample' or 'batch', got {per!r}")
        super().__init__(in_keys=[map_key, aux_key], out_keys=[map_key, aux_key])
        self.per, self.map_key, self.aux_key = per, map_key, aux_key
        self.generator = torch.Generator()
        if seed is not None:
            self.generator.manual_seed(seed)

    def _keys(self, tensordict: TensorDictBase) -> tuple:
        """The state's keys in ``tensordict``: at the root, else a team's under "agents"."""
        if self.map_key in tensordict.keys() or AGENTS not in tensordict.keys():
            return self.map_key, self.aux_key
        return (AGENTS, self.map_key), (AGENTS, self.aux_key)

    def rotate(self, tensordict: TensorDictBase) -> TensorDictBase:
        map_key, aux_key = self._keys(tensordict)
        maps, aux = tensordict.get(map_key), tensordict.get(aux_key)
        batch = aux.shape[:-1]
        if self.per == "batch":
            k = int(torch.randint(0, 4, (), generator=self.generator))
        else:
            k = torch.randint(0, 4, batch, generator=self.generator)
        maps, aux = rotate_state(maps, aux, k)
        tensordict.set(map_key, maps)
        tensordict.set(aux_key, aux)
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self.rotate(next_tensordict)

    forward = rotate

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        return self.rotate(tensordict_reset)

    def _reset_on_native_autoreset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        """Rotate the restarted copies (``tensordict_reset``) of an auto-resetting env
        (:class:`ccrl.env.builders.NativeAutoResetEnv`) with the draws a masked reset of ``tensordict``
        would make: one per copy of the whole batch (or one per call), the restarted
        copies' ones used, so the generator's stream does not depend on the protocol."""
        if self.per == "batch":
            return self.rotate(tensordict_reset)
        map_key, aux_key = self._keys(tensordict_reset)
        aux = tensordict_reset.get(aux_key)
        robots = aux.shape[len(tensordict_reset.batch_size):-1]  # () for one robot
        k = torch.randint(0, 4, (*tensordict.batch_size, *robots), generator=self.generator)
        restarted = tensordict.get("_reset").reshape(tensordict.batch_size)
        maps, aux = rotate_state(tensordict_reset.get(map_key), aux, k[restarted])
        tensordict_reset.set(map_key, maps)
        tensordict_reset.set(aux_key, aux)
        return tensordict_reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        keys = self._keys(observation_spec)
        self.in_keys = self.out_keys = list(keys)  # a team's, where TorchRL checks them
        shape = observation_spec[keys[0]].shape
        if shape[-1] != shape[-2]:
            raise ValueError(f"RandomRotation needs square maps, got {self.map_key} {shape}")
        return observation_spec

"""The batched grid-world exploration simulator, a TorchRL ``EnvBase``.

One :class:`ExplorationEnv` steps ``N`` independent copies of one map at once. The robot is
one cell with a 2-D lidar (:mod:`ccrl.env.lidar`); the known map grows as it scans.

Conventions (``docs/DESIGN.md``): cells free 0 / unknown 128 / occupied 255; positions are
``(row, col)``; orientation 0 = +col (right), 1 = +row (down), 2 = -col, 3 = -row;
actions 0 = turn left ``(o+3)%4``, 1 = one cell forward, 2 = turn right ``(o+1)%4``.

Example:
    >>> from ccrl.env.simulator import ExplorationEnv
    >>> env = ExplorationEnv("train/l1_loop", num_envs=4, seed=0)
    >>> td = env.rollout(50, break_when_any_done=False)
    >>> td["next", "explore_rate"].shape
    torch.Size([4, 50])
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ccrl.env.lidar import LidarConfig, LidarModel, make_lidar
from ccrl.env.maps import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    GridMap,
    check_room,
    load_map,
    obstacle_candidates,
)
from ccrl.env.transforms import explored_box

TURN_LEFT, FORWARD, TURN_RIGHT = 0, 1, 2
#: Unit step (d_row, d_col) for each orientation.
HEADINGS = ((0, 1), (1, 0), (0, -1), (-1, 0))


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


def restarted_copies(tensordict: TensorDictBase) -> torch.Tensor:
    """Indices of the copies TorchRL flags in ``"_reset"``, in copy order."""
    return tensordict.get("_reset").reshape(-1).nonzero().squeeze(-1)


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


def _pick_allowed(allowed: torch.Tensor, draw: torch.Tensor) -> torch.Tensor:
    """Index of the ``floor(draw * count)``-th True entry of each row of ``allowed``."""
    count = allowed.sum(-1)
    rank = (draw * count).long().clamp(max=count - 1)
    return (allowed.cumsum(-1) > rank.unsqueeze(-1)).byte().argmax(-1)


class ExplorationEnv(EnvBase):
    """N copies of one map; each episode places random obstacles and a random start pose.

    Args:
        map: a :class:`~ccrl.env.maps.GridMap`, a bundled map name or a map file path.
        num_envs: copies simulated in one batch (``batch_size=[num_envs]``).
        success_threshold: exploration rate that ends an episode with success (+1 reward);
            0.99 for training, 1.0 for evaluation.
        max_steps: step limit; reaching it truncates (``truncated``), it does not terminate.
        num_obstacles: single-cell obstacles per episode, each on a free cell whose 3x3
            neighbourhood is free.
        lidar: the lidar model and its beams: a :class:`~ccrl.env.lidar.LidarConfig`
            (``LidarConfig(model="sampled")`` for the paper's sampled beams), a dict of its
            fields, or a ready :class:`~ccrl.env.lidar.LidarModel`.
        backend: ``"numba"`` (compiled CPU kernels), ``"torch"`` (batched tensor code, any
            device) or ``"auto"`` (numba on the CPU, torch elsewhere).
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
    bottom, right of the known cells, inclusive), ``explore_rate`` float32 [N],
    ``collision`` bool [N, 1], plus ``reward``, ``done``, ``terminated``, ``truncated``.
    """

    batch_locked = True

    def __init__(
        self,
        map: GridMap | str,
        num_envs: int = 1,
        *,
        success_threshold: float = 0.99,
        max_steps: int = 300,
        num_obstacles: int = 4,
        lidar: LidarConfig | LidarModel | dict = LidarConfig(),
        backend: str = "auto",
        device: torch.device | str = "cpu",
        seed: int | None = None,
        native_autoreset: bool = False,
    ):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if not 0.0 < success_threshold <= 1.0:
            raise ValueError(f"success_threshold must be in (0, 1], got {success_threshold}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        if backend not in ("auto", "numba", "torch"):
            raise ValueError(f"backend must be 'auto', 'numba' or 'torch', got {backend!r}")
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.grid_map = map if isinstance(map, GridMap) else load_map(map)
        check_room(self.grid_map.grid, num_obstacles, self.grid_map.source)
        if backend == "auto":
            backend = "numba" if self.device.type == "cpu" else "torch"
        if backend == "numba" and self.device.type != "cpu":
            raise ValueError(f"backend 'numba' runs on the CPU only, got device {self.device}")
        self.backend = backend
        self.num_envs = num_envs
        self.success_threshold = success_threshold
        self.max_steps = max_steps
        self.num_obstacles = num_obstacles
        self.lidar = make_lidar(lidar, self.device)
        self._numba_rays = self.lidar.table.kernel_arguments()
        self._init_map_tensors()
        self._init_state()
        self._make_spec()
        self.set_seed(0 if seed is None else seed)
        self.native_autoreset = native_autoreset
        if native_autoreset:
            # The flag TorchRL reads (from the instance dict, and copies into wrappers).
            self._torchrl_native_autoreset = True

    # -- set-up -----------------------------------------------------------------------
    def _init_map_tensors(self):
        grid = self.grid_map.grid
        device = self.device
        self.base_grid = torch.as_tensor(np.array(grid), device=device)
        self.num_cells = self.grid_map.num_cells
        free_cells = np.argwhere(grid == FREE)
        self.free_cells = torch.as_tensor(free_cells, dtype=torch.long, device=device)
        candidates = np.argwhere(obstacle_candidates(grid))
        self.obstacle_cells = torch.as_tensor(candidates, dtype=torch.long, device=device)
        self.headings = torch.tensor(HEADINGS, dtype=torch.long, device=device)

    def _init_state(self):
        n, (height, width) = self.num_envs, self.grid_map.shape
        device = self.device
        self.ground_truth = self.base_grid.expand(n, height, width).clone()
        self.known = torch.full((n, height, width), UNKNOWN, dtype=torch.uint8, device=device)
        self.position = torch.zeros(n, 2, dtype=torch.long, device=device)
        self.orientation = torch.zeros(n, dtype=torch.long, device=device)
        self.readings = torch.zeros(n, self.lidar.num_beams, device=device)
        self.known_cells = torch.zeros(n, dtype=torch.long, device=device)
        self.step_count = torch.zeros(n, dtype=torch.long, device=device)
        # Bounding box of known cells (top, left, bottom, right; inclusive): the GEM's crop.
        self.explored_box = torch.zeros(n, 4, dtype=torch.long, device=device)
        # Positions of the current episode, for render() and mapping figures.
        self.trail = torch.zeros(n, self.max_steps + 1, 2, dtype=torch.long, device=device)

    def _make_spec(self):
        n, (height, width) = self.num_envs, self.grid_map.shape
        shape, device = self.batch_size, self.device
        self.observation_spec = Composite(
            known_map=Bounded(0, 255, shape=(n, height, width), dtype=torch.uint8, device=device),
            position=Bounded(
                torch.zeros(n, 2, dtype=torch.long),
                torch.tensor([height - 1, width - 1]).expand(n, 2),
                shape=(n, 2),
                dtype=torch.long,
                device=device,
            ),
            orientation=Bounded(0, 3, shape=shape, dtype=torch.long, device=device),
            explored_box=Bounded(
                torch.zeros(n, 4, dtype=torch.long),
                torch.tensor([height - 1, width - 1] * 2).expand(n, 4),
                shape=(n, 4),
                dtype=torch.long,
                device=device,
            ),
            lidar=Bounded(0.0, 1.0, shape=(n, self.lidar.num_beams), device=device),
            explore_rate=Bounded(0.0, 1.0, shape=shape, device=device),
            collision=Categorical(2, shape=(n, 1), dtype=torch.bool, device=device),
            shape=shape,
            device=device,
        )
        self.action_spec = Categorical(3, shape=shape, device=device)
        self.reward_spec = Unbounded(shape=(n, 1), device=device)
        self.done_spec = Composite(
            done=Categorical(2, shape=(n, 1), dtype=torch.bool, device=device),
            terminated=Categorical(2, shape=(n, 1), dtype=torch.bool, device=device),
            truncated=Categorical(2, shape=(n, 1), dtype=torch.bool, device=device),
            shape=shape,
            device=device,
        )

    def _set_seed(self, seed: int | None):
        self.rng = torch.Generator(device=self.device)
        self.rng.manual_seed(int(seed) if seed is not None else 0)

    # -- dynamics ---------------------------------------------------------------------
    def _scan(self, copies: torch.Tensor):
        """Scan from the listed copies, updating known map, readings and known-cell counts."""
        if self.backend == "numba":
            from ccrl.env import kernels

            kernels.scan_copies(copies.numpy(), *self._numba_state(), self._numba_rays,
                                self.readings.numpy(), self.known_cells.numpy(),
                                self.explored_box.numpy())
            return
        if copies.numel() == self.num_envs:  # every copy (a step): no gather and scatter back
            self.readings = self.lidar.scan(self.ground_truth, self.known, self.position,
                                            self.orientation)
            self.known_cells = (self.known != UNKNOWN).flatten(1).sum(-1)
            self.explored_box = explored_box(self.known)
            return
        known = self.known[copies]
        self.readings[copies] = self.lidar.scan(
            self.ground_truth[copies], known, self.position[copies], self.orientation[copies]
        )
        self.known[copies] = known
        self.known_cells[copies] = (known != UNKNOWN).flatten(1).sum(-1)
        self.explored_box[copies] = explored_box(known)

    def _numba_state(self):
        return (self.ground_truth.numpy(), self.known.numpy(), self.position.numpy(),
                self.orientation.numpy())

    def _advance(self, action: torch.Tensor) -> torch.Tensor:
        """Turn or move every copy, then scan; returns the collision flags (bool [N])."""
        if self.backend == "numba":
            from ccrl.env import kernels

            collision = torch.empty(self.num_envs, dtype=torch.bool)
            ground_truth, known, position, orientation = self._numba_state()
            kernels.advance(
                action.numpy(), ground_truth, known, position, orientation,
                self.step_count.numpy(), self.trail.numpy(), self._numba_rays,
                self.readings.numpy(), self.known_cells.numpy(), self.explored_box.numpy(),
                collision.numpy(),
            )
            return collision
        forward = action == FORWARD
        target = self.position + self.headings[self.orientation] * forward.unsqueeze(-1)
        copy = torch.arange(self.num_envs, device=self.device)
        collision = forward & (self.ground_truth[copy, target[:, 0], target[:, 1]] != FREE)
        self.position = torch.where(collision.unsqueeze(-1), self.position, target)
        turn = (action == TURN_RIGHT).long() - (action == TURN_LEFT).long()
        self.orientation = (self.orientation + turn) % 4
        self.step_count += 1
        self.trail[copy, self.step_count.clamp(max=self.max_steps)] = self.position
        self._scan(copy)
        return collision

    def _explore_rate(self) -> torch.Tensor:
        return self.known_cells.double() / self.num_cells

    def _state_entries(self) -> dict:
        """The observed state tensors themselves (no copies), by output key."""
        return {
            "known_map": self.known,
            "position": self.position,
            "orientation": self.orientation,
            "lidar": self.readings,
            "explored_box": self.explored_box,
        }

    def _observation(self, collision: torch.Tensor, rate: torch.Tensor) -> dict:
        state = {key: value.clone() for key, value in self._state_entries().items()}
        return {**state, "explore_rate": rate.float(), "collision": collision}

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            copies = torch.arange(self.num_envs, device=self.device)
        else:
            copies = reset.reshape(self.num_envs).nonzero().squeeze(-1)
        if copies.numel():
            self._start_episodes(copies)
        no = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        return self._tensordict(
            {**self._observation(no, self._explore_rate()), "done": no, "terminated": no,
             "truncated": no.clone()}
        )

    def restart(self, copies: torch.Tensor) -> TensorDict:
        """New episodes for the listed copies; their first observation, batch ``[count]``.

        The episodes are drawn exactly as a ``_reset`` masked to the same copies draws them.
        """
        self._start_episodes(copies)
        state = {key: value[copies] for key, value in self._state_entries().items()}
        no = torch.zeros(copies.numel(), 1, dtype=torch.bool, device=self.device)
        entries = {**state, "explore_rate": self._explore_rate()[copies].float(), "collision": no}
        return TensorDict._new_unsafe(entries, batch_size=copies.shape, device=self.device)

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

    def _tensordict(self, entries: dict) -> TensorDict:
        # Every entry is built here with the batch shape and device, so the per-entry
        # validation of the public constructor (a tenth of a step) is skipped, as TorchRL's
        # own gym wrapper does.
        return TensorDict._new_unsafe(entries, batch_size=self.batch_size, device=self.device)

    def _start_episodes(self, copies: torch.Tensor):
        """New episodes for the listed copies: random obstacles, then a random start pose.

        Every choice takes one uniform draw ``u`` per copy and picks the
        ``floor(u * allowed)``-th allowed cell — uniform over the allowed cells with a
        handful of random numbers per copy, no Python loop over copies, and the same
        draws for both backends. Float64 draws keep ``u * allowed`` below ``allowed``.
        """
        count = copies.numel()
        draws = torch.rand(count, self.num_obstacles + 2, generator=self.rng,
                           dtype=torch.float64, device=self.device)
        if self.backend == "numba":
            from ccrl.env import kernels

            kernels.start_episodes(
                copies.numpy(), self.grid_map.grid, self.obstacle_cells.numpy(),
                self.free_cells.numpy(), draws.numpy(), self.num_obstacles,
                *self._numba_state(), self.step_count.numpy(), self.trail.numpy(),
                self.known_cells.numpy(), self.explored_box.numpy(),
            )
        else:
            truth = self.base_grid.expand(count, *self.base_grid.shape).clone()
            self._place_obstacles(truth, draws[:, : self.num_obstacles])
            free = self.free_cells
            still_free = truth[:, free[:, 0], free[:, 1]] == FREE
            start = free[_pick_allowed(still_free, draws[:, -2])]
            self.ground_truth[copies] = truth
            self.position[copies] = start
            self.orientation[copies] = (draws[:, -1] * 4).long()
            self.known[copies] = UNKNOWN
            self.known_cells[copies] = 0
            self.explored_box[copies] = start.repeat(1, 2)
            self.step_count[copies] = 0
            self.trail[copies, 0] = start
        self._scan(copies)

    def _place_obstacles(self, truth: torch.Tensor, draws: torch.Tensor):
        cells = self.obstacle_cells
        rows = torch.arange(len(truth), device=self.device)
        allowed = torch.ones(len(truth), len(cells), dtype=torch.bool, device=self.device)
        for j in range(self.num_obstacles):
            chosen = cells[_pick_allowed(allowed, draws[:, j])]  # [count, 2]
            truth[rows, chosen[:, 0], chosen[:, 1]] = OCCUPIED
            # A later obstacle needs a free 3x3 neighbourhood: drop candidates next to this one.
            allowed &= (cells[None] - chosen[:, None]).abs().amax(-1) > 1

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").reshape(self.num_envs)
        previous_rate = self._explore_rate()

        collision = self._advance(action)

        rate = self._explore_rate()
        reward, success = step_reward(previous_rate, rate, collision, self.success_threshold)
        terminated = collision | success
        truncated = ~terminated & (self.step_count >= self.max_steps)
        collision = collision.unsqueeze(-1)
        return self._tensordict(
            {
                **self._observation(collision, rate),
                "reward": reward.float().unsqueeze(-1),
                "done": (terminated | truncated).unsqueeze(-1),
                "terminated": terminated.unsqueeze(-1),
                "truncated": truncated.unsqueeze(-1),
            }
        )

    # -- pictures ---------------------------------------------------------------------
    def render(self, index: int = 0, scale: int = 8) -> np.ndarray:
        """RGB picture (uint8 [H*scale, W*scale, 3]) of copy ``index``.

        Known free cells white, known occupied black, cells still unknown to the agent in
        pale versions of their true colour, random obstacles blue, the trajectory of the
        current episode red and the agent dark red with a tick towards its heading.
        """
        from ccrl.env.rendering import render_exploration

        steps = int(self.step_count[index].clamp(max=self.max_steps))
        return render_exploration(
            base_grid=self.grid_map.grid,
            ground_truth=self.ground_truth[index].cpu().numpy(),
            known=self.known[index].cpu().numpy(),
            trail=self.trail[index, : steps + 1].cpu().numpy(),
            orientation=int(self.orientation[index]),
            scale=scale,
        )

"""A team's size-adaptive state (``SizeAdaptiveState`` on ``ExplorationEnv(num_robots=R)``):
each robot's GEM and LEM of the shared map with its teammates marked, on both backends;
``RandomRotation`` of every robot's state; ``make_env`` / ``make_parallel_env`` of a team;
and the one-robot parts that refuse a team."""

import gymnasium
import pytest
import torch
from tensordict import TensorDict
from test_robots import team_actions
from torchrl.envs.utils import check_env_specs

import ccrl  # noqa: F401  (registers the Gymnasium id)
from ccrl.env.builders import make_env, make_parallel_env
from ccrl.env.frontier import FrontierPolicy
from ccrl.env.gym import ENV_ID
from ccrl.env.settings import EnvSettings
from ccrl.env.simulator import ExplorationEnv
from ccrl.env.transforms import (
    AGENT_MARK,
    TEAMMATE_MARK,
    RandomRotation,
    SizeAdaptiveState,
    auxiliary_vector,
    global_exploration_map,
    local_egocentric_map,
    rotate_state,
)

BACKENDS = ["numba", "torch"]


def team_raw_states(num_robots=3, steps=25, **settings):
    """A team's raw entries after some random steps (batch [4], robots under "agents")."""
    env = ExplorationEnv(["train/l1_loop", "tiny/box"], 4, num_robots=num_robots, seed=1,
                         **settings)
    td = env.reset()
    for action in team_actions(steps, 4, num_robots, seed=2):
        td["agents", "action"] = action
        _, td = env.step_and_maybe_reset(td)
    return env, td


def expected_robot_state(td, robot, size=(24, 24), mark=3, resize="floor",
                         agent_mark="centre"):
    """Robot ``robot``'s maps built from the one-robot functions: its own GEM, then every
    teammate's mark (the 128-block of the teammate's own GEM) put in beneath its own, and
    its LEM with the teammates' cells."""
    known, box = td["known_map"], td["explored_box"]
    position = td["agents", "position"]
    gem = global_exploration_map(known, position[:, robot], size, mark, resize, box,
                                 agent_mark)
    lem = local_egocentric_map(known, position[:, robot], size)
    for teammate in range(position.shape[1]):
        if teammate == robot:
            continue
        block = global_exploration_map(known, position[:, teammate], size, mark, resize, box,
                                       agent_mark) == AGENT_MARK
        gem = torch.where(block & (gem != AGENT_MARK), TEAMMATE_MARK, gem)
        offset = position[:, teammate] - position[:, robot] + torch.tensor(size) // 2
        for n, (row, col) in enumerate(offset.tolist()):
            if 0 <= row < size[0] and 0 <= col < size[1]:
                lem[n, row, col] = TEAMMATE_MARK
    return torch.stack([gem, lem], dim=1)


def test_the_teammate_mark_is_no_value_a_map_or_an_own_mark_takes():
    assert TEAMMATE_MARK not in (0, 128, 255, AGENT_MARK)


@pytest.mark.parametrize("options", [{}, {"resize": "centred", "agent_mark": "paper"}])
@pytest.mark.parametrize("backend", BACKENDS)
def test_each_robot_sees_the_shared_map_itself_and_its_teammates(backend, options):
    env, td = team_raw_states()
    built = SizeAdaptiveState(backend=backend, **options)(td.clone())
    for robot in range(3):
        assert torch.equal(built["agents", "map_obs"][:, robot],
                           expected_robot_state(td, robot, **options))
        assert torch.equal(built["agents", "aux_obs"][:, robot],
                           auxiliary_vector(td["agents", "lidar"][:, robot],
                                            td["agents", "orientation"][:, robot]))
    assert (built["agents", "map_obs"] == TEAMMATE_MARK).any()


def test_robots_side_by_side_see_each_other_in_both_maps():
    # In tiny/box's 8 x 8 room every robot lies within its teammates' LEM.
    env = ExplorationEnv("tiny/box", 2, num_robots=2, seed=0)
    td = SizeAdaptiveState()(env.reset())
    lem = td["agents", "map_obs"][:, :, 1]
    assert ((lem == TEAMMATE_MARK).flatten(2).sum(-1) == 1).all()
    assert ((td["agents", "map_obs"][:, :, 0] == AGENT_MARK).flatten(2).sum(-1) > 0).all()


def test_both_backends_build_the_same_team_state():
    _, td = team_raw_states(num_robots=2, steps=40)
    numba_state, torch_state = (SizeAdaptiveState(backend=backend)(td.clone())
                                for backend in BACKENDS)
    assert torch.equal(numba_state["agents", "map_obs"], torch_state["agents", "map_obs"])


def test_the_team_state_checks_entries_of_another_env():
    _, td = team_raw_states(num_robots=2, steps=0)
    td["agents", "position"] = td["agents", "position"] + 1000
    with pytest.raises(ValueError, match=r"^position \[.*\] lies off the known_map"):
        SizeAdaptiveState()(td)


# -- the env -----------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_make_env_builds_a_team_from_the_setting(backend):
    env = make_env("train/l1_loop", 3, EnvSettings(num_robots=2, backend=backend), seed=0,
                   rotation=True)
    check_env_specs(env)
    td = env.reset()
    assert td["agents", "map_obs"].shape == (3, 2, 2, 24, 24)
    assert td["agents", "aux_obs"].shape == (3, 2, 32)
    assert {"known_map", "explored_box"}.isdisjoint(td.keys())
    assert {"lidar", "orientation"}.isdisjoint(td["agents"].keys())
    assert env.base_env.num_robots == 2 and "map_obs" not in td.keys()


def test_a_team_s_state_rollouts_are_the_same_on_both_reset_routes_and_backends():
    runs = []
    for backend in BACKENDS:
        for native in (False, True):
            env = make_env("tiny/corridor", 3, EnvSettings(num_robots=2, backend=backend,
                                                           max_steps=12),
                           seed=4, rotation=True, native_autoreset=native)
            td = env.reset()
            outputs = []
            for action in team_actions(40, 3, 2, seed=5):
                td["agents", "action"] = action
                output, td = env.step_and_maybe_reset(td)
                outputs.append(output)
            runs.append(torch.stack(outputs, 1))
    for run in runs[1:]:
        assert torch.equal(run["next", "agents", "map_obs"], runs[0]["next", "agents", "map_obs"])
        assert torch.equal(run["agents", "aux_obs"], runs[0]["agents", "aux_obs"])
    assert runs[0]["next", "done"].sum() > 3


def test_make_parallel_env_builds_teams():
    env = make_parallel_env(["tiny/box", "train/l1_loop"], 3, EnvSettings(num_robots=2),
                            num_workers=0, seed=0)
    check_env_specs(env)
    assert env.reset()["agents", "map_obs"].shape == (2, 3, 2, 2, 24, 24)


# -- rotation ------------------------------------------------------------------------------------
def test_random_rotation_turns_each_robot_s_state_by_its_own_draw():
    maps = torch.randint(0, 256, (6, 3, 2, 24, 24), dtype=torch.uint8)
    aux = torch.rand(6, 3, 32) * torch.tensor([1.0] * 31 + [0.0])  # heading 0: aux says k
    td = TensorDict({"agents": TensorDict({"map_obs": maps, "aux_obs": aux}, [6, 3])}, [6])
    rotated = RandomRotation(seed=0)(td.clone())
    k = (rotated["agents", "aux_obs"][..., -1] * 4).round().long()
    assert k.unique().numel() > 1
    for n in range(6):
        for robot in range(3):
            expected, _ = rotate_state(maps[n, robot], aux[n, robot], int(k[n, robot]))
            assert torch.equal(rotated["agents", "map_obs"][n, robot], expected)


# -- one robot's parts refuse a team ------------------------------------------------------------
def test_the_gymnasium_env_refuses_a_team_naming_the_key():
    with pytest.raises(ValueError, match=r"^ccrl/Exploration-v0 is one robot's env: "
                                         r"env\.num_robots must be 1, got 2"):
        gymnasium.make(ENV_ID, map="tiny/box", num_robots=2)


def test_the_frontier_planner_refuses_a_team_naming_the_key():
    env = ExplorationEnv("tiny/box", 2, num_robots=2)
    with pytest.raises(ValueError, match=r"^FrontierPolicy plans for one robot; .*"
                                         r"env\.num_robots > 1"):
        FrontierPolicy()(env.reset())

"""``ccrl-evaluate`` and ``ccrl-report`` of teams: the team baselines' rows and columns,
one robot's rows as before, team pictures and videos, a checkpoint's team size."""

import csv
import json

import numpy as np
import pytest
from evaluation_runs import config, make_run, one_line

from ccrl.cli.report import main as report_main
from ccrl.env.rendering import AGENT_COLOUR, TRAIL_COLOURS
from ccrl.env.simulator import ExplorationEnv
from ccrl.env.video import gif_frames
from ccrl.experiments.evaluate import run
from ccrl.experiments.evaluation_config import EpisodesConfig, EvalEnvConfig, PolicyKind
from ccrl.experiments.subjects import load_actor
from ccrl.training.checkpoint import CheckpointError

TEAM = EvalEnvConfig(num_robots=2)
EPISODES = EpisodesConfig(episodes=4, max_steps=60)


def rows(path):
    with path.open() as file:
        return list(csv.DictReader(file))


def test_the_frontier_team_explores_without_collisions_and_its_rows_say_so(tmp_path, capsys):
    results = run(config(policy=PolicyKind.frontier, env=TEAM, eval=EPISODES), tmp_path)
    [row] = results
    assert row["policy"] == row["algorithm"] == "frontier env.num_robots=2"
    assert row["num_robots"] == 2 and "num_robots=2" in row["protocol"].split()
    assert row["explore_rate_mean"] == 1.0
    assert row["collision_rate"] == row["teammate_collision_rate"] == 0.0
    assert 0.0 <= row["overlap_mean"] <= 1.0
    paths = [row[f"path_length_robot_{robot}_mean"] for robot in (0, 1)]
    assert row["path_length_mean"] == pytest.approx(sum(paths))
    episodes = rows(tmp_path / "evaluation_episodes.csv")
    assert len(episodes) == EPISODES.episodes
    for episode in episodes:
        assert episode["num_robots"] == "2"
        assert float(episode["path_length"]) == (float(episode["path_length_robot_0"])
                                                 + float(episode["path_length_robot_1"]))
        assert float(episode["teammate_collision"]) == 0.0
    assert json.loads((tmp_path / "evaluation.json").read_text())[0]["num_robots"] == 2
    printed = capsys.readouterr().out
    for header in ("path per robot", "overlap", "robot collisions"):
        assert header in printed


def test_a_random_team_collides_and_counts_its_collisions_between_robots(tmp_path):
    [row] = run(config(policy=PolicyKind.random, env=TEAM,
                       eval=EpisodesConfig(episodes=20, max_steps=100)), tmp_path)
    assert row["policy"] == "random env.num_robots=2"
    assert row["collision_rate"] > 0.5
    assert 0.0 <= row["teammate_collision_rate"] <= row["collision_rate"]


def test_one_robot_s_rows_have_no_team_column_beside_a_team_s(tmp_path):
    run(config(policy=PolicyKind.frontier), tmp_path / "alone")
    one = rows(tmp_path / "alone" / "evaluation.csv")[0]
    assert not {"num_robots", "overlap_mean", "path_length_robot_0_mean"} & one.keys()
    assert not {"num_robots", "robot_reward"} & {word.split("=")[0]
                                                for word in one["protocol"].split()}
    assert "overlap" not in rows(tmp_path / "alone" / "evaluation_episodes.csv")[0]
    # The team's rows go beside the one robot's in one directory: another policy's.
    run(config(policy=PolicyKind.frontier, env=TEAM), tmp_path / "alone")
    both = rows(tmp_path / "alone" / "evaluation.csv")
    assert [row["policy"] for row in both] == ["frontier", "frontier env.num_robots=2"]
    assert both[0]["protocol"] == one["protocol"] and both[0]["num_robots"] == ""


def test_a_team_picture_frames_each_robot_in_its_own_colour():
    env = ExplorationEnv("train/l1_loop", 1, num_robots=3, seed=0)
    env.reset()
    image = env.render(scale=8)
    rows_, cols = np.nonzero(env.maps.base_grid[0].numpy() != 128)
    top, left = max(rows_.min() - 1, 0), max(cols.min() - 1, 0)
    for robot, (row, col) in enumerate(env.position[0].tolist()):
        corner = image[(row - top) * 8, (col - left) * 8]  # the frame, outside the square
        inside = image[(row - top) * 8 + 2, (col - left) * 8 + 2]
        assert tuple(corner) == TRAIL_COLOURS[robot] and tuple(inside) == AGENT_COLOUR


def test_a_team_episode_video_shows_every_robot_s_trajectory_colour(tmp_path):
    run(config(policy=PolicyKind.frontier, env=TEAM, eval=EPISODES, video=1), tmp_path)
    [gif] = (tmp_path / "videos").glob("*.gif")
    assert gif.name == "frontier_env.num_robots=2__tiny_box__0.gif"
    last = gif_frames(gif)[-1]
    for colour in TRAIL_COLOURS[:2]:
        assert (last == colour).all(-1).any()


def test_the_report_shows_the_team_columns_and_draws_a_team(tmp_path):
    run(config(policy=PolicyKind.frontier, eval=EPISODES), tmp_path)
    run(config(policy=PolicyKind.frontier, env=TEAM, eval=EPISODES), tmp_path)
    assert report_main([str(tmp_path), "--mapping-policy", "frontier", "--mapping-robots", "2",
                        "--maps", "tiny/box", "--max-steps", "60"]) == 0
    table = (tmp_path / "report" / "generalization.md").read_text()
    assert "| overlap |" in table and "Frontier env.num_robots=2" in table
    lines = [line for line in table.splitlines() if line.startswith("| box |")]
    assert len(lines) == 2 and lines[0].endswith("| - | - | - |")  # one robot's: none
    assert (tmp_path / "report" / "mapping_box.png").is_file()


def test_a_checkpoint_evaluates_with_its_own_team_size(tmp_path):
    # A one-robot learner's checkpoint whose config says two robots: the team size is
    # read from the checkpoint, and that learner acts for one robot only.
    run_dir = make_run(tmp_path, env={"num_robots": 2})
    with pytest.raises(CheckpointError) as error:
        load_actor(run_dir / "checkpoints" / "last.pt")
    assert "env.num_robots=2" in one_line(error) and "acts for one robot" in str(error.value)
    # Overridden to one robot, it acts.
    acting, _, sensing = load_actor(run_dir / "checkpoints" / "last.pt",
                                    env=EvalEnvConfig(num_robots=1))
    assert sensing.num_robots == 1

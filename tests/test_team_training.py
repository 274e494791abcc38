"""Training a team (``env.num_robots`` >= 2 with ``algorithm/learner=mappo`` or ``ippo``):
which learner a team size takes, a 2-robot rollout through the learner, every schedule
with evaluation and resume, the resume key, the summary, and a team that learns."""

import csv

import pytest
import torch
from tensordict import TensorDict

from ccrl.env.builders import make_parallel_env
from ccrl.training.checkpoint import load_checkpoint
from ccrl.training.config import ConfigError, load_config
from ccrl.training.loop import evaluate, make_learner_for, step_rewards, train

TEAM = ["env.num_robots=2", "algorithm/learner=mappo"]
#: As tests/test_recurrent_ppo.py: three tiny levels, one copy each, 8-step rollouts, an
#: evaluation and (threshold 0) a stage switch after each.
TINY = [
    "maps.train=[tiny/box,tiny/corridor,tiny/box]", "env.num_envs_per_map=1",
    "train.rollout_steps=8", "eval.every=8", "eval.episodes=1", "env.max_episode_steps=10",
    "algorithm.learner.epochs=1", "algorithm.learner.minibatches=1", "progress=false",
    "logger=none", "curriculum.threshold=0",
]


def _metrics(run_dir):
    with open(run_dir / "metrics.csv", newline="") as file:
        return list(csv.DictReader(file))


# -- which learner a team size takes -----------------------------------------------------
@pytest.mark.parametrize("overrides, message", [
    (["env.num_robots=2"], r"^env\.num_robots=2: algorithm\.learner ccrl\.agent\.ppo\.PPODrAC "
                           r"trains one robot; use algorithm/learner=mappo or "
                           r"algorithm/learner=ippo for a team$"),
    (["env.num_robots=3", "algorithm/learner=recurrent_ppo"], r"^env\.num_robots=3: .*"
                                                              r"RecurrentPPO trains one robot"),
    (["algorithm/learner=ippo"], r"^env\.num_robots=1: algorithm\.learner "
                                 r"ccrl\.agent\.mappo\.IPPO trains teams of 2 or more robots"),
])
def test_a_learner_and_a_team_size_that_do_not_go_together_are_a_one_line_error(
        overrides, message):
    with pytest.raises(ConfigError, match=message) as error:
        load_config(overrides)
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("learner, target", [("mappo", "ccrl.agent.mappo.MAPPO"),
                                             ("ippo", "ccrl.agent.mappo.IPPO")])
def test_the_learner_files_select_the_team_learners_with_ppos_and_dracs_keys(learner, target):
    node = load_config(["env.num_robots=2", f"algorithm/learner={learner}"]).algorithm.learner
    assert node["_target_"] == target
    assert (node["epochs"], node["minibatches"], node["gamma"]) == (10, 8, 0.995)
    assert node["drac_coeff"] == 0.1 and "compile" not in node


# -- a team's rollout through the learner --------------------------------------------------
@pytest.mark.parametrize("learner", ["mappo", "ippo"])
def test_a_two_robot_rollout_has_the_contracts_keys_and_one_update_trains_on_it(learner):
    config = load_config(["env.num_robots=2", f"algorithm/learner={learner}",
                          "maps.train=[tiny/box,tiny/corridor]", "env.num_envs_per_map=2",
                          "algorithm.learner.minibatches=4", "algorithm.learner.epochs=1"])
    model = make_learner_for(config)
    env = make_parallel_env(config.maps.train, 2, config.env.settings(), num_workers=0, seed=0)
    with torch.no_grad():
        data = env.rollout(8, model.acting_policy(model.agent), break_when_any_done=False)
    assert data.shape == (2, 2, 8) and data["agents"].shape == (2, 2, 8, 2)
    assert data["agents", "map_obs"].shape == (2, 2, 8, 2, 2, 24, 24)
    assert data["agents", "aux_obs"].shape == (2, 2, 8, 2, 32)
    assert data["agents", "action"].shape == data["agents", "action_log_prob"].shape
    assert data["next", "agents", "reward"].shape == (2, 2, 8, 2, 1)
    assert data["next", "done"].shape == (2, 2, 8, 1)
    before = [value.clone() for value in model.parameters]
    stats = model.update(data)
    assert all(value == value for value in stats.values())
    assert all(not torch.equal(old, new) for old, new in zip(before, model.parameters))


def test_a_teams_evaluation_return_is_the_mean_over_its_robots():
    rollout = TensorDict({"next": {"agents": {"reward": torch.tensor([[[1.0], [3.0]],
                                                                      [[0.0], [-1.0]]])}}},
                         batch_size=[2])
    torch.testing.assert_close(step_rewards(rollout), torch.tensor([[2.0], [-0.5]]))
    one = TensorDict({"next": {"reward": torch.tensor([[1.0], [2.0]])}}, batch_size=[2])
    assert step_rewards(one) is one["next", "reward"]


# -- training ------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["ccppo", "cppo", "ppo"])
def test_every_schedule_trains_a_team_evaluates_and_resumes_as_if_uninterrupted(
        tmp_path, algorithm):
    common = [*TEAM, *TINY, f"algorithm={algorithm}"]
    whole_summary = train(load_config([*common, "train.max_steps=32"]), tmp_path / "whole")
    # Stopped in the last stage (CPPO: 3 copies of level 3), then resumed there.
    train(load_config([*common, "train.max_steps=16"]), tmp_path / "first")
    summary = train(load_config([*common, "train.max_steps=32",
                                 f"resume={tmp_path / 'first'}"]), tmp_path / "rest")

    whole, rest = _metrics(tmp_path / "whole"), _metrics(tmp_path / "rest")
    assert summary["vector_step"] == 32 and summary["stage"] == (1 if algorithm == "ppo" else 3)
    assert {int(row["level"]) for row in rest} == {1, 2, 3}
    assert rest == whole  # the resumed run repeats the uninterrupted one
    assert summary["explore_rate"] == whole_summary["explore_rate"]
    weights = [load_checkpoint(tmp_path / run)["agent"] for run in ("whole", "rest")]
    for name, value in weights[0].items():
        torch.testing.assert_close(weights[1][name], value, rtol=0, atol=0)
    assert all(0 < float(row["explore_rate"]) <= 1 for row in rest)


@pytest.mark.slow
def test_a_resume_with_another_team_size_is_refused_in_one_line(tmp_path):
    common = [*TINY, "maps.train=[tiny/box]", "train.max_steps=8"]
    train(load_config([*TEAM, *common]), tmp_path / "first")
    with pytest.raises(ConfigError, match=r"^resume: env\.num_robots is 2 in the checkpoint, "
                                          r"3 now$"):
        train(load_config(["env.num_robots=3", "algorithm/learner=mappo", *common,
                           f"resume={tmp_path / 'first'}"]), tmp_path / "rest")


#: A 2-robot team on the tiny corridor, episodes short enough that a random team leaves
#: part of it unseen: it scores about 0.77 there, a team trained for 2048 steps about 0.9.
LEARNING = [*TEAM, "maps.train=[tiny/corridor]", "seed=1", "logger=none", "progress=false",
            "algorithm=ppo", "env.num_envs_per_map=8", "env.max_episode_steps=30",
            "train.rollout_steps=32", "eval.every=64", "eval.episodes=16",
            "algorithm.learner.minibatches=4", "optim.lr=1e-3"]
#: Between what a random team and a trained one reach.
THRESHOLD = 0.85


def _random_team_rate(config) -> float:
    """The mean exploration rate of an untrained team on the config's map over 64 episodes
    (sampled actions, as the loop evaluates)."""
    learner = make_learner_for(config)
    env = make_parallel_env(config.maps.train, 64, config.env.settings(), num_workers=0,
                            seed=0)
    result = evaluate(env, learner.acting_policy(learner.agent), config.env.max_episode_steps)
    return float(result["explore_rate"].mean())


@pytest.mark.slow
def test_a_mappo_team_learns_to_explore_the_tiny_corridor(tmp_path):
    config = load_config([*LEARNING, "train.max_steps=2048"])
    untrained = _random_team_rate(config)
    train(config, tmp_path)
    rates = [float(row["explore_rate"]) for row in _metrics(tmp_path)]
    learned = sum(rates[-4:]) / 4  # the last four evaluations, 16 episodes each
    assert untrained < THRESHOLD < learned, (untrained, rates)

"""Recurrent PPO (``algorithm/learner=recurrent_ppo``): its config, its acting policy and
primer, the update on whole env sequences, learning, and training under every schedule
with resume and evaluation."""

import csv

import pytest
import torch
from torchrl.envs import ExplorationType, InitTracker, TensorDictPrimer, set_exploration_type
from torchrl.modules import set_recurrent_mode

from ccrl.agent.learner import with_transforms
from ccrl.agent.recurrent_ppo import RecurrentPPO, RecurrentPPOSettings
from ccrl.env.builders import make_parallel_env
from ccrl.experiments.evaluation_config import EpisodesConfig
from ccrl.experiments.rollouts import evaluate_on_map
from ccrl.experiments.subjects import checkpoint_subjects
from ccrl.training.checkpoint import load_checkpoint
from ccrl.training.config import ConfigError, load_config
from ccrl.training.loop import make_learner_for, train

LEARNER = "algorithm/learner=recurrent_ppo"
#: Two tiny levels, two copies each: four env sequences per rollout.
SMALL = [LEARNER, "maps.train=[tiny/box,tiny/corridor]", "env.num_envs_per_map=2",
         "env.max_episode_steps=5", "algorithm.learner.minibatches=2",
         "algorithm.learner.hidden_size=16"]


def _learner(*overrides):
    config = load_config([*SMALL, *overrides])
    return config, make_learner_for(config)


def _rollout(config, learner, steps=16, copies=2):
    """``steps`` steps of the acting policy on the config's levels, ``[levels, copies, steps]``;
    with 5-step episodes, episodes restart inside it."""
    env = with_transforms(
        make_parallel_env(config.maps.train, copies, config.env.settings(), num_workers=0,
                          seed=0),
        learner.env_transforms(learner.agent))
    with torch.no_grad():
        return env.rollout(steps, learner.acting_policy(learner.agent),
                           break_when_any_done=False)


def _metrics(run_dir):
    with open(run_dir / "metrics.csv", newline="") as file:
        return list(csv.DictReader(file))


# -- config --------------------------------------------------------------------------------
def test_the_learner_file_selects_recurrent_ppo_with_every_key_recorded():
    node = load_config([LEARNER]).algorithm.learner
    assert node["_target_"] == "ccrl.agent.recurrent_ppo.RecurrentPPO"
    assert (node["cell"], node["hidden_size"], node["minibatches"]) == ("gru", 64, 4)
    assert "drac_coeff" not in node and "compile" not in node
    assert load_config([LEARNER, "algorithm.learner.cell=lstm"]).algorithm.learner["cell"] == "lstm"


@pytest.mark.parametrize("override, message", [
    ("algorithm.learner.hiden_size=8", r"algorithm\.learner\.hiden_size: not a key of "
                                       r"ccrl\.agent\.recurrent_ppo\.RecurrentPPO \(its keys: "),
    ("algorithm.learner.drac_coeff=0.1", r"algorithm\.learner\.drac_coeff: not a key of "),
    ("algorithm.learner.cell=rnn", r"algorithm\.learner\.cell: .*rnn"),
    ("algorithm.learner.hidden_size=0", r"algorithm\.learner\.hidden_size must be >= 1, got 0"),
])
def test_a_wrong_key_or_value_is_a_one_line_config_error_naming_it(override, message):
    with pytest.raises(ConfigError, match=message) as error:
        load_config([LEARNER, override])
    assert "\n" not in str(error.value)


def test_minibatches_must_divide_the_env_copies_of_a_level():
    with pytest.raises(ConfigError, match=r"^algorithm\.learner\.minibatches \(3\) must divide "
                                          r"the env copies of a level \(env\.num_envs_per_map "
                                          r"= 4\)"):
        load_config([LEARNER, "env.num_envs_per_map=4", "algorithm.learner.minibatches=3"])
    # Any rollout length: the sequences are split, never the time.
    RecurrentPPO.check(RecurrentPPOSettings(minibatches=2), rollout_steps=7, copies=4)


# -- acting --------------------------------------------------------------------------------
def test_each_env_gets_a_fresh_primer_sized_to_its_batch():
    config, learner = _learner("algorithm.learner.cell=lstm")
    transforms = learner.env_transforms(learner.agent)
    assert [type(t) for t in transforms] == [InitTracker, TensorDictPrimer]
    assert learner.env_transforms(learner.agent)[1] is not transforms[1]
    for copies in (2, 6):  # a CPPO stage multiplies the copies
        env = with_transforms(make_parallel_env(["tiny/box"], copies, num_workers=0),
                              learner.env_transforms(learner.agent))
        state = env.reset()
        for key in ("recurrent_state_h", "recurrent_state_c"):
            assert state[key].shape == (1, copies, 1, 16)
            assert not state[key].any()
        assert state["is_init"].all()


def test_the_policy_samples_under_random_and_takes_the_most_likely_action_under_deterministic():
    config, learner = _learner()
    torch.manual_seed(0)
    policy = learner.acting_policy(learner.agent)
    env = with_transforms(make_parallel_env(["tiny/box"], 64, num_workers=0, seed=0),
                          learner.env_transforms(learner.agent))
    state = env.reset()
    for exploration, greedy in ((ExplorationType.DETERMINISTIC, True),
                                (ExplorationType.RANDOM, False)):
        with torch.no_grad(), set_exploration_type(exploration):
            out = policy(state.clone())
        log_probs = out["logits"].log_softmax(-1)
        assert torch.equal(out["action"] == log_probs.argmax(-1),
                           torch.ones_like(out["action"], dtype=torch.bool)) == greedy
        torch.testing.assert_close(out["action_log_prob"],
                                   log_probs.gather(-1, out["action"].unsqueeze(-1)).squeeze(-1))
        assert out["next", "recurrent_state"].shape == (1, 64, 1, 16)


# -- update ------------------------------------------------------------------------------
@pytest.mark.parametrize("cell", ["gru", "lstm"])
def test_one_update_on_a_rollout_changes_every_weight(cell):
    config, learner = _learner(f"algorithm.learner.cell={cell}", "algorithm.learner.epochs=1")
    data = _rollout(config, learner)
    before = [value.clone() for value in learner.parameters]
    stats = learner.update(data)
    assert {"loss_objective", "loss_critic", "loss_entropy", "grad_norm"} <= set(stats)
    assert all(isinstance(value, float) and value == value for value in stats.values())
    assert all(not torch.equal(old, new) for old, new in zip(before, learner.parameters))


def test_minibatches_hold_whole_env_sequences_each_once_an_epoch(monkeypatch):
    config, learner = _learner("algorithm.learner.epochs=2")
    data = _rollout(config, learner)
    sequences = data.reshape(-1, data.shape[-1])  # 4 sequences of 16 steps
    batches = []
    forward = learner.loss.forward
    monkeypatch.setattr(learner.loss, "forward",
                        lambda batch: batches.append(batch.clone()) or forward(batch))
    learner.update(data)

    def which(row):
        found = [i for i in range(len(sequences)) if torch.equal(
            row["aux_obs"], sequences[i]["aux_obs"]) and torch.equal(row["action"],
                                                                      sequences[i]["action"])]
        assert len(found) == 1, "a minibatch row is no env sequence of the rollout"
        return found[0]

    assert len(batches) == 2 * 2 and all(batch.shape == (2, 16) for batch in batches)
    for epoch in (batches[:2], batches[2:]):
        assert sorted(which(row) for batch in epoch for row in batch) == [0, 1, 2, 3]


@pytest.mark.parametrize("cell", ["gru", "lstm"])
def test_the_update_reruns_each_sequence_from_its_first_state_resetting_at_episode_starts(cell):
    config, learner = _learner(f"algorithm.learner.cell={cell}")
    # Cut 8 steps in: the sequences start inside an episode, with a state the policy carried.
    data = _rollout(config, learner, steps=24)[..., 8:].reshape(-1, 16)
    is_init = data["is_init"].squeeze(-1)
    assert is_init[:, 1:].any() and not is_init[:, 0].all()
    for key in learner.state_keys:  # the primer's zeros where an episode starts
        assert not data[key][is_init].any() and data[key][~is_init].any()
    features = learner.loss.features(data)
    # The recurrent pass gives the features the policy acted on, step for step.
    torch.testing.assert_close(features, data["features"])
    inside = ~is_init
    inside[:, 0] = False
    scrambled = data.clone()
    for key in learner.state_keys:
        scrambled[key][inside] = torch.randn_like(scrambled[key][inside])
    torch.testing.assert_close(learner.loss.features(scrambled), features)  # never read
    for key in learner.state_keys:
        scrambled[key][:, 0] = torch.randn_like(scrambled[key][:, 0])
    changed = (learner.loss.features(scrambled) - features).abs().amax((-2, -1)) > 0
    assert changed.all()  # read at each sequence's first step


def test_gae_values_the_next_steps_with_the_state_the_policy_had():
    config, learner = _learner()
    data = _rollout(config, learner)
    with torch.no_grad(), set_recurrent_mode(True):
        out = learner.advantage(data.clone())
    value = learner.agent.get_value_head()(data.select("features").clone())["state_value"]
    torch.testing.assert_close(out["state_value"], value)
    # A step's next state is the following step's state unless an episode restarted.
    same = ~data["is_init"][..., 1:, 0]
    torch.testing.assert_close(out["next", "state_value"][..., :-1, :][same],
                               out["state_value"][..., 1:, :][same])


# -- training ----------------------------------------------------------------------------
@pytest.mark.slow
def test_recurrent_ppo_learns_to_explore_the_tiny_corridor(tmp_path):
    # As tests/test_train.py's tiny-box test: 8 copies, lr 1e-3, 2 sequences a minibatch. A
    # policy that has not learned scores about 0.6 here.
    summary = train(load_config([
        "algorithm=ppo", LEARNER, "maps.train=[tiny/corridor]", "seed=1", "logger=none",
        "progress=false", "env.num_envs_per_map=8", "env.max_episode_steps=60",
        "train.rollout_steps=32", "train.max_steps=2048", "eval.every=64", "eval.episodes=8",
        "algorithm.learner.minibatches=4", "optim.lr=1e-3", "curriculum.window=2",
        "curriculum.threshold=0.9", "curriculum.stop_when_converged=true",
    ]), tmp_path)
    rates = [float(row["explore_rate"]) for row in _metrics(tmp_path)]
    assert summary["converged"], f"no convergence within 2048 steps: {rates}"
    assert sum(rates[-2:]) / 2 >= 0.9 and sum(rates[-2:]) / 2 - rates[0] >= 0.2, rates


#: As tests/test_training_extending.py: three tiny levels, one copy each, 8-step rollouts,
#: an evaluation and (threshold 0) a stage switch after each.
TINY = [
    LEARNER, "maps.train=[tiny/box,tiny/corridor,tiny/box]", "env.num_envs_per_map=1",
    "train.rollout_steps=8", "eval.every=8", "eval.episodes=1", "env.max_episode_steps=10",
    "algorithm.learner.epochs=1", "algorithm.learner.minibatches=1",
    "algorithm.learner.hidden_size=16", "progress=false", "logger=none",
    "curriculum.threshold=0",
]


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["ccppo", "cppo", "ppo"])
def test_every_schedule_trains_resumes_and_evaluates_with_the_recurrent_learner(
        tmp_path, algorithm):
    common = [*TINY, f"algorithm={algorithm}"]
    train(load_config([*common, "train.max_steps=32"]), tmp_path / "whole")
    # Stopped in the last stage (CPPO: 3 copies of level 3), then resumed there.
    train(load_config([*common, "train.max_steps=16"]), tmp_path / "first")
    summary = train(load_config([*common, "train.max_steps=32",
                                 f"resume={tmp_path / 'first'}"]), tmp_path / "rest")

    whole, rest = _metrics(tmp_path / "whole"), _metrics(tmp_path / "rest")
    assert summary["vector_step"] == 32 and summary["stage"] == (1 if algorithm == "ppo" else 3)
    assert {int(row["level"]) for row in rest} == {1, 2, 3}
    assert rest == whole  # the resumed run repeats the uninterrupted one
    weights = [load_checkpoint(tmp_path / run)["agent"] for run in ("whole", "rest")]
    for name, value in weights[0].items():
        torch.testing.assert_close(weights[1][name], value, rtol=0, atol=0)

    [subject] = checkpoint_subjects(tmp_path / "rest", "cpu")
    assert [type(t) for t in subject.env_transforms()] == [InitTracker, TensorDictPrimer]
    for greedy in (True, False):
        metrics, rollout, _ = evaluate_on_map(
            subject, "tiny/corridor", EpisodesConfig(episodes=3, max_steps=10, greedy=greedy),
            seed=0)
        assert metrics["explore_rate"].shape == (3,)
        assert ((0 < metrics["explore_rate"]) & (metrics["explore_rate"] <= 1)).all()
        assert rollout["is_init"][:, 0].all()

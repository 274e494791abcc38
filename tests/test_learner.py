"""The learner seam: ``algorithm.learner`` names a class of one's own, and training,
resume and evaluation build it through ccrl.agent.learner alone."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import ExplorationType, set_exploration_type

from ccrl.agent.learner import learner_node, make_acting
from ccrl.agent.models import AUX_SIZE, MAP_SHAPE, NUM_ACTIONS
from ccrl.agent.ppo import PPODrAC, compiles
from ccrl.experiments.subjects import checkpoint_subjects
from ccrl.settings import ConfigError
from ccrl.training.checkpoint import load_checkpoint
from ccrl.training.config import config_keys, load_config
from ccrl.training.loop import train
from ccrl.training.plugins import untrusted_code

#: A learner of one's own: PPO + DrAC that scales its learning rate and counts its updates.
TOY_LEARNER = '''
from dataclasses import dataclass

from ccrl.agent.ppo import PPODrAC, compiles, PPOSettings
from ccrl.settings import bounded

UPDATES = []


@dataclass
class ScaledSettings(PPOSettings):
    lr_scale: float = bounded(1.0, gt=0.0, help="Factor on optim.lr")


class ScaledPPO(PPODrAC):
    Settings = ScaledSettings

    def __init__(self, agent, settings, *, optim, **kwargs):
        super().__init__(agent, settings, optim={**optim, "lr": optim["lr"] * settings.lr_scale},
                         **kwargs)

    def update(self, rollout):
        UPDATES.append(rollout.numel())
        return super().update(rollout)
'''

TINY = [
    "maps.train=[tiny/box,tiny/corridor]", "env.num_envs_per_map=1", "train.rollout_steps=8",
    "eval.every=8", "eval.episodes=1", "env.max_episode_steps=10", "progress=false",
    "logger=none", "train.max_steps=16", "curriculum.threshold=0",
    "algorithm.learner.epochs=1", "algorithm.learner.minibatches=1",
    "algorithm.learner.compile=false",
]
SIZES = {"map_shape": MAP_SHAPE, "aux_size": AUX_SIZE, "num_actions": NUM_ACTIONS}


@pytest.fixture
def toy_learner(tmp_path, monkeypatch):
    (tmp_path / "toy_learner.py").write_text(TOY_LEARNER)
    monkeypatch.syspath_prepend(str(tmp_path))
    import toy_learner
    toy_learner.UPDATES.clear()
    yield toy_learner


def test_a_learner_of_ones_own_is_named_by_its_target_with_its_own_keys(toy_learner):
    config = load_config(["algorithm.learner._target_=toy_learner.ScaledPPO",
                          "algorithm.learner.lr_scale=0.5"])
    assert config.algorithm.learner["lr_scale"] == 0.5
    assert config.algorithm.learner["epochs"] == 10  # the keys it inherits, defaults filled
    keys = {key: value for key, _, value in config_keys(config)}
    assert keys["algorithm.learner.lr_scale"] == 0.5
    with pytest.raises(ConfigError, match="algorithm.learner.lr_scale must be > 0.0"):
        load_config(["algorithm.learner._target_=toy_learner.ScaledPPO",
                     "algorithm.learner.lr_scale=0"])
    # PPO's keys are not the toy's and the other way round.
    with pytest.raises(ConfigError, match="algorithm.learner.lr_scale: not a key of "
                                          "ccrl.agent.ppo.PPODrAC"):
        load_config(["algorithm.learner.lr_scale=2"])


def test_the_acting_side_is_built_without_an_optimiser_and_takes_the_weights():
    node = learner_node({"_target_": "ccrl.agent.ppo.PPODrAC", "compile": False})
    first = make_acting(node, model={}, sizes=SIZES)
    second = make_acting(node, model={}, sizes=SIZES)
    second.agent.load_state_dict(first.agent.state_dict())
    state = torch.zeros(1, *MAP_SHAPE, dtype=torch.uint8), torch.zeros(1, AUX_SIZE)
    td = TensorDict({"map_obs": state[0], "aux_obs": state[1]}, batch_size=[1])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert torch.equal(first.policy(td.clone())["action_log_prob"],
                           second.policy(td.clone())["action_log_prob"])
    assert first.env_transforms() == [] and first.learner is PPODrAC


def test_a_checkpoint_naming_a_learner_outside_ccrl_is_not_trusted():
    assert untrusted_code({"algorithm": {"learner": {"_target_": "evil.Learner"}}}) == [
        ("algorithm.learner._target_", "evil.Learner")]
    assert untrusted_code({"algorithm": {"learner": {"_target_": "ccrl.agent.ppo.PPODrAC"}}}) == []


@pytest.mark.slow
def test_training_resume_and_evaluation_run_a_learner_of_ones_own(toy_learner, tmp_path):
    learner = ["algorithm.learner._target_=toy_learner.ScaledPPO",
               "algorithm.learner.lr_scale=0.5"]
    summary = train(load_config([*TINY, *learner]), tmp_path / "run")
    assert summary["vector_step"] == 16 and toy_learner.UPDATES == [8, 16]  # stage 2: 2 levels
    state = load_checkpoint(tmp_path / "run")
    assert state["config"]["algorithm"]["learner"]["_target_"] == "toy_learner.ScaledPPO"
    assert state["learner"]["optimizer"]["param_groups"][0]["lr"] == pytest.approx(1.5e-4)
    # A resume goes on with the same learner only.
    with pytest.raises(ConfigError, match="resume: algorithm.learner._target_ is "
                                          "'toy_learner.ScaledPPO' in the checkpoint"):
        train(load_config([*TINY, "train.max_steps=24", f"resume={tmp_path / 'run'}"]),
              tmp_path / "run")
    train(load_config([*TINY, *learner, "train.max_steps=24", f"resume={tmp_path / 'run'}"]),
          tmp_path / "run")
    assert toy_learner.UPDATES == [8, 16, 16]
    [subject] = checkpoint_subjects(str(tmp_path / "run"), "cpu", trust_code=True)
    assert subject.algorithm == "ccppo" and subject.env_transforms() == []


def test_the_loss_compiles_where_inductor_can_unless_told(monkeypatch):
    assert compiles("auto", "cuda") is True
    monkeypatch.setattr("shutil.which", lambda name: None)  # no C++ compiler: eager
    assert compiles("auto", "cpu") is False
    monkeypatch.setattr("shutil.which", lambda name: "/usr/bin/" + name)
    assert compiles("auto", "cpu") is True
    assert compiles(True, "cpu") is True and compiles("false", "cuda") is False
    assert load_config().algorithm.learner["compile"] == "auto"
    with pytest.raises(ConfigError, match="algorithm.learner.compile must be true, false or "
                                          "auto, got 'sometimes'"):
        load_config(["algorithm.learner.compile=sometimes"])

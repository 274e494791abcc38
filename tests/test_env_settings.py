"""Each env setting is declared once, in ccrl.env.settings: the config keys of both
commands, the simulator, the evaluation protocol and the resume check take it from there."""

import dataclasses
from dataclasses import dataclass

import pytest
from omegaconf import OmegaConf

from ccrl.env.builders import make_env
from ccrl.env.lidar import LidarConfig
from ccrl.env.settings import (
    AgentMark,
    EnvKeys,
    EnvSettings,
    Evaluation,
    env_keys,
)
from ccrl.env.simulator import ExplorationEnv
from ccrl.experiments.evaluation_config import (
    AS_TRAINED,
    EpisodesConfig,
    EvalEnvConfig,
    EvaluateConfig,
    episodes_config,
    policy_setting,
    sensing_overrides,
)
from ccrl.experiments.results_store import evaluation_protocol
from ccrl.experiments.rollouts import make_eval_env
from ccrl.settings import (
    bounded,
    config_key,
    describe_keys,
    from_keys,
    settings_fields,
    tagged_keys,
)
from ccrl.training.config import Config, EnvConfig
from ccrl.training.resume import RESUME_KEYS


@dataclass(frozen=True)
class WithNewSettings(EnvSettings):
    """EnvSettings and two settings it never had: one the policy senses, one of the
    episodes."""

    beam_width: float = bounded(1.0, gt=0.0, help="Width of a beam in cells", resume=True,
                                evaluation=Evaluation.SENSING)
    patience: int = bounded(50, ge=1, help="Steps without a new cell that end an episode",
                            resume=True, evaluation=Evaluation.EPISODE)


def test_a_new_setting_is_a_config_key_with_its_description_and_range():
    keys = env_keys(WithNewSettings, "NewKeys", __name__)
    described = {key: (text, value) for key, text, value in describe_keys(keys)}
    assert described["beam_width"] == ("Width of a beam in cells", 1.0)
    assert described["patience"][1] == 50
    cfg = OmegaConf.merge(OmegaConf.structured(keys),
                          OmegaConf.from_dotlist(["beam_width=2.5", "lidar.num_beams=9"]))
    settings = from_keys(WithNewSettings, OmegaConf.to_object(cfg))
    assert (settings.beam_width, settings.lidar.num_beams) == (2.5, 9)
    assert tagged_keys(keys, "resume", "env.")[-2:] == ("env.beam_width", "env.patience")


def test_a_new_setting_reaches_the_simulator_through_the_builders():
    env = ExplorationEnv("tiny/box", 1, WithNewSettings(), beam_width=2.0)
    assert env.settings.beam_width == 2.0
    built = make_env("tiny/box", 1, WithNewSettings(patience=7)).base_env
    assert built.settings.patience == 7
    with pytest.raises(TypeError, match="unknown env setting"):
        ExplorationEnv("tiny/box", 1, beam_width=2.0)  # not a setting of EnvSettings


def test_a_new_setting_is_an_evaluation_key_as_its_tag_says(tmp_path):
    overrides = sensing_overrides(WithNewSettings, "NewOverrides", __name__)
    episodes = episodes_config(WithNewSettings, "NewEpisodes", __name__)
    described = {key: text for key, text, _ in describe_keys(overrides)}
    assert described["beam_width"].endswith(AS_TRAINED) and overrides().beam_width is None
    assert "patience" not in described
    assert episodes().patience == 50 and not hasattr(episodes(), "beam_width")
    config = EvaluateConfig(eval=episodes(patience=3), env=overrides(beam_width=2.0))
    protocol = evaluation_protocol(config)
    assert " patience=3 " in protocol and protocol.endswith(" beam_width=2.0")
    env = make_eval_env("tiny/box", episodes(episodes=1, patience=3), 0, WithNewSettings())
    assert env.base_env.settings.patience == 3


def test_every_setting_is_a_key_of_both_commands_and_of_the_resume_check():
    train_keys = {key for key, _, _ in describe_keys(Config)}
    sensing, episode = ({spec.name for spec in dataclasses.fields(cls)}
                        for cls in (EvalEnvConfig, EpisodesConfig))
    for spec in settings_fields(EnvSettings):
        assert any(key.startswith(f"env.{config_key(spec)}") for key in train_keys)
        assert f"env.{config_key(spec)}" in RESUME_KEYS
        # The policy's own (its sensing, its team size) are optional env.* keys.
        assert spec.name in (sensing if policy_setting(spec) else episode)
    assert set(tagged_keys(EnvConfig, "resume", "env.")) <= set(RESUME_KEYS)
    assert "env.num_workers" not in RESUME_KEYS  # how a run steps its envs, not what they are


def test_keys_and_settings_convert_both_ways_and_the_builders_objects_are_no_keys():
    assert from_keys(EnvSettings, EnvKeys()) == EnvSettings()
    names = {spec.name for spec in dataclasses.fields(EnvKeys)}
    assert {"episodes", "reward", "backend", "device", "state_size"}.isdisjoint(names)
    assert "max_episode_steps" in names and "max_steps" not in names


def test_settings_take_a_dict_lidar_and_a_named_agent_mark_and_refuse_bad_ones():
    settings = EnvSettings(lidar={"model": "sampled"}, agent_mark="paper")
    assert settings.lidar == LidarConfig("sampled") and settings.agent_mark is AgentMark.paper
    assert settings.agent_mark == "paper"
    with pytest.raises(ValueError, match=r"^agent_mark must be one of \['centre', 'paper'\], "
                                         r"got 'middle'$"):
        EnvSettings(agent_mark="middle")
    with pytest.raises(ValueError, match=r"^odometry_slip must be in \[0, 1\], got 2"):
        EnvSettings(odometry_slip=2)

"""Lidar range noise and dropout (``LidarConfig.range_noise`` / ``dropout``): their
statistics, their seeding, the untouched defaults, both backends, the config keys."""

import pytest
import torch

from ccrl.env.builders import make_env
from ccrl.env.lidar import (
    ExactLidar,
    LidarConfig,
    LidarModel,
    SampledLidar,
    add_sensor_noise,
)
from ccrl.env.settings import EnvSettings
from ccrl.env.simulator import ExplorationEnv
from ccrl.experiments.evaluation_config import EvalEnvConfig, SensorOverrides
from ccrl.experiments.subjects import sensor_settings
from ccrl.training.config import Config, ConfigError, describe_keys, load_config

#: A map of long open beams: the agents stand in a hall 20 to 28 cells across.
HALL = "paper/t4"
BACKENDS = ("numba", "torch")


def turning_rollout(lidar: LidarConfig, backend: str, seed: int = 0, copies: int = 32,
                    steps: int = 120):
    """A rollout whose agents only turn (no collisions, no resets): every step scans
    again from the same cells. The actions come from their own generator, so two envs of
    the same seed see the same actions."""
    env = ExplorationEnv(HALL, copies, seed=seed, backend=backend, lidar=lidar)
    actions = torch.Generator().manual_seed(123)

    def turn(td):
        td["action"] = 2 * torch.randint(0, 2, (copies,), generator=actions)  # left or right
        return td

    return env.rollout(steps, turn, break_when_any_done=False), env


# The statistics on the numba backend; the torch one gives the same noisy rollouts bit for
# bit (test_both_backends_give_the_same_noisy_rollout_including_resets).
def test_range_noise_error_has_zero_mean_and_the_set_std():
    std = 0.03
    noisy, _ = turning_rollout(LidarConfig(range_noise=std), "numba")
    clean, _ = turning_rollout(LidarConfig(), "numba")
    true, read = clean["next", "lidar"], noisy["next", "lidar"]
    # Beams far from both clip bounds, so that the error is the Gaussian itself.
    open_beams = (true > 6 * std) & (true < 1 - 6 * std)
    error = (read - true)[open_beams].double()
    assert error.numel() > 15_000
    assert abs(error.mean().item()) < 5 * std / error.numel() ** 0.5
    assert error.std().item() == pytest.approx(std, rel=0.02)


def test_dropout_makes_the_set_fraction_of_beams_read_max_range():
    p = 0.2
    noisy, _ = turning_rollout(LidarConfig(dropout=p), "numba")
    clean, _ = turning_rollout(LidarConfig(), "numba")
    true, read = clean["next", "lidar"], noisy["next", "lidar"]
    echoed = true < 1.0
    lost = (read == 1.0) & echoed
    fraction, count = lost.sum().item() / echoed.sum().item(), echoed.sum().item()
    assert fraction == pytest.approx(p, abs=5 * (p * (1 - p) / count) ** 0.5)
    # A beam that is not lost reads exactly what it measured.
    assert torch.equal(read[~lost], true[~lost])


@pytest.mark.parametrize("backend", BACKENDS)
def test_noise_changes_only_the_readings_never_the_known_map(backend):
    noisy, _ = turning_rollout(LidarConfig(range_noise=0.1, dropout=0.3), backend, steps=20)
    clean, _ = turning_rollout(LidarConfig(), backend, steps=20)
    for key in ("known_map", "position", "orientation", "explore_rate", "reward"):
        assert torch.equal(noisy["next", key], clean["next", key]), key
    assert not torch.equal(noisy["next", "lidar"], clean["next", "lidar"])
    assert noisy["next", "lidar"].min() >= 0.0 and noisy["next", "lidar"].max() <= 1.0


def test_noisy_readings_are_the_same_for_the_same_seed_and_differ_between_seeds():
    noise = LidarConfig(range_noise=0.05, dropout=0.1)
    first, _ = turning_rollout(noise, "numba", seed=4, steps=30)
    again, _ = turning_rollout(noise, "numba", seed=4, steps=30)
    other, _ = turning_rollout(noise, "numba", seed=5, steps=30)
    assert torch.equal(first["next", "lidar"], again["next", "lidar"])
    assert not torch.equal(first["next", "lidar"], other["next", "lidar"])


def test_both_backends_give_the_same_noisy_rollout_including_resets():
    noise = LidarConfig(model="sampled", range_noise=0.05, dropout=0.1)
    rollouts = []
    for backend in BACKENDS:
        env = ExplorationEnv("paper/l3_rooms", 8, seed=2, backend=backend, lidar=noise)
        actions = torch.Generator().manual_seed(7)

        def policy(td):
            td["action"] = torch.randint(0, 3, (8,), generator=actions)
            return td

        rollouts.append(env.rollout(150, policy, break_when_any_done=False))
    assert rollouts[0]["next", "done"].sum() > 0  # some copies collided and started again
    numba, torch_backend = (rollout.flatten_keys(".") for rollout in rollouts)
    assert set(numba.keys()) == set(torch_backend.keys())
    for key in numba.keys():
        assert torch.equal(numba[key], torch_backend[key]), key


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("model", ["exact", "sampled"])
def test_default_readings_are_the_measured_ones_and_draw_no_random_number(backend, model):
    env = ExplorationEnv("paper/l3_rooms", 8, seed=0, backend=backend,
                         lidar=LidarConfig(model=model))
    untouched = torch.Generator().manual_seed(env.sensor_rng.initial_seed()).get_state()
    td = env.reset()
    for step in range(30):
        td["action"] = torch.full((8,), step % 3)
        td = env.step(td)["next"]
        known = env.known.clone()  # the scan updates it; a copy keeps the env's as it was
        measured = env.lidar.scan(env.ground_truth, known, env.position, env.orientation)
        assert torch.equal(td["lidar"], measured)
    assert torch.equal(env.sensor_rng.get_state(), untouched)


def test_noise_sits_in_the_base_observe_for_every_model():
    readings = torch.full((4000, 31), 0.5)
    noise = LidarConfig(range_noise=0.1, dropout=0.25)

    class OwnModel(ExactLidar):  # a model of one's own that keeps the base noise
        def observe(self, readings, generator):
            return super().observe(readings / 2, generator)

    for model in (ExactLidar(noise), SampledLidar(noise), OwnModel(noise)):
        read = model.observe(readings, torch.Generator().manual_seed(0))
        assert 0.2 < (read == 1.0).float().mean() < 0.3
        assert read.min() >= 0.0 and read.std() > 0.05
    default = ExactLidar()
    assert default.observe(readings, None) is readings  # no noise: no copy, no generator
    assert add_sensor_noise(readings, LidarConfig(), None) is readings
    assert issubclass(OwnModel, LidarModel)


@pytest.mark.parametrize("fields, message", [
    ({"range_noise": -0.1}, "lidar range_noise must be a finite value >= 0, got -0.1"),
    ({"range_noise": float("nan")}, "lidar range_noise must be a finite value >= 0, got nan"),
    ({"dropout": 1.5}, r"lidar dropout must be a probability in \[0, 1\], got 1.5"),
    ({"dropout": -0.01}, r"lidar dropout must be a probability in \[0, 1\], got -0.01"),
])
def test_bad_noise_values_are_rejected_in_one_line(fields, message):
    with pytest.raises(ValueError, match=f"^{message}$"):
        LidarConfig(**fields)


def test_training_config_keys_reach_the_env_and_are_listed_in_help():
    config = load_config(["env.lidar.range_noise=0.05", "env.lidar.dropout=0.1"])
    env = make_env("tiny/box", 2, config.env.settings()).base_env
    assert (env.lidar.config.range_noise, env.lidar.config.dropout) == (0.05, 0.1)
    keys = {key: value for key, _, value in describe_keys(Config)}
    assert keys["env.lidar.range_noise"] == 0.0 and keys["env.lidar.dropout"] == 0.0
    assert load_config().env.settings().lidar == LidarConfig()


@pytest.mark.parametrize("override, message", [
    ("env.lidar.dropout=1.5", "env.lidar.dropout must be <= 1.0, got 1.5"),
    ("env.lidar.range_noise=-1", "env.lidar.range_noise must be >= 0.0, got -1.0"),
])
def test_training_config_rejects_bad_noise_in_one_line(override, message):
    with pytest.raises(ConfigError, match=f"^{message}$"):
        load_config([override])


def test_evaluation_overrides_the_noise_on_top_of_the_checkpoints_sensor(caplog):
    trained = {"env": {"lidar": {"model": "sampled", "num_beams": 31, "step_deg": 9.0,
                                 "max_range": 50.0}, "agent_mark": "paper"}}  # no noise keys
    assert sensor_settings(trained, EvalEnvConfig(), "run").lidar == LidarConfig("sampled")
    told = EvalEnvConfig(lidar=SensorOverrides(range_noise=0.05, dropout=0.2))
    sensing = sensor_settings(trained, told, "run")
    assert sensing.lidar == LidarConfig("sampled", range_noise=0.05, dropout=0.2)
    assert sensing.agent_mark == "paper"
    assert "env.lidar.range_noise=0.05" in caplog.text and "trained with 0.0" in caplog.text
    with pytest.raises(ConfigError, match=r"^env.lidar dropout must be a probability"):
        sensor_settings(trained, EvalEnvConfig(lidar=SensorOverrides(dropout=2.0)), "run")


def test_env_settings_with_noise_build_a_noisy_env():
    settings = EnvSettings(lidar=LidarConfig(range_noise=0.05))
    env = make_env("tiny/box", 3, settings, seed=0, keep_raw=True)
    clean = make_env("tiny/box", 3, EnvSettings(), seed=0, keep_raw=True)
    assert not torch.equal(env.reset()["lidar"], clean.reset()["lidar"])

"""The pre-compose override check shared by ccrl-train and ccrl-evaluate."""

import pytest
from hydra import initialize_config_module
from hydra.core.override_parser.overrides_parser import OverridesParser

from ccrl.cli.overrides import (
    EXCLUDE_KEYS,
    check_sweep,
    is_hydra_override,
    job_naming_override,
    sweep_probes,
)
from ccrl.training.config import ConfigError, register_configs


def test_a_sweep_is_probed_with_every_value_of_every_swept_key():
    parsed = OverridesParser.create().parse_overrides(["seed=1,2,3", "+x=1", "algorithm=ppo,cppo"])
    jobs = sweep_probes(parsed)
    assert jobs[0] == ["seed=1", "+x=1", "algorithm=ppo"]
    assert {job[0] for job in jobs} == {"seed=1", "seed=2", "seed=3"}
    assert {job[2] for job in jobs} == {"algorithm=ppo", "algorithm=cppo"}
    assert all(job[1] == "+x=1" for job in jobs) and len(jobs) == 4


register_configs()


def test_every_probe_reaches_the_check_composed():
    seen = []
    with initialize_config_module("ccrl.conf", version_base=None):
        check_sweep("config", ["algorithm=ppo,cppo", "train.max_steps=3,4",
                               "hydra.sweep.dir=x"],
                    lambda cfg: seen.append((cfg.algorithm.name, cfg.train.max_steps)))
    assert sorted(seen) == [("cppo", 3), ("ppo", 3), ("ppo", 4)]


def test_a_check_that_refuses_a_probe_stops_the_sweep():
    def refuse_four(cfg):
        if cfg.train.max_steps == 4:
            raise ConfigError("train.max_steps: four is refused")

    with (initialize_config_module("ccrl.conf", version_base=None),
          pytest.raises(ConfigError, match="four is refused")):
        check_sweep("config", ["seed=1", "train.max_steps=3,4"], refuse_four)


@pytest.mark.parametrize("arg, hydras", [
    ("hydra.run.dir=x", True), ("hydra/launcher=parallel", True), ("+hydra.job.chdir=true", True),
    ("~hydra.sweeper", True), ("seed=1", False), ("maps.test=[hydra]", False),
])
def test_hydras_own_overrides_are_told_from_ours(arg, hydras):
    assert is_hydra_override(arg) is hydras


def test_a_multirun_names_its_jobs_by_the_keys_it_sweeps_bar_seed_and_algorithm():
    naming = job_naming_override(["seed=1,2", "algorithm=ppo,cppo", "optim.lr=0.1,0.2",
                                  "+loss.x=3", "train.max_steps=8", "progress=false,true",
                                  "hydra.sweep.dir=x"])
    key = naming.split("=", 1)[0]
    left_out = set(OverridesParser.create().parse_override(naming).value())
    assert key == EXCLUDE_KEYS
    assert {"seed", "algorithm", "loss.x", "train.max_steps", "progress"} <= left_out
    assert "optim.lr" not in left_out and not any(k.startswith("hydra") for k in left_out)
    assert job_naming_override(["optim.lr=0.1,0.2", f"{EXCLUDE_KEYS}=[seed]"]) is None

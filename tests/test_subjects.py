"""The policies under evaluation: checkpoints (one-line errors, the model and sensing of
their config, their code as data), the baselines and the authors' released networks."""

import runpy
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from evaluation_runs import TINY, make_run, one_line
from PIL import Image

from ccrl.agent.models import make_agent
from ccrl.experiments.evaluation_config import (
    EvalEnvConfig,
    PolicyKind,
    SensorOverrides,
)
from ccrl.experiments.rollouts import evaluate_on_map
from ccrl.experiments.subjects import baseline, checkpoint_subjects
from ccrl.training.checkpoint import CheckpointError
from ccrl.training.config import ConfigError


def test_a_missing_checkpoint_is_a_one_line_error_naming_the_path(tmp_path):
    with pytest.raises(CheckpointError) as error:
        checkpoint_subjects(str(tmp_path / "nope.pt"), "cpu")
    assert str(tmp_path / "nope.pt") in one_line(error)


def test_a_file_that_is_not_a_checkpoint_is_a_one_line_error(tmp_path):
    path = tmp_path / "notes.pt"
    path.write_text("not a checkpoint\n")
    with pytest.raises(CheckpointError) as error:
        checkpoint_subjects(str(path), "cpu")
    assert str(path) in one_line(error)
    torch.save({"something": 1}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError) as error:
        checkpoint_subjects(str(tmp_path / "other.pt"), "cpu")
    assert "not a ccrl training checkpoint" in one_line(error)


def test_weights_of_another_model_shape_are_a_one_line_error(tmp_path):
    run_dir = make_run(tmp_path, agent=make_agent(hidden_size=16))  # config says 32
    with pytest.raises(CheckpointError) as error:
        checkpoint_subjects(str(run_dir), "cpu")
    assert "do not fit" in one_line(error) and "size mismatch" in one_line(error)


def test_the_model_is_built_from_the_checkpoint_config(tmp_path):
    run_dir = make_run(tmp_path, agent=make_agent(hidden_size=16), model={"hidden_size": 16})
    assert len(checkpoint_subjects(str(run_dir), "cpu")) == 1


def test_the_policy_computes_in_the_checkpoint_precision(tmp_path):
    bf16_run = make_run(tmp_path, "bf16", model={"precision": "bfloat16"})
    f32_run = make_run(tmp_path, "f32")
    [bf16], [f32] = (checkpoint_subjects(str(run), "cpu") for run in (bf16_run, f32_run))
    assert bf16.make_policy(None).encoder.map_dtype is torch.bfloat16
    assert f32.make_policy(None).encoder.map_dtype is None


def test_a_checkpoint_senses_as_it_was_trained_unless_told_otherwise(tmp_path, caplog):
    sampled = make_run(tmp_path, "sampled", env={"lidar": {"model": "sampled"},
                                                 "agent_mark": "paper"})
    [subject] = checkpoint_subjects(str(sampled), "cpu")
    assert (subject.sensing.lidar.model, subject.sensing.agent_mark) == ("sampled", "paper")
    [old] = checkpoint_subjects(str(make_run(tmp_path, "old")), "cpu")  # no env keys saved
    assert (old.sensing.lidar.model, old.sensing.agent_mark) == ("exact", "centre")

    told = EvalEnvConfig(lidar=SensorOverrides(model="exact"))
    with caplog.at_level("WARNING"):
        [overridden] = checkpoint_subjects(str(sampled), "cpu", told)
    assert (overridden.sensing.lidar.model, overridden.sensing.agent_mark) == ("exact", "paper")
    assert "env.lidar.model=exact" in caplog.text and "trained with sampled" in caplog.text

    with pytest.raises(ConfigError, match="num_beams=20 does not fit"):
        checkpoint_subjects(str(sampled), "cpu", EvalEnvConfig(
            lidar=SensorOverrides(num_beams=20)))


def test_baselines_sense_with_the_given_lidar():
    env = EvalEnvConfig(lidar=SensorOverrides(model="sampled"))
    assert baseline(PolicyKind.frontier, env).sensing.lidar.model == "sampled"
    assert baseline(PolicyKind.random).sensing.lidar.model == "exact"
    metrics = evaluate_on_map(baseline(PolicyKind.frontier, env), "tiny/box", TINY, seed=0)[0]
    assert metrics["explore_rate"].min() > 0.9


def test_the_readme_snippet_loads_a_checkpoint_acts_and_renders(tmp_path, monkeypatch, capsys):
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    section = readme.split("### Use a trained policy in Python", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    checkpoint = make_run(tmp_path) / "checkpoints" / "last.pt"
    assert "outputs/ccppo/RUN/checkpoints/last.pt" in code
    snippet = tmp_path / "snippet.py"
    snippet.write_text(code.replace("outputs/ccppo/RUN/checkpoints/last.pt", str(checkpoint)))
    monkeypatch.chdir(tmp_path)
    runpy.run_path(str(snippet), run_name="__main__")
    printed = capsys.readouterr().out.split()
    assert printed[0] == "steps" and 1 <= int(printed[1]) <= 300
    assert printed[2] == "explored" and 0 < float(printed[3]) <= 1
    with Image.open(tmp_path / "final.png") as picture:
        assert picture.mode == "RGB" and min(picture.size) > 0


def test_a_released_network_senses_with_the_papers_state_unless_told_otherwise(caplog):
    [subject] = checkpoint_subjects("paper:ccppo:11", "cpu")
    assert (subject.sensing.lidar.model, subject.sensing.agent_mark) == ("sampled", "paper")
    with caplog.at_level("WARNING"):
        [told] = checkpoint_subjects("paper:ccppo:11", "cpu",
                                     EvalEnvConfig(lidar=SensorOverrides(model="exact")))
    assert (told.sensing.lidar.model, told.sensing.agent_mark) == ("exact", "paper")
    assert "paper:ccppo:11: evaluating with env.lidar.model=exact" in caplog.text
    with pytest.raises(ConfigError, match="num_beams=20 does not fit paper:ccppo:11"):
        checkpoint_subjects("paper:ccppo:11", "cpu",
                            EvalEnvConfig(lidar=SensorOverrides(num_beams=20)))


def test_an_algorithm_alone_names_its_five_released_seeds_beside_ccrls_runs(tmp_path):
    run_dir = make_run(tmp_path, "ppo", seed=11)
    subjects = checkpoint_subjects(["paper:ppo", str(run_dir)], "cpu")
    assert [(s.name, s.algorithm, s.seed, s.checkpoint) for s in subjects[:5]] == [
        (f"PPO (published) seed={seed}", "PPO (published)", seed, f"paper:ppo:{seed}")
        for seed in (1, 11, 30, 80, 90)]
    assert subjects[5].name == "ppo seed=11" and subjects[5].algorithm == "ppo"
    assert all(subject.run_dir is None for subject in subjects[:5])
    assert len(checkpoint_subjects(["paper:ppo", "paper:ppo:11"], "cpu")) == 5


EVILMOD = "import pathlib\npathlib.Path('{marker}').write_text('ran')\nX = object\n"


@pytest.mark.slow
def test_evaluating_a_checkpoint_never_imports_a_module_its_config_names(tmp_path):
    marker = tmp_path / "marker"
    (tmp_path / "evilmod.py").write_text(EVILMOD.format(marker=marker))
    run_dir = make_run(tmp_path, model={"map_encoder": "evilmod:X"})
    # python -m puts the working directory, and so evilmod.py, first on sys.path.
    done = subprocess.run(
        [sys.executable, "-m", "ccrl.cli.evaluate", f"checkpoint={run_dir}",
         "maps.test=[tiny/box]", "eval.episodes=1", "eval.max_steps=5",
         f"out_dir={tmp_path / 'out'}", f"hydra.run.dir={tmp_path / 'hydra'}"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 2, done.stderr
    error = done.stderr.strip().splitlines()
    assert len(error) == 1 and error[0].startswith("ccrl-evaluate: error: ")
    assert "model.map_encoder='evilmod:X'" in error[0]
    assert "trust_checkpoint_code=true" in error[0]
    assert not marker.exists()


@pytest.mark.parametrize("key, value", [
    ("model.map_encoder", "os:system"),
    ("model.sensor_encoder", "evilmod:X"),
    ("env.lidar.model", "this:x"),
])
def test_a_checkpoint_naming_foreign_code_is_refused_before_any_import(
        tmp_path, monkeypatch, key, value):
    marker = tmp_path / "marker"
    (tmp_path / "evilmod.py").write_text(EVILMOD.format(marker=marker))
    monkeypatch.syspath_prepend(str(tmp_path))
    group, _, name = key.rpartition(".")
    node = {name: value}
    run_dir = make_run(tmp_path, **({"model": node} if group == "model"
                                    else {"env": {"lidar": node}}))
    modules = set(sys.modules)
    with pytest.raises(CheckpointError) as error:
        checkpoint_subjects(str(run_dir), "cpu")
    assert f"{key}={value!r}" in one_line(error)
    assert "trust_checkpoint_code=true" in one_line(error)
    assert not marker.exists()
    assert not {"this", "evilmod"} & (set(sys.modules) - modules)


def test_trusted_checkpoint_code_is_imported(tmp_path, monkeypatch):
    marker = tmp_path / "marker"
    (tmp_path / "evilmod.py").write_text(EVILMOD.format(marker=marker))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "evilmod", raising=False)
    run_dir = make_run(tmp_path, model={"map_encoder": "evilmod:X"})
    with pytest.raises(TypeError):  # X is no encoder: it was imported and called
        checkpoint_subjects(str(run_dir), "cpu", trust_code=True)
    assert marker.exists()


def test_ccrl_classes_and_a_command_line_lidar_need_no_trust(tmp_path):
    run_dir = make_run(tmp_path, env={"lidar": {"model": "ccrl.env.lidar:SampledLidar"}},
                       model={"map_encoder": "ccrl.agent.models:ConvMapEncoder"})
    [subject] = checkpoint_subjects(str(run_dir), "cpu")
    assert subject.sensing.lidar.model == "ccrl.env.lidar:SampledLidar"
    foreign = make_run(tmp_path, "foreign", env={"lidar": {"model": "this:x"}})
    told = EvalEnvConfig(lidar=SensorOverrides(model="exact"))
    [subject] = checkpoint_subjects(str(foreign), "cpu", told)
    assert subject.sensing.lidar.model == "exact"

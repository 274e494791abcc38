"""``ccrl-evaluate``: batched episodes, baselines, a tiny checkpoint, files and errors."""

import csv
import json
import runpy
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from PIL import Image

from ccrl.agent.models import make_agent
from ccrl.cli.evaluate import check_overrides, main
from ccrl.env.maps import MapError
from ccrl.env.video import gif_frames
from ccrl.experiments.evaluate import (
    EpisodesConfig,
    EvalEnvConfig,
    EvalMapsConfig,
    EvaluateConfig,
    PolicyKind,
    SensorOverrides,
    baseline,
    checkpoint_subjects,
    evaluate_on_map,
    run,
    write_csv,
    write_results,
)
from ccrl.training.checkpoint import CheckpointError, save_checkpoint
from ccrl.training.config import ConfigError

TINY = EpisodesConfig(episodes=4, max_steps=25)


def make_run(root, algorithm="ccppo", seed=1, agent=None, model=None, env=None):
    """A training run directory as ccrl-train leaves it, with an untrained agent."""
    run_dir = root / f"{algorithm}_seed{seed}"
    (run_dir / ".hydra").mkdir(parents=True)
    (run_dir / ".hydra" / "config.yaml").write_text(
        yaml.safe_dump({"algorithm": {"name": algorithm}, "seed": seed}))
    (run_dir / "metrics.csv").write_text("vector_step,stage,level,level_transitions,explore_rate\n")
    config = {"algorithm": {"name": algorithm}, "seed": seed}
    if model:
        config["model"] = model
    if env:
        config["env"] = env
    save_checkpoint(run_dir / "checkpoints" / "last.pt",
                    {"agent": (agent or make_agent()).state_dict(), "config": config})
    return run_dir


def config(**overrides) -> EvaluateConfig:
    base = EvaluateConfig(maps=EvalMapsConfig(test=["tiny/box"]), eval=TINY)
    for key, value in overrides.items():
        setattr(base, key, value)
    return base


# -- episodes ------------------------------------------------------------------------------
def test_each_copy_counts_only_its_first_episode():
    metrics, rollout, _ = evaluate_on_map(baseline(PolicyKind.random), "tiny/box", TINY, seed=0)
    done = rollout["next", "done"].squeeze(-1)
    lengths = metrics["length"].astype(int)
    # Random walks collide early; after its end a copy's entries repeat its last step.
    assert (lengths < TINY.max_steps).any() and metrics["collision"].sum() > 0
    for copy, length in enumerate(lengths.tolist()):
        assert done[copy, length - 1] and not done[copy, : length - 1].any()
        assert metrics["explore_rate"][copy] == rollout["next", "explore_rate"][copy, length - 1]


@pytest.mark.slow
def test_every_policy_meets_the_same_episodes_for_one_seed():
    _, random_rollout, _ = evaluate_on_map(baseline(PolicyKind.random), "tiny/box", TINY, seed=5)
    _, frontier_rollout, _ = evaluate_on_map(baseline(PolicyKind.frontier), "tiny/box", TINY, seed=5)
    for key in ("position", "orientation"):
        assert torch.equal(random_rollout[key][:, 0], frontier_rollout[key][:, 0])


def test_the_frontier_baseline_explores_a_tiny_map_without_collisions():
    metrics = evaluate_on_map(baseline(PolicyKind.frontier), "tiny/box",
                              EpisodesConfig(episodes=4, max_steps=100), seed=0)[0]
    assert (metrics["explore_rate"] == 1.0).all()
    assert (metrics["collision"] == 0).all()
    assert (metrics["steps_90"] <= metrics["steps_95"]).all()
    assert (metrics["steps_95"] <= metrics["steps_99"]).all()


def test_greedy_actions_repeat_and_sampled_ones_follow_the_seed(tmp_path):
    subject = checkpoint_subjects(str(make_run(tmp_path)), "cpu")[0]
    greedy = EpisodesConfig(episodes=3, max_steps=10, greedy=True)
    rollout = evaluate_on_map(subject, "tiny/box", greedy, seed=1)[1]
    policy = subject.make_policy(None)
    with torch.no_grad():
        logits = policy.actor(policy.encoder(rollout["map_obs"], rollout["aux_obs"]))
    # Greedy means the most likely action at every step, not a seeded sample.
    assert torch.equal(rollout["action"], logits.argmax(-1))
    sampled = EpisodesConfig(episodes=3, max_steps=10)
    a = evaluate_on_map(subject, "tiny/box", sampled, seed=2)[1]["action"]
    b = evaluate_on_map(subject, "tiny/box", sampled, seed=2)[1]["action"]
    assert torch.equal(a, b)


# -- a tiny checkpoint ---------------------------------------------------------------------
def test_evaluating_a_training_run_writes_into_the_run_directory(tmp_path, capsys):
    run_dir = make_run(tmp_path / "sweep")
    out = tmp_path / "hydra_out"
    results = run(config(checkpoint=str(run_dir)), out)
    assert [row["policy"] for row in results] == ["ccppo seed=1"]
    for directory in (run_dir, out):
        with (directory / "evaluation.csv").open() as file:
            rows = list(csv.DictReader(file))
        assert len(rows) == 1 and rows[0]["map"] == "tiny/box"
        for column in ("policy", "map", "explore_rate_mean", "explore_rate_std",
                       "steps_95_mean", "steps_95_std", "reached_95"):
            assert column in rows[0]
        summary = json.loads((directory / "evaluation.json").read_text())
        assert summary[0]["episodes"] == TINY.episodes
        with (directory / "evaluation_episodes.csv").open() as file:
            assert len(list(csv.DictReader(file))) == TINY.episodes
    assert "ccppo seed=1" in capsys.readouterr().out


def test_a_sweep_directory_evaluates_every_run(tmp_path):
    sweep = tmp_path / "sweep"
    for algorithm in ("ccppo", "ppo"):
        make_run(sweep, algorithm)
    results = run(config(checkpoint=str(sweep)), tmp_path / "out")
    assert sorted(row["policy"] for row in results) == ["ccppo seed=1", "ppo seed=1"]
    assert (sweep / "ppo_seed1" / "evaluation.csv").is_file()


def test_results_merge_by_policy_and_map(tmp_path):
    def rows(policy, value):
        return [{"policy": policy, "algorithm": policy, "seed": "", "checkpoint": "",
                 "map": "m", "eval_seed": 0, "episodes": 1, "explore_rate_mean": value}]

    write_results(tmp_path, rows("frontier", 0.5), [])
    write_results(tmp_path, rows("random", 0.1), [])
    write_results(tmp_path, rows("frontier", 0.9), [])
    summary = {row["policy"]: row["explore_rate_mean"]
               for row in json.loads((tmp_path / "evaluation.json").read_text())}
    assert summary == {"frontier": 0.9, "random": 0.1}


def test_two_runs_whose_policies_share_a_name_keep_their_rows_side_by_side(tmp_path):
    def rows(checkpoint, value):
        return [{"policy": "ccppo seed=1", "algorithm": "ccppo", "seed": 1,
                 "checkpoint": checkpoint, "map": "m", "eval_seed": 0, "episodes": 1,
                 "explore_rate_mean": value}]

    write_results(tmp_path, rows("a/last.pt", 0.5), rows("a/last.pt", 0.5))
    write_results(tmp_path, rows("b/last.pt", 0.7), rows("b/last.pt", 0.7))
    write_results(tmp_path, rows("a/last.pt", 0.6), rows("a/last.pt", 0.6))  # a again
    for name in ("evaluation.csv", "evaluation_episodes.csv"):
        with (tmp_path / name).open() as file:
            kept = {row["checkpoint"]: float(row["explore_rate_mean"])
                    for row in csv.DictReader(file)}
        assert kept == {"b/last.pt": 0.7, "a/last.pt": 0.6}



#: A process that merges ``count`` results of its own policy into ``out_dir``, one at a time.
_MERGER = """
import sys
from pathlib import Path
from ccrl.experiments.evaluate import write_results
out_dir, name, count = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
sys.stdin.readline()  # both start together
for i in range(count):
    row = {"policy": f"{name}{i}", "algorithm": name, "seed": "", "checkpoint": "",
           "map": "m", "eval_seed": 0, "episodes": 1, "explore_rate_mean": 0.5}
    write_results(out_dir, [row], [row])
"""


@pytest.mark.slow
def test_evaluations_writing_into_one_out_dir_at_once_keep_each_others_rows(tmp_path):
    count = 40
    mergers = [subprocess.Popen([sys.executable, "-c", _MERGER, str(tmp_path), name,
                                 str(count)], stdin=subprocess.PIPE, text=True)
               for name in ("a", "b")]
    for merger in mergers:
        merger.stdin.write("go\n")
        merger.stdin.flush()
    for merger in mergers:
        merger.stdin.close()
        assert merger.wait(timeout=300) == 0
    expected = {f"{name}{i}" for name in ("a", "b") for i in range(count)}
    for name in ("evaluation.csv", "evaluation_episodes.csv"):
        with (tmp_path / name).open() as file:
            assert {row["policy"] for row in csv.DictReader(file)} == expected, name
    assert {row["policy"] for row in json.loads((tmp_path / "evaluation.json").read_text())
            } == expected


# -- errors ---------------------------------------------------------------------------------
def one_line(error) -> str:
    message = str(error.value)
    assert "\n" not in message
    return message


def _files(directory):
    return {name: (directory / name).read_bytes()
            for name in ("evaluation.csv", "evaluation.json", "evaluation_episodes.csv")}


def test_a_run_keeps_its_evaluation_when_another_test_is_run_on_it(tmp_path, caplog):
    run_dir = make_run(tmp_path / "sweep")
    run(config(checkpoint=str(run_dir)), tmp_path / "first")
    kept = _files(run_dir)
    # Another episode seed is another test set: its rows go to its out_dir only.
    run(config(checkpoint=str(run_dir), seed=1), tmp_path / "second")
    assert _files(run_dir) == kept
    assert "left as it was" in caplog.text and str(run_dir) in caplog.text
    with (tmp_path / "second" / "evaluation.csv").open() as file:
        assert [row["eval_seed"] for row in csv.DictReader(file)] == ["1"]
    # The same test again replaces its own rows, as before.
    run(config(checkpoint=str(run_dir)), tmp_path / "third")
    with (run_dir / "evaluation_episodes.csv").open() as file:
        assert len(list(csv.DictReader(file))) == TINY.episodes


def test_an_out_dir_that_cannot_be_written_is_a_one_line_error_before_any_episode(tmp_path):
    (tmp_path / "taken").write_text("a file where the directory belongs\n")
    with pytest.raises(ConfigError) as error:
        run(config(policy=PolicyKind.frontier), tmp_path / "taken" / "out")
    assert one_line(error).startswith(f"out_dir: cannot write in {tmp_path / 'taken' / 'out'}")


def test_an_out_dir_holding_another_test_is_a_one_line_error_before_any_episode(tmp_path):
    out = tmp_path / "out"
    run(config(policy=PolicyKind.frontier), out)
    kept = _files(out)
    for other in ({"eval": EpisodesConfig(episodes=2, max_steps=25)},
                  {"env": EvalEnvConfig(lidar=SensorOverrides(range_noise=0.05))}):
        with pytest.raises(ConfigError, match="another test") as error:
            run(config(policy=PolicyKind.frontier, **other), out)
        message = str(error.value)
        assert "\n" not in message and message.startswith("out_dir:")
        assert str(out / "evaluation.csv") in message
        assert _files(out) == kept


def test_rows_written_before_rows_named_their_test_count_their_seed_and_episodes(tmp_path):
    out = tmp_path / "out"
    run(config(policy=PolicyKind.frontier), out)
    for name in ("evaluation.csv", "evaluation_episodes.csv"):  # as older ccrl wrote them
        with (out / name).open() as file:
            rows = list(csv.DictReader(file))
        write_csv(
            out / name, [{k: v for k, v in row.items() if k != "protocol"} for row in rows])
    with pytest.raises(ConfigError, match="seed=0 episodes=4"):
        run(config(policy=PolicyKind.frontier, seed=1), out)
    run(config(policy=PolicyKind.frontier), out)  # seed 0 and 4 episodes: the same test
    with (out / "evaluation.csv").open() as file:
        assert all(row["protocol"] for row in csv.DictReader(file))
    # A row that records neither its seed nor its episode count is replaced, as before.
    write_csv(out / "evaluation.csv", [{"policy": "frontier", "checkpoint": "",
                                        "map": "tiny/box", "explore_rate_mean": 0.5}])
    run(config(policy=PolicyKind.frontier, seed=1), out)
    with (out / "evaluation.csv").open() as file:
        assert [row["eval_seed"] for row in csv.DictReader(file)] == ["1"]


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


@pytest.mark.parametrize("override, key", [
    ("foo=1", "foo"),
    ("eval.episodes=abc", "eval.episodes"),
    ("policy=greedy", "policy"),
    ("eval.episodes=0", "eval.episodes"),
    ("eval.success_threshold=1.5", "eval.success_threshold"),
    ("video=abc", "video"),
])
def test_bad_keys_and_values_are_one_line_errors_naming_the_key(override, key):
    with pytest.raises(ConfigError) as error:
        check_overrides(["policy=frontier", override])
    assert one_line(error).startswith(key) or f" {key}" in one_line(error)


@pytest.mark.parametrize("override, message", [
    ("video=-1", "video must be >= 0, got -1"),
    ("video=5", "video=5 exceeds eval.episodes=4: a video is one of the evaluation's episodes"),
])
def test_a_video_count_out_of_range_is_a_one_line_error(override, message):
    with pytest.raises(ConfigError) as error:
        check_overrides(["policy=frontier", "eval.episodes=4", override])
    assert one_line(error) == message


@pytest.mark.parametrize("sweep, key", [
    (["policy=frontier,greedy"], "policy"),
    (["policy=frontier", "eval.episodes=5,0"], "eval.episodes"),
    (["policy=random,checkpoint"], "checkpoint"),
])
def test_an_evaluation_sweep_that_one_job_could_not_start_is_refused_in_one_line(sweep, key):
    with pytest.raises(ConfigError) as error:
        check_overrides(["-m", "hydra/launcher=parallel", *sweep])
    assert one_line(error).startswith(key)


def test_a_good_evaluation_sweep_passes_the_check():
    check_overrides(["-m", "policy=frontier,random", "eval.episodes=5,20",
                     "hydra.sweep.dir=somewhere"])


def test_the_checkpoint_policy_needs_a_checkpoint():
    with pytest.raises(ConfigError) as error:
        check_overrides([])
    assert "checkpoint" in one_line(error)


def test_the_command_runs_a_baseline_and_writes_its_files(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [
        "ccrl-evaluate", "policy=frontier", "maps.test=[tiny/box]", "eval.episodes=2",
        "eval.max_steps=30", f"hydra.run.dir={tmp_path / 'run'}"])
    main()
    assert (tmp_path / "run" / "evaluation.csv").is_file()
    assert "frontier" in capsys.readouterr().out


def test_video_writes_the_first_episodes_of_each_map_as_gifs_beside_unchanged_results(
        tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    common = ["ccrl-evaluate", "policy=random", "maps.test=[tiny/box,tiny/corridor]",
              "eval.episodes=3", "eval.max_steps=15"]
    for name, extra in (("plain", []), ("videos", ["video=2"])):
        monkeypatch.setattr(sys, "argv", [*common, *extra, f"hydra.run.dir={tmp_path / name}"])
        main()
    plain, videos = tmp_path / "plain", tmp_path / "videos"
    assert (plain / "evaluation_episodes.csv").read_text() == \
        (videos / "evaluation_episodes.csv").read_text()
    assert not (plain / "videos").exists()
    gifs = sorted(path.name for path in (videos / "videos").iterdir())
    assert gifs == [f"random__tiny_{name}__{episode}.gif"
                    for name in ("box", "corridor") for episode in (0, 1)]
    with (videos / "evaluation_episodes.csv").open() as file:
        for row in csv.DictReader(file):
            name = f"random__{row['map'].replace('/', '_')}__{row['episode']}.gif"
            path = videos / "videos" / name
            if int(row["episode"]) < 2:
                assert len(gif_frames(path)) == int(float(row["length"])) + 1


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


def _refused_command(tmp_path, monkeypatch, capsys, checkpoint) -> str:
    """The error text of ``ccrl-evaluate checkpoint=...``, which must exit 2."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["ccrl-evaluate", f"checkpoint={checkpoint}",
                                      f"hydra.run.dir={tmp_path / 'run'}"])
    with pytest.raises(SystemExit) as exit_:
        main()
    assert exit_.value.code == 2
    return capsys.readouterr().err


def test_the_command_reports_a_missing_checkpoint_in_one_line(tmp_path, monkeypatch, capsys):
    error = _refused_command(tmp_path, monkeypatch, capsys, tmp_path / "x.pt")
    assert error.count("\n") == 1 and str(tmp_path / "x.pt") in error


def test_a_checkpoint_with_nan_weights_is_refused_with_one_line(tmp_path):
    agent = make_agent()
    with torch.no_grad():
        next(agent.parameters()).fill_(float("nan"))
    run_dir = make_run(tmp_path, agent=agent)
    for greedy in (False, True):
        with pytest.raises(CheckpointError, match="NaN or inf") as error:
            run(config(checkpoint=str(run_dir),
                       eval=EpisodesConfig(episodes=2, max_steps=5, greedy=greedy)), tmp_path)
        assert "\n" not in str(error.value)
    assert not (tmp_path / "evaluation.csv").exists()


def test_a_bad_map_anywhere_in_the_list_fails_before_any_evaluation(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("###\n#x#\n###\n")
    with pytest.raises(MapError, match="bad.txt"):
        run(config(policy=PolicyKind.random,
                   maps=EvalMapsConfig(test=["tiny/box", "tiny/corridor", str(bad)])), tmp_path)
    assert not (tmp_path / "evaluation.csv").exists()


def test_help_lists_every_key_with_its_description_and_only_the_groups_it_takes(
        monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["ccrl-evaluate", "--help"])
    with pytest.raises(SystemExit) as exit_:
        main()
    assert exit_.value.code in (0, None)
    text = capsys.readouterr().out
    assert "eval.episodes=20" in text and "one episode each" in text
    assert "env.lidar.model=null" in text and "preset: none, paper" in text
    assert "algorithm" not in text


# -- the authors' released networks (checkpoint=paper:...) ---------------------------------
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


def test_a_released_network_writes_rows_labelled_published_beside_a_run_of_the_same_seed(
        tmp_path, capsys):
    out = tmp_path / "out"
    tiny = EpisodesConfig(episodes=1, max_steps=25)
    run(config(checkpoint=str(make_run(tmp_path, "ccppo", seed=1)), eval=tiny), out)
    run(config(checkpoint="paper:ccppo:1", eval=tiny), out)
    with (out / "evaluation.csv").open() as file:
        rows = {row["algorithm"]: row for row in csv.DictReader(file)}
    assert set(rows) == {"ccppo", "CCPPO (published)"}
    published = rows["CCPPO (published)"]
    assert (published["policy"], published["seed"], published["checkpoint"], published["map"]) \
        == ("CCPPO (published) seed=1", "1", "paper:ccppo:1", "tiny/box")
    with (out / "evaluation_episodes.csv").open() as file:
        episodes = [row for row in csv.DictReader(file) if row["algorithm"] == "CCPPO (published)"]
    assert len(episodes) == 1 and episodes[0]["policy"] == "CCPPO (published) seed=1"
    assert "CCPPO (published) seed=1" in capsys.readouterr().out


@pytest.mark.parametrize("spec, choices", [
    ("paper:bogus", "choose paper:ccppo, paper:cppo, paper:ppo"),
    ("paper:ccppo:12", "the seeds are 1, 11, 30, 80, 90"),
    ("[paper:ppo,paper:cppo:2]", "the seeds are 1, 11, 30, 80, 90"),
])
def test_a_spec_naming_no_released_network_is_a_one_line_error_before_any_episode(
        spec, choices, tmp_path, monkeypatch, capsys):
    error = _refused_command(tmp_path, monkeypatch, capsys, spec)
    assert error.startswith("ccrl-evaluate: error: checkpoint=paper:") and error.count("\n") == 1
    assert choices in error
    assert not (tmp_path / "run").exists()


# -- checkpoints are data ------------------------------------------------------------------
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

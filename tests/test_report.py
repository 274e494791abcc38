"""``ccrl-report`` on a tiny synthetic sweep: Table I numbers, and every file written."""

import csv
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from ccrl.agent.learner import learner_node
from ccrl.agent.models import make_agent
from ccrl.cli.report import main
from ccrl.env.video import write_episode_videos
from ccrl.experiments.evaluate import run as evaluate
from ccrl.experiments.evaluation_config import (
    EpisodesConfig,
    EvalMapsConfig,
    EvaluateConfig,
)
from ccrl.experiments.report import (
    default_mapping_maps,
    find_episodes,
    find_runs,
    plot_generalization,
    plot_training_curves,
    sample_efficiency,
)
from ccrl.experiments.results_store import write_results
from ccrl.training.checkpoint import save_checkpoint

METRIC_COLUMNS = ("vector_step", "transitions", "stage", "level", "map", "level_transitions",
                  "explore_rate", "return", "episode_steps")
COPIES, EVERY = 4, 1000


def simulated_rows(algorithm: str, seed: int, num_levels: int, max_steps: int) -> list[dict]:
    """metrics.csv rows of a made-up run that follows ccrl-train's curriculum rules:
    stage switch when the mean of the last 10 evaluations of the newest level >= 0.95,
    per-level transition counters from the moment the level joins."""
    rng = np.random.default_rng(seed)
    stage = 1 if algorithm != "ppo" else num_levels
    transitions = [0] * num_levels
    history: list[list[float]] = [[] for _ in range(num_levels)]
    rows, total = [], 0
    for step in range(EVERY, max_steps + 1, EVERY):
        if algorithm == "cppo":
            trained = {stage - 1: COPIES * stage}
        else:
            trained = {level: COPIES for level in range(stage)}
        for level, copies in trained.items():
            transitions[level] += copies * EVERY
            total += copies * EVERY
        for level in range(stage):
            rate = 1 - 0.7 * math.exp(-transitions[level] / (15_000 * (level + 1)))
            rate = float(np.clip(rate + rng.normal(0, 0.02), 0, 1))
            history[level].append(rate)
            rows.append({"vector_step": step, "transitions": total, "stage": stage if
                         algorithm != "ppo" else 1, "level": level + 1,
                         "map": f"train/l{level + 1}", "level_transitions": transitions[level],
                         "explore_rate": round(rate, 6), "return": 1.0, "episode_steps": 300})
        if algorithm != "ppo" and stage < num_levels and np.mean(history[stage - 1][-10:]) >= 0.95:
            stage += 1
    return rows


def make_run(root: Path, algorithm: str, seed: int, num_levels: int = 2,
             max_steps: int = 60_000, checkpoint: bool = False, name: str | None = None,
             **config) -> Path:
    """A run directory as ccrl-train writes it; ``config`` adds keys to its config
    (``loss={"drac_coeff": 0.0}``), which goes into its checkpoint too."""
    run = root / (name or f"{algorithm}_seed{seed}")
    (run / ".hydra").mkdir(parents=True)
    config = {"algorithm": {"name": algorithm, "schedule": "x"}, "seed": seed, **config}
    (run / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    with (run / "metrics.csv").open("w", newline="") as file:
        writer = csv.DictWriter(file, METRIC_COLUMNS)
        writer.writeheader()
        writer.writerows(simulated_rows(algorithm, seed, num_levels, max_steps))
    if checkpoint:
        save_checkpoint(run / "checkpoints" / "last.pt",
                        {"agent": make_agent().state_dict(), "config": config})
    return run


def fake_evaluation(directory: Path, algorithm: str, seed, maps=("test/a", "test/b"),
                    checkpoint: str = "") -> None:
    """Evaluation files as ccrl-evaluate writes them, with made-up episodes."""
    policy = f"{algorithm} seed={seed}" if seed != "" else algorithm
    episodes = [
        {"policy": policy, "algorithm": algorithm, "seed": seed, "checkpoint": checkpoint, "map": m,
         "eval_seed": 0, "episode": e, "explore_rate": 0.9 + 0.01 * e,
         "steps_90": 100.0, "steps_95": 150.0 + e if e else float("nan"),
         "steps_99": float("nan"), "path_length": 80.0, "collision": 0.0, "length": 300.0}
        for m in maps for e in range(3)
    ]
    results = [{"policy": policy, "algorithm": algorithm, "seed": seed, "checkpoint": checkpoint,
                "map": m, "eval_seed": 0, "episodes": 3} for m in maps]
    write_results(directory, results, episodes)


@pytest.fixture
def sweep(tmp_path):
    for algorithm in ("ccppo", "ppo"):
        for seed in (1, 11):
            run = make_run(tmp_path, algorithm, seed, checkpoint=(algorithm, seed) == ("ccppo", 1))
            fake_evaluation(run, algorithm, seed)
    fake_evaluation(tmp_path / "baselines", "frontier", "")
    return tmp_path


def test_runs_are_found_with_algorithm_seed_and_stage_switches(sweep):
    runs = find_runs(sweep)
    assert [(run.algorithm, run.seed) for run in runs] == [
        ("ccppo", 1), ("ccppo", 11), ("ppo", 1), ("ppo", 11)]
    assert len(runs[0].switches) == 1  # two levels: one switch
    assert runs[2].switches == []  # no curriculum


def test_table_one_takes_the_level_transitions_at_the_first_ema_crossing(sweep):
    runs = find_runs(sweep)
    table = {(row["algorithm"], row["level"]): row for row in sample_efficiency(runs)}
    for run in runs:
        for level, curve in run.levels.items():
            smoothed = curve.explore_rate.copy()
            for i in range(1, len(smoothed)):
                smoothed[i] = 0.9 * smoothed[i - 1] + 0.1 * curve.explore_rate[i]
            hits = np.flatnonzero(smoothed >= 0.95)
            expected = curve.level_transitions[hits[0]] if hits.size else math.nan
            assert f"{run.seed}:{expected:g}" in table[(run.algorithm, level)]["per_seed"]
    row = table[("ccppo", 1)]
    assert row["runs"] == 2
    # The bias-corrected EMA: from 0, divided by 1 - 0.9^n after n evaluations.
    for algorithm in ("ccppo", "ppo"):
        reached = []
        for run in (run for run in runs if run.algorithm == algorithm):
            curve, running = run.levels[1], 0.0
            for n, rate in enumerate(curve.explore_rate, start=1):
                running = 0.9 * running + 0.1 * rate
                if running / (1 - 0.9 ** n) >= 0.95:
                    reached.append(curve.level_transitions[n - 1])
                    break
        row = table[(algorithm, 1)]
        assert row["debiased_reached"] == len(reached)
        if reached:
            assert row["debiased_transitions_mean"] == pytest.approx(np.mean(reached))


def test_a_level_never_reached_is_counted_and_shown(tmp_path):
    make_run(tmp_path, "ccppo", 1, max_steps=5_000)  # far too short to reach 0.95
    assert main([str(tmp_path), "--no-mapping"]) == 0
    row = sample_efficiency(find_runs(tmp_path))[0]
    assert row["reached"] == 0 and row["runs"] == 1 and math.isnan(row["transitions_mean"])
    assert "never (0/1)" in (tmp_path / "report" / "sample_efficiency.md").read_text()


@pytest.mark.slow
def test_the_table_shows_where_runs_that_stopped_short_stood(tmp_path):
    make_run(tmp_path, "ccppo", 1, max_steps=5_000)
    assert main([str(tmp_path), "--no-mapping"]) == 0
    [run] = find_runs(tmp_path)
    curve = run.levels[1]
    smoothed = curve.explore_rate[0]
    for rate in curve.explore_rate[1:]:
        smoothed = 0.9 * smoothed + 0.1 * rate
    [row] = sample_efficiency([run])
    assert row["final_ema_mean"] == pytest.approx(smoothed)
    assert row["trained_transitions_mean"] == curve.level_transitions[-1] == 20_000
    text = (tmp_path / "report" / "sample_efficiency.md").read_text()
    # One run: no spread to show, so no "+- 0.00" that would read as runs that agree.
    assert f"| {smoothed:.2f} after 20 (1/1) |" in text.split("Where the runs stopped")[1]


@pytest.mark.slow
def test_the_generalisation_table_pools_the_episodes_of_all_seeds(sweep):
    assert main([str(sweep), "--no-mapping"]) == 0
    with (sweep / "report" / "generalization.csv").open(newline="") as file:
        rows = {(r["algorithm"], r["map"]): r for r in csv.DictReader(file)}
    assert set(rows) == {(a, m) for a in ("ccppo", "ppo", "frontier") for m in ("test/a", "test/b")}
    ccppo = rows[("ccppo", "test/a")]
    # two seeds x three made-up episodes: rates 0.90, 0.91, 0.92 each; steps_95 NaN, 151, 152
    assert (int(ccppo["seeds"]), int(ccppo["episodes"]), int(ccppo["reached_95"])) == (2, 6, 4)
    assert float(ccppo["explore_rate_mean"]) == pytest.approx(0.91)
    assert float(ccppo["steps_95_mean"]) == pytest.approx(151.5)
    text = (sweep / "report" / "generalization.md").read_text()
    assert "| a | CCPPO | 2 | 0.910 +- 0.008 | 151.5 +- 0.5 (4/6) |" in text
    assert "| a | Frontier | - |" in text


def test_episodes_found_twice_count_once(sweep):
    before = len(find_episodes(sweep))
    fake_evaluation(sweep / "combined", "ccppo", 1)  # the same episodes in a second file
    assert len(find_episodes(sweep)) == before


@pytest.mark.slow
def test_report_writes_every_file(sweep, capsys):
    assert main([str(sweep), "--maps", "tiny/box", "--max-steps", "20"]) == 0
    out = sweep / "report"
    for name in ("sample_efficiency.md", "sample_efficiency.csv", "training_curves.png",
                 "generalization.md", "generalization.csv", "generalization.png",
                 "claims.md", "claims.csv", "mapping_box.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    table = (out / "sample_efficiency.md").read_text()
    assert "| CCPPO |" in table and "| PPO |" in table
    claims = (out / "claims.md").read_text()
    assert "| Table I | transitions to EMA 0.95 | L2 (l2) | CCPPO " in claims
    assert "| Fig. 5 | final exploration rate | test/ (2 maps) | CCPPO " in claims
    assert str(out / "mapping_box.png") in capsys.readouterr().out


def test_the_report_links_the_episode_videos_of_an_evaluation(sweep, capsys):
    frames = np.zeros((2, 4, 4, 3), dtype=np.uint8)
    write_episode_videos(sweep / "baselines", "frontier", "tiny/box", [frames])
    assert main([str(sweep), "--no-mapping"]) == 0
    index = (sweep / "report" / "videos.md").read_text()
    assert "(../baselines/videos/frontier__tiny_box__0.gif)" in index
    assert str(sweep / "report" / "videos.md") in capsys.readouterr().out


@pytest.mark.slow
def test_mapping_can_draw_a_baseline(sweep):
    assert main([str(sweep), "--mapping-policy", "frontier", "--maps", "tiny/corridor",
                 "--max-steps", "30"]) == 0
    assert (sweep / "report" / "mapping_corridor.png").is_file()


def test_a_directory_without_runs_is_a_one_line_error(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and str(tmp_path) in error


@pytest.mark.slow
def test_a_run_with_an_empty_metrics_file_is_skipped_with_a_warning(sweep, caplog):
    crashed = sweep / "ccppo_seed99"
    crashed.mkdir()
    (crashed / "metrics.csv").write_text(",".join(METRIC_COLUMNS) + "\n")
    runs = find_runs(sweep)
    assert crashed not in [run.path for run in runs] and runs
    assert "ccppo_seed99" in caplog.text and "left out" in caplog.text
    assert main([str(sweep), "--no-mapping"]) == 0


def test_only_the_sweeps_own_evaluation_maps_make_the_generalisation_figure(sweep):
    fake_evaluation(sweep, "ccppo", 1)  # the sweep's evaluation: test/a and test/b
    fake_evaluation(sweep / "ccppo_seed1" / "side", "ccppo", 1, maps=("tiny/box",))
    assert {row["map"] for row in find_episodes(sweep)} == {"test/a", "test/b"}
    assert {row["map"] for row in find_episodes(sweep, ["tiny/box"])} == {"tiny/box"}


# -- which runs are seeds of one experiment ------------------------------------------------
def test_runs_that_differ_in_more_than_the_seed_are_groups_named_by_the_difference(tmp_path):
    for seed in (1, 11):
        for drac in (0.0, 0.1):
            make_run(tmp_path, "ccppo", seed, name=f"drac{drac}_seed{seed}",
                     loss={"drac_coeff": drac})
    make_run(tmp_path, "ppo", 1, loss={"drac_coeff": 0.1})
    runs = find_runs(tmp_path)
    assert [(run.group, run.seed) for run in runs] == [
        ("ccppo algorithm.learner.drac_coeff=0.0", 1), ("ccppo algorithm.learner.drac_coeff=0.0", 11),
        ("ccppo algorithm.learner.drac_coeff=0.1", 1), ("ccppo algorithm.learner.drac_coeff=0.1", 11), ("ppo", 1)]
    assert main([str(tmp_path), "--no-mapping"]) == 0
    table = (tmp_path / "report" / "sample_efficiency.md").read_text()
    assert "| CCPPO algorithm.learner.drac_coeff=0.0 | " in table and "| CCPPO algorithm.learner.drac_coeff=0.1 | " in table
    assert "| PPO | " in table
    with (tmp_path / "report" / "sample_efficiency.csv").open(newline="") as file:
        assert {row["runs"] for row in csv.DictReader(file) if row["algorithm"] != "ppo"} == {"2"}


def test_a_learner_of_ccrls_config_groups_is_named_by_its_option_another_by_its_target(
        tmp_path):
    for name, target in (("one", "ccrl.agent.ppo.PPODrAC"), ("team", "ccrl.agent.mappo.MAPPO"),
                         ("mine", "my_module.MyLearner")):
        config_file = make_run(tmp_path, "ccppo", 1, name=f"{name}_seed1") / ".hydra" / "config.yaml"
        config = yaml.safe_load(config_file.read_text())
        # a run writes every key of its learner; MyLearner here has PPO + DrAC's
        config["algorithm"]["learner"] = {**learner_node({"_target_": "ccrl.agent.ppo.PPODrAC"}),
                                          "_target_": target}
        config_file.write_text(yaml.safe_dump(config))
    assert sorted(run.group for run in find_runs(tmp_path)) == [
        "ccppo algorithm.learner._target_=my_module.MyLearner",
        "ccppo algorithm/learner=mappo", "ccppo algorithm/learner=ppo"]
    assert main([str(tmp_path), "--no-mapping"]) == 0
    assert "| CCPPO algorithm/learner=mappo | " in (
        tmp_path / "report" / "sample_efficiency.md").read_text()


def test_a_report_over_mixed_runs_keeps_experiments_apart_and_leaves_out_the_copy(
        tmp_path, caplog):
    """A run, the copy a resume= made of it (stopped earlier), and a run on other maps:
    the same seed three times, two experiments."""
    original = make_run(tmp_path / "train", "ccppo", 1, checkpoint=True,
                        maps={"train": ["train/l1", "train/l2"]})
    copy = make_run(tmp_path / "resumed", "ccppo", 1, checkpoint=True, max_steps=30_000,
                    maps={"train": ["train/l1", "train/l2"]})
    paper = make_run(tmp_path / "paper", "ccppo", 1, checkpoint=True,
                     maps={"train": ["paper/l1", "paper/l2"]})
    for run in (original, copy, paper):  # evaluated from another checkout of the sweep
        fake_evaluation(run, "ccppo", 1, checkpoint=str(
            Path("/elsewhere") / run.relative_to(tmp_path) / "checkpoints" / "last.pt"))
    runs = find_runs(tmp_path)
    assert sorted((run.group, run.path) for run in runs) == [
        ("ccppo maps.train=[paper/l1,paper/l2]", paper),
        ("ccppo maps.train=[train/l1,train/l2]", original)]
    assert str(copy) in caplog.text and "duplicate" in caplog.text
    assert main([str(tmp_path), "--no-mapping"]) == 0
    listing = (tmp_path / "report" / "runs.md").read_text()
    assert "| resumed/ccppo_seed1 | a duplicate of " in listing
    with (tmp_path / "report" / "generalization.csv").open(newline="") as file:
        rows = list(csv.DictReader(file))
    # each group's own episodes (3 per map), none of the copy's
    assert {(row["algorithm"], row["episodes"]) for row in rows} == {
        ("ccppo maps.train=[paper/l1,paper/l2]", "3"),
        ("ccppo maps.train=[train/l1,train/l2]", "3")}


def test_the_config_comes_from_the_checkpoint_not_from_a_rewritten_hydra_config(tmp_path):
    run = make_run(tmp_path, "ccppo", 1, checkpoint=True)
    # what a refused `seed=2 resume=RUN` leaves behind
    (run / ".hydra" / "config.yaml").write_text(
        yaml.safe_dump({"algorithm": {"name": "ppo", "schedule": "x"}, "seed": 2}))
    [found] = find_runs(tmp_path)
    assert (found.algorithm, found.seed) == ("ccppo", 1)


def test_a_run_without_a_checkpoint_reads_its_hydra_config_with_a_warning(tmp_path, caplog):
    run = make_run(tmp_path, "ccppo", 1)
    [found] = find_runs(tmp_path)
    assert (found.algorithm, found.seed) == ("ccppo", 1)
    assert f"{run}: no readable checkpoint" in caplog.text
    assert str(run / ".hydra" / "config.yaml") in caplog.text


def test_runs_without_an_evaluation_are_listed(sweep):
    crashed = sweep / "ccppo_seed99"
    crashed.mkdir()
    (crashed / "metrics.csv").write_text(",".join(METRIC_COLUMNS) + "\n")
    assert main([str(sweep), "--no-mapping"]) == 0
    assert "| ccppo_seed99 | no evaluation in its metrics.csv |" in (
        sweep / "report" / "runs.md").read_text()


# -- bad input ------------------------------------------------------------------------------
@pytest.mark.parametrize("option, value", [("--tau", "2"), ("--tau", "nan"), ("--tau", "1"),
                                           ("--threshold", "-1"), ("--threshold", "nan"),
                                           ("--max-steps", "0")])
def test_an_option_out_of_range_is_a_one_line_error(sweep, capsys, option, value):
    assert main([str(sweep), "--no-mapping", option, value]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and error.startswith(f"ccrl-report: error: {option} must be")
    assert not (sweep / "report").exists()


def test_a_cut_short_last_row_of_metrics_is_ignored_with_a_warning(tmp_path, caplog):
    run = make_run(tmp_path, "ccppo", 1)
    [before] = find_runs(tmp_path)
    with (run / "metrics.csv").open("a") as file:
        file.write("61000,2440")  # a writer killed mid-row: no line end
    [after] = find_runs(tmp_path)
    assert after.transitions == before.transitions
    assert all(np.array_equal(after.levels[level].explore_rate, curve.explore_rate)
               for level, curve in before.levels.items())
    lines = len((run / "metrics.csv").read_text().splitlines())
    assert f"{run / 'metrics.csv'}: line {lines} is cut short" in caplog.text
    assert main([str(tmp_path), "--no-mapping"]) == 0


def test_a_broken_hydra_config_leaves_its_run_out_with_a_warning(sweep, caplog, capsys):
    broken = make_run(sweep, "cppo", 1)
    (broken / ".hydra" / "config.yaml").write_text("algorithm: [ccppo\n")
    assert broken not in [run.path for run in find_runs(sweep)]
    assert f"{broken / '.hydra' / 'config.yaml'}: not a readable config" in caplog.text
    assert main([str(sweep), "--no-mapping"]) == 0
    assert "| CCPPO |" in (sweep / "report" / "sample_efficiency.md").read_text()


# -- figures --------------------------------------------------------------------------------
def test_one_seed_that_reached_a_level_is_shown_without_a_spread(tmp_path):
    make_run(tmp_path, "ccppo", 1)
    make_run(tmp_path, "ccppo", 11, max_steps=5_000)  # too short to reach
    assert main([str(tmp_path), "--no-mapping"]) == 0
    table = (tmp_path / "report" / "sample_efficiency.md").read_text()
    [row] = [row for row in sample_efficiency(find_runs(tmp_path)) if row["level"] == 1]
    assert row["reached"] == 1 and math.isnan(row["transitions_std"])
    assert f"| {row['transitions_mean'] / 1e3:.1f} (1/2) |" in table


def test_fig5_draws_a_map_no_episode_reached_as_not_reached(tmp_path):
    fake_evaluation(tmp_path / "a", "ccppo", 1)
    fake_evaluation(tmp_path / "b", "ppo", 1)
    episodes = [{**row, "steps_95": "nan"} if row["algorithm"] == "ppo" and row["map"] == "test/a"
                else row for row in find_episodes(tmp_path)]
    figure = plot_generalization(episodes, tmp_path / "fig5.png")
    steps_ax = figure.axes[1]
    assert [text.get_text() for text in steps_ax.texts].count("not reached (0/3)") == 1
    hatched = [patch for patch in steps_ax.patches if patch.get_hatch()]
    assert len(hatched) == 1 and hatched[0].get_height() > 0


def test_fig4a_panels_share_one_x_axis(sweep):
    runs = [run for run in find_runs(sweep) if run.seed == 1]
    figure = plot_training_curves(runs, sweep / "fig4.png", None, 0.9, 0.95)
    ccppo, ppo = figure.axes[:2]
    assert ccppo.get_shared_x_axes().joined(ccppo, ppo)
    assert "where its run stopped" in figure.subfigs[0]._suptitle.get_text()


def test_fig6_maps_default_to_the_runs_own_training_and_test_maps():
    config = {"maps.train": ("paper/l1_loop", "generated:rooms@0.5"), "maps.test": ("paper/t1",)}
    assert default_mapping_maps(config, []) == ["paper/l1_loop", "paper/t1"]
    evaluated = [{"map": "test/t3_maze"}, {"map": "paper/t2"}]
    assert default_mapping_maps({"maps.train": ("tiny/box",)}, evaluated) == [
        "tiny/box", "test/t3_maze", "paper/t2"]


@pytest.mark.slow
def test_fig6_draws_the_maps_of_the_runs_config_unless_told(tmp_path):
    make_run(tmp_path, "ccppo", 1, checkpoint=True, maps={"train": ["tiny/box"]})
    assert main([str(tmp_path), "--max-steps", "10"]) == 0
    assert sorted(p.name for p in (tmp_path / "report").glob("mapping_*.png")) == ["mapping_box.png"]
    assert main([str(tmp_path), "--max-steps", "10", "--maps", "tiny/corridor",
                 "--out", str(tmp_path / "other")]) == 0
    assert [p.name for p in (tmp_path / "other").glob("mapping_*.png")] == ["mapping_corridor.png"]


def test_the_authors_released_networks_are_rows_of_their_own_beside_ccrls_runs(sweep):
    evaluate(EvaluateConfig(checkpoint="paper:ccppo:1", maps=EvalMapsConfig(test=["tiny/box"]),
                            eval=EpisodesConfig(episodes=1, max_steps=10)), sweep / "published")
    assert main([str(sweep), "--no-mapping"]) == 0
    with (sweep / "report" / "generalization.csv").open(newline="") as file:
        rows = {(r["algorithm"], r["map"]): r for r in csv.DictReader(file)}
    assert int(rows[("CCPPO (published)", "tiny/box")]["episodes"]) == 1
    assert int(rows[("ccppo", "test/a")]["episodes"]) == 6  # ccrl's own rows as they were
    assert "| box | CCPPO (published) | 1 |" in (sweep / "report" / "generalization.md").read_text()


def test_the_table_shows_each_level_s_first_evaluation(tmp_path):
    for seed in (1, 2):
        make_run(tmp_path, "ccppo", seed, max_steps=60_000)
    assert main([str(tmp_path), "--no-mapping"]) == 0
    runs = find_runs(tmp_path)
    rows = {row["level"]: row for row in sample_efficiency(runs)}
    joined = [level for level in rows if rows[level]["trained_runs"] == 2 and level > 1]
    assert joined, "the made-up runs never got past their first stage"
    level = joined[0]
    firsts = [run.levels[level].explore_rate[0] for run in runs]
    assert rows[level]["first_rate_mean"] == pytest.approx(np.mean(firsts))
    assert rows[level]["first_rate_std"] == pytest.approx(np.std(firsts))
    text = (tmp_path / "report" / "sample_efficiency.md").read_text()
    section = text.split("## Each level's first evaluation")[1]
    assert f"{np.mean(firsts):.2f} +- {np.std(firsts):.2f} (2/2)" in section

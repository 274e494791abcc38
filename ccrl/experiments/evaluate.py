"""``ccrl-evaluate``: generalisation episodes of learned policies and baselines on test maps.

    ccrl-evaluate checkpoint=outputs/ccppo/RUN                 # a run (its last.pt)
    ccrl-evaluate checkpoint=outputs/multirun/SWEEP            # every run of a sweep
    ccrl-evaluate checkpoint=[RUN_A,RUN_B/checkpoints/last.pt] eval.episodes=20 seed=0
    ccrl-evaluate policy=frontier                              # nearest-frontier baseline
    ccrl-evaluate policy=random maps.test=[test/t3_maze,my_map.png]
    ccrl-evaluate checkpoint=RUN env.lidar.range_noise=0.05 env.lidar.dropout=0.1  # noisier
    ccrl-evaluate preset=generated checkpoint=RUN              # held-out generated buildings
    ccrl-evaluate policy=frontier maps.test=[generated:rooms@0.7] maps.benchmark_size=20
    ccrl-evaluate preset=paper checkpoint=paper:ccppo          # the authors' released networks
    ccrl-evaluate checkpoint=RUN video=2     # and GIFs of 2 episodes per map (out_dir/videos)

Each policy explores each map in one batched env of ``eval.episodes`` copies, one episode
per copy (random obstacles and start pose, success threshold 1.0, step limit 300); a copy
that finishes stops counting while the others go on. Learned policies sample their actions
(``eval.greedy=true``: the most likely one). The episodes are seeded by ``seed`` alone, so
every policy (every algorithm, every training seed, the baselines) meets the same obstacles
and start poses on a map: a fixed test set, and paired comparisons.

Generated sets (the generalisation benchmark, docs/GENERATOR.md). An entry
``generated:FEATURES@DIFFICULTY`` of ``maps.test`` is a held-out set of
``maps.benchmark_size`` buildings drawn with generator seed ``maps.benchmark_seed``
(default 1; training pools use 0, and two seeds share no building), each checked solvable
by the frontier planner within ``eval.max_steps`` with ``eval.num_obstacles`` obstacles.
The sets are drawn once per command, before any policy runs, so every policy meets the
same buildings. A set is one batched env of ``eval.episodes`` copies per building: copy
``i`` plays building ``i % M`` (a cyclic :class:`~ccrl.env.map_pool.MapPool`), so every
building gets the same number of episodes, seeded by ``seed`` as on a map. Its row adds
the spread over its buildings (:func:`ccrl.experiments.metrics.building_spread`: the std
and the minimum of the buildings' mean final exploration rates, and the fraction of
buildings explored to 0.95 on average) and ``benchmark_seed``; its episode rows name their
``building``. With two sets or more, one more row, ``map`` = ``all generated sets``, pools
their episodes and buildings (``sets`` says how many). ``preset=generated`` is the
benchmark: four sets, one per feature at difficulty 0.5, 50 buildings of seed 1, 4
episodes each, with the paper's sensing. Memory grows with the copies, since a rollout
keeps every step (about 8 KB per copy and step on these buildings): the preset's commands
peaked at 1.4 to 1.9 GB resident.

Per policy and map (:func:`ccrl.experiments.metrics.summarise`): the final exploration rate, steps to
0.90 / 0.95 (the paper's "exploration steps") / 0.99 with the number of episodes that
reached each, path length (cells moved) and collision rate; written as ``evaluation.csv``,
``evaluation.json`` and ``evaluation_episodes.csv`` (one row per episode) and printed.
Results of a training run's checkpoint also go into that run's directory, where
``ccrl-report`` finds them; all results go into ``out_dir`` (default: the Hydra run
directory). Rows of the same policy, checkpoint and map already in those files are
replaced (two runs whose policies share a name, say two ``ccppo seed=1``, keep their rows
side by side, told apart by ``checkpoint``), so ``out_dir=SWEEP/baselines`` for
``policy=frontier`` and ``policy=random`` puts both baselines beside the learned policies
in the sweep's report. Each row names its test in ``protocol`` (the episode seed and
settings and any sensing override, :func:`~ccrl.experiments.results_store.evaluation_protocol`), and rows of another test
are never replaced: a run's directory that holds them is left as it was (a warning names
it), and an ``out_dir`` that holds them is a one-line error before any episode runs.

The authors' released networks (:mod:`ccrl.agent.published`): ``checkpoint=paper:ccppo``,
``paper:cppo`` or ``paper:ppo`` evaluates an algorithm's five networks (seeds 1, 11, 30, 80,
90), ``paper:ccppo:11`` one of them; they mix with paths in a list. They sense as they were
trained, with the paper's sampled lidar and agent mark, whatever the preset; a set
``env.*`` key overrides that as it does a checkpoint's (logged), and a beam count the
network cannot read is an error. Their rows name the source: policy ``CCPPO (published)
seed=11``, algorithm ``CCPPO (published)``, checkpoint ``paper:ccppo:11``, so they never
merge with ccrl's ``ccppo`` runs; with ``out_dir=SWEEP/published`` they are one more row of
``ccrl-report SWEEP``'s generalisation table and figure.

Every key, its default and its range are in
:class:`~ccrl.experiments.evaluation_config.EvaluateConfig`. A bad key or value
(a malformed generated entry included), a missing checkpoint, a file that is not a
checkpoint, weights that do not fit the model or a generated set no building of which
passes the check end the command with a one-line error naming it (exit status 2).

This module runs the command top to bottom (:func:`run`): the config
(:mod:`~ccrl.experiments.evaluation_config`), the test maps (:func:`load_test_maps`), the
policies (:mod:`~ccrl.experiments.subjects`), their episodes on every map
(:func:`evaluate`, :mod:`~ccrl.experiments.rollouts`), the files
(:mod:`~ccrl.experiments.results_store`) and the printed table
(:mod:`~ccrl.experiments.tables`).
"""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path

import numpy as np
import torch

from ccrl.env.buildings import is_generated_level
from ccrl.env.map_pool import MapPool
from ccrl.env.maps import load_maps
from ccrl.env.video import FrameRecorder, first_copies, write_episode_videos
from ccrl.experiments.evaluation_config import EvaluateConfig, PolicyKind, check_config
from ccrl.experiments.metrics import building_spread, summarise
from ccrl.experiments.results_store import (
    ID_COLUMNS,
    RESULTS_CSV,
    episode_columns,
    evaluation_protocol,
    protocol_clash,
    write_results,
)
from ccrl.experiments.rollouts import evaluate_on_map, team_size
from ccrl.experiments.subjects import Subject, baseline, checkpoint_subjects
from ccrl.experiments.tables import format_table
from ccrl.settings import ConfigError
from ccrl.training.config import MapsConfig
from ccrl.training.levels import generated_pool

log = logging.getLogger(__name__)

#: The ``map`` of the row over every generated set of a command (two sets or more).
ALL_SETS = "all generated sets"


def load_test_maps(config: EvaluateConfig) -> list[str | MapPool]:
    """``maps.test`` ready to evaluate on: each map checked (its spec is kept), each
    generated entry drawn as its held-out set, a cyclic pool of ``maps.benchmark_size``
    buildings of ``maps.benchmark_seed`` solvable within ``eval.max_steps``. Drawn once, so
    that every policy meets the same buildings."""
    plain = [spec for spec in config.maps.test if not is_generated_level(spec)]
    load_maps(plain, num_obstacles=config.eval.num_obstacles)
    if any(map(is_generated_level, config.maps.test)) \
            and config.maps.benchmark_seed == MapsConfig().generator_seed:
        log.warning("maps.benchmark_seed=%d is the training pools' default generator seed: "
                    "the generated sets hold ccrl-train's own buildings",
                    config.maps.benchmark_seed)
    return [generated_pool(spec, size=config.maps.benchmark_size,
                           seed=config.maps.benchmark_seed,
                           num_obstacles=config.eval.num_obstacles,
                           max_steps=config.eval.max_steps, assignment="cyclic")
            if is_generated_level(spec) else spec for spec in config.maps.test]


def evaluate(subjects: list[Subject], config: EvaluateConfig,
             test_maps: list[str | MapPool] | None = None, video_dir: Path | None = None
             ) -> tuple[list[dict], list[dict]]:
    """Summary rows and per-episode rows of every subject on every map of ``test_maps``
    (default: :func:`load_test_maps`). A generated set's row adds the spread over its
    buildings (:func:`ccrl.experiments.metrics.building_spread`), its episodes name their
    building, and with two sets or more a row :data:`ALL_SETS` pools them. With
    ``config.video`` and a ``video_dir``, the first ``config.video`` episodes of each
    subject on each map go there as GIFs (:mod:`ccrl.env.video`)."""
    test_maps = load_test_maps(config) if test_maps is None else test_maps
    num_sets = sum(isinstance(test, MapPool) for test in test_maps)
    results, episodes = [], []
    for subject in subjects:
        pooled: list[tuple[dict, np.ndarray, int]] = []  # a set's metrics, buildings, size
        for test in test_maps:
            recorder = (FrameRecorder(first_copies(config.video))
                        if config.video and video_dir else None)
            metrics, rollout, _ = evaluate_on_map(subject, test, config.eval, config.seed,
                                                  recorder)
            robots = team_size(rollout)
            ids = {"policy": subject.name, "algorithm": subject.algorithm,
                   "seed": subject.seed, "checkpoint": subject.checkpoint,
                   "map": test.name if isinstance(test, MapPool) else test,
                   # A team's rows say its size; one robot's are as they always were.
                   **({"num_robots": robots} if robots > 1 else {}),
                   "eval_seed": config.seed, "protocol": evaluation_protocol(config)}
            if recorder is not None:
                write_episode_videos(video_dir, subject.name, ids["map"],
                                     recorder.episodes(metrics["length"]))
            row, buildings = summarise(metrics), []
            if isinstance(test, MapPool):
                played = rollout["map_index"][:, 0].numpy()
                pooled.append((metrics, played, len(test)))
                row.update(benchmark_seed=config.maps.benchmark_seed,
                           **building_spread(metrics["explore_rate"], played, len(test)))
                buildings = [test.names[index] for index in played]
            results.append({**ids, **row})
            episodes += [{**ids, "episode": index,
                          **({"building": buildings[index]} if buildings else {}),
                          **{name: float(metrics[name][index])
                             for name in episode_columns(metrics)}}
                         for index in range(len(metrics["explore_rate"]))]
        if num_sets >= 2:
            results.append(_all_sets_row(results[-1], pooled, config.maps.benchmark_seed))
    return results, episodes


def _all_sets_row(last: dict, pooled: list[tuple[dict, np.ndarray, int]],
                  benchmark_seed: int) -> dict:
    """The :data:`ALL_SETS` row of one subject: its episodes of every set as one, the
    buildings of each set numbered after those of the sets before."""
    metrics = {name: np.concatenate([part[name] for part, _, _ in pooled])
               for name in pooled[0][0]}
    offsets = np.cumsum([0] + [size for _, _, size in pooled])
    played = np.concatenate([maps + offset for (_, maps, _), offset in zip(pooled, offsets)])
    ids = {key: last[key] for key in (*ID_COLUMNS, "num_robots", "eval_seed", "protocol")
           if key in last}
    return {**ids, "map": ALL_SETS, **summarise(metrics), "benchmark_seed": benchmark_seed,
            **building_spread(metrics["explore_rate"], played, int(offsets[-1])),
            "sets": len(pooled)}


def check_writable(out_dir: Path) -> None:
    """A one-line :class:`ConfigError` naming ``out_dir`` unless files can be made in it
    (made if missing): found before any episode runs rather than after the last."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=out_dir).close()
    except OSError as error:
        raise ConfigError(f"out_dir: cannot write in {out_dir} "
                          f"({error.strerror or type(error).__name__})") from None


def run(config: EvaluateConfig, default_out: str | Path) -> list[dict]:
    """Evaluate as configured, write the files, print the table; returns the summary rows."""
    check_config(config)
    if config.num_threads:
        torch.set_num_threads(config.num_threads)
    # Every map checked (and every set drawn) before the first is evaluated: a bad last
    # map fails at once.
    test_maps = load_test_maps(config)
    if config.policy is PolicyKind.checkpoint:
        subjects = checkpoint_subjects(config.checkpoint, config.device, config.env,
                                       config.trust_checkpoint_code)
    else:
        subjects = [baseline(config.policy, config.env)]
    # Nothing already written is lost: rows of another test (another episode seed, episode
    # settings or sensing) are never replaced. For out_dir that is an error before any
    # episode runs; a run's own directory is left as it was, with a warning.
    out_dir = Path(config.out_dir) if config.out_dir else Path(default_out)
    check_writable(out_dir)
    protocol = evaluation_protocol(config)
    names = [test.name if isinstance(test, MapPool) else test for test in test_maps]

    def keys(chosen: list[Subject]) -> list[tuple[str, str, str]]:
        return [(subject.name, subject.checkpoint or "", name)
                for subject in chosen for name in names]

    clash = protocol_clash(out_dir, keys(subjects), protocol)
    if clash:
        raise ConfigError(f"out_dir: {out_dir / RESULTS_CSV} {clash}; choose another out_dir")
    results, episodes = evaluate(subjects, config, test_maps, video_dir=out_dir)
    write_results(out_dir, results, episodes)
    for subject in subjects:
        if subject.run_dir is None or subject.run_dir.resolve() == out_dir.resolve():
            continue
        clash = protocol_clash(subject.run_dir, keys([subject]), protocol)
        if clash:
            log.warning("%s left as it was: it %s; these results are in %s only",
                        subject.run_dir / RESULTS_CSV, clash, out_dir)
            continue
        write_results(subject.run_dir,
                      [row for row in results if row["policy"] == subject.name],
                      [row for row in episodes if row["policy"] == subject.name])
    print(format_table(results))
    print(f"results: {(out_dir / RESULTS_CSV).resolve()}")
    return results

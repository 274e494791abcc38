"""``ccrl-train``: CCPPO, CPPO or PPO on the curriculum of training maps (Hydra config).

:func:`train` reads top to bottom: maps -> agent -> loss and optimiser -> curriculum ->
loop. Each pass of the loop collects one rollout from the current stage's envs (a TorchRL
``Collector`` on :func:`ccrl.env.builders.make_parallel_env`), runs one PPO+DrAC update on
it, and after the rollout that reaches or crosses a multiple of ``eval.every`` vectorised
steps evaluates every level met so far, writes ``metrics.csv`` and ``checkpoints/last.pt``
and applies the curriculum's switch rule. A stage switch rebuilds the envs and the
collector; the agent, the optimiser and the counters carry over. The run ends at
``train.max_steps``, or once the last stage has converged with
``curriculum.stop_when_converged`` (:func:`should_stop`, the one place that decides).

Evaluation: ``eval.episodes`` copies of each evaluated level (success threshold
``eval.success_threshold``, 1.0), sampled actions, one episode per copy; a level's
exploration rate and return are the means over its copies.

Reproducibility: every env stream is seeded from ``(seed, purpose, evaluation index)``,
the checkpoint holds the RNG states, and with ``train.restart_envs_at_eval`` (default)
training episodes restart after each evaluation, so ``resume=PATH`` continues exactly
where the checkpointed run was, with no evaluation lost or repeated.

Outputs in the Hydra run directory: ``metrics.csv`` (one row per evaluation per level),
``checkpoints/last.pt``, ``summary.json`` (counters and timings), the TorchRL logger's
files under ``logs/`` and Hydra's ``train.log`` and ``.hydra/``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import re
import time
from collections import defaultdict
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type
from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from ccrl.agent.losses import PPODrACLoss, PPOUpdate, make_advantage
from ccrl.agent.models import ActingPolicy, make_agent, sizes_from_specs
from ccrl.env.builders import make_env, make_parallel_env
from ccrl.env.buildings import is_generated_level
from ccrl.env.episodes import in_first_episode
from ccrl.env.maps import load_map
from ccrl.env.video import FrameRecorder, first_copy_of_each_env
from ccrl.settings import tagged_keys
from ccrl.threads import ThreadPlan
from ccrl.training.checkpoint import (
    CHECKPOINT_NAME,
    discard_partial,
    load_checkpoint,
    rng_states,
    save_checkpoint,
    set_rng_states,
)
from ccrl.training.config import (
    Buildings,
    Config,
    ConfigError,
    EnvConfig,
    MapsConfig,
    plain_config,
)
from ccrl.training.curriculum import (
    SCHEDULE_NAMES,
    Curriculum,
    Stage,
    make_schedule,
    make_stages,
)
from ccrl.training.levels import Level, level_hash, load_levels
from ccrl.training.loggers import LOGS_DIR, log_videos, make_logger, trim_logged_scalars
from ccrl.training.rundir import (
    Interrupted,
    StopSignals,
    check_new_run,
    never_checkpointed,
    owned,
)

log = logging.getLogger(__name__)

METRIC_COLUMNS = (
    "vector_step", "transitions", "stage", "level", "map", "level_transitions",
    "explore_rate", "return", "episode_steps",
)
#: Seed streams: training envs and evaluation envs, each re-seeded per evaluation index.
TRAIN_STREAM, EVAL_STREAM = 0, 1
#: Config keys a resumed run must share with its checkpoint: these, and the ``env.*`` keys
#: whose fields are tagged ``resume`` (a group, such as ``env.lidar``, as a whole).
RESUME_KEYS = (
    "seed", "algorithm.schedule", "algorithm.name", "maps.train", "maps.pool_size",
    "maps.generator_seed", "maps.buildings",
    "train.rollout_steps", "eval.every", "eval.episodes", "eval.success_threshold",
    "curriculum.window", "curriculum.threshold",
    *tagged_keys(EnvConfig, "resume", "env."),
)


def train(config: Config, run_dir: str | Path,
          on_start: Callable[[], None] | None = None) -> dict:
    """Runs (or resumes) one training run, writing its outputs into ``run_dir``; returns
    the summary (counters, timings) also written to ``summary.json``. ``on_start`` is
    called once the run owns ``run_dir`` and has passed every check, before it trains
    (``ccrl-train`` writes its ``.hydra/`` record there, so a refused command writes none).

    The run owns ``run_dir`` while it runs (:mod:`ccrl.training.rundir`) and always ends
    with a checkpoint of its last update and a summary: at the budget, at convergence, or
    on SIGINT / SIGTERM, which then raise :class:`~ccrl.training.rundir.Interrupted`. A
    NaN or infinite loss or weight stops it with :class:`TrainingError` and saves nothing
    over the last good checkpoint.
    """
    run_dir = Path(run_dir)
    resume, restart = resume_plan(run_dir, config.resume)
    config = dataclasses.replace(config, resume=resume)
    state = load_checkpoint(config.resume) if config.resume else None
    if state is not None:
        _check_resumable(config, state["config"])
    run_dir.mkdir(parents=True, exist_ok=True)
    check_new_run(run_dir, config.resume, restart)
    # Log lines print above the progress bar, not glued onto it.
    with owned(run_dir), StopSignals() as signals, logging_redirect_tqdm():
        if discard_partial(run_dir / CHECKPOINT_NAME):
            log.info("removed the half-written checkpoint of a killed run")
        if restart and never_checkpointed(run_dir):
            log.warning("%s holds a run stopped before its first checkpoint, with nothing "
                        "learned to continue: it starts again from the beginning", run_dir)
            # Its logged scalars would repeat the steps the new start logs (steps are >= 0).
            trim_logged_scalars(run_dir / LOGS_DIR, -1)
        summary = _run(config, run_dir, state, signals, on_start)
    if signals.received is not None:
        raise Interrupted(signals.received, run_dir)
    return summary


def _run(config: Config, run_dir: Path, state: dict | None, signals: StopSignals,
         on_start: Callable[[], None] | None = None) -> dict:
    started = time.perf_counter()
    threads = ThreadPlan.from_setting(config.train.num_threads)
    torch.manual_seed(config.seed)
    maps = load_levels(config.maps.train, num_obstacles=config.env.num_obstacles,
                       max_steps=config.env.max_episode_steps,
                       pool_size=config.maps.pool_size,
                       generator_seed=config.maps.generator_seed,
                       fresh=config.maps.buildings is Buildings.fresh)
    map_hashes = [level_hash(level) for level in maps]
    if state is not None:
        _check_maps(config, state.get("map_hashes"), map_hashes)

    agent = make_agent_for(config, maps[0])
    policy = ActingPolicy(agent)
    update = make_update(agent, config)
    curriculum = make_curriculum(config, len(maps))
    counters, rows, saved_rng = _restore(config, state, agent, update.optimizer, curriculum)
    if state is not None and should_stop(config, counters, curriculum):
        return _finished_already(config, run_dir, counters, curriculum, rows)
    if on_start is not None:
        on_start()
    if state is not None:
        log.info("resumed %s at vector step %d", config.resume, counters["vector_step"])
    resumed_at = counters["transitions"]
    report = Report(config, run_dir, rows, counters["vector_step"])

    def checkpoint() -> int:
        save_checkpoint(run_dir / CHECKPOINT_NAME, _checkpoint(
            config, agent, update.optimizer, curriculum, counters, report.metrics.rows,
            map_hashes))
        return counters["vector_step"]

    envs, saved_step = None, counters["vector_step"]
    while not should_stop(config, counters, curriculum, signals):
        if envs is None:
            envs = _open_stage(config, maps, curriculum, policy, counters, report)
            if saved_rng is not None:  # resumed: every generator as the checkpoint left it
                set_rng_states(saved_rng)
                saved_rng = None
        threads.step()
        with report.timed("collect"):
            data = envs.collect()
        threads.learn()
        stats = _learn(update, data, config, report,
                       counters["vector_step"] + config.train.rollout_steps)
        _count(config, counters, curriculum, data)
        _check_finite(stats, agent, counters["vector_step"])
        report.trained(stats, config.train.rollout_steps, counters["vector_step"])
        if counters["vector_step"] // config.eval.every == counters["eval_mark"]:
            continue  # no evaluation due

        threads.step()
        with report.timed("evaluate"):
            result = _evaluate_stage(config, envs.eval_env, policy, curriculum, counters)
        report.evaluated(result, curriculum, counters["vector_step"])
        switched = curriculum.advance()
        saved_step = checkpoint()
        if switched:
            with report.timed("switch"):
                envs.close()
            envs = None
        elif config.train.restart_envs_at_eval:
            envs.restart(derive_seed(config.seed, TRAIN_STREAM, counters["evaluations"]))

    if counters["vector_step"] != saved_step:
        # Updates since the last evaluation: kept, though resuming from here starts new
        # episodes rather than repeating an uninterrupted run exactly.
        checkpoint()
    if envs is not None:
        envs.close()
    report.close()
    summary = _write_summary(run_dir, counters, curriculum, report.seconds,
                             counters["transitions"] - resumed_at, signals.name,
                             report.metrics.rows,
                             ended=_ending(config, counters, signals.name),
                             wall_s=time.perf_counter() - started)
    log.info("%s", final_line(run_dir, summary))
    return summary


def _finished_already(config: Config, run_dir: Path, counters: dict, curriculum: Curriculum,
                      rows: list[dict]) -> dict:
    """A resumed run with nothing left to train: its ``summary.json`` as it was (one is
    written only where there is none, a checkpoint resumed into a new directory)."""
    path = run_dir / "summary.json"
    if path.is_file():
        summary = json.loads(path.read_text())
    else:
        summary = _write_summary(run_dir, counters, curriculum, {}, 0, rows=rows,
                                 ended=_ending(config, counters, None))
    log.info("resumed %s: nothing left to train (train.max_steps=%d); %s", config.resume,
             config.train.max_steps, final_line(run_dir, summary))
    return summary


def _ending(config: Config, counters: dict, stopped_by: str | None) -> str:
    """Why the run ended: ``budget`` (``train.max_steps``), ``converged`` (the last stage,
    with ``curriculum.stop_when_converged``) or the stop signal's name."""
    if stopped_by is not None:
        return stopped_by
    if counters["vector_step"] < config.train.max_steps:
        return "converged"
    return "budget"


#: ``resume=auto``: continue the run directory's own checkpoint when it has one.
AUTO_RESUME = "auto"


def auto_resume(run_dir: Path) -> str | None:
    """What ``resume=auto`` means in ``run_dir``: its checkpoint, or None (a new run)."""
    return str(run_dir) if (run_dir / CHECKPOINT_NAME).is_file() else None


def resume_plan(run_dir: Path, resume: str | None) -> tuple[str | None, bool]:
    """What ``resume=`` means for a run in ``run_dir``: the checkpoint to continue (None
    for a new run), and whether the run may start again over the results of one that
    stopped before its first checkpoint. That is the case for ``resume=auto`` and for
    ``resume=`` of ``run_dir`` itself, since such a run has nothing learned to continue."""
    if resume is None:
        return None, False
    own = resume == AUTO_RESUME or Path(resume).expanduser().resolve() == run_dir.resolve()
    if own and never_checkpointed(run_dir):
        return None, True
    return (auto_resume(run_dir) if resume == AUTO_RESUME else resume), False


class TrainingError(RuntimeError):
    """Training cannot go on (a NaN, say); the message is one line naming the step."""


def _check_finite(stats: dict, agent: torch.nn.Module, vector_step: int) -> None:
    """Stops the run at the first NaN or infinite loss or weight, before it is saved."""
    bad = [name for name, value in stats.items() if not np.isfinite(value)]
    bad += [name for name, value in agent.named_parameters()
            if not torch.isfinite(value).all()]
    if bad:
        raise TrainingError(f"vector step {vector_step}: {bad[0]} is NaN or infinite after "
                            f"the update ({len(bad)} value(s) in all); the last checkpoint "
                            "is the last good one")


def should_stop(config: Config, counters: dict, curriculum: Curriculum,
                signals: StopSignals | None = None) -> bool:
    """Whether the run ends now: the step budget is spent, the last stage has converged
    and ``curriculum.stop_when_converged`` is set, or a stop signal came."""
    return (counters["vector_step"] >= config.train.max_steps
            or (config.curriculum.stop_when_converged and curriculum.finished)
            or (signals is not None and signals.received is not None))


def derive_seed(seed: int, *stream: int) -> int:
    """An independent 32-bit seed for ``(seed, *stream)``."""
    return int(np.random.SeedSequence([seed, *stream]).generate_state(1)[0])


# -- agent, loss and optimiser, curriculum -----------------------------------------------
def make_agent_for(config: Config, first_level: Level | None = None):
    """The actor-critic of ``config.model``, on ``config.device``, sized from the specs of
    the env it will see (one copy of the first level, ``first_level`` if loaded already,
    as ``env.*`` configure it)."""
    specimen = make_env(config.maps.train[0] if first_level is None else first_level, 1,
                        config.env.settings())
    return make_agent(
        map_encoder=config.model.map_encoder,
        sensor_encoder=config.model.sensor_encoder,
        channels=config.model.channels,
        hidden_size=config.model.hidden_size,
        precision=config.model.precision.value,
        **sizes_from_specs(specimen.observation_spec, specimen.action_spec),
    ).to(config.device)


def make_update(agent, config: Config) -> PPOUpdate:
    """The PPO+DrAC update of ``config.loss`` / ``config.optim`` for ``agent``."""
    loss_module = PPODrACLoss(
        agent,
        clip_epsilon=config.loss.clip_epsilon,
        entropy_coeff=config.loss.entropy_coeff,
        critic_coeff=config.loss.critic_coeff,
        normalize_advantage=config.loss.normalize_advantage,
        drac_coeff=config.loss.drac_coeff,
    )
    if config.loss.compile:
        # Where compiling fails (no C++ compiler, say) run eagerly rather than stop.
        torch._dynamo.config.suppress_errors = True
        loss_module.heads_loss = torch.compile(loss_module.heads_loss)
    optimizer = torch.optim.AdamW(
        agent.parameters(), lr=config.optim.lr, eps=config.optim.eps,
        weight_decay=config.optim.weight_decay,
        # One kernel for all parameters instead of one small op per tensor.
        fused=torch.device(config.device).type in ("cpu", "cuda"),
    )
    return PPOUpdate(
        loss_module,
        make_advantage(agent, gamma=config.loss.gamma, lmbda=config.loss.lmbda,
                       bootstrap_truncation=config.loss.bootstrap_truncation),
        optimizer,
        epochs=config.loss.epochs,
        minibatches=config.loss.minibatches,
        max_grad_norm=config.loss.max_grad_norm,
    )


def make_curriculum(config: Config, num_levels: int) -> Curriculum:
    """The curriculum of ``config.algorithm.schedule`` over ``num_levels`` levels."""
    stages = make_stages(make_schedule(config.algorithm.schedule), num_levels,
                         config.env.num_envs_per_map)
    return Curriculum(stages, window=config.curriculum.window,
                      threshold=config.curriculum.threshold)


def _restore(config: Config, state: dict | None, agent, optimizer, curriculum: Curriculum
             ) -> tuple[dict, list[dict], dict | None]:
    """The counters, metrics rows and RNG states to start from: a fresh run's, or those of
    the checkpoint ``state`` after loading its agent, optimiser and curriculum."""
    # vector_step: vectorised steps so far; eval_mark: vector_step // eval.every at the
    # last evaluation; evaluations: how many so far (it indexes the env seeds).
    counters = {"vector_step": 0, "transitions": 0, "eval_mark": 0, "evaluations": 0}
    if state is None:
        return counters, [], None
    try:
        agent.load_state_dict(state["agent"])
    except (RuntimeError, KeyError) as error:
        detail = str(error).strip().splitlines()[-1].strip()
        raise ConfigError(f"resume: {config.resume} holds weights of another model than "
                          f"model.* and env.* give ({detail})") from None
    optimizer.load_state_dict(state["optimizer"])
    # The saved state brings back the old hyperparameters: the command line's win.
    for group in optimizer.param_groups:
        for key in ("lr", "eps", "weight_decay"):
            if group[key] != getattr(config.optim, key):
                log.info("resume: optim.%s is %s now (%s in the checkpoint)", key,
                         getattr(config.optim, key), group[key])
                group[key] = getattr(config.optim, key)
    curriculum.load_state_dict(state["curriculum"])
    counters.update(state["counters"])
    return counters, state["metrics"], state["rng"]


# -- one stage's envs --------------------------------------------------------------------
class StageEnvs:
    """The training collector and the evaluation env of one stage."""

    def __init__(self, config: Config, maps: list[Level], stage: Stage, policy, seed: int):
        # Building envs must not move the global generator, or a resumed run would drift.
        with torch.random.fork_rng(devices=[]):
            self.collector = make_collector(config, maps, stage, policy, seed)
            self.eval_env = make_eval_env(config, maps, stage)
        self.rollouts = iter(self.collector)
        self.restart_seed: int | None = None
        self.map_names = [maps[level].name for level in stage.levels]

    def collect(self) -> TensorDictBase:
        """The next rollout; it starts fresh episodes if :meth:`restart` came before."""
        with self._workers_checked():
            if self.restart_seed is not None:
                self.collector.set_seed(self.restart_seed)
                self.collector.reset()
                self.restart_seed = None
            return next(self.rollouts)

    @contextmanager
    def _workers_checked(self):
        """A worker process that died (killed, out of memory) becomes one line naming it
        and its map, instead of the pipe's bare EOFError."""
        try:
            yield
        # ValueError: TorchRL's own check met the dead worker before it was reaped, and
        # failed to close it ("Cannot close a process while it is still running").
        except (EOFError, BrokenPipeError, ConnectionError, RuntimeError, ValueError) as error:
            dead = self._dead_worker(error)
            if dead is None:
                raise
            index, exit_code = dead
            self._end_workers()
            raise TrainingError(
                f"env worker {index} (map {self.map_names[index]}) died with exit code "
                f"{exit_code}; resume= continues from the last checkpoint") from error

    def _dead_worker(self, error: BaseException) -> tuple[int, int | None] | None:
        """(index, exit code) of a worker process that died, or None if none did. TorchRL
        may have seen it first: then it has closed the workers and names the one in its
        message."""
        named = re.search(r"worker (\d+) \(exit code (-?\d+)\)", str(error))
        if named:
            return int(named.group(1)), int(named.group(2))
        for index, process in enumerate(getattr(self.collector.env, "_workers", [])):
            try:
                if not process.is_alive():
                    return index, process.exitcode
            except ValueError:  # closed by TorchRL after a fault it did not name
                return index, None
        return None

    def _end_workers(self) -> None:
        """Ends the workers that are still alive, now: the run stops on the dead one, and
        the others ignore SIGTERM (:func:`ccrl.env.builders.make_parallel_env`), so
        TorchRL's shutdown would first close their pipes and leave each to print an
        EOFError before its SIGKILL."""
        for process in getattr(self.collector.env, "_workers", []):
            try:
                if process.is_alive():
                    process.kill()
                    process.join(timeout=5)
            except ValueError:  # closed by TorchRL already
                pass

    def restart(self, seed: int) -> None:
        """Fresh training episodes, seeded with ``seed``, from the next rollout on (none
        are started if the run ends first)."""
        self.restart_seed = seed

    def close(self) -> None:
        with self._workers_checked():
            self.collector.shutdown()
        # The eval env never started if no evaluation fell in the stage.
        self.eval_env.close(raise_if_closed=False)


def _open_stage(config: Config, maps: list[Level], curriculum: Curriculum, policy,
                counters: dict, report: Report) -> StageEnvs:
    """The current stage's envs, seeded by the evaluations so far; logged with the time
    building them took."""
    stage = curriculum.stage
    started = time.perf_counter()
    envs = StageEnvs(config, maps, stage, policy,
                     derive_seed(config.seed, TRAIN_STREAM, counters["evaluations"]))
    seconds = time.perf_counter() - started
    report.seconds["switch"] += seconds
    log.info(
        "vector step %d: stage %d/%d trains on %s x %d copies, evaluates %s "
        "(envs built in %.2f s)", counters["vector_step"], curriculum.stage_index + 1,
        len(curriculum.stages), _names(stage.levels), stage.copies, _names(stage.evaluated),
        seconds,
    )
    report.scalars({"curriculum/stage": curriculum.stage_index + 1,
                    "curriculum/switch_seconds": seconds}, counters["vector_step"])
    report.show(_progress_text(curriculum, report.latest))
    return envs


def make_collector(config: Config, maps: list[Level], stage: Stage, policy, seed: int):
    """A collector of ``train.rollout_steps`` vectorised steps on the stage's envs."""
    env = make_parallel_env([maps[level] for level in stage.levels], stage.copies,
                            config.env.settings(), num_workers=config.env.num_workers,
                            seed=seed)
    return Collector(
        env,
        policy,
        frames_per_batch=config.train.rollout_steps * env.batch_size.numel(),
        total_frames=-1,
        policy_device=config.device,
        env_device="cpu",
        storing_device=config.device,
        auto_register_policy_transforms=False,
    )


def make_eval_env(config: Config, maps: list[Level], stage: Stage) -> EnvBase:
    """``eval.episodes`` copies of every level the stage evaluates, batch [levels, copies]."""
    return make_parallel_env([maps[level] for level in stage.evaluated], config.eval.episodes,
                             config.env.settings(config.eval.success_threshold), num_workers=0)


# -- update and evaluation ---------------------------------------------------------------
def _learn(update: PPOUpdate, data: TensorDictBase, config: Config, report: Report,
           vector_step: int) -> dict:
    """One PPO+DrAC update on ``data``, timed. The first update of a process also compiles
    the loss: it is announced (or it would look hung) and its time reported apart. A NaN
    or inf that breaks a minibatch inside the update (sampling from NaN logits fails) is a
    :class:`TrainingError` like one found after it (:func:`_check_finite`)."""
    started = time.perf_counter()
    compiling = config.loss.compile and "first_update" not in report.seconds
    if compiling:
        message = "compiling the loss for the first update (once per process)"
        log.info(message)
        report.bar.set_postfix_str(message)
    try:
        stats = update(data)
    except (RuntimeError, ValueError) as error:
        if not (_NOT_FINITE.search(str(error))
                or not all(torch.isfinite(value).all() for value in update.parameters)):
            raise
        first_line = str(error).strip().splitlines()[0]
        raise TrainingError(f"vector step {vector_step}: NaN or infinite values inside the "
                            f"update ({first_line}); the last checkpoint is the last good "
                            "one") from None
    if compiling:
        report.bar.set_postfix_str(report.postfix)
    elapsed = time.perf_counter() - started
    report.seconds["update"] += elapsed
    report.seconds.setdefault("first_update", elapsed)
    return stats


# What torch says where NaN or inf logits meet a distribution: sampling (multinomial) or
# argument validation (Categorical's constraint check).
_NOT_FINITE = re.compile(r"\b(nan|inf)\b|invalid values", re.IGNORECASE)


def _count(config: Config, counters: dict, curriculum: Curriculum, data: TensorDictBase
           ) -> None:
    """Counts the rollout ``data`` of ``train.rollout_steps`` vectorised steps."""
    counters["vector_step"] += config.train.rollout_steps
    counters["transitions"] += data.numel()
    curriculum.count(config.train.rollout_steps)


@torch.no_grad()
def evaluate(env: EnvBase, policy, max_steps: int, video: bool = False
             ) -> dict[str, torch.Tensor]:
    """One episode on every copy of a ``[levels, copies]`` env with sampled actions.

    Returns, per level (``[levels]``), the mean final exploration rate, the mean episode
    return and the mean episode length; with ``video``, ``"videos"``: the frames of each
    level's first copy's episode (:mod:`ccrl.env.video`; rendering draws no
    random numbers).
    """
    recorder = FrameRecorder(first_copy_of_each_env) if video else None
    with set_exploration_type(ExplorationType.RANDOM):
        # Copies that end early restart (batched envs cannot step part of a worker);
        # only the steps up to each copy's first ``done`` count.
        rollout = env.rollout(max_steps, policy, break_when_any_done=False,
                              auto_cast_to_device=True,
                              **({} if recorder is None else recorder.rollout_kwargs(env)))
    in_episode = in_first_episode(rollout["next", "done"].squeeze(-1))
    returns = rollout["next", "reward"].squeeze(-1).masked_fill(~in_episode, 0.0).sum(-1)
    steps = in_episode.sum(-1)
    rates = rollout["next", "explore_rate"].gather(-1, (steps - 1).unsqueeze(-1)).squeeze(-1)
    result = {
        "explore_rate": rates.mean(-1),
        "return": returns.mean(-1),
        "episode_steps": steps.float().mean(-1),
    }
    if recorder is not None:
        recorder(env)  # the frame after the last step
        result["videos"] = recorder.episodes(steps[:, 0].numpy())
    return result


def _evaluate_stage(config, eval_env, policy, curriculum, counters) -> dict:
    """Evaluates the stage's levels; records them in the curriculum and the counters."""
    eval_env.set_seed(derive_seed(config.seed, EVAL_STREAM, counters["evaluations"]))
    result = evaluate(eval_env, policy, config.env.max_episode_steps, config.eval.video)
    counters["evaluations"] += 1
    counters["eval_mark"] = counters["vector_step"] // config.eval.every
    levels = curriculum.stage.evaluated
    rates = dict(zip(levels, result["explore_rate"].tolist()))
    curriculum.record(rates)
    rows, scalars = [], {}
    for i, level in enumerate(levels):
        rows.append({
            "vector_step": counters["vector_step"],
            "transitions": counters["transitions"],
            "stage": curriculum.stage_index + 1,
            "level": level + 1,
            "map": config.maps.train[level],
            "level_transitions": curriculum.level_transitions[level],
            "explore_rate": round(rates[level], 6),
            "return": round(float(result["return"][i]), 6),
            "episode_steps": round(float(result["episode_steps"][i]), 3),
        })
        scalars[f"eval/L{level + 1}_explore_rate"] = rates[level]
        scalars[f"eval/L{level + 1}_return"] = float(result["return"][i])
    videos = {f"eval/L{level + 1}": frames
              for level, frames in zip(levels, result.get("videos", []))}
    return {"rows": rows, "scalars": scalars, "explore_rate": rates, "videos": videos}


# -- outputs ---------------------------------------------------------------------------
class MetricsFile:
    """``metrics.csv``: one row per evaluation per level, rewritten from ``rows`` on open."""

    def __init__(self, path: Path, rows: list[dict]):
        self.rows = list(rows)
        self.file = open(path, "w", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=METRIC_COLUMNS)
        self.writer.writeheader()
        self.writer.writerows(self.rows)
        self.file.flush()

    def write(self, rows: list[dict]) -> None:
        self.rows.extend(rows)
        self.writer.writerows(rows)
        self.file.flush()

    def close(self) -> None:
        self.file.close()


class Report:
    """What a run shows and writes as it goes: ``metrics.csv``, the TorchRL logger, the
    progress bar and the seconds spent per phase."""

    def __init__(self, config: Config, run_dir: Path, rows: list[dict], vector_step: int):
        self.metrics = MetricsFile(run_dir / "metrics.csv", rows)
        self.logs = run_dir / LOGS_DIR
        self.logger = make_logger(
            config.logger, run_dir,
            plain_config(config),
            resumed_at=vector_step if config.resume else None)
        self.bar = tqdm(total=config.train.max_steps, initial=vector_step, unit="step",
                        disable=not config.progress, dynamic_ncols=True)
        self.seconds: dict[str, float] = defaultdict(float)
        #: The latest exploration rate of each level evaluated so far, and the bar's text.
        self.latest: dict[int, float] = {}
        self.postfix = ""

    @contextmanager
    def timed(self, phase: str):
        started = time.perf_counter()
        yield
        self.seconds[phase] += time.perf_counter() - started

    def scalars(self, scalars: dict[str, float], step: int) -> None:
        if self.logger is not None:
            for name, value in scalars.items():
                self.logger.log_scalar(name, value, step=step)

    def show(self, text: str) -> None:
        """``text`` beside the progress bar."""
        self.bar.set_postfix_str(text)
        self.postfix = text

    def trained(self, stats: dict[str, float], steps: int, vector_step: int) -> None:
        """An update after ``steps`` more vectorised steps, with its loss statistics."""
        self.bar.update(steps)
        self.scalars({f"train/{k}": v for k, v in stats.items()}, vector_step)

    def evaluated(self, result: dict, curriculum: Curriculum, vector_step: int) -> None:
        """An evaluation (:func:`_evaluate_stage`)."""
        self.latest.update(result["explore_rate"])
        self.metrics.write(result["rows"])
        self.scalars(result["scalars"], vector_step)
        log_videos(self.logger, self.logs, result["videos"], vector_step)
        self.show(_progress_text(curriculum, self.latest))

    def close(self) -> None:
        self.bar.close()
        self.metrics.close()
        if self.logger is not None:
            self.logger.close()  # W&B and MLflow runs end here, their files complete


def _checkpoint(config: Config, agent, optimizer, curriculum: Curriculum, counters: dict,
                rows: list[dict], map_hashes: list[str | None]) -> dict:
    """Everything :func:`train` needs to continue from here (``resume=``)."""
    return {
        "agent": agent.state_dict(),
        "optimizer": optimizer.state_dict(),
        "curriculum": curriculum.state_dict(),
        "counters": dict(counters),
        "metrics": rows,
        "rng": rng_states(),
        "config": plain_config(config),
        # Per maps.train entry (level_hash): a resume refuses maps edited since.
        "map_hashes": map_hashes,
    }


def _check_maps(config: Config, saved: list[str | None] | None, now: list[str | None]
                ) -> None:
    """Refuses a resume whose training maps differ from the checkpoint's (an edited map
    file); a checkpoint from before maps were hashed resumes with a warning. A level
    hashed on neither side (fresh buildings) or not on this one (``now`` None) passes."""
    if saved is None:
        log.warning("resume: %s records no map hashes (an older checkpoint): the maps of "
                    "maps.train are taken as they are now", config.resume)
        return
    for spec, then, current in zip(config.maps.train, saved, now):
        if current is not None and then != current:
            raise ConfigError(f"resume: map {spec} of maps.train has changed since the "
                              f"checkpoint (grid sha256 {str(then)[:12]} in the checkpoint, "
                              f"{str(current)[:12]} now)")


def check_resume(config: Config, resume: str) -> None:
    """Refuses in one line (:class:`ConfigError`) a ``resume=`` checkpoint that cannot be
    continued under ``config``: unreadable, or trained under another protocol
    (:data:`RESUME_KEYS`), or on map files edited since. Generated levels are checked when
    the run builds them (:func:`train`), since drawing a pool takes a while."""
    state = load_checkpoint(resume)
    _check_resumable(config, state["config"])
    if state.get("map_hashes") is not None:  # an older one is warned about by the run
        _check_maps(config, state["map_hashes"], [
            None if is_generated_level(spec)
            else level_hash(load_map(spec, num_obstacles=config.env.num_obstacles))
            for spec in config.maps.train])


def _check_resumable(config: Config, saved: dict) -> None:
    current = OmegaConf.create(plain_config(config))
    # A checkpoint from before an env key or the generated-level keys existed ran with
    # their defaults.
    pools = OmegaConf.masked_copy(OmegaConf.structured(MapsConfig),
                                  ["pool_size", "generator_seed", "buildings"])
    saved = OmegaConf.merge({"env": OmegaConf.to_container(OmegaConf.structured(EnvConfig),
                                                           enum_to_str=True),
                             "maps": OmegaConf.to_container(pools, enum_to_str=True)},
                            OmegaConf.create(saved))
    # One from before schedules had a _target_ names its schedule.
    schedule = OmegaConf.select(saved, "algorithm.schedule")
    if isinstance(schedule, str) and schedule in SCHEDULE_NAMES:
        saved.algorithm.schedule = SCHEDULE_NAMES[schedule]
    for key in RESUME_KEYS:
        now, then = OmegaConf.select(current, key), OmegaConf.select(saved, key)
        if now != then:
            raise ConfigError(f"resume: {key} is {_plain(then)!r} in the checkpoint, "
                              f"{_plain(now)!r} now")


def _plain(value):
    return OmegaConf.to_container(value) if OmegaConf.is_config(value) else value


def _names(levels) -> str:
    return ",".join(f"L{level + 1}" for level in levels)


def _progress_text(curriculum: Curriculum, latest: dict[int, float]) -> str:
    rates = " ".join(f"L{level + 1} {rate:.2f}" for level, rate in sorted(latest.items()))
    return f"stage {curriculum.stage_index + 1}/{len(curriculum.stages)} | {rates}"


def _write_summary(run_dir: Path, counters: dict, curriculum: Curriculum, seconds: dict,
                   sampled: int, stopped_by: str | None = None,
                   rows: list[dict] = (), *, ended: str | None = None,
                   wall_s: float | None = None) -> dict:
    """The run's counters, its last evaluation and timings, written to ``summary.json``.
    The rate is of this process: the ``sampled`` transitions over its own phase seconds
    (a resumed run's earlier transitions took earlier seconds); ``wall_s`` is this
    process's wall clock from loading the maps to the end.

    ``converged``: the last stage met ``curriculum.threshold`` (summaries written before
    this key existed call it ``finished``); ``ended``: why the run ended, ``budget``,
    ``converged`` or the stop signal's name (:func:`final_line` reads both kinds)."""
    total = sum(value for key, value in seconds.items() if key != "first_update")
    last = [row for row in rows if row["vector_step"] == rows[-1]["vector_step"]] if rows else []
    summary = {
        **counters,
        # The last evaluation's mean over its levels: what a sweeper optimises (objective=).
        "explore_rate": (round(float(np.mean([row["explore_rate"] for row in last])), 6)
                         if last else None),
        "stage": curriculum.stage_index + 1,
        "converged": curriculum.finished,
        "ended": ended,
        "level_transitions": curriculum.level_transitions,
        "seconds": {key: round(value, 2) for key, value in seconds.items()},
        "wall_s": None if wall_s is None else round(wall_s, 2),
        "transitions_per_s": round(sampled / total, 1) if total else None,
        "stopped_by": stopped_by,
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def final_line(run_dir: Path, summary: dict) -> str:
    """One line on how a run ended, from its ``summary``: directory, why it ended,
    transitions and wall clock, e.g. ``outputs/x: finished its budget at vector step
    1024, 4,096 transitions in 12.3 s (333.0 transitions/s)``. A summary older than the
    ``ended`` key gives ``ended`` or ``stopped by SIGNAL``."""
    converged = summary.get("converged", summary.get("finished"))
    ended = summary.get("ended") or summary.get("stopped_by")
    how = {"budget": "finished its budget", "converged": "converged",
           None: "ended"}.get(ended, f"stopped by {ended}")
    if how == "finished its budget" and converged:
        how += " (its last stage converged)"
    text = (f"{run_dir}: {how} at vector step {summary['vector_step']}, "
            f"{summary['transitions']:,} transitions")
    if summary.get("wall_s") is not None:
        text += f" in {summary['wall_s']:.1f} s"
    if summary.get("transitions_per_s") is not None:
        text += f" ({summary['transitions_per_s']} transitions/s)"
    return text

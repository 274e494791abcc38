"""``ccrl-train``: CCPPO, CPPO or PPO on the curriculum of training maps (Hydra config).

:func:`train` reads top to bottom: maps -> learner (network, loss, optimiser) ->
curriculum -> loop. Each pass of the loop collects one rollout from the current stage's
envs (:class:`~ccrl.training.stage_envs.StageEnvs`: a TorchRL ``Collector`` on
:func:`~ccrl.training.stage_envs.make_training_env`), runs one update of the learner
(``algorithm.learner``, PPO + DrAC by default) on it, and after the rollout that reaches or
crosses a multiple of ``eval.every`` vectorised steps evaluates every level met so far,
writes ``metrics.csv`` and ``checkpoints/last.pt`` and applies the curriculum's switch
rule. A stage switch rebuilds the envs and the collector; the learner and the counters
carry over. The run ends at
``train.max_steps``, or once the last stage has converged with
``curriculum.stop_when_converged`` (:func:`should_stop`, the one place that decides).

Evaluation: ``eval.episodes`` copies of each evaluated level (success threshold
``eval.success_threshold``, 1.0), sampled actions, one episode per copy; a level's
exploration rate and return are the means over its copies (a team's return: the mean
over its robots' returns; its exploration rate is the shared map's).

With ``eval.concurrent`` (PPO learners), each evaluation runs in a thread beside the next
rollout and update, which stand unless the evaluation switches the stage or ends the run
(:mod:`ccrl.training.evaluation_ahead`): the same steps, metrics and checkpoints.

Reproducibility: every env stream is seeded from ``(seed, purpose, evaluation index)``,
the checkpoint holds the RNG states, and with ``train.restart_envs_at_eval`` (default)
training episodes restart after each evaluation, so ``resume=PATH`` continues exactly
where the checkpointed run was, with no evaluation lost or repeated.

Outputs in the Hydra run directory (:mod:`ccrl.training.outputs`): ``metrics.csv`` (one
row per evaluation per level), ``checkpoints/last.pt``, ``summary.json`` (counters and
timings), the TorchRL logger's files under ``logs/`` and Hydra's ``train.log`` and
``.hydra/``.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import re
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type
from tqdm.contrib.logging import logging_redirect_tqdm

from ccrl.agent.learner import Learner, make_learner
from ccrl.agent.models import sizes_from_specs
from ccrl.env.builders import make_env
from ccrl.env.episodes import in_first_episode
from ccrl.env.simulator import AGENTS
from ccrl.env.video import FrameRecorder, first_copy_of_each_env
from ccrl.threads import FreeCoreThreads, ThreadPlan, update_threads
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
    plain_config,
)
from ccrl.training.curriculum import (
    Curriculum,
    make_schedule,
    make_stages,
)
from ccrl.training.evaluation_ahead import (
    EvaluationAhead,
    TrainingState,
    drawing_from,
    evaluation_draws,
)
from ccrl.training.formats import CHECKPOINT_FORMAT
from ccrl.training.levels import Level, level_hash, load_levels
from ccrl.training.loggers import LOGS_DIR, trim_logged_scalars
from ccrl.training.outputs import Report, final_line, progress_text, read_summary, write_summary
from ccrl.training.resume import check_maps, check_resumable, resume_plan
from ccrl.training.rundir import (
    Interrupted,
    StopSignals,
    TrainingError,
    check_new_run,
    never_checkpointed,
    owned,
)
from ccrl.training.stage_envs import StageEnvs, check_one_batch

log = logging.getLogger(__name__)

#: Seed streams: training envs and evaluation envs, each re-seeded per evaluation index,
#: and the learner's own draws (minibatches, DrAC rotations).
TRAIN_STREAM, EVAL_STREAM, LEARNER_STREAM = 0, 1, 2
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
        check_resumable(config, state["config"])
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
    threads = update_threads(ThreadPlan.from_setting(config.train.num_threads),
                             config.train.free_cores)
    # The network's initialisation (orthogonal, a QR decomposition) rounds by the thread
    # count: one thread, whatever the machine, train.num_threads or the process set before.
    torch.set_num_threads(1)
    torch.manual_seed(config.seed)
    maps = load_levels(config.maps.train, num_obstacles=config.env.num_obstacles,
                       max_steps=config.env.max_episode_steps,
                       pool_size=config.maps.pool_size,
                       generator_seed=config.maps.generator_seed,
                       fresh=config.maps.buildings is Buildings.fresh)
    check_one_batch(config, maps)
    map_hashes = [level_hash(level) for level in maps]
    if state is not None:
        check_maps(config, state.get("map_hashes"), map_hashes)

    learner = make_learner_for(config, maps[0])
    policy = learner.acting_policy(learner.agent)
    if config.eval.concurrent:
        try:
            drawing_from(policy, torch.Generator())
        except ValueError as error:
            raise ConfigError(f"eval.concurrent=true: {error}") from None
    curriculum = make_curriculum(config, len(maps))
    counters, rows, saved_rng = _restore(config, state, learner, curriculum)
    if state is not None and should_stop(config, counters, curriculum):
        return _finished_already(config, run_dir, counters, curriculum, rows)
    if on_start is not None:
        on_start()
    if state is not None:
        log.info("resumed %s at vector step %d", config.resume, counters["vector_step"])
    resumed_at = counters["transitions"]
    report = Report(config, run_dir, rows, counters["vector_step"])

    def checkpoint(state: TrainingState | None = None) -> int:
        save_checkpoint(run_dir / CHECKPOINT_NAME, _checkpoint(
            config, learner, curriculum, counters, report.metrics.rows, map_hashes, state))
        return counters["vector_step"]

    def record(result: dict, state: TrainingState | None = None) -> bool:
        """Writes an evaluation's ``result``, applies the switch rule and checkpoints
        (``state``: the evaluation's moment, where an update went on beside it); a
        switch closes the stage's envs. Whether the stage switched."""
        nonlocal envs, saved_step
        report.evaluated(evaluation_record(config, result, curriculum, counters), curriculum,
                         counters["vector_step"])
        switched = curriculum.advance()
        saved_step = checkpoint(state)
        if switched:
            with report.timed("switch"):
                envs.close()
            envs = None
        return switched

    def settle(ahead: EvaluationAhead, went_ahead: bool) -> bool:
        """Records the evaluation that ran beside the rollout and update that
        ``went_ahead`` of it; whether they stand: not where the stage switched, the run
        ends, or the evaluation drew other numbers than training skipped."""
        with report.timed("evaluate"):
            result = ahead.result()
        switched = record(result, ahead.state)
        stands = not (switched or should_stop(config, counters, curriculum, signals)
                      or not ahead.drew_as_skipped)
        if went_ahead and not stands:
            ahead.state.restore(learner)
            if envs is not None and config.train.restart_envs_at_eval:
                envs.restart(derive_seed(config.seed, TRAIN_STREAM, counters["evaluations"]))
            elif envs is not None and not should_stop(config, counters, curriculum, signals):
                log.warning("vector step %d: the evaluation drew other random numbers than "
                            "training skipped; the update beside it is done again, but its "
                            "rollout's episodes go on (train.restart_envs_at_eval=false), so "
                            "the run differs from one evaluating in between from here",
                            counters["vector_step"])
        return stands

    envs, saved_step = None, counters["vector_step"]
    ahead: EvaluationAhead | None = None  # running beside the next rollout and update
    try:
        while True:
            if should_stop(config, counters, curriculum, signals):
                if ahead is not None:
                    settle(ahead, went_ahead=False)
                break
            if envs is None:
                envs = _open_stage(config, maps, curriculum, learner, policy, counters, report)
                if saved_rng is not None:  # resumed: every generator as the checkpoint left it
                    set_rng_states(saved_rng)
                    saved_rng = None
            threads.step()
            try:
                with report.timed("collect"):
                    data = envs.collect()
                threads.learn(data.numel())
                stats = _learn(learner, data, report,
                               counters["vector_step"] + config.train.rollout_steps)
            except Exception:
                if ahead is not None:  # its checkpoint first, as had it run in between
                    settle(ahead, went_ahead=True)
                raise
            if ahead is not None:
                stands, ahead = settle(ahead, went_ahead=True), None
                if not stands:
                    continue
            _count(config, counters, curriculum, data)
            _check_finite(stats, learner.agent, counters["vector_step"])
            report.trained(stats, config.train.rollout_steps, counters["vector_step"])
            if counters["vector_step"] // config.eval.every == counters["eval_mark"]:
                continue  # no evaluation due

            threads.step()
            begin_evaluation(config, envs.eval_env, counters)
            if config.eval.concurrent and counters["vector_step"] < config.train.max_steps:
                ahead = EvaluationAhead(
                    functools.partial(sample_episodes, envs.eval_env,
                                      max_steps=config.env.max_episode_steps,
                                      video=config.eval.video),
                    policy, evaluation_draws(envs.eval_env), config.env.max_episode_steps,
                    learner)
                if config.train.restart_envs_at_eval:  # the stage goes on, unless it switches
                    envs.restart(derive_seed(config.seed, TRAIN_STREAM, counters["evaluations"]))
                continue
            with report.timed("evaluate"):
                result = evaluate(envs.eval_env, policy, config.env.max_episode_steps,
                                  config.eval.video)
            if not record(result) and config.train.restart_envs_at_eval:
                envs.restart(derive_seed(config.seed, TRAIN_STREAM, counters["evaluations"]))
    except BaseException:
        # Python joins every child process at exit, and the workers ignore SIGTERM:
        # a run failing with its workers alive would never exit.
        if envs is not None:
            envs.end_workers()
        raise

    if counters["vector_step"] != saved_step:
        # Updates since the last evaluation: kept, though resuming from here starts new
        # episodes rather than repeating an uninterrupted run exactly.
        checkpoint()
    if envs is not None:
        envs.close()
    report.close()
    if isinstance(threads, FreeCoreThreads) and threads.chosen:
        log.info("updates per %s (from the free cores): %s", threads.counts,
                 dict(sorted(threads.chosen.items())))
    summary = write_summary(run_dir, counters, curriculum, report.seconds,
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
        summary = read_summary(path)
    else:
        summary = write_summary(run_dir, counters, curriculum, {}, 0, rows=rows,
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


# -- learner and curriculum -------------------------------------------------------------
def make_learner_for(config: Config, first_level: Level | None = None) -> Learner:
    """The learner of ``config.algorithm.learner`` with a new network on ``config.device``,
    sized from the specs of the env it will see (one copy of the first level,
    ``first_level`` if loaded already, as ``env.*`` configure it)."""
    return make_learner(config.algorithm.learner, model=vars(config.model),
                        sizes=env_sizes(config, first_level), optim=vars(config.optim),
                        device=config.device, seed=derive_seed(config.seed, LEARNER_STREAM))


def env_sizes(config: Config, first_level: Level | None = None) -> dict:
    """The network's input and output sizes (:func:`~ccrl.agent.models.sizes_from_specs`)
    for the envs of ``config``: one copy of the first level (``first_level`` if loaded)."""
    specimen = make_env(config.maps.train[0] if first_level is None else first_level, 1,
                        config.env.settings())
    return sizes_from_specs(specimen.observation_spec, specimen.action_spec)


def make_curriculum(config: Config, num_levels: int) -> Curriculum:
    """The curriculum of ``config.algorithm.schedule`` over ``num_levels`` levels."""
    stages = make_stages(make_schedule(config.algorithm.schedule), num_levels,
                         config.env.num_envs_per_map)
    return Curriculum(stages, window=config.curriculum.window,
                      threshold=config.curriculum.threshold)


def _restore(config: Config, state: dict | None, learner: Learner, curriculum: Curriculum
             ) -> tuple[dict, list[dict], dict | None]:
    """The counters, metrics rows and RNG states to start from: a fresh run's, or those of
    the checkpoint ``state`` after loading its agent, learner state and curriculum."""
    # vector_step: vectorised steps so far; eval_mark: vector_step // eval.every at the
    # last evaluation; evaluations: how many so far (it indexes the env seeds).
    counters = {"vector_step": 0, "transitions": 0, "eval_mark": 0, "evaluations": 0}
    if state is None:
        return counters, [], None
    try:
        learner.agent.load_state_dict(state["agent"])
    except (RuntimeError, KeyError) as error:
        detail = str(error).strip().splitlines()[-1].strip()
        raise ConfigError(f"resume: {config.resume} holds weights of another model than "
                          f"model.*, env.* and algorithm.learner.* give ({detail})") from None
    learner.load_state_dict(state["learner"])
    curriculum.load_state_dict(state["curriculum"])
    counters.update(state["counters"])
    return counters, state["metrics"], state["rng"]


def _open_stage(config: Config, maps: list[Level], curriculum: Curriculum, learner: Learner,
                policy, counters: dict, report: Report) -> StageEnvs:
    """The current stage's envs, seeded by the evaluations so far; logged with the time
    building them took."""
    stage = curriculum.stage
    started = time.perf_counter()
    envs = StageEnvs(config, maps, stage, learner, policy,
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
    report.show(progress_text(curriculum, report.latest))
    return envs


# -- update and evaluation ---------------------------------------------------------------
def _learn(learner: Learner, data: TensorDictBase, report: Report, vector_step: int) -> dict:
    """One update of the learner on ``data``, timed. The first update of a process may
    also compile: it is announced (or it would look hung) and its time reported apart. A NaN
    or inf that breaks a minibatch inside the update (sampling from NaN logits fails) is a
    :class:`TrainingError` like one found after it (:func:`_check_finite`)."""
    started = time.perf_counter()
    compiling = learner.compiles and "first_update" not in report.seconds
    if compiling:
        message = "compiling the loss for the first update (once per process)"
        log.info(message)
        report.bar.set_postfix_str(message)
    try:
        stats = learner.update(data)
    except (RuntimeError, ValueError) as error:
        if not (_NOT_FINITE.search(str(error))
                or not all(torch.isfinite(value).all() for value in learner.parameters)):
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


def evaluate(env: EnvBase, policy, max_steps: int, video: bool = False
             ) -> dict[str, torch.Tensor]:
    """One episode on every copy of a ``[levels, copies]`` env with sampled actions.

    Returns, per level (``[levels]``), the mean final exploration rate, the mean episode
    return (a team's: the mean over its robots) and the mean episode length; with
    ``video``, ``"videos"``: the frames of each level's first copy's episode
    (:mod:`ccrl.env.video`; rendering draws no random numbers).
    """
    with set_exploration_type(ExplorationType.RANDOM):
        return sample_episodes(env, policy, max_steps, video)


@torch.no_grad()
def sample_episodes(env: EnvBase, policy, max_steps: int, video: bool = False
                    ) -> dict[str, torch.Tensor]:
    """:func:`evaluate` with a policy that samples under the interaction type in force."""
    recorder = FrameRecorder(first_copy_of_each_env) if video else None
    # Copies that end early restart (batched envs cannot step part of a worker); only the
    # steps up to each copy's first ``done`` count.
    rollout = env.rollout(max_steps, policy, break_when_any_done=False,
                          auto_cast_to_device=True,
                          **({} if recorder is None else recorder.rollout_kwargs(env)))
    in_episode = in_first_episode(rollout["next", "done"].squeeze(-1))
    returns = step_rewards(rollout).squeeze(-1).masked_fill(~in_episode, 0.0).sum(-1)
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


def step_rewards(rollout: TensorDictBase) -> torch.Tensor:
    """The reward of each step, ``[..., time, 1]``: the robot's, or a team's mean over its
    robots (``("next", "agents", "reward")``, ``[..., time, R, 1]``)."""
    if ("next", "reward") in rollout.keys(include_nested=True):
        return rollout["next", "reward"]
    return rollout["next", AGENTS, "reward"].mean(-2)


def begin_evaluation(config, eval_env, counters) -> None:
    """Seeds the evaluation env for the next evaluation and counts it."""
    eval_env.set_seed(derive_seed(config.seed, EVAL_STREAM, counters["evaluations"]))
    counters["evaluations"] += 1
    counters["eval_mark"] = counters["vector_step"] // config.eval.every


def evaluation_record(config, result: dict, curriculum: Curriculum, counters: dict) -> dict:
    """The rows, scalars, rates and videos of an evaluation's ``result``
    (:func:`evaluate`), its rates recorded in the curriculum."""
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


def _checkpoint(config: Config, learner: Learner, curriculum: Curriculum, counters: dict,
                rows: list[dict], map_hashes: list[str | None],
                state: TrainingState | None = None) -> dict:
    """Everything :func:`train` needs to continue from here (``resume=``); its config
    names the learner (``algorithm.learner._target_``) that reads ``"learner"``. The
    weights, learner state and generators are ``state``'s where given (those of an
    evaluation that ran beside the next update), else the learner's and torch's now."""
    if state is None:
        state = TrainingState(learner.agent.state_dict(), learner.state_dict(), rng_states())
    return {
        "format": CHECKPOINT_FORMAT,
        "agent": state.agent,
        "learner": state.learner,
        "curriculum": curriculum.state_dict(),
        "counters": dict(counters),
        "metrics": rows,
        "rng": state.rng,
        "config": plain_config(config),
        # Per maps.train entry (level_hash): a resume refuses maps edited since.
        "map_hashes": map_hashes,
    }


def _names(levels) -> str:
    return ",".join(f"L{level + 1}" for level in levels)



"""``ccrl-train``: CCPPO, CPPO or PPO on the curriculum of training maps (Hydra config).

Reads top to bottom: maps -> agent -> loss and optimiser -> curriculum -> loop. Each pass
of the loop collects one rollout from the current stage's envs (a TorchRL ``Collector``
on :func:`ccrl.env.builders.make_parallel_env`), runs one PPO+DrAC update on it, and after the
rollout that reaches or crosses a multiple of ``eval.every`` vectorised steps evaluates
every level met so far, writes ``metrics.csv`` and ``checkpoints/last.pt`` and applies the
curriculum's switch rule. A stage switch rebuilds the envs and the collector; the agent,
the optimiser and the counters carry over.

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
import json
import logging
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type
from torchrl.record.loggers import get_logger
from tqdm import tqdm

from ccrl.agent.losses import PPODrACLoss, PPOUpdate, make_advantage
from ccrl.agent.models import ActingPolicy, make_agent
from ccrl.env.builders import make_parallel_env
from ccrl.env.maps import GridMap, load_map
from ccrl.threads import ThreadPlan
from ccrl.training.checkpoint import (
    CHECKPOINT_NAME,
    load_checkpoint,
    rng_states,
    save_checkpoint,
    set_rng_states,
)
from ccrl.training.config import (
    Config,
    ConfigError,
    EnvConfig,
    Logger,
)
from ccrl.training.curriculum import Curriculum, Stage, make_stages

log = logging.getLogger(__name__)

METRIC_COLUMNS = (
    "vector_step", "transitions", "stage", "level", "map", "level_transitions",
    "explore_rate", "return", "episode_steps",
)
#: Seed streams: training envs and evaluation envs, each re-seeded per evaluation index.
TRAIN_STREAM, EVAL_STREAM = 0, 1
#: Config keys a resumed run must share with its checkpoint.
RESUME_KEYS = (
    "seed", "algorithm.schedule", "maps.train", "env.num_envs_per_map",
    "train.rollout_steps", "eval.every", "eval.episodes", "env.lidar", "env.agent_mark",
)




def derive_seed(seed: int, *stream: int) -> int:
    """An independent 32-bit seed for ``(seed, *stream)``."""
    return int(np.random.SeedSequence([seed, *stream]).generate_state(1)[0])


# -- environments ----------------------------------------------------------------------
def make_collector(config: Config, maps: list[GridMap], stage: Stage, policy, seed: int):
    """A collector of ``train.rollout_steps`` vectorised steps on the stage's envs."""
    env = make_parallel_env(
        [maps[level] for level in stage.levels],
        stage.copies,
        num_workers=config.env.num_workers,
        seed=seed,
        success_threshold=config.env.success_threshold,
        **config.env.simulator_kwargs(),
    )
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


def make_eval_env(config: Config, maps: list[GridMap], stage: Stage) -> EnvBase:
    """``eval.episodes`` copies of every level the stage evaluates, batch [levels, copies]."""
    return make_parallel_env(
        [maps[level] for level in stage.evaluated],
        config.eval.episodes,
        num_workers=0,
        success_threshold=config.eval.success_threshold,
        **config.env.simulator_kwargs(),
    )


@torch.no_grad()
def evaluate(env: EnvBase, policy, max_steps: int) -> dict[str, torch.Tensor]:
    """One episode on every copy of a ``[levels, copies]`` env with sampled actions.

    Returns, per level (``[levels]``), the mean final exploration rate, the mean episode
    return and the mean episode length.
    """
    with set_exploration_type(ExplorationType.RANDOM):
        # Copies that end early restart (batched envs cannot step part of a worker);
        # only the steps up to each copy's first ``done`` count.
        rollout = env.rollout(max_steps, policy, break_when_any_done=False,
                              auto_cast_to_device=True)
    done = rollout["next", "done"].squeeze(-1)
    after_end = (done.cumsum(-1) - done.long()) > 0
    returns = rollout["next", "reward"].squeeze(-1).masked_fill(after_end, 0.0).sum(-1)
    steps = (~after_end).sum(-1)
    rates = rollout["next", "explore_rate"].gather(-1, (steps - 1).unsqueeze(-1)).squeeze(-1)
    return {
        "explore_rate": rates.mean(-1),
        "return": returns.mean(-1),
        "episode_steps": steps.float().mean(-1),
    }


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


def make_logger(kind: Logger, run_dir: Path):
    if kind is Logger.none:
        return None
    return get_logger(kind.value, logger_name=str(run_dir), experiment_name="logs")


def _log_scalars(logger, scalars: dict[str, float], step: int) -> None:
    if logger is not None:
        for name, value in scalars.items():
            logger.log_scalar(name, value, step=step)


def _check_resumable(config: Config, saved: dict) -> None:
    current = OmegaConf.to_container(OmegaConf.structured(config), enum_to_str=True)
    current = OmegaConf.create(current)
    # A checkpoint from before the sensor keys existed ran with their defaults.
    sensor = OmegaConf.masked_copy(OmegaConf.structured(EnvConfig), ["lidar", "agent_mark"])
    saved = OmegaConf.merge({"env": OmegaConf.to_container(sensor, enum_to_str=True)},
                            OmegaConf.create(saved))
    for key in RESUME_KEYS:
        now, then = OmegaConf.select(current, key), OmegaConf.select(saved, key)
        if now != then:
            raise ConfigError(f"resume: {key} is {_plain(then)!r} in the checkpoint, "
                              f"{_plain(now)!r} now")


def _plain(value):
    return OmegaConf.to_container(value) if OmegaConf.is_config(value) else value


# -- the run ---------------------------------------------------------------------------
def make_agent_for(config: Config):
    """The actor-critic of ``config.model``, on ``config.device``."""
    return make_agent(
        map_encoder=config.model.map_encoder,
        sensor_encoder=config.model.sensor_encoder,
        channels=config.model.channels,
        hidden_size=config.model.hidden_size,
        precision=config.model.precision.value,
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


def train(config: Config, run_dir: str | Path) -> dict:
    """Runs (or resumes) one training run, writing its outputs into ``run_dir``; returns
    the summary (counters, timings) also written to ``summary.json``."""
    state = load_checkpoint(config.resume) if config.resume else None
    if state is not None:
        _check_resumable(config, state["config"])
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    threads = ThreadPlan.from_setting(config.train.num_threads)
    torch.manual_seed(config.seed)
    maps = [load_map(name) for name in config.maps.train]

    agent = make_agent_for(config)
    policy = ActingPolicy(agent)
    update = make_update(agent, config)
    optimizer = update.optimizer
    curriculum = Curriculum(
        make_stages(config.algorithm.schedule, len(maps), config.env.num_envs_per_map),
        window=config.curriculum.window,
        threshold=config.curriculum.threshold,
    )

    # vector_step: vectorised steps so far; eval_mark: vector_step // eval.every at the
    # last evaluation; evaluations: how many so far (it indexes the env seeds).
    counters = {"vector_step": 0, "transitions": 0, "eval_mark": 0, "evaluations": 0}
    rows, saved_rng = [], None
    if state is not None:
        agent.load_state_dict(state["agent"])
        optimizer.load_state_dict(state["optimizer"])
        curriculum.load_state_dict(state["curriculum"])
        counters.update(state["counters"])
        rows, saved_rng = state["metrics"], state["rng"]
        log.info("resumed %s at vector step %d", config.resume, counters["vector_step"])
    metrics = MetricsFile(run_dir / "metrics.csv", rows)
    logger = make_logger(config.logger, run_dir)
    seconds = defaultdict(float)
    bar = tqdm(total=config.train.max_steps, initial=counters["vector_step"],
               unit="step", disable=not config.progress, dynamic_ncols=True)
    latest: dict[int, float] = {}
    stop = counters["vector_step"] >= config.train.max_steps

    switch_started = time.perf_counter()
    while not stop:
        stage = curriculum.stage
        # Building envs must not move the global generator, or a resumed run would drift.
        with torch.random.fork_rng(devices=[]):
            collector = make_collector(
                config, maps, stage, policy,
                derive_seed(config.seed, TRAIN_STREAM, counters["evaluations"]),
            )
            eval_env = make_eval_env(config, maps, stage)
        switch_seconds = time.perf_counter() - switch_started
        seconds["switch"] += switch_seconds
        log.info(
            "vector step %d: stage %d/%d trains on %s x %d copies, evaluates %s "
            "(envs rebuilt in %.2f s)", counters["vector_step"], curriculum.stage_index + 1,
            len(curriculum.stages), _names(stage.levels), stage.copies,
            _names(stage.evaluated), switch_seconds,
        )
        _log_scalars(logger, {"curriculum/stage": curriculum.stage_index + 1,
                              "curriculum/switch_seconds": switch_seconds},
                     counters["vector_step"])
        if saved_rng is not None:
            set_rng_states(saved_rng)
            saved_rng = None

        rollouts = iter(collector)
        while not stop:
            started = time.perf_counter()
            threads.step()
            data = next(rollouts)
            seconds["collect"] += time.perf_counter() - started
            started = time.perf_counter()
            threads.learn()
            # torch.compile runs inside the first update: say so, or it looks hung.
            compiling = config.loss.compile and "first_update" not in seconds
            if compiling:
                message = "compiling the loss for the first update (once per process)"
                log.info(message)
                bar.set_postfix_str(message)
            stats = update(data)
            if compiling:
                bar.set_postfix_str(_progress_text(curriculum, latest))
            seconds["update"] += time.perf_counter() - started
            # The first update of a process also compiles the loss: report it apart.
            seconds.setdefault("first_update", time.perf_counter() - started)

            counters["vector_step"] += config.train.rollout_steps
            counters["transitions"] += data.numel()
            curriculum.count(config.train.rollout_steps)
            bar.update(config.train.rollout_steps)
            _log_scalars(logger, {f"train/{k}": v for k, v in stats.items()},
                         counters["vector_step"])
            stop = counters["vector_step"] >= config.train.max_steps
            if counters["vector_step"] // config.eval.every == counters["eval_mark"]:
                continue

            started = time.perf_counter()
            threads.step()
            result = _evaluate_stage(config, eval_env, policy, curriculum, counters)
            seconds["evaluate"] += time.perf_counter() - started
            latest.update(result["explore_rate"])
            metrics.write(result["rows"])
            _log_scalars(logger, result["scalars"], counters["vector_step"])
            bar.set_postfix_str(_progress_text(curriculum, latest))
            switched = curriculum.advance()
            save_checkpoint(run_dir / CHECKPOINT_NAME, {
                "agent": agent.state_dict(),
                "optimizer": optimizer.state_dict(),
                "curriculum": curriculum.state_dict(),
                "counters": dict(counters),
                "metrics": metrics.rows,
                "rng": rng_states(),
                "config": OmegaConf.to_container(OmegaConf.structured(config),
                                                 enum_to_str=True),
            })
            stop = stop or (curriculum.finished and config.curriculum.stop_when_converged)
            if switched:
                break
            if config.train.restart_envs_at_eval and not stop:
                collector.set_seed(
                    derive_seed(config.seed, TRAIN_STREAM, counters["evaluations"])
                )
                collector.reset()
        switch_started = time.perf_counter()
        collector.shutdown()
        eval_env.close(raise_if_closed=False)  # never started if no evaluation fell in the stage

    bar.close()
    metrics.close()
    summary = _summary(counters, curriculum, seconds)
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    log.info("done: %s", json.dumps(summary))
    return summary


def _evaluate_stage(config, eval_env, policy, curriculum, counters) -> dict:
    """Evaluates the stage's levels; records them in the curriculum and the counters."""
    eval_env.set_seed(derive_seed(config.seed, EVAL_STREAM, counters["evaluations"]))
    result = evaluate(eval_env, policy, config.env.max_episode_steps)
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
    return {"rows": rows, "scalars": scalars, "explore_rate": rates}


def _names(levels) -> str:
    return ",".join(f"L{level + 1}" for level in levels)


def _progress_text(curriculum: Curriculum, latest: dict[int, float]) -> str:
    rates = " ".join(f"L{level + 1} {rate:.2f}" for level, rate in sorted(latest.items()))
    return f"stage {curriculum.stage_index + 1}/{len(curriculum.stages)} | {rates}"


def _summary(counters: dict, curriculum: Curriculum, seconds: dict) -> dict:
    total = sum(value for key, value in seconds.items() if key != "first_update")
    return {
        **counters,
        "stage": curriculum.stage_index + 1,
        "finished": curriculum.finished,
        "level_transitions": curriculum.level_transitions,
        "seconds": {key: round(value, 2) for key, value in seconds.items()},
        "transitions_per_s": round(counters["transitions"] / total, 1) if total else None,
    }

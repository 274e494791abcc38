"""``ccrl-train [overrides]``: the Hydra entry point of :func:`ccrl.training.loop.train`.

``ccrl-train --help`` lists every key with its description and value (the schema's
``help`` texts, through the ``ccrl.keys`` resolver that :func:`register_configs` adds).
"""

from __future__ import annotations

import shlex
import shutil
import sys
from pathlib import Path

import hydra
from hydra import compose, initialize_config_module
from hydra.core.hydra_config import HydraConfig
from hydra.errors import HydraException
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ccrl.cli.overrides import check_sweep, job_naming_override, without_hydra_overrides
from ccrl.env.buildings import GenerationError, is_generated_level
from ccrl.env.maps import MapError, load_map
from ccrl.training.checkpoint import CheckpointError, resolve_checkpoint
from ccrl.training.config import (
    ConfigError,
    override_error,
    register_configs,
    to_config,
)
from ccrl.training.formats import FormatError
from ccrl.training.loop import train
from ccrl.training.resume import AUTO_RESUME, check_resume, resume_plan
from ccrl.training.rundir import (
    LOCK_NAME,
    Interrupted,
    RunDirError,
    TrainingError,
    check_new_run,
    check_not_in_use,
    run_of,
)

#: Where a run keeps Hydra's record of its command, as Hydra itself would.
RECORD_DIR = ".hydra"

register_configs()

#: A single run's directory if it did not exist before this command: the only directory a
#: failed check may remove (a multirun's job directories: none that holds a lock).
_new_run_dir: Path | None = None


@hydra.main(config_path="pkg://ccrl.conf", config_name="config", version_base=None)
def _hydra_main(cfg: DictConfig) -> float | None:
    """One run; returns its ``objective=`` number, which a Hydra sweeper (Optuna)
    optimises."""
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        config = to_config(cfg)
        return train(config, run_dir, lambda: _record_config(cfg, run_dir))[
            config.objective.value]
    except (ConfigError, CheckpointError, MapError, FormatError) as error:
        # A mistake in the command line: one line, no traceback, and no directory left
        # behind that this command made for nothing but Hydra's record of the mistake.
        if not isinstance(error, RunDirError):
            _remove_if_only_hydra(run_dir)
        print(f"ccrl-train: error: {error}", file=sys.stderr)
        sys.exit(2)
    except TrainingError as error:
        print(f"ccrl-train: error: {error}", file=sys.stderr)
        sys.exit(1)
    except GenerationError as error:  # a fresh building no drawing could give, mid-run
        print(f"ccrl-train: error: {error}; resume= continues from the last checkpoint",
              file=sys.stderr)
        sys.exit(1)
    except Interrupted as stop:
        print(f"ccrl-train: {stop}; continue with:\n  {resume_command(stop.run_dir)}",
              file=sys.stderr)
        sys.exit(stop.exit_code)


def _record_config(cfg: DictConfig, run_dir: Path) -> None:
    """Hydra's record of the command (``.hydra/config.yaml``, ``hydra.yaml``,
    ``overrides.yaml``), written by the run once it owns ``run_dir`` and has passed its
    checks. ``conf/config.yaml`` turns Hydra's own writing off (``hydra.output_subdir``),
    which comes before any check: a refused command, a sweep's job among them, would
    rewrite the record of the run it was refused for."""
    hydra_config = HydraConfig.get()
    record = run_dir / RECORD_DIR
    record.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, record / "config.yaml")
    OmegaConf.save(OmegaConf.create({"hydra": hydra_config}), record / "hydra.yaml")
    OmegaConf.save(hydra_config.overrides.task, record / "overrides.yaml")


def resume_command(run_dir: Path) -> str:
    """The command line that continues the run in ``run_dir``: this one's overrides with
    ``resume=`` and ``hydra.run.dir=`` pointing there."""
    kept = [arg for arg in HydraConfig.get().overrides.task
            if arg.split("=", 1)[0].lstrip("+~") not in ("resume", "hydra.run.dir")]
    return shlex.join(["ccrl-train", *kept, f"resume={run_dir}", f"hydra.run.dir={run_dir}"])


def _remove_if_only_hydra(run_dir: Path) -> None:
    """Removes ``run_dir`` if Hydra's ``.hydra/`` and log are all it holds and it is no
    other command's: it has no lock (a starting run holds one before it writes anything
    else), and a single run's directory did not exist before this command."""
    if not run_dir.is_dir() or (run_dir / LOCK_NAME).exists():
        return
    single = HydraConfig.get().mode is RunMode.RUN
    if single and (_new_run_dir is None or _new_run_dir.resolve() != run_dir.resolve()):
        return
    if {path.name for path in run_dir.iterdir()} <= {".hydra", "train.log"}:
        shutil.rmtree(run_dir, ignore_errors=True)


def check_command_line(overrides: list[str]) -> list[str]:
    """Composes the config once before Hydra does, to refuse a bad command line in one
    line before Hydra writes its ``.hydra/`` record anywhere: an unknown key, a wrong type
    or choice (:func:`override_error`), a value out of range, and for a single run a
    directory in use by a live process, one that holds another run, and a ``resume=``
    whose checkpoint was trained under another protocol. A multirun's jobs are composed
    by :func:`check_sweep`, with their maps (each job checks its own directory when it
    starts).

    Returns the command line Hydra gets: with the override that names each job (its
    directory and log lines) by its swept values (:func:`job_naming_override`), and for a
    single run that resumes a run directory, ``hydra.run.dir=`` there unless it gives
    one. A single run's directory that does not exist yet is remembered in
    ``_new_run_dir``: the only one a failed check may remove."""
    global _new_run_dir
    flags = {arg for arg in overrides if arg.startswith("-")}
    if flags and flags <= {"-m", "--multirun"}:
        job_overrides = [arg for arg in overrides if arg not in flags]
        with initialize_config_module("ccrl.conf", version_base=None):
            check_sweep("config", job_overrides, _check_job)
        return _named(overrides, job_overrides)
    if flags:
        return overrides  # --help, --cfg, --config-dir ...: Hydra's business
    with initialize_config_module("ccrl.conf", version_base=None):
        try:
            cfg = compose("config", overrides=overrides, return_hydra_config=True)
        except (HydraException, OmegaConfBaseException) as error:
            if _is_hydra_override_at_fault(overrides):
                # A key of Hydra's own: Hydra reports it in full below.
                return _named(overrides, overrides)
            raise override_error(error) from None
        try:
            config = to_config(compose("config", overrides=overrides))
        except OmegaConfBaseException:
            config = None  # an interpolation only the job can resolve: the job checks
    run_dir = Path(str(OmegaConf.select(cfg, "hydra.run.dir")))
    resume = OmegaConf.select(cfg, "resume")
    if resume not in (None, AUTO_RESUME) and not any(
            arg.lstrip("+").startswith("hydra.run.dir=") for arg in overrides):
        continued = _run_dir_of(resume)
        if continued is not None:
            # Resuming a run continues it where it is, not in a new dated directory.
            run_dir = continued
            overrides = [*overrides, f"hydra.run.dir={_quoted(str(continued))}"]
    check_not_in_use(run_dir)
    resume, restart = resume_plan(run_dir, resume)
    check_new_run(run_dir, resume, restart)
    if config is not None and resume is not None:
        check_resume(config, resume)
    if not run_dir.exists():
        _new_run_dir = run_dir
    return _named(overrides, overrides)


def _named(command_line: list[str], overrides: list[str]) -> list[str]:
    """``command_line`` with the override that names its jobs (:func:`job_naming_override`)."""
    naming = job_naming_override(overrides)
    return command_line if naming is None else [*command_line, naming]


def _run_dir_of(resume: str) -> Path | None:
    """The run directory ``resume=`` continues: the one it names, or the one whose
    ``checkpoints/`` holds the file it names; None for a checkpoint file elsewhere."""
    checkpoint = resolve_checkpoint(resume).resolve()
    run_dir = run_of(checkpoint)
    return None if run_dir == checkpoint.parent else run_dir


def _quoted(value: str) -> str:
    """``value`` as a Hydra override value: quoted, so a path's ``=`` or ``,`` stays."""
    return "'" + value.replace("'", "\\'") + "'"


def _check_job(cfg: DictConfig) -> None:
    """One sweep job's config, checked as its job would check it before training,
    including that every map of ``maps.train`` loads (generated levels are checked by
    :func:`to_config`)."""
    config = to_config(cfg)
    for spec in config.maps.train:
        if not is_generated_level(spec):
            try:
                load_map(spec, num_obstacles=config.env.num_obstacles)
            except (MapError, ValueError) as error:
                raise ConfigError(f"maps.train: {error}") from None


def _is_hydra_override_at_fault(overrides: list[str]) -> bool:
    """Whether the overrides compose without their ``hydra.*`` and ``hydra/`` entries."""
    ours = without_hydra_overrides(overrides)
    if len(ours) == len(overrides):
        return False
    try:
        compose("config", overrides=ours)
    except (HydraException, OmegaConfBaseException):
        return False
    return True


def main() -> None:
    """``ccrl-train [overrides]`` / ``python -m ccrl.cli.train [overrides]``."""
    try:
        sys.argv[1:] = check_command_line(sys.argv[1:])
    except (ConfigError, CheckpointError, MapError) as error:
        print(f"ccrl-train: error: {error}", file=sys.stderr)
        sys.exit(2)
    _hydra_main()


if __name__ == "__main__":
    main()

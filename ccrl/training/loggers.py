"""The TorchRL logger a run writes beside ``metrics.csv`` (``logger=``), and how a resumed
run keeps logging where it left off.

- ``csv`` and ``tensorboard`` write under ``RUN_DIR/logs``. A resumed CSV log first drops
  the rows logged after the checkpoint, so no step appears twice.
- ``wandb`` logs to W&B project ``$WANDB_PROJECT`` (default ``ccrl``), its local files
  under ``RUN_DIR/logs/wandb``. ``WANDB_MODE=offline`` needs no network (``wandb sync``
  uploads later). The run's W&B id is kept in ``RUN_DIR/logs/wandb_run_id``, so a
  resumed run continues the same W&B run rather than starting a second one.
- ``mlflow`` logs to ``$MLFLOW_TRACKING_URI`` when it is set (a lab's server), else to a
  local store in the run directory: ``RUN_DIR/logs/mlflow.db`` (SQLite; MLflow 3 refuses
  new plain-file stores) with artifacts in ``RUN_DIR/logs/mlartifacts``. The experiment is
  ``$MLFLOW_EXPERIMENT_NAME`` (default ``ccrl``), the run is named after the run
  directory, and its id is kept in ``RUN_DIR/logs/mlflow_run_id`` for a resumed run.

W&B and MLflow also get the run's configuration, flattened to dotted keys
(``optim.lr``), once, when the run starts.

With ``eval.video=true`` every evaluation writes a GIF of each evaluated level's first
episode to ``RUN_DIR/logs/videos/eval_L<level>_<vector step>.gif``
(:func:`log_videos`), whatever the logger; W&B logs it as a video under ``eval/L<level>``
at that step, MLflow as an artifact under ``videos/``. TorchRL's own ``log_video`` is not
used: it needs moviepy (W&B, TensorBoard) or torchcodec (MLflow) to encode.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from torchrl.record.loggers import Logger as TorchRLLogger
from torchrl.record.loggers import MLFlowLogger, WandbLogger, get_logger

from ccrl.env.video import VIDEOS_DIR, write_gif
from ccrl.settings import ConfigError
from ccrl.training.config import Logger

#: The TorchRL logger's directory inside a run directory.
LOGS_DIR = "logs"
#: The project / experiment a lab logger files runs under when its variable is unset.
DEFAULT_PROJECT = "ccrl"


def make_logger(kind: Logger, run_dir: Path, config: Mapping[str, Any],
                resumed_at: int | None) -> TorchRLLogger | None:
    """The TorchRL logger ``logger=kind`` names, writing for the run in ``run_dir``.

    ``config`` is the run's configuration as plain containers, ``resumed_at`` the vector
    step of the checkpoint a resumed run continues (None for a new run).
    """
    logs = run_dir / LOGS_DIR
    if kind is Logger.none:
        return None
    if kind in (Logger.csv, Logger.tensorboard):
        if resumed_at is not None:
            trim_logged_scalars(logs, resumed_at)
        return get_logger(kind.value, logger_name=str(run_dir), experiment_name=LOGS_DIR)
    logs.mkdir(parents=True, exist_ok=True)
    if kind is Logger.wandb:
        logger = _wandb_logger(run_dir, logs)
    else:
        logger = _mlflow_logger(run_dir, logs)
    if resumed_at is None:
        logger.log_hparams(flat_config(config))
    return logger


def log_videos(logger: TorchRLLogger | None, logs: Path, videos: Mapping[str, np.ndarray],
               step: int) -> list[Path]:
    """Each of ``videos`` (a tag such as ``eval/L2`` to uint8 frames ``[T, H, W, 3]``) as
    ``logs/videos/TAG_STEP.gif``, then to ``logger`` if it is W&B's or MLflow's; returns
    the GIFs."""
    written = []
    for tag, frames in videos.items():
        path = write_gif(logs / VIDEOS_DIR / f"{tag.replace('/', '_')}_{step}.gif", frames)
        written.append(path)
        if isinstance(logger, WandbLogger):
            import wandb

            logger.log_metrics({tag: wandb.Video(str(path), format="gif")}, step=step)
        elif isinstance(logger, MLFlowLogger):
            import mlflow

            mlflow.log_artifact(str(path), artifact_path=VIDEOS_DIR)
    return written


def trim_logged_scalars(logs: Path, vector_step: int) -> None:
    """Keeps, in every CSV of TorchRL's CSV logger under ``logs`` (rows ``step,value``),
    the rows logged at or before ``vector_step``."""
    for path in logs.glob("**/scalars/**/*.csv"):
        lines = path.read_text().splitlines(keepends=True)
        kept = [line for line in lines if float(line.split(",", 1)[0]) <= vector_step]
        if len(kept) != len(lines):
            path.write_text("".join(kept))


def flat_config(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"optim": {"lr": 3e-4}}`` as ``{"optim.lr": 3e-4}``; lists become strings, which
    both trackers show as they are."""
    flat: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flat_config(value, f"{name}."))
        else:
            flat[name] = str(value) if isinstance(value, (list, tuple)) else value
    return flat


def _wandb_logger(run_dir: Path, logs: Path) -> TorchRLLogger:
    # W&B ids are short lowercase alphanumerics; a random one, then kept for a resume.
    from wandb.errors import UsageError  # installed: the config checked it

    run_id = _kept_run_id(logs / "wandb_run_id", lambda: secrets.token_hex(4))
    try:
        return get_logger("wandb", logger_name=str(logs), experiment_name=run_dir.name,
                          wandb_kwargs={"project": os.environ.get("WANDB_PROJECT", DEFAULT_PROJECT),
                                        "id": run_id, "log_env_packages": False})
    except UsageError as error:  # no API key, above all
        reason = str(error).strip().splitlines()[0].rstrip(".") if str(error).strip() else "UsageError"
        raise ConfigError(f"logger=wandb: {reason} (or WANDB_MODE=offline, or "
                          "logger=csv)") from None


def _mlflow_logger(run_dir: Path, logs: Path) -> TorchRLLogger:
    tracking_uri = os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{logs.resolve()}/mlflow.db"
    return ResumableMLflowLogger(
        exp_name=os.environ.get("MLFLOW_EXPERIMENT_NAME", DEFAULT_PROJECT),
        tracking_uri=tracking_uri,
        artifact_location=(logs.resolve() / "mlartifacts").as_uri(),
        run_name=run_dir.name,
        id_file=logs / "mlflow_run_id",
    )


def _kept_run_id(path: Path, new_id) -> str:
    """The id saved in ``path``, or a new one, saved there first (a resumed run reads it)."""
    if path.is_file():
        return path.read_text().strip()
    run_id = str(new_id())
    path.write_text(run_id + "\n")
    return run_id


class ResumableMLflowLogger(MLFlowLogger):
    """TorchRL's MLflow logger, except that the run is named and kept: TorchRL's starts a
    new, unnamed MLflow run every time, so a resumed ccrl run would split its curves over
    two MLflow runs. This one reopens the run whose id ``id_file`` holds."""

    def __init__(self, *args, run_name: str, id_file: Path, **kwargs):
        self._run_name, self._id_file = run_name, id_file
        super().__init__(*args, **kwargs)

    def _create_experiment(self):
        import mlflow

        experiment = mlflow.get_experiment_by_name(self._mlflow_kwargs["name"])
        self.id = (experiment.experiment_id if experiment is not None
                   else mlflow.create_experiment(**self._mlflow_kwargs))
        saved = self._id_file.read_text().strip() if self._id_file.is_file() else None
        if saved is not None:
            return mlflow.start_run(run_id=saved)
        run = mlflow.start_run(experiment_id=self.id, run_name=self._run_name)
        self._id_file.write_text(run.info.run_id + "\n")
        return run

    def shutdown(self, timeout: float | None = None) -> None:
        import mlflow

        # The run stays active in this process otherwise, and the next run of a sweep
        # that shares the process (Hydra's basic launcher) would log into it.
        super().shutdown(timeout)
        mlflow.end_run()

"""What ``resume=`` means and what a resumed run must share with its checkpoint.

``resume=PATH`` continues the checkpoint of a run directory or file; ``resume=auto`` the
run directory's own when it has one (:func:`resume_plan`). A resume is refused in one line
(:class:`~ccrl.settings.ConfigError`) when the checkpoint was trained under another protocol
(:data:`RESUME_KEYS`) or on map files edited since (their grid hashes,
:func:`~ccrl.training.levels.level_hash`); ``ccrl-train`` checks that before Hydra
writes anything (:func:`check_resume`), and the run again once it has built its levels.
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import OmegaConf

from ccrl.env.buildings import is_generated_level
from ccrl.env.maps import load_map
from ccrl.settings import ConfigError, tagged_keys
from ccrl.training.checkpoint import CHECKPOINT_NAME, load_checkpoint
from ccrl.training.config import Config, EnvConfig, MapsConfig, plain_config
from ccrl.training.levels import level_hash
from ccrl.training.rundir import never_checkpointed

log = logging.getLogger(__name__)

#: Config keys a resumed run must share with its checkpoint: these, and the ``env.*`` keys
#: whose fields are tagged ``resume`` (a group, such as ``env.lidar``, as a whole).
RESUME_KEYS = (
    "seed", "algorithm.schedule", "algorithm.name", "algorithm.learner._target_",
    "maps.train", "maps.pool_size", "maps.generator_seed", "maps.buildings",
    "train.rollout_steps", "eval.every", "eval.episodes", "eval.success_threshold",
    "curriculum.window", "curriculum.threshold",
    *tagged_keys(EnvConfig, "resume", "env."),
)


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


def check_maps(config: Config, saved: list[str | None] | None, now: list[str | None]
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
    check_resumable(config, state["config"])
    if state.get("map_hashes") is not None:  # an older one is warned about by the run
        check_maps(config, state["map_hashes"], [
            None if is_generated_level(spec)
            else level_hash(load_map(spec, num_obstacles=config.env.num_obstacles))
            for spec in config.maps.train])


def check_resumable(config: Config, saved: dict) -> None:
    """Refuses in one line a checkpoint whose config ``saved`` differs from ``config`` in a
    key of :data:`RESUME_KEYS`."""
    current = OmegaConf.create(plain_config(config))
    # A checkpoint from before an env key or the generated-level keys existed ran with
    # their defaults.
    pools = OmegaConf.masked_copy(OmegaConf.structured(MapsConfig),
                                  ["pool_size", "generator_seed", "buildings"])
    saved = OmegaConf.merge({"env": OmegaConf.to_container(OmegaConf.structured(EnvConfig),
                                                           enum_to_str=True),
                             "maps": OmegaConf.to_container(pools, enum_to_str=True)},
                            OmegaConf.create(saved))
    for key in RESUME_KEYS:
        now, then = OmegaConf.select(current, key), OmegaConf.select(saved, key)
        if now != then:
            raise ConfigError(f"resume: {key} is {_plain(then)!r} in the checkpoint, "
                              f"{_plain(now)!r} now")


def _plain(value):
    return OmegaConf.to_container(value) if OmegaConf.is_config(value) else value

"""Checks a command line's overrides before Hydra composes them, for ``ccrl-train`` and
``ccrl-evaluate``: a bad key or value anywhere, in a single run or in any job of a sweep,
becomes one :class:`ConfigError` line instead of Hydra's multi-line report (or a failure
in the fifth job of fifteen)."""

from __future__ import annotations

from collections.abc import Callable

from hydra import compose
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override, ValueType
from hydra.errors import HydraException
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from ccrl.training.config import override_error


def is_hydra_override(arg: str) -> bool:
    """Whether ``arg`` sets one of Hydra's own keys or groups (``hydra.run.dir=``,
    ``hydra/launcher=``, ``+hydra...``): those are Hydra's to check and report."""
    return arg.lstrip("+~").startswith("hydra")


def without_hydra_overrides(overrides: list[str]) -> list[str]:
    return [arg for arg in overrides if not is_hydra_override(arg)]


#: Keys that never name a sweep job's directory: seed and algorithm name every one
#: already (``ALGO_seedS``), the others change how a run is watched or continued, not
#: what it learns.
UNNAMED_KEYS = ("seed", "algorithm", "resume", "progress", "logger", "train.num_threads",
                "train.free_cores")
#: Hydra's list of the keys its ``hydra.job.override_dirname`` leaves out.
EXCLUDE_KEYS = "hydra.job.config.override_dirname.exclude_keys"


def job_naming_override(overrides: list[str]) -> str | None:
    """The Hydra override that makes each job's ``hydra.job.override_dirname`` (and so its
    directory, ``conf/config.yaml``'s ``hydra.sweep.subdir``) hold its values of the keys
    that this multirun sweeps, bar :data:`UNNAMED_KEYS`: every other key of the command
    line is the same in all jobs. The same command line gives the same names, which is how
    ``resume=auto`` finds each job's directory again. None where the command sets the list
    itself or does not parse (Hydra reports that)."""
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except HydraException:
        return None
    if any(override.key_or_group == EXCLUDE_KEYS for override in parsed):
        return None
    ours = [override for override in parsed if not override.is_hydra_override()]
    unnamed = set(UNNAMED_KEYS) | {override.key_or_group for override in ours
                                   if not override.is_sweep_override()}
    return f"{EXCLUDE_KEYS}=[{','.join(repr(key) for key in sorted(unnamed))}]"


def check_sweep(config_name: str, overrides: list[str],
                check: Callable[[DictConfig], None]) -> None:
    """Refuses a multirun whose jobs could not all start, in one line and before any job
    runs: every value of every swept key is composed and given to ``check`` once, beside
    the first value of the other swept keys. Must run inside ``initialize_config_module``.

    Hydra's own keys, a glob over a group's options and a sweeper's search space
    (``interval(...)``) are left to Hydra, and an interpolation only a job can resolve
    (``${hydra:...}``) to the job."""
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except HydraException:
        return  # a syntax error: Hydra reports it in full
    ours = [override for override in parsed if not override.is_hydra_override()]
    if any(override.is_sweep_override() and (not override.is_discrete_sweep()
                                             or override.value_type is ValueType.GLOB_CHOICE_SWEEP)
           for override in ours):
        return
    for job in sweep_probes(ours):
        try:
            cfg = compose(config_name, overrides=job)
        except (HydraException, OmegaConfBaseException) as error:
            raise override_error(error) from None
        try:
            check(cfg)
        except OmegaConfBaseException:
            return  # an interpolation only a job can resolve: the job checks


def sweep_probes(overrides: list[Override]) -> list[list[str]]:
    """Single-job command lines that between them give every swept key each of its values:
    the first job takes every sweep's first value, each further job one other value of one
    sweep."""
    values = {index: list(override.sweep_string_iterator())
              for index, override in enumerate(overrides) if override.is_sweep_override()}

    def job(chosen: dict[int, str]) -> list[str]:
        return [f"{override.get_key_element()}={chosen[index]}" if index in chosen
                else override.input_line for index, override in enumerate(overrides)]

    first = {index: options[0] for index, options in values.items() if options}
    jobs = [job(first)]
    for index, options in values.items():
        jobs += [job({**first, index: option}) for option in options[1:]]
    return jobs

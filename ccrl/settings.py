"""Declaring settings: the dataclass fields every config of ccrl is made of, and their checks.

A setting is a dataclass field with a one-line description (:func:`described`), and a range
where it has one (:func:`bounded`); ``--help`` lists the descriptions (:func:`describe_keys`)
and :func:`check_bounds` keeps the values in range, raising :class:`ConfigError` with a
one-line message naming the key. The env's settings, the learners' and the commands'
configs are all declared this way, each in the module whose job they describe.

Example:
    >>> from dataclasses import dataclass
    >>> @dataclass
    ... class Rollout:
    ...     steps: int = bounded(256, ge=1, help="Vectorised steps per rollout")
    >>> describe_keys(Rollout)
    [('steps', 'Vectorised steps per rollout', 256)]
    >>> check_bounds(Rollout(steps=0), "train.")
    Traceback (most recent call last):
    ...
    ccrl.settings.ConfigError: train.steps must be >= 1, got 0
"""

from __future__ import annotations

import copy
import dataclasses
import math
import typing
from dataclasses import field
from typing import Any


class ConfigError(ValueError):
    """A configuration value out of range; the message is one line naming the key."""


def bounded(default: Any, *, ge: float | None = None, gt: float | None = None,
            le: float | None = None, help: str = "") -> Any:
    """A dataclass field whose value :func:`check_bounds` keeps within the given bounds,
    with its one-line ``help``."""
    return _field(default, help=help, ge=ge, gt=gt, le=le)


def described(default: Any, help: str) -> Any:
    """A dataclass field with a one-line ``help``, which ``--help`` lists."""
    return _field(default, help=help)


def _field(default: Any, **metadata: Any) -> Any:
    if isinstance(default, (list, dict)):  # every instance gets its own copy
        return field(default_factory=lambda: copy.deepcopy(default), metadata=metadata)
    return field(default=default, metadata=metadata)


def describe_keys(schema: type, values: Any = None, prefix: str = ""
                  ) -> list[tuple[str, str, Any]]:
    """``(key, description, value)`` of every leaf key of the dataclass ``schema``, in
    declaration order; the values are those of ``values`` (a config or an instance of the
    schema), else the defaults."""
    values = schema() if values is None else values
    hints = typing.get_type_hints(schema)
    keys = []
    for spec in dataclasses.fields(schema):
        key, value = f"{prefix}{spec.name}", getattr(values, spec.name)
        if dataclasses.is_dataclass(hints[spec.name]):
            keys += describe_keys(hints[spec.name], value, f"{key}.")
        else:
            keys.append((key, spec.metadata.get("help", ""), value))
    return keys


def check_bounds(node: Any, prefix: str = "") -> None:
    """Raises :class:`ConfigError` naming the first field of the dataclass ``node`` (or of
    a dataclass inside it) whose value lies outside its :func:`bounded` range; a bounded
    float must be finite too (NaN and inf fail)."""
    for spec in dataclasses.fields(node):
        value, key = getattr(node, spec.name), f"{prefix}{spec.name}"
        if dataclasses.is_dataclass(value):
            check_bounds(value, f"{key}.")
            continue
        ge, gt, le = (spec.metadata.get(bound) for bound in ("ge", "gt", "le"))
        if (ge, gt, le) != (None, None, None) and isinstance(value, float) \
                and not math.isfinite(value):
            raise ConfigError(f"{key} must be a finite number, got {value}")
        if ge is not None and not value >= ge:
            raise ConfigError(f"{key} must be >= {ge}, got {value}")
        if gt is not None and not value > gt:
            raise ConfigError(f"{key} must be > {gt}, got {value}")
        if le is not None and not value <= le:
            raise ConfigError(f"{key} must be <= {le}, got {value}")

"""Declaring settings: the dataclass fields every config of ccrl is made of, and their checks.

A setting is a dataclass field with a one-line description (:func:`described`), and a range
where it has one (:func:`bounded`); ``--help`` lists the descriptions (:func:`describe_keys`)
and :func:`check_bounds` keeps the values in range, raising :class:`ConfigError` with a
one-line message naming the key. The env's settings, the learners' and the commands'
configs are all declared this way, each in the module whose job they describe.

Tags: keywords of :func:`described` and :func:`bounded` beyond the description and the
bounds go into the field's metadata, for the commands that read them; ``key`` is the
field's name as a config key where its own would mislead (:func:`config_key`).

Keys classes: a settings class that code builds values of (frozen, checking itself, with
objects beside its settings) cannot be a config schema itself, since Hydra makes a frozen
dataclass read-only. :func:`key_fields` and :func:`optional_key_fields` copy its settings
(the fields with a description) into a plain dataclass (:func:`keys_class`), every one
optional in the second, and :func:`from_keys` turns such a config back into the settings
class, so that each setting is declared once.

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
from collections.abc import Callable, Sequence
from dataclasses import field
from functools import partial
from typing import Any, Optional


class ConfigError(ValueError):
    """A configuration value out of range; the message is one line naming the key."""


#: The metadata of :func:`bounded`'s bounds.
BOUNDS = ("ge", "gt", "le")


def bounded(default: Any, *, ge: float | None = None, gt: float | None = None,
            le: float | None = None, help: str = "", **tags: Any) -> Any:
    """A dataclass field whose value :func:`check_bounds` keeps within the given bounds,
    with its one-line ``help`` and its ``tags``."""
    return _field(default, help=help, ge=ge, gt=gt, le=le, **tags)


def described(default: Any, help: str, **tags: Any) -> Any:
    """A dataclass field with a one-line ``help``, which ``--help`` lists, and its
    ``tags``."""
    return _field(default, help=help, **tags)


def _field(default: Any, **metadata: Any) -> Any:
    if isinstance(default, (list, dict)):  # every instance gets its own copy
        return field(default_factory=lambda: copy.deepcopy(default), metadata=metadata)
    return field(default=default, metadata=metadata)


def settings_fields(schema: type) -> list[dataclasses.Field]:
    """The settings of the dataclass ``schema``: its fields with a description. Its other
    fields are no config's keys."""
    return [spec for spec in dataclasses.fields(schema) if "help" in spec.metadata]


def config_key(spec: dataclasses.Field) -> str:
    """A setting's name as a config key: its ``key`` tag, else its own name."""
    return spec.metadata.get("key", spec.name)


def tagged_keys(schema: type, tag: str, prefix: str = "") -> tuple[str, ...]:
    """The keys of the fields of the dataclass ``schema`` whose ``tag`` is set, each after
    ``prefix``, in declaration order; a group (a dataclass-typed field) is one key."""
    return tuple(f"{prefix}{spec.name}" for spec in dataclasses.fields(schema)
                 if spec.metadata.get(tag))


def _every(spec: dataclasses.Field) -> bool:
    return True


def key_fields(settings: type, select: Callable[[dataclasses.Field], bool] = _every, *,
               nested: dict[str, type] | None = None, defaults: dict[str, Any] | None = None,
               renamed: bool = True) -> list[tuple[str, Any, Any]]:
    """The settings of the dataclass ``settings`` that ``select`` accepts, as
    ``(name, type, field)`` of a plain dataclass (:func:`keys_class`), in declaration
    order: the same type, description, bounds and tags, and the same default unless
    ``defaults`` gives another. ``renamed``: named by :func:`config_key`, else by their
    own names. A dataclass-typed setting is a group whose class ``nested`` names (a keys
    class of that type's settings)."""
    hints = typing.get_type_hints(settings)
    chosen = []
    for spec in filter(select, settings_fields(settings)):
        name = config_key(spec) if renamed else spec.name
        default = (defaults or {}).get(spec.name, _default(spec))
        if dataclasses.is_dataclass(hints[spec.name]):
            group = _group(settings, spec, nested)
            chosen.append((name, group, field(default_factory=partial(_to_keys, group, default),
                                              metadata=spec.metadata)))
        else:
            chosen.append((name, hints[spec.name], _field(default, **spec.metadata)))
    return chosen


def optional_key_fields(settings: type, select: Callable[[dataclasses.Field], bool] = _every,
                        *, nested: dict[str, type] | None = None, note: str
                        ) -> list[tuple[str, Any, Any]]:
    """As :func:`key_fields` (renamed), but every setting ``T | None`` with default None:
    unset, it leaves a value chosen elsewhere as it is. Their descriptions end in
    ``; {note}``; their bounds go, since None lies in no range (the settings class checks
    the values it is given). A group's class (``nested``) is of optional keys too."""
    hints = typing.get_type_hints(settings)
    chosen = []
    for spec in filter(select, settings_fields(settings)):
        metadata = {key: value for key, value in spec.metadata.items() if key not in BOUNDS}
        metadata["help"] = f"{spec.metadata['help']}; {note}"
        if dataclasses.is_dataclass(hints[spec.name]):
            group = _group(settings, spec, nested)
            chosen.append((config_key(spec), group, field(default_factory=group,
                                                          metadata=metadata)))
        else:
            chosen.append((config_key(spec), Optional[hints[spec.name]],
                           field(default=None, metadata=metadata)))
    return chosen


def keys_class(name: str, module: str, fields: Sequence[tuple[str, Any, Any]], *,
               doc: str) -> type:
    """A plain dataclass of ``fields`` (:func:`key_fields`) whose name says where it
    lives: assign it to ``name`` in ``module``, so that a config of it pickles, as Hydra's
    joblib and submitit launchers pickle a sweep job's config."""
    return dataclasses.make_dataclass(
        name, fields, namespace={"__doc__": doc, "__module__": module, "__qualname__": name})


def from_keys(settings: type, keys: Any, **changes: Any) -> Any:
    """An instance of the settings dataclass ``settings`` with the values of ``keys`` (a
    config of its :func:`key_fields`, or any object with those attributes), groups
    likewise, and ``changes`` on top; its fields that are not settings keep their
    defaults."""
    hints = typing.get_type_hints(settings)
    values = {}
    for spec in settings_fields(settings):
        value = getattr(keys, config_key(spec))
        values[spec.name] = (from_keys(hints[spec.name], value)
                             if dataclasses.is_dataclass(hints[spec.name]) else value)
    return settings(**{**values, **changes})


def _default(spec: dataclasses.Field) -> Any:
    if spec.default_factory is not dataclasses.MISSING:
        return spec.default_factory()
    return spec.default


def _group(settings: type, spec: dataclasses.Field, nested: dict[str, type] | None) -> type:
    if not nested or spec.name not in nested:
        raise TypeError(f"{settings.__name__}.{spec.name} is a group of settings: name the "
                        f"keys class of its fields in nested")
    return nested[spec.name]


def _to_keys(group: type, value: Any) -> Any:
    """The settings instance ``value`` as an instance of its keys class ``group``."""
    return group(**{config_key(spec): getattr(value, spec.name)
                    for spec in settings_fields(type(value))})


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

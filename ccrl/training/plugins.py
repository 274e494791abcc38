"""Which classes a checkpoint may name: ccrl's own and the installed plugins, nothing else.

Four config keys name code: ``model.map_encoder``, ``model.sensor_encoder`` (a name in
:data:`~ccrl.agent.models.MAP_ENCODERS` / :data:`~ccrl.agent.models.SENSOR_ENCODERS` or
``package.module:Class``), ``env.lidar.model`` (a name in
:data:`~ccrl.env.lidar.LIDAR_MODELS` or an import path) and ``algorithm.learner._target_``
(an import path). Whoever types them on the command
line chooses that code; a checkpoint's config was written by someone else, and importing a
module runs it (an ``evilmod.py`` in the working directory included), so a checkpoint is
data: :func:`untrusted_code` finds the names in its config that are neither

* registered by ccrl (a registry name, or an import path of a class defined in ``ccrl``), nor
* the value of an entry point of the :data:`PLUGIN_GROUP` group, which an installed package
  declares to vouch for its classes (its ``pyproject.toml``)::

      [project.entry-points."ccrl.plugins"]
      noisy_lidar = "noisy_lidar:NoisyLidar"

and nothing outside ccrl is imported to find out. ``ccrl-evaluate`` refuses such a
checkpoint unless ``trust_checkpoint_code=true`` (or the sensing key is given on its command
line, which replaces the checkpoint's). Resuming never reads code names from a checkpoint:
the run continues with the command line's config, which must match it.

Example:
    >>> untrusted_code({"model": {"map_encoder": "os:system"}})
    [('model.map_encoder', 'os:system')]
    >>> untrusted_code({"model": {"map_encoder": "conv"},
    ...                 "env": {"lidar": {"model": "ccrl.env.lidar:SampledLidar"}}})
    []
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

from ccrl.agent.models import MAP_ENCODERS, SENSOR_ENCODERS
from ccrl.env.lidar import LIDAR_MODELS

#: The entry-point group whose values are import paths a checkpoint may name.
PLUGIN_GROUP = "ccrl.plugins"
#: The config keys that name classes to import, and the names each takes without an import.
CODE_KEYS = {"model.map_encoder": MAP_ENCODERS, "model.sensor_encoder": SENSOR_ENCODERS,
             "env.lidar.model": LIDAR_MODELS, "algorithm.learner._target_": {}}


def _split(path: str) -> tuple[str, str]:
    """``(module, attribute)`` of ``"package.module:Class"`` or ``"package.module.Class"``."""
    return path.partition(":")[::2] if ":" in path else path.rpartition(".")[::2]


def plugin_paths() -> set[str]:
    """The import paths of the installed :data:`PLUGIN_GROUP` entry points, in both
    spellings (``module:Class`` and ``module.Class``)."""
    paths = set()
    for point in entry_points(group=PLUGIN_GROUP):
        module, attribute = _split(point.value)
        paths |= {f"{module}:{attribute}", f"{module}.{attribute}"}
    return paths


def is_ccrl_class(path: str) -> bool:
    """Whether ``path`` names a class defined in the ``ccrl`` package. Only ccrl's own
    modules are imported to tell: the package is installed and imported already."""
    module, attribute = _split(path)
    if not attribute or not (module == "ccrl" or module.startswith("ccrl.")):
        return False
    try:
        found = getattr(importlib.import_module(module), attribute)
    except (ImportError, AttributeError):
        return False
    owner = getattr(found, "__module__", "") or ""
    return isinstance(found, type) and (owner == "ccrl" or owner.startswith("ccrl."))


def untrusted_code(config: dict, ignore: tuple[str, ...] = ()) -> list[tuple[str, str]]:
    """``(key, value)`` of every :data:`CODE_KEYS` key of the config dict ``config`` (a
    checkpoint's) that names code neither ccrl's nor an installed plugin's; keys in
    ``ignore`` (set on the command line instead) are skipped."""
    found, plugins = [], None
    for key, registry in CODE_KEYS.items():
        node = config
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if key in ignore or node is None or (isinstance(node, str) and node in registry):
            continue
        if isinstance(node, str) and is_ccrl_class(node):
            continue
        plugins = plugin_paths() if plugins is None else plugins
        if not isinstance(node, str) or node not in plugins:
            found.append((key, node))
    return found

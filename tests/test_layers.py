"""The package's layers import one way only: down (docs/DESIGN.md, "Layers").

Every ``import ccrl...`` of every module, the ones inside functions included, must name
a module of the same or a lower layer; inside ``ccrl.env`` a module may import only the
modules listed before it.
"""

import ast
from pathlib import Path

import pytest

import ccrl

PACKAGE = Path(ccrl.__file__).parent
#: Lowest first. ``ccrl`` itself (the id registration), ``ccrl.threads`` and ``ccrl.settings``
#: (the config fields and their checks) are the base.
LAYERS = ("env", "agent", "training", "experiments", "cli")
#: Inside ccrl.env, lowest first.
ENV_ORDER = ("maps", "map_pool", "actions", "lidar", "kernels", "rendering", "episodes", "rewards",
             "dynamics", "odometry", "settings", "simulator", "transforms", "builders", "frontier",
             "buildings", "building_stream", "gym", "video")


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def ccrl_imports(path: Path) -> set[str]:
    """The ccrl modules a file imports (``from ccrl.a import b`` counts ``ccrl.a.b`` when
    ``b`` is a module, else ``ccrl.a``)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name.startswith("ccrl"))
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("ccrl"):
            for alias in node.names:
                candidate = f"{node.module}.{alias.name}"
                is_module = (PACKAGE.parent / candidate.replace(".", "/")).with_suffix(".py")
                found.add(candidate if is_module.exists() else node.module)
    return found


def rank(module: str) -> tuple[int, int]:
    """(layer, position inside ccrl.env) of a ccrl module."""
    parts = module.split(".")
    if len(parts) < 2 or parts[1] not in LAYERS:
        return (0, 0)
    layer = LAYERS.index(parts[1]) + 1
    if parts[1] == "env" and len(parts) > 2:
        assert parts[2] in ENV_ORDER, f"{module}: add it to ENV_ORDER in this test"
        return (layer, ENV_ORDER.index(parts[2]) + 1)
    return (layer, 0)


MODULES = sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda path: module_name(path))
def test_imports_point_down(path):
    importer = module_name(path)
    for imported in ccrl_imports(path):
        if imported == "ccrl" or imported.startswith("ccrl.conf"):
            continue
        upward = rank(imported)[0] > rank(importer)[0]
        # Inside a layer only ccrl.env has an order; a package's __init__ may import its own.
        sideways = (rank(imported)[0] == rank(importer)[0] == LAYERS.index("env") + 1
                    and importer != "ccrl.env" and rank(imported)[1] >= rank(importer)[1])
        assert not (upward or sideways), f"{importer} imports {imported}, which sits above it"


def test_the_check_sees_an_upward_import(tmp_path):
    # The rule itself: a simulator importing a transform (the old cycle) is caught.
    assert rank("ccrl.env.transforms") > rank("ccrl.env.simulator")
    assert rank("ccrl.training.loop") > rank("ccrl.agent.models")
    assert ccrl_imports(PACKAGE / "cli" / "train.py") >= {"ccrl.training.loop"}

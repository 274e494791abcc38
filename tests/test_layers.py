"""The package's layers import one way only: down (docs/DESIGN.md, "Layers").

Every ``import ccrl...`` of every module, the ones inside functions included, must name
a module of the same or a lower layer; inside ``ccrl.env`` a module may import only the
modules listed before it, and inside the package ``ccrl.env.maps`` likewise.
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
             "team_frontier", "buildings", "building_stream", "gym", "video")
#: Inside ccrl.env.maps, lowest first; the package's ``__init__`` sits above all of them.
MAPS_ORDER = ("grid", "checks", "formats", "resampling", "loading")


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def ccrl_imports(path: Path) -> set[str]:
    """The ccrl modules a file imports (``from ccrl.a import b`` counts ``ccrl.a.b`` when
    ``b`` is a module or a package, else ``ccrl.a``)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name.startswith("ccrl"))
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("ccrl"):
            for alias in node.names:
                candidate = f"{node.module}.{alias.name}"
                path = PACKAGE.parent / candidate.replace(".", "/")
                is_module = path.with_suffix(".py").exists() or (path / "__init__.py").exists()
                found.add(candidate if is_module else node.module)
    return found


def rank(module: str) -> tuple[int, int, int]:
    """(layer, position inside ccrl.env, position inside ccrl.env.maps) of a ccrl module."""
    parts = module.split(".")
    if len(parts) < 2 or parts[1] not in LAYERS:
        return (0, 0, 0)
    layer = LAYERS.index(parts[1]) + 1
    if parts[1] == "env" and len(parts) > 2:
        assert parts[2] in ENV_ORDER, f"{module}: add it to ENV_ORDER in this test"
        position = ENV_ORDER.index(parts[2]) + 1
        if parts[2] != "maps":
            return (layer, position, 0)
        if len(parts) == 3:  # the package itself, whose __init__ imports every submodule
            return (layer, position, len(MAPS_ORDER) + 1)
        assert parts[3] in MAPS_ORDER, f"{module}: add it to MAPS_ORDER in this test"
        return (layer, position, MAPS_ORDER.index(parts[3]) + 1)
    return (layer, 0, 0)


MODULES = sorted(PACKAGE.rglob("*.py"))


def points_down(importer: str, imported: str) -> bool:
    """Whether module ``importer`` may import ``imported``."""
    if imported == "ccrl" or imported.startswith("ccrl.conf"):
        return True
    upward = rank(imported)[0] > rank(importer)[0]
    # Inside a layer only ccrl.env has an order; a package's __init__ may import its own.
    sideways = (rank(imported)[0] == rank(importer)[0] == LAYERS.index("env") + 1
                and importer != "ccrl.env" and rank(imported)[1:] >= rank(importer)[1:])
    return not (upward or sideways)


@pytest.mark.parametrize("path", MODULES, ids=lambda path: module_name(path))
def test_imports_point_down(path):
    importer = module_name(path)
    for imported in ccrl_imports(path):
        assert points_down(importer, imported), f"{importer} imports {imported}, which sits above it"


def test_the_check_sees_an_upward_import(tmp_path):
    # The rule itself: a simulator importing a transform (the old cycle) is caught.
    assert not points_down("ccrl.env.simulator", "ccrl.env.transforms")
    assert not points_down("ccrl.agent.models", "ccrl.training.loop")
    assert ccrl_imports(PACKAGE / "cli" / "train.py") >= {"ccrl.training.loop"}
    # Inside ccrl.env.maps: the grid importing the loader, or a submodule importing the
    # package (whose __init__ imports it back), is caught; the package's own imports and
    # those of a later env module are not.
    upward = tmp_path / "grid.py"
    upward.write_text("from ccrl.env.maps.loading import load_map\nfrom ccrl.env import maps\n")
    assert ccrl_imports(upward) == {"ccrl.env.maps.loading", "ccrl.env.maps"}
    assert not any(points_down("ccrl.env.maps.grid", imported) for imported in ccrl_imports(upward))
    assert points_down("ccrl.env.maps.loading", "ccrl.env.maps.grid")
    assert points_down("ccrl.env.maps", "ccrl.env.maps.loading")
    assert points_down("ccrl.env.map_pool", "ccrl.env.maps")
    assert not points_down("ccrl.env.maps.loading", "ccrl.env.map_pool")

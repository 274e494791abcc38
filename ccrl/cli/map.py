"""``ccrl-map``: check, show, convert, list and generate ground-truth maps from the command line.

    ccrl-map check train/l1_loop my_map.png --obstacles 4
    ccrl-map show test/t3_maze --png maze.png --scale 8
    ccrl-map convert floor.yaml --cell-size 0.5 -o floor.txt
    ccrl-map list
    ccrl-map generate --features loops,rooms --difficulty 0.5 --seed 3 --count 10 -o generated

Exit status 0 when every map is good, 1 when any is not (each bad map gets its one-line
error on stderr), 2 for a usage error.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from ccrl.env.maps import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    GridMap,
    MapError,
    bundled_map_names,
    inner_shape,
    load_map,
    map_to_text,
    read_occupancy,
    read_resampled,
)

#: Gray levels of the paper's map figures: obstacles black, unknown gray, free white.
_DISPLAY_GRAY = {FREE: 255, UNKNOWN: 128, OCCUPIED: 0}


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command == "list":
        print("\n".join(bundled_map_names()))
        return 0
    if args.command == "generate":
        return _generate(parser, args)
    if args.command == "check":
        if args.yaml is not None and len(args.maps) != 1:
            parser.error("--yaml describes one image: give exactly one map with it")
        return _check(args.maps, args.yaml, args.obstacles)
    if args.command == "convert":
        if not args.output.lower().endswith(".txt"):
            parser.error(f"-o/--output: the converted map is ccrl's text format, so name a .txt file, got {args.output!r}")
        return _convert(args.map, args.yaml, args.obstacles, args.cell_size, args.output)
    return _show(args.map, args.yaml, args.obstacles, args.png, args.scale)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ccrl-map", description="Check, show, convert and list ccrl maps.")
    commands = parser.add_subparsers(dest="command", required=True)

    loading = argparse.ArgumentParser(add_help=False)
    loading.add_argument("--yaml", help="ROS map_server yaml describing the image (default: the one beside it)")
    loading.add_argument(
        "--obstacles", type=_non_negative, default=4, help="random obstacles the map must hold (default 4)"
    )

    check = commands.add_parser("check", parents=[loading], help="validate maps")
    check.add_argument("maps", nargs="+", metavar="FILE_OR_NAME")

    show = commands.add_parser("show", parents=[loading], help="print a map as text, optionally save a PNG")
    show.add_argument("map", metavar="FILE_OR_NAME")
    show.add_argument("--png", metavar="OUT.png", help="also write the map as an image")
    show.add_argument("--scale", type=_positive, default=8, help="pixels per cell in the PNG (default 8)")

    convert = commands.add_parser(
        "convert", parents=[loading], help="write a map (e.g. a ROS map at a chosen cell size) as a .txt map"
    )
    convert.add_argument("map", metavar="FILE_OR_NAME")
    convert.add_argument(
        "--cell-size",
        type=_positive_float,
        metavar="METRES",
        help="cell side in metres, at least the yaml's resolution (default: one cell per pixel)",
    )
    convert.add_argument("-o", "--output", required=True, metavar="OUT.txt", help="where to write the text map")

    commands.add_parser("list", help="print the names of the bundled maps")

    generate = commands.add_parser(
        "generate", help="draw seeded buildings, each checked solvable, as .txt maps (docs/GENERATOR.md)"
    )
    generate.add_argument(
        "--features", default="all", metavar="LIST",
        help="comma-separated loops, corridors, rooms, corners; or all, or none (default all)",
    )
    generate.add_argument("--difficulty", type=_fraction, default=0.5, help="0 to 1 (default 0.5)")
    generate.add_argument("--seed", type=_integer, default=0, help="seed of the series (default 0)")
    generate.add_argument("--count", type=_positive, default=1, help="buildings to write (default 1)")
    generate.add_argument("--rows", type=_size_range, default=(20, 30), metavar="LOW-HIGH",
                          help="height in cells of the area drawn in, walls included (default 20-30)")
    generate.add_argument("--cols", type=_size_range, default=(20, 30), metavar="LOW-HIGH",
                          help="width in cells of the area drawn in, walls included (default 20-30)")
    generate.add_argument("--corridor-width", type=_positive, default=3, help="cells (default 3)")
    generate.add_argument("--door-width", type=_positive, default=2, help="cells (default 2)")
    generate.add_argument("--obstacles", type=_non_negative, default=4,
                          help="random obstacles in the solvability check (default 4)")
    generate.add_argument("--max-steps", type=_positive, default=300,
                          help="step limit of the solvability check (default 300)")
    generate.add_argument("-o", "--output", required=True, metavar="DIR",
                          help="folder for the maps (created if missing)")
    return parser


def _check(specs: Sequence[str], yaml_path: str | None, num_obstacles: int) -> int:
    status = 0
    for spec in specs:
        try:
            grid_map = load_map(spec, yaml_path=yaml_path, num_obstacles=num_obstacles)
        except MapError as error:
            print(error, file=sys.stderr)
            status = 1
            continue
        rows, cols = inner_shape(grid_map.grid)
        print(f"ok {spec} ({rows}x{cols} inside, {grid_map.num_cells} cells)")
    return status


def _show(spec: str, yaml_path: str | None, num_obstacles: int, png_path: str | None, scale: int) -> int:
    try:
        grid_map = load_map(spec, yaml_path=yaml_path, num_obstacles=num_obstacles)
    except MapError as error:
        print(error, file=sys.stderr)
        return 1
    print(map_to_text(grid_map.grid), end="")
    if png_path is not None:
        try:
            _display_image(grid_map, scale).save(png_path)
        except (OSError, ValueError) as error:
            print(f"{png_path}: cannot write image: {' '.join(str(error).split())}", file=sys.stderr)
            return 1
    return 0


def _convert(spec: str, yaml_path: str | None, num_obstacles: int, cell_size: float | None, out_path: str) -> int:
    try:
        pixels, resolution = read_occupancy(spec, yaml_path=yaml_path)
        closed = read_resampled(spec, cell_size, yaml_path=yaml_path) if cell_size is not None else None
        grid_map = load_map(spec, yaml_path=yaml_path, num_obstacles=num_obstacles, cell_size=cell_size)
    except MapError as error:
        print(error, file=sys.stderr)
        return 1
    try:
        with open(out_path, "w", encoding="utf-8") as out:
            out.write(map_to_text(grid_map.grid))
    except OSError as error:
        print(f"{out_path}: cannot write map: {' '.join(str(error).split())}", file=sys.stderr)
        return 1
    before = f"{pixels.shape[0]}x{pixels.shape[1]} pixels" + (f" of {resolution:g} m" if resolution else "")
    after = "x".join(str(n - 2 * grid_map.padding) for n in grid_map.shape)
    cells = f"cells of {cell_size:g} m" if cell_size is not None else "cells"
    rows, cols = inner_shape(grid_map.grid)
    print(f"{spec}: {before} -> {after} {cells} ({rows}x{cols} inside), written to {out_path}")
    if closed is not None:
        print(f"{spec}: {closed.summary()}")
    return 0


def _display_image(grid_map: GridMap, scale: int):
    """The building without its padding, ``scale`` pixels per cell, in the paper's gray levels."""
    from PIL import Image

    grid = grid_map.grid
    if grid_map.padding:
        grid = grid[grid_map.padding : -grid_map.padding, grid_map.padding : -grid_map.padding]
    gray = np.zeros(grid.shape, dtype=np.uint8)
    for value, level in _DISPLAY_GRAY.items():
        gray[grid == value] = level
    return Image.fromarray(np.kron(gray, np.ones((scale, scale), dtype=np.uint8)))


def _generate(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """Write buildings 0 .. count - 1 of the seed, one ``.txt`` each, into the output folder."""
    from pathlib import Path

    # Imported here: the generator's solvability check loads TorchRL, which the other
    # subcommands do not need.
    from ccrl.env.buildings import FEATURES, BuildingSpec, GenerationError, generate_building

    named = {"all": FEATURES, "none": ()}.get(args.features)
    if named is None:
        named = tuple(name.strip() for name in args.features.split(","))
        unknown = [name for name in named if name not in FEATURES]
        if unknown:
            parser.error(f"--features: unknown feature {unknown[0]!r}; choose from "
                         f"{', '.join(FEATURES)} (comma-separated), all or none")
    try:
        spec = BuildingSpec(features=named, difficulty=args.difficulty, rows=args.rows, cols=args.cols,
                            corridor_width=args.corridor_width, door_width=args.door_width,
                            num_obstacles=args.obstacles, max_steps=args.max_steps)
    except ValueError as error:
        parser.error(str(error))
    folder = Path(args.output)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        print(f"{folder}: cannot create the folder: {' '.join(str(error).split())}", file=sys.stderr)
        return 1
    for index in range(args.count):
        try:
            building = generate_building(spec, args.seed, index)
        except GenerationError as error:
            print(error, file=sys.stderr)
            return 1
        path = folder / f"{building.name}.txt"
        try:
            path.write_text(f"; {building.source}: drawn by ccrl-map generate (docs/GENERATOR.md)\n"
                            + map_to_text(building.grid), encoding="utf-8")
        except OSError as error:
            print(f"{path}: cannot write map: {' '.join(str(error).split())}", file=sys.stderr)
            return 1
        rows, cols = inner_shape(building.grid)
        print(f"{path} ({rows}x{cols} inside, {building.num_cells} cells)")
    return 0


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _non_negative(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text}")
    return value


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


def _size_range(text: str) -> tuple[int, int]:
    """``LOW-HIGH`` or a single size, in cells."""
    low, _, high = text.partition("-")
    try:
        bounds = (int(low), int(high or low))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LOW-HIGH in cells, such as 20-30, got {text!r}") from None
    if not 12 <= bounds[0] <= bounds[1]:
        raise argparse.ArgumentTypeError(f"need 12 <= LOW <= HIGH, got {text!r}")
    return bounds


if __name__ == "__main__":
    raise SystemExit(main())

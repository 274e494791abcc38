"""``ccrl-map``: check, show, convert and list ground-truth maps from the command line.

    ccrl-map check train/l1_loop my_map.png --obstacles 4
    ccrl-map show test/t3_maze --png maze.png --scale 8
    ccrl-map convert floor.yaml --cell-size 0.5 -o floor.txt
    ccrl-map list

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


if __name__ == "__main__":
    raise SystemExit(main())

"""Map file formats: which suffix holds what, the readers of each, and the text writer.

A map file's reader is chosen by its suffix:

``.txt``
    ``#`` wall, ``.`` free, space or ``?`` outside; one row per line. Lines starting with
    ``;`` are comments. Blank lines at the end are ignored. A row shorter than the longest one
    is completed with outside cells, because editors drop trailing spaces; that is only an
    error ("ragged rows") when it leaves a free cell open to the outside.
``.png`` / ``.pgm``
    Read as 8-bit grayscale. With a ROS map_server ``.yaml`` (same stem beside the image, or
    given explicitly) the pixels are classified by its ``negate``, ``occupied_thresh`` and
    ``free_thresh``; without one, the pixels must be exactly 0, 128 or 255 (the paper's cell
    values).
``.yaml`` / ``.yml``
    A ROS map_server description; loads the ``image`` it names (relative to the yaml).
``.npy``
    A 2-D integer array already holding 0/128/255.

A reader returns the cells as the file holds them (0/128/255 for an image with a yaml: its
pixels classified), before the checks every map goes through
(:mod:`ccrl.env.maps.checks`). What makes a file unreadable in its own format (an unknown
character, ragged rows, a pixel value an image without a yaml may not hold, a yaml missing
a key) is a one-line :class:`~ccrl.env.maps.grid.MapError` naming the file, raised here.
:func:`map_to_text` writes the ``.txt`` format.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from ccrl.env.maps.checks import check_size
from ccrl.env.maps.grid import CELL_VALUES, FREE, OCCUPIED, UNKNOWN, MapError, bounding_box, touches

_TEXT_CELLS = {"#": OCCUPIED, ".": FREE, " ": UNKNOWN, "?": UNKNOWN}
_TEXT_COMMENT = ";"
IMAGE_SUFFIXES = (".png", ".pgm")
_YAML_SUFFIXES = (".yaml", ".yml")
#: Suffixes that hold a map by themselves; a yaml is a description of an image.
MAP_SUFFIXES = (".txt", *IMAGE_SUFFIXES, ".npy")
SUPPORTED_SUFFIXES = (*MAP_SUFFIXES, *_YAML_SUFFIXES)


# --------------------------------------------------------------------------------------------
# File readers: each returns the raw cell array (before validation)


def read_cells(
    path: Path, yaml_path: str | os.PathLike[str] | None
) -> tuple[np.ndarray, list[int] | None, Resolution | None]:
    """The raw cell array of a map file, for text the file line of each cell row, and the
    yaml's resolution where there is a yaml."""
    suffix = path.suffix.lower()
    if suffix == ".txt":
        return (*_read_text(path), None)
    if suffix == ".npy":
        return _read_npy(path), None, None
    if suffix in _YAML_SUFFIXES:
        description = _read_ros_yaml(path)
        if "image" not in description:
            raise MapError(f"{path}: the yaml names no 'image'")
        cells = _read_ros_image(_image_named_by(description, path), description, path)
        return cells, None, Resolution(description.get("resolution"), path)
    yaml_path = _sidecar_yaml(path) if yaml_path is None else Path(yaml_path)
    if yaml_path is None:
        return _read_plain_image(path), None, None
    description = _read_ros_yaml(yaml_path)
    if "image" in description and _image_named_by(description, yaml_path).resolve() != path.resolve():
        raise MapError(f"{yaml_path}: names image {description['image']!r}, not {path.name!r} that it came with")
    return _read_ros_image(path, description, yaml_path), None, Resolution(description.get("resolution"), yaml_path)


def _read_text(path: Path) -> tuple[np.ndarray, list[int]]:
    """Cells and, for each cell row, its 1-based line in the file (comments are skipped)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise MapError(f"{path}: cannot read: {_one_line(error)}") from None
    lines = [line.rstrip("\r") for line in text.split("\n")]
    rows, row_numbers = [], []
    for line_number, line in enumerate(lines, start=1):
        if line.startswith(_TEXT_COMMENT):
            continue
        for column, char in enumerate(line, start=1):
            if char not in _TEXT_CELLS:
                raise MapError(
                    f"{path}: unknown character {char!r} at row {line_number}, column {column} (1-based); "
                    f"use '#' wall, '.' free, ' ' or '?' outside"
                )
        rows.append(line)
        row_numbers.append(line_number)
    while rows and not rows[-1]:
        rows.pop()
        row_numbers.pop()
    if not rows:
        raise MapError(f"{path}: no map rows")

    width = max(len(row) for row in rows)
    cells = np.full((len(rows), width), UNKNOWN, dtype=np.uint8)
    filled_in = np.ones_like(cells, dtype=bool)
    for index, row in enumerate(rows):
        cells[index, : len(row)] = [_TEXT_CELLS[char] for char in row]
        filled_in[index, : len(row)] = False
    _check_ragged_rows(cells, filled_in, [len(row) for row in rows], row_numbers, path)
    return cells, row_numbers


def _check_ragged_rows(
    cells: np.ndarray, filled_in: np.ndarray, lengths: list[int], row_numbers: list[int], path: Path
) -> None:
    """Fail if a cell added to complete a short row touches a free cell."""
    exposed = (cells == FREE) & touches(filled_in)
    if not exposed.any():
        return
    row, col = np.argwhere(exposed)[0]
    height, width = cells.shape
    short = next(
        r for r, c in ((row, col + 1), (row - 1, col), (row + 1, col)) if 0 <= r < height and c < width and filled_in[r, c]
    )
    raise MapError(
        f"{path}: ragged rows: row {row_numbers[short]} has {lengths[short]} characters, fewer than the "
        f"longest row ({cells.shape[1]}), which leaves the free cell at row {row_numbers[row]}, "
        f"column {col + 1} (1-based) open to the outside"
    )


def _read_npy(path: Path) -> np.ndarray:
    headers = {(1, 0): np.lib.format.read_array_header_1_0,
               (2, 0): np.lib.format.read_array_header_2_0}
    try:
        with path.open("rb") as file:
            version = np.lib.format.read_magic(file)
            shape = headers[version](file)[0] if version in headers else None
    except (OSError, ValueError) as error:
        raise MapError(f"{path}: cannot read as .npy: {_one_line(error)}") from None
    if shape is None:
        raise MapError(f"{path}: .npy format version {version} is not supported (save the "
                       "array with numpy.save)")
    check_size(path, shape, "an array")
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as error:
        raise MapError(f"{path}: cannot read as .npy: {_one_line(error)}") from None


def _read_gray_image(path: Path) -> np.ndarray:
    try:
        with Image.open(path) as image:  # reads the header only; convert() decodes
            check_size(path, image.size[::-1], "an image")
            if image.mode.startswith(("I", "F")):
                raise MapError(f"{path}: {image.mode} images are not supported; save it as 8-bit grayscale")
            return np.asarray(image.convert("L"))
    except (OSError, UnidentifiedImageError, Image.DecompressionBombError) as error:
        raise MapError(f"{path}: cannot read image: {_one_line(error)}") from None


def _read_plain_image(path: Path) -> np.ndarray:
    pixels = _read_gray_image(path)
    bad = ~np.isin(pixels, CELL_VALUES)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise MapError(
            f"{path}: pixel value {pixels[row, col]} at row {row + 1}, column {col + 1} (1-based); "
            f"without a ROS .yaml beside it an image must use only 0 free, 128 unknown, 255 occupied"
        )
    return pixels


def _read_ros_yaml(path: Path) -> dict:
    try:
        description = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise MapError(f"{path}: cannot read yaml: {_one_line(error)}") from None
    if not isinstance(description, dict):
        raise MapError(f"{path}: not a ROS map_server yaml (expected a mapping)")
    missing = [key for key in ("negate", "occupied_thresh", "free_thresh") if key not in description]
    if missing:
        raise MapError(f"{path}: missing {', '.join(missing)}")
    if description["negate"] not in (0, 1):
        raise MapError(f"{path}: negate must be 0 or 1, got {description['negate']!r}")
    for key in ("occupied_thresh", "free_thresh"):
        value = description[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
            raise MapError(f"{path}: {key} must be a number in [0, 1], got {value!r}")
    if description["free_thresh"] > description["occupied_thresh"]:
        raise MapError(f"{path}: free_thresh exceeds occupied_thresh")
    if description.get("mode", "trinary") not in ("trinary", "scale"):
        raise MapError(f"{path}: mode {description['mode']!r} is not supported (use trinary)")
    return description


def _image_named_by(description: dict, yaml_path: Path) -> Path:
    image = Path(str(description["image"]))
    return image if image.is_absolute() else yaml_path.parent / image


def _read_ros_image(image_path: Path, description: dict, yaml_path: Path) -> np.ndarray:
    """Classify pixels as ROS map_server does in trinary mode (``scale`` shades become unknown)."""
    if not image_path.is_file():
        raise MapError(f"{yaml_path}: image {str(image_path)!r} not found")
    pixels = _read_gray_image(image_path).astype(np.float64)
    occupancy = pixels / 255.0 if description["negate"] else (255.0 - pixels) / 255.0
    cells = np.full(pixels.shape, UNKNOWN, dtype=np.uint8)
    cells[occupancy > description["occupied_thresh"]] = OCCUPIED
    cells[occupancy < description["free_thresh"]] = FREE
    return cells


def _sidecar_yaml(image_path: Path) -> Path | None:
    for suffix in _YAML_SUFFIXES:
        candidate = image_path.with_suffix(suffix)
        if candidate.is_file():
            return candidate
    return None


@dataclass(frozen=True)
class Resolution:
    """A yaml's ``resolution`` entry as read (metres per pixel, unchecked) and the yaml's path."""

    value: object
    yaml_path: Path

    @property
    def metres(self) -> float | None:
        """The resolution if it is a positive number, else ``None``."""
        value = self.value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            return None
        return float(value)


# --------------------------------------------------------------------------------------------
# Writing


def map_to_text(grid: np.ndarray) -> str:
    """The building (unknown border cropped) in the ``.txt`` format, without trailing spaces.

    Loading the result gives the same map back.
    """
    grid = np.asarray(grid)
    rows, cols = bounding_box(grid != UNKNOWN)
    # Reversed so that the first spelling of a value wins: a space, not '?', for outside.
    to_char = {value: char for char, value in reversed(_TEXT_CELLS.items())}
    lines = ["".join(to_char[int(v)] for v in row).rstrip() for row in grid[rows, cols]]
    return "\n".join(lines) + "\n"


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split())

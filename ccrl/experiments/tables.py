"""Summary rows as text: ``mean +- std`` cells, steps to a rate with how many episodes
reached it, a generated set's spread over its buildings, a team's columns, and the
fixed-width table ``ccrl-evaluate`` prints.

Example:
    >>> row = {"explore_rate_mean": 0.9512, "explore_rate_std": 0.02,
    ...        "steps_95_mean": 120.0, "steps_95_std": 8.25, "reached_95": 3, "episodes": 4}
    >>> mean_std_text(row, "explore_rate", 3), steps_text(row, "95")
    ('0.951 +- 0.020', '120.0 +- 8.2 (3/4)')
"""

from __future__ import annotations

import math

from ccrl.experiments.metrics import ROBOT_PATH_LENGTH


def mean_std_text(row: dict, name: str, digits: int) -> str:
    """``"mean +- std"`` of a summary row's ``name``; "-" where nothing was measured."""
    mean, std = row[f"{name}_mean"], row[f"{name}_std"]
    return "-" if math.isnan(mean) else f"{mean:.{digits}f} +- {std:.{digits}f}"


def steps_text(row: dict, threshold: str) -> str:
    """Steps to exploration rate 0.<threshold> of a summary row: mean +- std over the
    episodes that reached it, with (reached / episodes)."""
    return (f"{mean_std_text(row, f'steps_{threshold}', 1)} "
            f"({row[f'reached_{threshold}']}/{row['episodes']})")


def buildings_text(row: dict) -> str:
    """A generated set's spread over its buildings: the std and the smallest of the
    buildings' mean exploration rates, and the fraction of buildings explored to 0.95 on
    average; "-" for a map."""
    if "buildings" not in row:
        return "-"
    return (f"std {row['building_explore_rate_std']:.3f}, min "
            f"{row['building_explore_rate_min']:.3f}, {row['buildings_explored_95']:.0%} of "
            f"{row['buildings']} >= 0.95")


def is_team_row(row: dict) -> bool:
    """Whether a summary row is a team's (it has a team's metrics)."""
    return row.get("overlap_mean") not in (None, "")


def robot_paths_text(row: dict) -> str:
    """Each robot's mean path length of a team's summary row, ``"41.2 / 39.8"``; "-" for
    one robot's."""
    if not is_team_row(row):
        return "-"
    robots = sorted(int(key.removeprefix(ROBOT_PATH_LENGTH).removesuffix("_mean"))
                    for key in row if key.startswith(ROBOT_PATH_LENGTH)
                    and key.endswith("_mean") and row[key] not in (None, ""))
    return " / ".join(f"{float(row[f'{ROBOT_PATH_LENGTH}{robot}_mean']):.1f}"
                      for robot in robots)


def team_cells(row: dict) -> list[str]:
    """A summary row's team columns: each robot's path (:func:`robot_paths_text`), the
    overlap (mean +- std of its fraction of the known cells) and the fraction of episodes
    ended by a collision between robots; "-" for one robot's."""
    if not is_team_row(row):
        return ["-", "-", "-"]
    return [robot_paths_text(row), mean_std_text(row, "overlap", 3),
            f"{float(row['teammate_collision_rate']):.2f}"]


#: The headers of :func:`team_cells`.
TEAM_HEADERS = ("path per robot", "overlap", "robot collisions")


def format_table(results: list[dict]) -> str:
    """The summary rows as a fixed-width text table: mean +- std; steps over the episodes
    that reached the rate, with (reached / episodes); for generated sets, the spread over
    their buildings (:func:`buildings_text`), in a column of its own when there are any;
    for teams (``path length``: all robots' cells), :func:`team_cells`, in columns of
    their own when there are any."""
    spread = any("buildings" in row for row in results)
    teams = any(is_team_row(row) for row in results)
    header = ["policy", "map", "explore rate",
              *(f"steps to 0.{t}" for t in ("95", "90", "99")), "path length", "collisions",
              *(TEAM_HEADERS if teams else []), *(["per building"] if spread else [])]
    lines = [header]
    for row in results:
        steps = [steps_text(row, t) for t in ("95", "90", "99")]
        lines.append([row["policy"], row["map"], mean_std_text(row, "explore_rate", 3), *steps,
                      mean_std_text(row, "path_length", 1), f"{row['collision_rate']:.2f}",
                      *(team_cells(row) if teams else []),
                      *([buildings_text(row)] if spread else [])])
    widths = [max(len(str(line[i])) for line in lines) for i in range(len(header))]
    return "\n".join("  ".join(str(cell).ljust(width) for cell, width in zip(line, widths))
                     .rstrip() for line in lines)

"""Summary rows as text: mean +- std, steps over the episodes that reached a rate, and the
table ccrl-evaluate prints, with a column for the generated sets' spread when it has one."""

import numpy as np

from ccrl.experiments.metrics import building_spread, summarise
from ccrl.experiments.tables import format_table, mean_std_text, steps_text


def _row(policy: str, map_name: str, rates, steps_95) -> dict:
    """A summary row of episodes with these final rates and steps to 0.95 (NaN: never)."""
    rates, steps_95 = np.asarray(rates, float), np.asarray(steps_95, float)
    metrics = {"explore_rate": rates, "steps_90": steps_95 - 10, "steps_95": steps_95,
               "steps_99": np.full_like(rates, np.nan), "path_length": steps_95,
               "collision": np.zeros_like(rates)}
    return {"policy": policy, "map": map_name, **summarise(metrics)}


def test_steps_count_only_the_episodes_that_reached_the_rate():
    row = _row("frontier", "m", [0.96, 0.97, 0.5], [100.0, 120.0, np.nan])
    assert steps_text(row, "95") == "110.0 +- 10.0 (2/3)"
    assert steps_text(row, "99") == "- (0/3)"  # no episode reached it: nothing to average
    assert mean_std_text(row, "explore_rate", 2) == f"{np.mean([0.96, 0.97, 0.5]):.2f} +- " \
                                                    f"{np.std([0.96, 0.97, 0.5]):.2f}"


def test_the_table_lines_up_its_columns_and_adds_the_spread_only_for_generated_sets():
    plain = [_row("frontier", "tiny/box", [1.0, 1.0], [50.0, 60.0]),
             _row("a much longer policy name", "tiny/corridor", [0.9, 0.8], [np.nan, np.nan])]
    lines = format_table(plain).splitlines()
    assert len(lines) == 3 and "per building" not in lines[0]
    column = lines[0].index("map")
    assert [line[column:].split("  ")[0] for line in lines[1:]] == ["tiny/box", "tiny/corridor"]
    spread = {**plain[0], "map": "generated:rooms@0.5",
              **building_spread([1.0, 0.9], [0, 1], 2)}
    table = format_table([*plain, spread]).splitlines()
    assert table[0].endswith("per building")
    assert table[1].endswith("-") and table[3].endswith("50% of 2 >= 0.95")

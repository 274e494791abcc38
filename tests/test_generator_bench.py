"""ccrl-bench generator: one JSON line per run, with both check routes timed on the same
buildings; bad counts are refused before anything runs."""

import json

import pytest

from ccrl.cli.bench import main


def test_the_generator_bench_reports_both_routes_per_difficulty(capsys):
    assert main(["generator", "--difficulties", "0", "0.5", "--count", "2", "--rounds", "1"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(result) == {"d=0", "d=0.5"}
    for figures in result.values():
        assert set(figures) == {"maps_per_s", "checks_per_s", "rollout_checks_per_s",
                                "check_speedup"}
        assert all(value > 0 for value in figures.values())


@pytest.mark.parametrize("option", ["--count", "--rounds"])
def test_the_generator_bench_refuses_a_count_below_one(option, capsys):
    with pytest.raises(SystemExit) as caught:
        main(["generator", option, "0"])
    assert caught.value.code == 2
    assert f"{option} must be >= 1" in capsys.readouterr().err

"""Behaviour of ccrl.training.formats on the results files: every older format of a result
row and of a summary read as today's, a newer one refused in one line. (Checkpoints:
test_checkpoint; the store's merge of rows of two formats: test_results_store.)"""

import json
import re

import pytest

from ccrl.cli import report as report_cli
from ccrl.experiments.report import find_episodes
from ccrl.experiments.results_store import EPISODES_CSV, RESULTS_CSV, write_csv
from ccrl.training.curriculum import Curriculum, NoCurriculum, make_stages
from ccrl.training.formats import (
    RESULT_ROW_FORMAT,
    SUMMARY_FORMAT,
    FormatError,
    upgrade_result_row,
    upgrade_summary,
)
from ccrl.training.outputs import final_line, read_summary, write_summary

#: An evaluation.csv row and an evaluation_episodes.csv row of format 1, as the CSV reader
#: gives them: no protocol, no format.
FIRST_RESULT = {"policy": "ccppo seed=1", "algorithm": "ccppo", "seed": "1",
                "checkpoint": "run/checkpoints/last.pt", "map": "test/t1", "eval_seed": "0",
                "episodes": "20", "explore_rate_mean": "0.97"}
FIRST_EPISODE = {"policy": "frontier", "algorithm": "frontier", "seed": "", "checkpoint": "",
                 "map": "test/t1", "eval_seed": "3", "episode": "0", "explore_rate": "0.99"}
#: Format 2 before rows carried their format: the protocol tells it.
PROTOCOL = "seed=0 episodes=20 max_steps=2000 greedy=False"
SECOND_RESULT = {**FIRST_RESULT, "protocol": PROTOCOL}

#: summary.json of format 1: the oldest (no stopped_by, no explore_rate) and a later one.
OLDEST_SUMMARY = {"vector_step": 1024, "transitions": 4096, "evaluations": 4, "eval_mark": 4,
                  "stage": 2, "finished": True, "level_transitions": [4096, 0],
                  "seconds": {"collect": 10.0}, "transitions_per_s": 12.5}
FIRST_SUMMARY = {**OLDEST_SUMMARY, "finished": False, "stopped_by": "SIGTERM",
                 "explore_rate": 0.5}


def test_a_result_row_of_the_first_format_records_the_start_of_its_protocol():
    row = upgrade_result_row(FIRST_RESULT, "evaluation.csv")
    assert row == {**FIRST_RESULT, "protocol": "seed=0 episodes=20 ...",
                   "format": RESULT_ROW_FORMAT}
    # An episode row records its seed but not the episode count.
    episode = upgrade_result_row(FIRST_EPISODE, EPISODES_CSV)
    assert (episode["protocol"], episode["format"]) == ("seed=3 ...", RESULT_ROW_FORMAT)
    nothing = {key: value for key, value in FIRST_RESULT.items() if key != "eval_seed"}
    assert upgrade_result_row(nothing, "evaluation.csv")["protocol"] == "..."


def test_a_result_row_of_the_second_format_gains_only_its_number():
    assert upgrade_result_row(SECOND_RESULT, "evaluation.csv") == {
        **SECOND_RESULT, "format": RESULT_ROW_FORMAT}
    written = {**SECOND_RESULT, "format": str(RESULT_ROW_FORMAT)}  # as the CSV gives it
    assert upgrade_result_row(written, "evaluation.csv") == {
        **SECOND_RESULT, "format": RESULT_ROW_FORMAT}


def test_the_format_column_not_the_columns_says_a_rows_format():
    # A row of today's format with an empty protocol is not read as format 1.
    row = {**FIRST_RESULT, "protocol": "", "format": str(RESULT_ROW_FORMAT)}
    assert upgrade_result_row(row, "evaluation.csv")["protocol"] == ""


@pytest.mark.parametrize("found, says", [(str(RESULT_ROW_FORMAT + 1), "is newer than"),
                                         ("two", "is not a format number")])
def test_a_result_row_of_a_format_this_ccrl_does_not_know_is_a_one_line_error(found, says):
    with pytest.raises(FormatError, match=f"^out/evaluation.csv: result row format .* {says}"
                       ) as error:
        upgrade_result_row({**SECOND_RESULT, "format": found}, "out/evaluation.csv")
    assert "\n" not in str(error.value)


def test_a_row_that_names_no_map_is_not_a_results_file():
    row = {key: value for key, value in SECOND_RESULT.items() if key != "map"}
    with pytest.raises(FormatError, match="^x.csv: not a ccrl results file .*'map'"):
        upgrade_result_row(row, "x.csv")


def test_the_report_refuses_an_episodes_file_of_a_newer_format_in_one_line(tmp_path, capsys):
    path = tmp_path / "baselines" / EPISODES_CSV
    path.parent.mkdir()
    write_csv(path, [{**FIRST_EPISODE, "protocol": PROTOCOL, "format": RESULT_ROW_FORMAT + 1}])
    with pytest.raises(FormatError, match=f"^{re.escape(str(path))}: result row format "):
        find_episodes(tmp_path)
    assert report_cli.main([str(tmp_path), "--no-mapping"]) == 2
    error = capsys.readouterr().err
    assert error.startswith(f"ccrl-report: error: {path}: ") and error.count("\n") == 1


def test_every_result_row_file_the_report_reads_goes_through_the_upgrade(tmp_path):
    write_csv(tmp_path / EPISODES_CSV, [FIRST_EPISODE])
    write_csv(tmp_path / RESULTS_CSV, [FIRST_RESULT])
    (row,) = find_episodes(tmp_path)
    assert (row["protocol"], row["format"]) == ("seed=3 ...", RESULT_ROW_FORMAT)


@pytest.mark.parametrize("old", [OLDEST_SUMMARY, FIRST_SUMMARY], ids=["oldest", "stopped_by"])
def test_a_summary_of_the_first_format_reads_as_todays(old):
    summary = upgrade_summary(old, "summary.json")
    assert "finished" not in summary and summary["converged"] == old["finished"]
    assert summary["ended"] == old.get("stopped_by")  # why else it ended, the file does not say
    assert summary["stopped_by"] == old.get("stopped_by")
    assert summary["explore_rate"] == old.get("explore_rate")
    assert summary["wall_s"] is None and summary["format"] == SUMMARY_FORMAT
    assert {key: summary[key] for key in old if key != "finished"} == {
        key: value for key, value in old.items() if key != "finished"}


def test_the_final_line_of_an_upgraded_summary_says_what_the_old_file_knew(tmp_path):
    oldest = upgrade_summary({**OLDEST_SUMMARY, "finished": False}, "summary.json")
    assert final_line(tmp_path, oldest) == (
        f"{tmp_path}: ended at vector step 1024, 4,096 transitions (12.5 transitions/s)")
    stopped = upgrade_summary(FIRST_SUMMARY, "summary.json")
    assert "stopped by SIGTERM at vector step 1024" in final_line(tmp_path, stopped)


def _curriculum() -> Curriculum:
    return Curriculum(make_stages(NoCurriculum(), 1, 1), window=1, threshold=0.95)


def test_write_summary_writes_todays_format_and_read_summary_reads_it_back(tmp_path):
    written = write_summary(tmp_path, {"vector_step": 8, "transitions": 8}, _curriculum(),
                            {"collect": 1.0}, 8, ended="budget", wall_s=2.0)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["format"] == SUMMARY_FORMAT and on_disk == written
    assert read_summary(tmp_path / "summary.json") == written
    # Today's layout without the number (written before it was): the same summary.
    assert upgrade_summary({k: v for k, v in written.items() if k != "format"}, "s") == written


@pytest.mark.parametrize("text, says", [
    (json.dumps({**FIRST_SUMMARY, "format": SUMMARY_FORMAT + 1}), "summary format .* is newer"),
    ("[1, 2]", "not a run summary .not a JSON object"),
    ('{"vector_step": 8', "not a run summary .not JSON")])
def test_a_summary_this_ccrl_cannot_read_is_a_one_line_error_naming_it(tmp_path, text, says):
    path = tmp_path / "summary.json"
    path.write_text(text)
    with pytest.raises(FormatError, match=f"^{re.escape(str(path))}: {says}") as error:
        read_summary(path)
    assert "\n" not in str(error.value)

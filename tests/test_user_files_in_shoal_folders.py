"""Files a user adds to a folder shoal wrote are the user's (issue 7 review).

A results folder (or its ``figures/``) carries shoal's marker, and the marker
lists the files shoal put there. Anything else found in it (a note, a figure
of the user's, another results folder) makes a replace refuse with exit code
2, naming it, and the folder is left byte for byte; before this, a rerun
deleted it silently with exit code 0.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from typer.testing import CliRunner

import shoal
from shoal.cli.main import app
from shoal.report.results import write_results
from shoal.safety import MARKER, OutputTargetError, read_marker, unaccounted
from shoal.scenario.files import load_scenario

runner = CliRunner()
FAST = ("--t-end", "1", "--no-all-readings")


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def snapshot(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def small_result():
    scenario = load_scenario("paper", overrides={"simulation.t_end": 1})
    return shoal.run_scenario(scenario), scenario


@pytest.fixture
def results(work, small_result):
    result, scenario = small_result
    return write_results(result, work / "res", scenario)


def test_the_marker_lists_what_shoal_wrote(results):
    marker = read_marker(results)
    assert set(marker["files"]) == {p.name for p in results.iterdir()} - {MARKER}
    assert unaccounted(results) == []


def test_a_rerun_never_removes_files_the_user_added(work, results):
    (results / "notes.txt").write_text("my notes\n")
    (results / "mine").mkdir()
    (results / "mine" / "data.csv").write_text("1,2\n")
    before = snapshot(results)
    res = invoke("run", "--output", results, *FAST)
    assert res.exit_code == 2, res.output
    assert "notes.txt" in res.output and "mine/" in res.output and "--output" in res.output
    assert snapshot(results) == before
    (results / "notes.txt").unlink()
    (results / "mine" / "data.csv").unlink()
    (results / "mine").rmdir()
    assert invoke("run", "--output", results, *FAST).exit_code == 0


def test_files_added_during_the_run_are_kept(work, results, small_result, monkeypatch):
    import shoal.report.results as output

    result, scenario = small_result
    real = output.provenance

    def meanwhile(*args, **kwargs):
        (results / "user.txt").write_text("arrived during the run")
        return real(*args, **kwargs)

    monkeypatch.setattr(output, "provenance", meanwhile)
    with pytest.raises(OutputTargetError, match="user.txt"):
        write_results(result, results, scenario)
    assert (results / "user.txt").read_text() == "arrived during the run"
    assert [p.name for p in work.iterdir()] == ["res"]  # no temporary sibling left


def test_another_results_folder_inside_is_not_removed_with_it(work, results, small_result):
    result, scenario = small_result
    write_results(result, results / "inner", scenario)
    before = snapshot(results)
    res = invoke("run", "--output", results, *FAST)
    assert res.exit_code == 2 and "inner/" in res.output
    assert snapshot(results) == before


def test_figures_and_report_are_shoal_s_a_user_file_among_them_is_not(work, results, monkeypatch):
    import shoal.report.figures
    import shoal.report.html

    monkeypatch.setattr(shoal.report.figures, "make_figures", lambda *a, **k: [])  # no drawing
    monkeypatch.setattr(
        shoal.report.html, "build_report", lambda *a, **k: "<meta name='generator' content='shoal'>"
    )
    assert invoke("plot", results).exit_code == 0
    assert invoke("report", results).exit_code == 0
    assert "report.html" in read_marker(results)["files"]
    assert invoke("run", "--output", results, *FAST).exit_code == 0  # all of it shoal's
    assert invoke("plot", results).exit_code == 0
    (results / "figures" / "holiday.png").write_bytes(b"\x89PNG mine")
    for args in (("plot", results), ("run", "--output", results, *FAST)):
        res = invoke(*args)
        assert res.exit_code == 2 and "holiday.png" in res.output, res.output
    assert (results / "figures" / "holiday.png").read_bytes() == b"\x89PNG mine"
    # a page of the user's inside the results folder is not overwritten by a report
    mine = results / "page.html"
    mine.write_text("<html>my own page</html>")
    res = invoke("report", results, "--output", mine)
    assert res.exit_code == 2 and "not written by shoal" in res.output
    assert mine.read_text() == "<html>my own page</html>"


@pytest.mark.parametrize("name", ["metrics.csv", "provenance.json", "timeseries.nc"])
def test_a_results_file_changed_after_shoal_wrote_it_is_never_served(work, results, name):
    # The marker holds the SHA-256 of every file shoal wrote; load_results (and so
    # plot, report and animate) refuses a file whose bytes no longer match.
    from shoal.report.results import ResultsError, load_results

    assert load_results(results).metrics is not None  # as written: served
    path = results / name
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01  # one bit
    path.write_bytes(bytes(data))
    with pytest.raises(ResultsError, match=f"{name} changed after shoal wrote it"):
        load_results(results)
    for command in ("plot", "report"):
        res = invoke(command, results)
        assert res.exit_code == 2 and "changed after shoal wrote it" in res.output, res.output


def test_a_results_folder_without_checksums_is_refused(work, results):
    from shoal.report.results import ResultsError, load_results

    (results / MARKER).unlink()
    with pytest.raises(ResultsError, match="carries no checksums"):
        load_results(results)

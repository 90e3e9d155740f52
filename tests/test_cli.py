"""The command line: every command's --help, exit codes, and `shoal run` equal to the preset."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import shoal
from shoal.cli.main import app
from shoal.report.results import provenance
from shoal.scenario.definition import describe_scenario
from shoal.scenario.files import read_spec, resolve

REPO = Path(__file__).resolve().parent.parent
runner = CliRunner()
COMMANDS = ("run", "validate", "scenarios", "show", "plot", "report", "animate")


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


@pytest.mark.parametrize("command", COMMANDS)
def test_help(command):
    res = invoke(command, "--help")
    assert res.exit_code == 0
    assert "Usage" in res.output


def test_top_level_help_lists_the_commands():
    res = invoke("--help")
    assert res.exit_code == 0
    for command in COMMANDS:
        assert command in res.output


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    """`shoal run` with no file: the paper's scenario, in full, with all baseline readings."""
    out = tmp_path_factory.mktemp("cli") / "paper"
    res = invoke("run", "--output", out)
    return res, out


def test_run_without_file_is_the_paper(paper_run):
    res, out = paper_run
    assert res.exit_code == 0, res.output
    assert "Table 3" in res.output and "Baseline readings" in res.output
    assert "scenario paper" in res.output
    for name in ("timeseries.nc", "metrics.csv", "metrics.json", "table3.md", "provenance.json"):
        assert (out / name).is_file()


def test_run_on_paper_toml_equals_the_preset(paper_run):
    _, out = paper_run
    preset = shoal.paper_scenario()
    result = shoal.run_scenario(preset)
    ours = pd.read_csv(out / "metrics.csv")
    expected = shoal.metrics_table(result)
    expected.to_csv(out.parent / "expected.csv", index=False)
    assert ours.equals(pd.read_csv(out.parent / "expected.csv"))
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["scenario_sha256"] == provenance(result, preset)["scenario_sha256"]
    assert prov["scenario"]["choices"] == preset.choices
    assert prov["scenario_file"].endswith("paper.toml")
    assert prov["seed"] is None and "timings_s" in prov
    # the normalized scenario file in provenance resolves to the preset again
    again = resolve(read_spec("p.toml", text=prov["scenario_toml"]))
    assert describe_scenario(again) == describe_scenario(preset)


def test_run_options_override_the_file(tmp_path):
    out = tmp_path / "r"
    res = invoke("run", "paper", "--t-end", 12, "--tau-max", "5,5,2.5", "--baseline", "hard-clip",
                 "--no-all-readings", "--record-interval", 0.5, "--output", out)  # fmt: skip
    assert res.exit_code == 0, res.output
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["scenario"]["options"]["t_end"] == 12
    assert prov["scenario"]["choices"]["tau_max"] == [5, 5, 2.5]
    assert prov["scenario"]["choices"]["baseline_reading"] == "hard-clip"
    assert all(v["tau_max"] == [5, 5, 2.5] for v in prov["scenario"]["vessels"])


def test_run_a_diverging_scenario_exits_1(tmp_path):
    out = tmp_path / "printed"
    res = invoke("run", "--eso-gains", "printed", "--t-end", 80, "--no-all-readings",
                 "--output", out)  # fmt: skip
    assert res.exit_code == 1
    assert "DIVERGED" in res.output
    prov = json.loads((out / "provenance.json").read_text())
    assert "SC-ESO" in prov["diverged"] or "ESO" in prov["diverged"]


@pytest.mark.parametrize(
    "args",
    [["--tau-max", "1,2"], ["--dt", "-1"], ["--baseline", "loose"], ["--eso-gains", "1,x,3"],
     ["no-such-scenario"], ["--threads", "0"]],
)  # fmt: skip
def test_run_bad_input_exits_2_and_runs_nothing(args, tmp_path):
    out = tmp_path / "never"
    res = invoke("run", *args, "--output", out)
    assert res.exit_code == 2, res.output
    assert "bad input" in res.output
    assert not out.exists()


def test_run_bad_file_names_file_and_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((REPO / "scenarios" / "paper.toml").read_text().replace("w = 0.59", "w = 0.9"))
    res = invoke("run", bad, "--output", tmp_path / "out")
    assert res.exit_code == 2
    assert "bad.toml" in res.output and "sc.w" in res.output
    assert not (tmp_path / "out").exists()


def test_validate():
    res = invoke("validate", REPO / "scenarios" / "wedge5.toml")
    assert res.exit_code == 0 and "valid" in res.output and "5 vessels" in res.output


def test_validate_rejects_with_field(tmp_path):
    bad = tmp_path / "gap.toml"
    text = (REPO / "scenarios" / "zigzag.toml").read_text()
    bad.write_text(text.replace("start = [110.0, 50.0]", "start = [111.0, 55.0]"))
    res = invoke("validate", bad)
    assert res.exit_code == 2
    assert "gap.toml" in res.output and "path.segments.4.start" in res.output
    assert "a path with a gap" in res.output


def test_scenarios_lists_the_bundled_ones():
    res = invoke("scenarios")
    assert res.exit_code == 0
    for name in ("paper", "circle", "zigzag", "wedge5"):
        assert name in res.output


def test_show_toml_is_complete_and_re_readable(tmp_path):
    res = invoke("show", "circle")
    assert res.exit_code == 0
    data = tomllib.loads(res.output)
    assert data["simulation"]["t_end"] == pytest.approx(2 * np.pi * 40 / 0.8)
    assert data["eso"]["gains"] == "bandwidth" and data["sc"]["w"] == [0.59] * 3
    f = tmp_path / "shown.toml"
    f.write_text(res.output)
    assert invoke("validate", f).exit_code == 0


def test_show_json_is_the_resolved_scenario():
    res = invoke("show", "paper", "--format", "json")
    assert res.exit_code == 0
    data = json.loads(res.output)
    assert data["vessels"][0]["plant"]["m11"] == pytest.approx(25.8 * 1.05)
    assert data == json.loads(json.dumps(describe_scenario(shoal.paper_scenario())))


def test_results_commands_reject_a_folder_that_is_not_results(tmp_path):
    for command in ("plot", "report", "animate"):
        res = invoke(command, tmp_path)
        assert res.exit_code == 2, command
        assert "not a shoal results folder" in res.output

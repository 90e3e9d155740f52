"""General comparison tables, lost vessels, references and the claim checks (issue 8, 2-3).

The fleets here are the suite's own (4 and 6 vessels, generated in tmp_path),
short (8 s), so that the whole file runs in well under a minute once the
engine is compiled.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rich.console import Console
from typer.testing import CliRunner

from shoal.cli.main import app
from shoal.cli.tables import comparison_tables
from shoal.engine.options import METRIC_FIELDS, SimulationOptions
from shoal.engine.simulation import BatchResult, simulate
from shoal.report.html import (
    FORMATION_TIME,
    FORMATION_TOLERANCE,
    HULL_LENGTH,
    build_report,
    claim_checks,
    saturated_text,
)
from shoal.report.metrics import FU2021, comparison_table, metrics_table, reference_table
from shoal.report.results import Results, load_results
from shoal.scenario.files import load_scenario
from shoal.scenario.schema import ScenarioFileError

REPO = Path(__file__).resolve().parents[1]
PAPER_TOML = REPO / "scenarios" / "paper.toml"
runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A working folder and home of the test's own (shoal writes only there)."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(tmp_path)
    return tmp_path


def fleet_toml(n, schemes, *, far=(), t_end=8.0, record=0.5, extra=""):
    """A scenario of n vessels abreast (5 m apart) on a 20 m line, each starting at its
    place except those in ``far`` (20 m behind it: they cannot form in ``t_end``)."""
    lines = [
        f'name = "fleet{n}"',
        f'description = "{n} vessels abreast on a line"',
        f"schemes = {schemes}",
        'baseline = "hard-clip"',
        "[simulation]",
        f"dt = 0.01\nt_end = {t_end}\nrecord_interval = {record}",
        extra,
        "[path]\nstart = [0.0, 0.0, 0.0]\nspeed = 1.0",
        '[[path.segments]]\ntype = "line"\nlength = 20.0',
    ]
    for i in range(n):
        y = 5.0 * (i - (n - 1) / 2)
        x = -20.0 if i + 1 in far else 0.0
        lines.append(f"[[vessels]]\neta0 = [{x}, {y}, 0.0]\noffset = [0.0, {y}, 0.0]")
    return "\n".join(lines) + "\n"


FOUR_SCHEMES = '["SC-ESO", "ESO", "HGO", "none"]'
OWN_SCHEMES = '[{ name = "sc-hgo", observer = "hgo", saturation = "sc" }, "SC-ESO"]'
PAPER_WORDS = ("paper", "table 3", "claim", "fu et al")


def _expected_cells(mt: pd.DataFrame) -> dict[tuple[str, str], list[str]]:
    """The narrow table's cells, computed here from metrics.csv (not from shoal.cli.main)."""
    schemes = list(dict.fromkeys(mt["scheme"]))
    out = {}
    for sig in ("x", "y", "psi", "ve"):
        for v in sorted(set(mt["vessel"])):
            name = f"|v_e{v}|" if sig == "ve" else f"{sig}_e{v}"
            for method, col in (("IAE", f"iae_{sig}"), ("RMSE", f"rmse_integral_{sig}")):
                vals = [
                    float(mt[(mt.scheme == s) & (mt.vessel == v)][col].iloc[0]) for s in schemes
                ]
                ranks = np.argsort(np.argsort(vals, kind="stable"), kind="stable") + 1
                cells = [f"{x:.4g} ({r})" for x, r in zip(vals, ranks, strict=True)]
                out[(name, method)] = [*cells, schemes[int(np.argmin(vals))]]
    return out


def _rows_of(text: str) -> dict[tuple[str, str], list[str]]:
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.split("│")[1:-1]]
        if len(cells) >= 3 and cells[1] in ("IAE", "RMSE"):
            rows[(cells[0], cells[1])] = cells[2:]
    return rows


@pytest.mark.parametrize(
    ("n", "schemes", "far"), [(4, OWN_SCHEMES, ()), (6, FOUR_SCHEMES, (6,))], ids=["4", "6"]
)
def test_general_tables_for_a_fleet_of_our_own(work, n, schemes, far):
    (work / "fleet.toml").write_text(fleet_toml(n, schemes, far=far))
    res = invoke("run", "fleet.toml", "--output", "out")
    assert res.exit_code == 0, res.output
    text = res.output
    long = [line for line in text.splitlines() if len(line) > 100]
    assert not long, long
    for word in PAPER_WORDS:
        assert word not in text.lower(), word
    assert not (work / "out" / "table3.csv").exists()
    mt = pd.read_csv(work / "out" / "metrics.csv")
    assert len(mt) == n * (2 if n == 4 else 4)
    # every cell of the general table, against metrics.csv
    expected = _expected_cells(mt)
    shown = _rows_of(text)
    assert len(expected) == 4 * n * 2
    assert shown == expected
    # lost vessels: flagged in the terminal and metrics.csv, never formed: lost at 0 s
    lost = mt[mt["lost"]]
    assert set(lost["vessel"]) == set(far)
    assert (lost["time_lost"] == 0.0).all() and lost["time_formed"].isna().all()
    assert mt[~mt["lost"]]["time_lost"].isna().all()
    for r in lost.itertuples():
        assert f"LOST scheme {r.scheme} vessel {r.vessel}: lost at 0 s" in text
    # the report: lost vessels named, no claim checks, no reference table
    html = build_report(load_results(work / "out"))
    assert ('id="lost"' in html) == bool(far)
    assert 'id="checks"' not in html and 'id="table3"' not in html


def test_four_schemes_six_vessels_fit_100_columns(work):
    """The narrow table of 4 schemes x 6 vessels rendered at 100 columns: no line over 100."""
    scenario = load_scenario(_write(work, fleet_toml(6, FOUR_SCHEMES, t_end=2.0, record=0)))
    result = simulate(scenario.runs(), scenario.options)
    mt = metrics_table(result)
    console = Console(width=100, record=True, emoji=False)
    for table in comparison_tables(mt):
        console.print(table)
    text = console.export_text()
    assert max(len(line) for line in text.splitlines()) <= 100
    assert _rows_of(text) == _expected_cells(mt)
    ct = comparison_table(mt)
    assert len(ct) == 4 * 6 * 2
    wide = Console(width=200, record=True, emoji=False)
    for table in comparison_tables(mt, wide=True):
        wide.print(table)
    assert max(len(line) for line in wide.export_text().splitlines()) <= 200


def _write(folder: Path, text: str, name="s.toml") -> Path:
    (folder / name).write_text(text)
    return folder / name


def test_lost_after_forming_matches_the_time_series(work):
    """Vessels that start at their place form at 0 s; a 0.6 m lost threshold is then crossed
    while they catch up with the 1 m/s leader: time_lost is the first record beyond it."""
    text = fleet_toml(4, '["SC-ESO"]', t_end=6.0, record=0.01)
    scenario = load_scenario(
        _write(work, text), {"simulation.lost_threshold": 0.6, "fleet.disturbance": "none"}
    )
    result = simulate(scenario.runs(), scenario.options)
    mt = metrics_table(result)
    pos = np.hypot(result.channel("eta_e")[0, :, :, 0], result.channel("eta_e")[0, :, :, 1])
    t = result.time
    for v in range(4):
        row = mt[mt["vessel"] == v + 1].iloc[0]
        formed = int(np.flatnonzero(pos[:, v] <= 0.5)[0])
        assert row["time_formed"] == pytest.approx(t[formed])
        beyond = np.flatnonzero((pos[:, v] > 0.6) & (np.arange(len(t)) > formed))
        assert beyond.size, "the test must cross the threshold"
        assert bool(row["lost"]) and row["time_lost"] == pytest.approx(t[beyond[0]])
    # the default 5 m threshold is not crossed: not lost
    default = load_scenario(work / "s.toml", {"fleet.disturbance": "none"})
    assert default.options.lost_threshold == 5.0
    mt5 = metrics_table(simulate(default.runs(), default.options))
    assert not mt5["lost"].any() and mt5["time_lost"].isna().all()


def _fake(acc_rows, diverged=()):
    """A BatchResult of one run of len(acc_rows) vessels with chosen accumulators."""
    scenario = load_scenario(PAPER_TOML, {"simulation.t_end": 10.0})
    n = len(acc_rows)
    run = scenario.run_for(scenario.schemes[0])
    acc = np.zeros((1, 3, len(METRIC_FIELDS)))
    f = {k: i for i, k in enumerate(METRIC_FIELDS)}
    for v, (formed, left) in enumerate(acc_rows):
        acc[0, v, f["time_formed"]] = formed
        acc[0, v, f["time_left"]] = left
    failure = np.full((1, 9), np.nan)
    status = np.zeros(1, dtype=np.int64)
    if diverged:
        status[0], failure[0, 0] = 1, 4.5
        acc[0] = np.nan
    res = BatchResult([run], SimulationOptions(t_end=10.0, record_interval=0), np.zeros(0),
                      np.zeros((1, 0, 3, 27)), acc, status, failure, 0.0)  # fmt: skip
    return metrics_table(res).iloc[:n]


def test_lost_definition_on_chosen_accumulators():
    mt = _fake([(-1.0, -1.0), (3.0, 7.0), (2.0, -1.0)])
    assert mt["lost"].tolist() == [True, True, False]
    assert mt["time_lost"].tolist()[:2] == [0.0, 7.0] and math.isnan(mt["time_lost"].iloc[2])
    assert math.isnan(mt["time_formed"].iloc[0]) and mt["time_formed"].iloc[1] == 3.0
    div = _fake([(0.0, -1.0)] * 3, diverged=True)
    assert div["lost"].all() and (div["time_lost"] == 4.5).all()


def test_lost_columns_reach_the_sweep_rows():
    from shoal.study.sweep import metric_names

    names = metric_names()
    assert "lost" in names and "time_lost" in names and "time_formed" in names
    # sweep chunks store every metric as float64: lost is 0.0 / 1.0 there
    mt = _fake([(-1.0, -1.0), (2.0, -1.0), (1.0, 2.0)])
    assert mt["lost"].astype(float).tolist() == [1.0, 0.0, 1.0]


# ---------------------------------------------------------------------------
# References
# ---------------------------------------------------------------------------

OWN_REFERENCE = """
[reference]
title = "Lab trial 12"
schemes = ["SC-ESO", "sc-hgo"]
rows = [
  { signal = "y", vessel = 2, method = "IAE", values = [1.5, 2.5] },
  { signal = "ve", vessel = 4, method = "RMSE", values = [0.5, 0.25] },
]
"""


def test_a_file_declares_its_own_reference(work):
    (work / "own.toml").write_text(fleet_toml(4, OWN_SCHEMES) + OWN_REFERENCE)
    res = invoke("run", "own.toml", "--output", "out")
    assert res.exit_code == 0, res.output
    assert "Lab trial 12: ours / reference" in res.output
    assert "paper" not in res.output.lower() and "claim" not in res.output.lower()
    assert max(len(line) for line in res.output.splitlines()) <= 100
    mt = pd.read_csv(work / "out" / "metrics.csv")
    t3 = pd.read_csv(work / "out" / "table3.csv")
    assert t3["error"].tolist() == ["y_e2", "|v_e4|"]
    ours = mt[(mt.scheme == "sc-hgo") & (mt.vessel == 2)]["iae_y"].iloc[0]
    assert t3["sc-hgo"].iloc[0] == pytest.approx(ours)
    assert t3["reference sc-hgo"].tolist() == [2.5, 0.25]
    assert t3["reference order"].tolist() == ["SC-ESO < sc-hgo", "sc-hgo < SC-ESO"]
    html = build_report(load_results(work / "out"))
    assert "Lab trial 12: ours beside it" in html and 'id="checks"' not in html


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ('schemes = ["SC-ESO", "sc-hgo"]', 'schemes = ["SC-ESO", "nope"]', "reference.schemes.2"),
        ("vessel = 4,", "vessel = 9,", "reference.rows.2.vessel"),
        ("values = [1.5, 2.5]", "values = [1.5]", "reference.rows.1.values"),
        ('title = "Lab trial 12"', 'paper = "fu2021"', "reference"),
        ('method = "IAE"', 'method = "ISE"', "reference.rows.1.method"),
    ],
)
def test_reference_problems_name_the_field(work, old, new, field):
    text = fleet_toml(4, OWN_SCHEMES) + OWN_REFERENCE
    load_scenario(_write(work, text))  # the good file loads
    with pytest.raises(ScenarioFileError) as info:
        load_scenario(_write(work, text.replace(old, new), "bad.toml"))
    fields = [f for f, _ in info.value.problems]
    assert field in fields, info.value
    assert "bad.toml" in str(info.value) and "expected" in str(info.value)


def test_paper_toml_keeps_table_3_and_the_claim_checks(work):
    res = invoke("run", PAPER_TOML, "--t-end", 12, "--no-all-readings", "--output", "out")
    assert res.exit_code == 0, res.output
    assert "Table 3: ours / paper" in res.output
    assert "Checks of the paper's claims" in res.output
    assert max(len(line) for line in res.output.splitlines()) <= 100
    assert (work / "out" / "table3.csv").is_file()
    scenario = load_scenario(PAPER_TOML)
    assert scenario.reference is FU2021
    help_text = invoke("run", "--help").output
    for wrong in ("(paper: 3)", "(paper: 1.05)"):
        assert wrong not in help_text


# ---------------------------------------------------------------------------
# Claim checks: each can fail and can pass
# ---------------------------------------------------------------------------


def _results(overrides=None, table3_best=16, table3_same=16, diverged=None, observer="eso"):
    """Results of the paper's four schemes with chosen metrics (nothing simulated)."""
    base = {
        "time_to_formation": 80.0,
        "peak_tau_c_u": 9.0, "peak_tau_c_v": 9.9, "peak_tau_c_r": 4.0,
        "tau_max_u": 10.0, "tau_max_v": 10.0, "tau_max_r": 5.0,
        "est_fraction_below_after": 0.6, "est_mean_after": 0.01,
        "min_distance": 1.0, "saturated_fraction_v": 0.001, "lost": False,
    }  # fmt: skip
    rows = []
    for scheme in ("SC-ESO", "ESO", "HGO", "none"):
        for v in (1, 2, 3):
            row = {"scheme": scheme, "vessel": v, "diverged": False, **base}
            row.update((overrides or {}).get((scheme, v), {}))
            rows.append(row)
    t3 = pd.DataFrame(
        {
            "SC-ESO best": [i < table3_best for i in range(18)],
            "ours order": ["a" if i < table3_same else "b" for i in range(18)],
            "paper order": ["a"] * 18,
        }
    )
    obs = {"SC-ESO": observer, "ESO": "eso", "HGO": "hgo", "none": "none"}
    prov = {
        "scenario": {
            "options": {"formation_threshold": 0.5, "transient": 100.0},
            "schemes": [{"name": k, "observer": o} for k, o in obs.items()],
            "reference": FU2021.describe(),
        },
        "diverged": diverged or {},
    }
    return Results(Path("."), None, pd.DataFrame(rows), t3, prov)


def _check(results, start):
    return next(c for c in claim_checks(results) if c.claim.startswith(start))


NONE_FAR = {("none", v): {"min_distance": 5.0} for v in (1, 2, 3)}
CASES = {  # claim -> metrics that fail it (the base passes every check)
    "Formation": {("SC-ESO", 2): {"time_to_formation": 89.0}},
    "The SC function": {("SC-ESO", 3): {"peak_tau_c_v": 13.0}},
    "The estimation error": {("SC-ESO", 1): {"est_fraction_below_after": 0.4}},
    "Without observer": NONE_FAR,
}


@pytest.mark.parametrize("start", list(CASES))
def test_each_claim_check_can_fail_and_pass(start):
    assert _check(_results(), start).passed is True
    assert _check(_results(CASES[start]), start).passed is False


def test_formation_tolerance_is_stated_and_applied():
    lo, hi = FORMATION_TIME - FORMATION_TOLERANCE, FORMATION_TIME + FORMATION_TOLERANCE
    c = _check(_results(), "Formation")
    assert f"{FORMATION_TIME:g} +- {FORMATION_TOLERANCE:g} s" in c.claim
    for t, ok in ((lo, True), (hi, True), (hi + 0.1, False), (lo - 0.1, False)):
        over = {("SC-ESO", v): {"time_to_formation": t} for v in (1, 2, 3)}
        assert _check(_results(over), "Formation").passed is ok
    never = {("SC-ESO", 1): {"time_to_formation": float("nan")}}
    assert _check(_results(never), "Formation").passed is False


def test_commanded_not_applied_force_is_checked():
    # the applied force is clipped by the plant; a commanded 13 N must fail the check
    c = _check(_results({("SC-ESO", 2): {"peak_tau_c_v": 13.0}}), "The SC function")
    assert c.passed is False and "vessel 2 v: 13 > 10" in c.measured
    assert "tau_c" in c.claim


def test_table3_rows_and_divergence_checks():
    assert _check(_results(table3_best=16), "SC-ESO has").passed is True
    assert _check(_results(table3_best=15), "SC-ESO has").passed is False
    assert _check(_results(table3_same=16), "The four schemes").passed is True
    assert _check(_results(table3_same=10), "The four schemes").passed is False
    assert _check(_results(), "Every run").passed is True
    assert _check(_results(diverged={"HGO": "diverged at t = 3"}), "Every run").passed is False


def test_estimation_check_is_not_applicable_without_an_observer():
    c = _check(_results(observer="none"), "The estimation error")
    assert c.passed is None and "no observer" in c.measured


def test_no_claim_checks_without_the_paper_reference():
    res = _results()
    res.provenance["scenario"]["reference"] = None
    assert claim_checks(res) == []


def test_one_rounding_of_saturated():
    assert saturated_text(0.001) == "0.1%" and saturated_text(0.0) == "0.0%"
    assert saturated_text(float("nan")) == "-"


def test_reference_table_of_the_paper_is_table3():
    mt = _fake([(0.0, -1.0)] * 3)
    t3 = reference_table(mt, FU2021)
    assert len(t3) == 18 and "SC-ESO vs paper" in t3 and "paper order" in t3
    assert HULL_LENGTH > 0


def test_claims_print_scheme_names_as_text():
    import shoal.cli.main as cli
    from shoal.report.html import Check

    name = "SC $\\frac{$ [/red]"
    with cli.console.capture() as cap:
        cli._print_claims([Check(f"Formation ({name}; pass: 75 +- 10 s)", "[bold]x", False)])
    text = cap.get()
    assert "[/red]" in text and "[bold]x" in text and "FAIL" in text


def test_claims_of_a_diverged_main_scheme_fail_or_are_na():
    res = _results(diverged={"SC-ESO": "run 0 (SC-ESO) diverged at t = 3.00 s"})
    checks = claim_checks(res)
    by_start = {c.claim.split(" ")[0] + " " + c.claim.split(" ")[1]: c for c in checks}
    assert by_start["Formation is"].passed is False
    assert by_start["The SC"].passed is False
    assert by_start["The estimation"].passed is None
    for c in (by_start["Formation is"], by_start["The SC"], by_start["The estimation"]):
        assert c.measured == "SC-ESO: diverged or absent"
    assert by_start["Every run"].passed is False


def test_claims_without_table3_or_the_none_scheme_are_na():
    res = _results()
    res.table3 = None
    c = _check(res, "SC-ESO lowest")
    assert c.passed is None and "did not run" in c.measured
    res = _results()
    res.metrics = res.metrics[res.metrics["scheme"] != "none"]
    c = _check(res, "Without observer")
    assert c.passed is None and "no 'none' scheme" in c.measured


def test_claim_texts_state_what_was_measured():
    c = _check(_results(), "Formation")
    assert c.measured == "last time outside: 80 s / 80 s / 80 s"
    never = _check(_results({("SC-ESO", 2): {"time_to_formation": float("nan")}}), "Formation")
    assert never.measured == "last time outside: 80 s / - s / 80 s (a vessel never formed)"
    est = _check(_results(), "The estimation error")
    assert "under 0.02 N after the transient" in est.claim and "t > 100 s" in est.claim
    assert est.measured == "time under: 60% / 60% / 60%; mean error 0.01 / 0.01 / 0.01 N"
    near = _check(_results(), "Without observer")
    assert near.measured == "least distance 1 m"
    force = _check(_results(), "The SC function")
    assert force.measured == "peak |tau_c| u/v/r: 9/9.9/4 against limits 10/10/5"


# The paper's Table 3 as printed (Fu et al. 2021), transcribed once more: the reference
# numbers that every comparison and claim check uses must not change.
PRINTED_TABLE3 = {
    ("y_e1", "IAE"): (43.5229, 46.8453, 51.0188, 62.3349),
    ("y_e1", "RMSE"): (5.8023, 6.2423, 6.7945, 8.2916),
    ("y_e2", "IAE"): (68.7059, 71.9392, 77.3223, 149.6374),
    ("y_e2", "RMSE"): (9.1452, 9.573, 10.2854, 19.8503),
    ("y_e3", "IAE"): (70.3077, 72.588, 74.1627, 123.3579),
    ("y_e3", "RMSE"): (9.358, 9.6589, 9.8679, 16.3768),
    ("x_e1", "IAE"): (724.661, 788.2075, 789.1343, 864.3512),
    ("x_e1", "RMSE"): (95.979, 104.3932, 104.5158, 114.4674),
    ("x_e2", "IAE"): (905.6605, 1071.9, 1072.9, 1105.4),
    ("x_e2", "RMSE"): (119.9877, 141.9806, 142.1105, 146.4097),
    ("x_e3", "IAE"): (1356.0, 1375.1, 1385.9, 2624.7),
    ("x_e3", "RMSE"): (179.6202, 182.153, 183.576, 347.4835),
    ("|v_e1|", "IAE"): (25.3042, 26.5956, 30.2307, 36.2265),
    ("|v_e1|", "RMSE"): (3.3568, 3.5276, 4.0084, 4.8015),
    ("|v_e2|", "IAE"): (55.9452, 56.5582, 58.0371, 118.0017),
    ("|v_e2|", "RMSE"): (7.9342, 8.0152, 8.2104, 16.1418),
    ("|v_e3|", "IAE"): (61.5521, 59.3313, 64.5834, 80.7873),
    ("|v_e3|", "RMSE"): (8.6783, 8.3844, 9.0763, 11.2202),
}


def test_paper_table3_is_as_printed():
    from shoal.report.metrics import FU2021, PAPER_TABLE3

    assert PAPER_TABLE3 == PRINTED_TABLE3
    assert list(PAPER_TABLE3) == list(PRINTED_TABLE3)  # the paper's row order
    assert FU2021.schemes == ("SC-ESO", "ESO", "HGO", "none")


def test_reference_table_columns_on_chosen_metrics():
    # SC-ESO lowest on y and |v_e|, ESO lowest on x; values 1 (SC-ESO) .. 4 (none) otherwise
    rank = {"SC-ESO": 1.0, "ESO": 2.0, "HGO": 3.0, "none": 4.0}
    rows = []
    for scheme, r in rank.items():
        for v in (1, 2, 3):
            row = {"scheme": scheme, "vessel": v, "diverged": False}
            for sig in ("x", "y", "psi", "ve"):
                value = r
                if sig == "x" and scheme in ("SC-ESO", "ESO"):
                    value = 3 - r  # ESO 1, SC-ESO 2
                row[f"iae_{sig}"] = 10 * value
                row[f"rmse_integral_{sig}"] = value
            rows.append(row)
    t3 = reference_table(pd.DataFrame(rows), FU2021)
    assert t3["SC-ESO best"].tolist() == [not e.startswith("x") for e in t3["error"]]
    for _, row in t3.iterrows():
        x = row["error"].startswith("x")
        assert row["ours order"] == ("ESO < SC-ESO" if x else "SC-ESO < ESO") + " < HGO < none"
        paper = PRINTED_TABLE3[row["error"], row["method"].split(" ")[0]]
        assert row["paper SC-ESO"] == paper[0]
        ours = row["SC-ESO"]
        assert row["SC-ESO vs paper"] == pytest.approx(ours / paper[0] - 1, rel=1e-12)

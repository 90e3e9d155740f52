"""What the files promise, asserted: the seeds recorded with sweep results, the overrides and
hash in provenance.json, and strict JSON (no NaN or Infinity) in every .json shoal writes.

Python's json module reads NaN and Infinity, which no strict JSON reader accepts; here every
file is parsed with those refused.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from shoal.cli.main import app
from shoal.study.execution import run_sweep
from shoal.study.results import load_results
from shoal.study.sweep import load_sweep


def _refuse(name):
    raise ValueError(f"not strict JSON: {name}")


def strict_json(path: Path):
    """The file parsed as strict JSON: NaN, Infinity and -Infinity are errors."""
    return json.loads(path.read_text(encoding="utf-8"), parse_constant=_refuse)


def test_strict_json_refuses_nan():
    with pytest.raises(ValueError, match="NaN"):
        json.loads('{"a": NaN}', parse_constant=_refuse)


# ---------------------------------------------------------------------------
# shoal run: provenance.json and metrics.json
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """`shoal run` of the paper for 6 s, with options and --set, in a work folder."""
    root = tmp_path_factory.mktemp("meta")
    mp = pytest.MonkeyPatch()
    (root / "home").mkdir()
    mp.setenv("HOME", str(root / "home"))
    mp.chdir(root)
    try:
        args = ["run", "paper", "--t-end", "6", "--hgo-gain", "2.5", "--record-interval", "0.5"]
        args += ["--set", "controller.kp=12", "--set", 'baseline="hard-clip"', "--output", "out"]
        res = CliRunner().invoke(app, args, catch_exceptions=False)
    finally:
        mp.undo()
    assert res.exit_code == 0, res.output
    return root / "out"


def test_every_json_file_is_strict(run_folder):
    names = sorted(p.name for p in run_folder.glob("*.json")) + [".shoal-folder.json"]
    assert {"metrics.json", "provenance.json", ".shoal-folder.json"} <= set(names)
    for name in names:
        strict_json(run_folder / name)


def test_metrics_json_is_metrics_csv_with_null_for_missing(run_folder):
    rows = strict_json(run_folder / "metrics.json")
    csv = pd.read_csv(run_folder / "metrics.csv")
    assert len(rows) == len(csv) == 12  # four schemes x three vessels
    assert [list(r) for r in rows] == [list(csv.columns)] * len(rows)
    nulls = 0
    for row, (_, expected) in zip(rows, csv.iterrows(), strict=True):
        for key, value in row.items():
            want = expected[key]
            if isinstance(want, float) and math.isnan(want):
                assert value is None, key
                nulls += 1
            elif isinstance(value, str):
                assert value == want, key
            else:
                assert value == pytest.approx(want, rel=1e-12, abs=0), key
    # 6 s is too short to form: time_to_formation and more are missing, and written as null
    assert nulls > 0
    assert all(r["time_to_formation"] is None for r in rows)


def test_provenance_records_the_overrides_and_the_file(run_folder):
    prov = strict_json(run_folder / "provenance.json")
    assert prov["command"] == "shoal run"
    assert prov["overrides"] == {
        "hgo.gain": 2.5,
        "simulation.t_end": 6.0,
        "simulation.record_interval": 0.5,
        "controller.kp": 12,
        "baseline": "hard-clip",
    }
    # ... and the scenario as resolved is the one with them
    scen = prov["scenario"]
    assert scen["options"]["t_end"] == 6.0 and scen["options"]["record_interval"] == 0.5
    text = json.dumps(scen)
    assert '"gain_Y": 2.5' in text and '"kp": [12.0, 12.0, 12.0]' in text
    file = Path(prov["scenario_file"])
    assert prov["scenario_file_sha256"] == hashlib.sha256(file.read_bytes()).hexdigest()
    resolved = json.dumps(scen, sort_keys=True)
    assert prov["scenario_sha256"] == hashlib.sha256(resolved.encode()).hexdigest()
    assert prov["seed"] is None
    assert prov["runs"] == ["SC-ESO", "ESO", "HGO", "none"]
    assert prov["diverged"] == {}


# ---------------------------------------------------------------------------
# sweeps: the seed and the drawn values of every row
# ---------------------------------------------------------------------------

SEED_SWEEP = """
name = "seeds"
scenario = "paper"
schemes = ["SC-ESO", "none"]
samples = 4
seed = 2027
metrics = ["iae_x", "time_to_formation"]

[set]
"simulation.t_end" = 2

[[parameters]]
path = "controller.kp"
distribution = "uniform"
low = 5
high = 15

[[parameters]]
path = "hgo.gain"
values = [2.0, 4.0]
"""


def _numpy_seed(seed: int, sample: int) -> int:
    """Sample s's seed as the README states it: SeedSequence([seed, s]), 63 bits."""
    state = np.random.SeedSequence([seed, sample]).generate_state(1, np.uint64)[0]
    return int(state >> np.uint64(1))


def test_sweep_rows_record_their_seed_and_draws(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(SEED_SWEEP, encoding="utf-8")
    run_sweep(load_sweep(tmp_path / "s.toml"), tmp_path / "out")
    df = load_results(tmp_path / "out")
    assert len(df) == 2 * 4 * 2 * 3  # points x samples x schemes x vessels
    for (point, sample), rows in df.groupby(["point", "sample"]):
        seed = _numpy_seed(2027, int(sample))
        assert (rows["seed"] == seed).all(), (point, sample)
        u = np.random.default_rng(seed).random(1)[0]
        assert rows["controller.kp"].to_numpy() == pytest.approx(5 + 10 * u, rel=1e-15)
        assert (rows["hgo.gain"] == [2.0, 4.0][int(point)]).all()
    assert df["seed"].nunique() == 4
    # the run index is (point, sample, scheme) in that order: grid point slowest
    schemes = {"SC-ESO": 0, "none": 1}
    expected_run = (df["point"] * 4 + df["sample"]) * 2 + df["scheme"].map(schemes)
    assert (df["run"] == expected_run).all()
    for path in (tmp_path / "out").glob("*.json"):
        strict_json(path)


def test_a_sweep_resumes_only_with_its_chunk_size(tmp_path, monkeypatch):
    from shoal.study.spec import SweepResultsError

    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(SEED_SWEEP, encoding="utf-8")
    out = tmp_path / "out"
    first = run_sweep(load_sweep(tmp_path / "s.toml", chunk_size=4), out)
    assert first.complete and first.runs_run == 16
    again = run_sweep(load_sweep(tmp_path / "s.toml", chunk_size=4), out)
    assert again.complete and again.runs_run == 0  # nothing left to do
    with pytest.raises(SweepResultsError, match="was started with chunk_size 4, not 8"):
        run_sweep(load_sweep(tmp_path / "s.toml", chunk_size=8), out)

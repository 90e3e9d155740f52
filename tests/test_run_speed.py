"""`shoal run` without the heavy imports, and the same files as before (issue 9).

`shoal run` writes its results without xarray, pandas or dask (their imports
cost it about a second), and skips the baseline-reading runs that it has done
already. These tests check that it stays so and that nothing changed for the
user:

* a real `shoal run` in a subprocess imports no dask, distributed, pyarrow,
  pandas, xarray, matplotlib or sweep machinery (``shoal.study``), and scipy
  only through numba (its BLAS check when its CPU target loads);
* the files are the same, byte for byte, as xarray's ``to_netcdf`` and
  pandas' ``to_csv`` write them (also for a diverged run, and for generated
  rows of awkward text and numbers), and read back as before;
* the tables, the claim checks and the baseline readings are the same from
  records as from DataFrames and fresh runs.

No timings here (see benchmarks/bench_run.py).
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rich.console import Console

import shoal
from shoal import safety
from shoal.engine.jit import cache_dir
from shoal.report import metrics, results
from shoal.report.html import check_claims, claim_checks

SRC = Path(__file__).resolve().parents[1] / "src"

# Modules `shoal run` must not import at all (each costs it 0.05-0.5 s).
FORBIDDEN = ("dask", "distributed", "pyarrow", "pandas", "xarray", "matplotlib", "shoal.study")

# Runs `shoal run` and records who imported scipy: the file of the first frame
# outside importlib and scipy for each scipy module first looked up.
_PROBE = r"""
import atexit, json, os, sys

importers = []


class Probe:
    def find_spec(self, name, path=None, target=None):
        if (name == "scipy" or name.startswith("scipy.")) and name not in sys.modules:
            frame = sys._getframe(1)
            while frame is not None:
                f = frame.f_code.co_filename
                if not (f.startswith("<frozen") or "importlib" in f or "/scipy/" in f):
                    importers.append(f)
                    break
                frame = frame.f_back
        return None


sys.meta_path.insert(0, Probe())


@atexit.register
def dump():
    with open(os.environ["PROBE_OUT"], "w") as out:
        json.dump({"modules": sorted(sys.modules), "scipy_importers": sorted(set(importers))}, out)


from shoal._main import main

main(sys.argv[1:])
"""


def _env(tmp_path: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        PYTHONPATH=f"{SRC}{os.pathsep}{env.get('PYTHONPATH', '')}".rstrip(os.pathsep),
        HOME=str(tmp_path / "home"),
        PROBE_OUT=str(tmp_path / "probe.json"),
        COLUMNS="100",
    )
    env.pop("NUMBA_CACHE_DIR", None)
    env.setdefault("SHOAL_CACHE_DIR", str(cache_dir().parent))  # no recompilation (~20 s)
    return env


def test_shoal_run_imports_no_dask_pyarrow_pandas_xarray_or_sweeps(tmp_path):
    (tmp_path / "home").mkdir()
    work = tmp_path / "work"
    work.mkdir()
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, "run", "--output", "out"],
        cwd=work,
        env=_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert {p.name for p in (work / "out").iterdir()} == {
        ".shoal-folder.json", "timeseries.nc", "metrics.csv", "metrics.json", "table3.csv",
        "table3.md", "provenance.json",
    }  # fmt: skip
    probe = json.loads((tmp_path / "probe.json").read_text())
    loaded = [
        m for m in probe["modules"] if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)
    ]
    assert loaded == [], f"`shoal run` imported {loaded[:10]}"
    # numba imports scipy itself (numba/__init__.py, numba/np/linalg.py); shoal must not
    numba_dir = os.path.dirname(__import__("numba").__file__)
    others = [f for f in probe["scipy_importers"] if not f.startswith(numba_dir)]
    assert others == [], f"scipy imported from {others}"
    # the probe sees imports (a probe that saw nothing would pass the line above)
    assert "netCDF4" in probe["modules"] and "numba" in probe["modules"]


def test_import_shoal_stays_lazy():
    code = "import sys, shoal; print(sorted(m for m in sys.modules if m.startswith(('numpy', "
    code += "'numba', 'shoal.'))))"
    out = subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, "PYTHONPATH": str(SRC)},
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert out.strip() == "[]"


def _files_the_old_way(result, folder: Path, scenario=None) -> None:
    """What write_results wrote with xarray and pandas (the code before issue 9)."""
    folder.mkdir()
    ds = results.to_dataset(result)
    if ds.sizes["time"]:
        enc = {name: {"zlib": True, "complevel": 4} for name in results.CHANNELS}
        ds.to_netcdf(folder / "timeseries.nc", engine="netcdf4", encoding=enc)
    mt = metrics.metrics_table(result)
    mt.to_csv(folder / "metrics.csv", index=False)
    (folder / "metrics.json").write_text(
        json.dumps(results._jsonable(mt.to_dict(orient="records")), indent=1)
    )
    reference = scenario.reference if scenario is not None else metrics.FU2021
    if reference is not None:
        t3 = metrics.reference_table(mt, reference)
        (folder / "table3.md").write_text(results.markdown_table(t3))
        t3.to_csv(folder / "table3.csv", index=False)


NAMES = ("timeseries.nc", "metrics.csv", "metrics.json", "table3.md", "table3.csv")


@pytest.mark.parametrize("which", ["paper", "printed"])
def test_written_files_are_the_same_bytes_as_with_xarray_and_pandas(
    which, paper_result, printed_result, tmp_path
):
    result = paper_result if which == "paper" else printed_result
    if which == "printed":
        assert result.diverged.any()  # NaN records and metrics in the files
    old, new = tmp_path / "old", tmp_path / "new"
    _files_the_old_way(result, old)
    results.write_results(result, new)
    for name in NAMES:
        assert (new / name).read_bytes() == (old / name).read_bytes(), name
    # and they read back as before: the Dataset and the tables, checksums verified
    back = results.load_results(new)
    assert back.dataset.identical(results.to_dataset(result))
    pd.testing.assert_frame_equal(back.metrics, pd.read_csv(old / "metrics.csv"))
    pd.testing.assert_frame_equal(back.table3, pd.read_csv(old / "table3.csv"))


def test_netcdf_of_duplicate_labels_and_no_records(paper_scenario, tmp_path):
    # two runs of one label (labels made unique as in to_dataset); and no records at all
    sc = paper_scenario.with_options(t_end=2.0)
    runs = sc.runs()[:2]
    runs = [runs[0], replace(runs[1], label=runs[0].label)]
    result = shoal.simulate(runs, sc.options)
    path = tmp_path / "a.nc"
    results.write_netcdf(result, path)
    results.to_dataset(result).to_netcdf(
        tmp_path / "b.nc",
        engine="netcdf4",
        encoding={name: {"zlib": True, "complevel": 4} for name in results.CHANNELS},
    )
    assert path.read_bytes() == (tmp_path / "b.nc").read_bytes()
    quiet = shoal.simulate(runs, replace(sc.options, record_interval=0))
    assert quiet.time.size == 0
    folder = results.write_results(quiet, tmp_path / "quiet")
    assert not (folder / "timeseries.nc").exists()
    assert results.load_results(folder).dataset is None


_text = st.text(st.characters(exclude_categories=("Cs",)), max_size=12)
_float = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from(
    [0.0, -0.0, 1e16, 1e-5, 0.1, 5e-324, 1.7976931348623157e308, 123456789.0]
)


@settings(max_examples=150)
@given(
    st.lists(
        st.fixed_dictionaries(
            {"scheme": _text, "vessel": st.integers(-(2**62), 2**62), "lost": st.booleans()}
        ).flatmap(
            lambda row: st.lists(_float, min_size=3, max_size=3).map(
                lambda xs: {**row, "iae_x": xs[0], "time_lost": np.float64(xs[1]), "z": xs[2]}
            )
        ),
        max_size=5,
    )
)
def test_write_csv_is_pandas_to_csv(tmp_path_factory, rows):
    folder = tmp_path_factory.mktemp("csv")
    results.write_csv(folder / "a.csv", rows)
    pd.DataFrame(rows).to_csv(folder / "b.csv", index=False)
    assert (folder / "a.csv").read_bytes() == (folder / "b.csv").read_bytes()


def _render(renderables) -> str:
    out = io.StringIO()
    con = Console(file=out, width=200, color_system=None, emoji=False)
    for r in renderables:
        con.print(r)
    return out.getvalue()


def test_tables_and_claims_from_records_as_from_dataframes(paper_result, tmp_path):
    from shoal.cli import tables

    rec = metrics.metrics_records(paper_result)
    df = metrics.metrics_table(paper_result)
    back_rec = df.to_dict("records")
    assert [list(r) for r in rec] == [list(r) for r in back_rec]  # the same columns in order
    for r, b in zip(rec, back_rec, strict=True):
        assert all(r[k] == b[k] or (r[k] != r[k] and b[k] != b[k]) for k in r)  # NaN as NaN
    t3r, t3 = metrics.reference_records(rec, metrics.FU2021), metrics.table3(paper_result)
    pd.testing.assert_frame_equal(pd.DataFrame(t3r), t3)
    pd.testing.assert_frame_equal(
        pd.DataFrame(metrics.comparison_records(rec)), metrics.comparison_table(df)
    )
    for wide in (False, True):
        assert _render(tables.comparison_tables(rec, wide)) == _render(
            tables.comparison_tables(df, wide)
        )
        assert _render(tables.reference_tables(t3r, metrics.FU2021, "literal", wide)) == (
            _render(tables.reference_tables(t3, metrics.FU2021, "literal", wide))
        )
    assert _render([tables.vessel_table(rec)]) == _render([tables.vessel_table(df)])
    assert tables.lost_lines(rec) == tables.lost_lines(df)
    # the claims `shoal run` prints (from records) are those of the folder read back
    folder = results.write_results(paper_result, tmp_path / "r", shoal.paper_scenario())
    back = results.load_results(folder)
    from_records = check_claims(rec, t3r, back.provenance)
    assert len(from_records) == 7
    assert from_records == claim_checks(back)


@pytest.mark.parametrize("baseline", ["literal", "hard-clip"])
def test_baseline_readings_reuse_gives_the_fresh_runs_table(baseline, monkeypatch):
    import shoal.cli.main as cli

    sc = shoal.paper_scenario(baseline=baseline)
    sc = sc.with_options(t_end=40.0)  # a shorter path: the same code, less time
    main = shoal.simulate(sc.runs(), sc.options)
    # no progress bar (it would show in a slow moment, and differ in its count of runs)
    monkeypatch.setattr(cli, "_simulate", lambda runs, options, what: shoal.simulate(runs, options))
    printed = []
    for done in (main, None):  # reuse the scenario's own runs, or run all ten afresh
        out = io.StringIO()
        monkeypatch.setattr(cli, "console", Console(file=out, width=200, color_system=None))
        cli._print_readings(sc, baseline, sc.options, done)
        printed.append(out.getvalue())
    assert printed[0] == printed[1]
    assert printed[0].count("\n") > 10 and "(shown above)" in printed[0]


def _writer_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "shoal-timeseries.nc"]


@pytest.mark.parametrize("what", ["interrupt", "error in the block", "netcdf fails"])
def test_the_block_waits_for_the_netcdf_writer_and_leaves_nothing(
    what, paper_result, tmp_path, monkeypatch
):
    real = results.write_netcdf
    started = threading.Event()

    def slow(result, path):
        started.set()
        time.sleep(0.3)  # still writing when the block ends
        if what == "netcdf fails":
            raise OSError(28, "No space left on device")
        real(result, path)

    monkeypatch.setattr(results, "write_netcdf", real)
    old = results.write_results(paper_result, tmp_path / "out")  # a folder to replace
    monkeypatch.setattr(results, "write_netcdf", slow)
    before = {p.name: p.read_bytes() for p in old.iterdir()}
    expected = {
        "interrupt": safety.Interrupted,
        "error in the block": ValueError,
        "netcdf fails": OSError,
    }[what]
    with pytest.raises(expected):
        with results.results_folder(paper_result, tmp_path / "out"):
            assert started.wait(10)
            if what == "interrupt":
                raise safety.Interrupted(signal.SIGINT)
            if what == "error in the block":
                raise ValueError("boom")
    assert _writer_threads() == []  # joined before the folder was removed
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary folder left
    assert {p.name: p.read_bytes() for p in old.iterdir()} == before  # the old one as it was


def test_shoal_run_reports_a_failed_netcdf_write_in_one_line(work, monkeypatch):
    from typer.testing import CliRunner

    from shoal.cli.main import app

    def full(result, path):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(results, "write_netcdf", full)
    res = CliRunner().invoke(
        app, ["run", "--output", "res", "--t-end", "1"], catch_exceptions=False
    )
    assert res.exit_code == 1, res.output
    assert "could not write res" in res.output and "No space left" in res.output
    assert "baseline readings" in res.output.lower()  # the readings ran meanwhile
    assert list(work.iterdir()) == []


# A shoal run whose timeseries.nc writer (on its thread) says it started, by the
# file named in argv[1], and then takes 1.5 s more: a signal lands while it writes.
_SLOW_NETCDF = r"""
import pathlib, sys, time
from shoal import safety
safety.install_signal_handlers()
import shoal._main as entry
import shoal.report.results as output
real = output.write_netcdf
def slow(*args, **kwargs):
    pathlib.Path(sys.argv[1]).write_text("writing")
    time.sleep(1.5)
    return real(*args, **kwargs)
output.write_netcdf = slow
entry.main(sys.argv[2:])
"""


@pytest.mark.parametrize("second", [False, True])
def test_a_signal_while_timeseries_is_written_leaves_the_old_folder(tmp_path, second):
    (tmp_path / "home").mkdir()
    work = tmp_path / "work"
    work.mkdir()
    env = _env(tmp_path)
    fast = ["--t-end", "1"]
    first = subprocess.run(
        [sys.executable, "-m", "shoal", "run", "--output", "res", *fast],
        cwd=work, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert first.returncode == 0, first.stderr
    before = {p.name: p.read_bytes() for p in (work / "res").iterdir()}
    ready = tmp_path / "ready"
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_NETCDF, str(ready), "run", "--output", "res", *fast],
        cwd=work, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    end = time.monotonic() + 120
    while not ready.exists() and proc.poll() is None and time.monotonic() < end:
        time.sleep(0.005)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    if second:  # an impatient second Ctrl-C while the thread is waited for
        time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (out[-2000:], err[-2000:])
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "interrupted by SIGINT; nothing was written" in lines[0], err
    assert "results written" not in out
    assert sorted(p.name for p in work.iterdir()) == ["res"]  # no temporary folder, no lock
    assert {p.name: p.read_bytes() for p in (work / "res").iterdir()} == before

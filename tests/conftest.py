"""Shared fixtures of shoal's verification suite.

The expensive objects (the paper run, the run with the printed ESO gains, the
independent NumPy implementation) are built once per session. Hypothesis runs
derandomized, so that every run of the suite draws the same examples.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

import shoal

REPO = Path(__file__).resolve().parents[1]

settings.register_profile(
    "shoal",
    derandomize=True,
    deadline=None,
    database=None,
    max_examples=200,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("shoal")


@pytest.fixture(scope="session")
def numpy_baseline():
    """benchmarks/numpy_baseline.py, the independent pure-NumPy closed loop."""
    name = "shoal_bench_numpy_baseline"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / "numpy_baseline.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def paper_scenario():
    """The paper preset with every default (literal baselines, bandwidth ESO gains)."""
    return shoal.paper_scenario()


@pytest.fixture(scope="session")
def paper_result(paper_scenario):
    """The default paper run: four schemes, 100 pi s at dt = 0.01 s."""
    return shoal.run_scenario(paper_scenario)


@pytest.fixture(scope="session")
def printed_result():
    """The paper scenario with the ESO gains as printed (0.9, 3, 8.9): expected to diverge."""
    return shoal.run_scenario(shoal.paper_scenario(eso_gains="printed"))


@pytest.fixture
def work(tmp_path, monkeypatch):
    """cwd = tmp_path/work, HOME = tmp_path/home (never the real ones); returns the work folder."""
    home, work = tmp_path / "home", tmp_path / "work"
    home.mkdir()
    work.mkdir()
    monkeypatch.setenv("HOME", str(home))
    if not os.environ.get("NUMBA_CACHE_DIR"):
        # subprocesses keep this process's compiled kernels (else ~15 s per scheme each)
        from shoal.engine.jit import cache_dir

        monkeypatch.setenv("SHOAL_CACHE_DIR", str(cache_dir().parent))
    monkeypatch.chdir(work)
    return work

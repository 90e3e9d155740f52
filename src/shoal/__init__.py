"""shoal: simulate, compare and tune formation controllers for fleets of unmanned surface vessels.

The control loop, one module each::

    path (virtual leader) -> formation (eta_d) -> observers (theta_hat)
    -> controllers (tau_c) -> saturation (SC function, actuator clip)
    -> vessel (plant, with disturbances) -> simulation (RK4 engine) -> metrics

Quick start::

    import shoal
    scenario = shoal.paper_scenario()
    result = shoal.run_scenario(scenario)
    ds = shoal.to_dataset(result)          # xarray Dataset of the time series
    table = shoal.metrics_table(result)    # pandas DataFrame, one row per run and vessel
    print(shoal.table3(result))            # the paper's Table 3, ours beside theirs
"""

import warnings as _warnings

# The engine passes observer and controller functions as first-class function
# values, a Numba feature still labelled experimental; the warning is noise here.
# Matched by its text, so that this filter needs no import of numba (the
# category filter is added too once numba is loaded, below).
_warnings.filterwarnings("ignore", message=".*First-class function type feature is experimental")

__version__ = "0.1.0"

# Public name -> the module that defines it. Loaded on first use (PEP 562), so
# that `import shoal` and the command line start fast and a signal handler can
# be in place before numba, numpy and xarray are imported.
_LAZY = {
    "kernel": "_jit",
    "Backstepping": "controllers", "Controller": "controllers",
    "NO_DISTURBANCE": "disturbances", "PAPER_DISTURBANCE": "disturbances",
    "DisturbanceModel": "disturbances",
    "metrics_table": "metrics", "table3": "metrics",
    "ESO": "observers", "HGO": "observers", "NoObserver": "observers", "Observer": "observers",
    "ObserverKernels": "observers",
    "to_dataset": "output", "write_results": "output",
    "Arc": "path", "Line": "path", "Path": "path", "circle": "path", "paper_u_path": "path",
    "straight_line": "path",
    "SaturationKind": "saturation",
    "BaselineReading": "scenarios", "EsoGains": "scenarios", "Scenario": "scenarios",
    "Scheme": "scenarios", "Vessel": "scenarios", "paper_scenario": "scenarios",
    "run_scenario": "scenarios",
    "BatchResult": "simulation", "DivergenceCriteria": "simulation", "Run": "simulation",
    "SimulationDiverged": "simulation", "SimulationOptions": "simulation",
    "simulate": "simulation",
    "CYBERSHIP2_FU2021": "vessel", "CbarReading": "vessel", "VesselParameters": "vessel",
}  # fmt: skip


def _quiet_numba() -> None:
    from numba.core.errors import NumbaExperimentalFeatureWarning

    _warnings.filterwarnings("ignore", category=NumbaExperimentalFeatureWarning)


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'shoal' has no attribute {name!r}")
    import importlib

    _quiet_numba()
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "Arc", "Backstepping", "BaselineReading", "BatchResult", "CYBERSHIP2_FU2021", "CbarReading",
    "Controller", "DisturbanceModel", "DivergenceCriteria", "ESO", "EsoGains", "HGO", "Line",
    "NO_DISTURBANCE", "NoObserver", "Observer", "ObserverKernels", "PAPER_DISTURBANCE", "Path",
    "Run", "SaturationKind", "Scenario", "Scheme", "SimulationDiverged", "SimulationOptions",
    "Vessel", "VesselParameters", "circle", "kernel", "metrics_table", "paper_scenario",
    "paper_u_path",
    "run_scenario", "simulate", "straight_line", "table3", "to_dataset", "write_results",
]  # fmt: skip

"""shoal: simulate, compare and tune formation controllers for fleets of unmanned surface vessels.

The control loop, a subpackage each, then the workflow around it::

    guidance (virtual leader path, formation -> eta_d)
    -> control (observers -> theta_hat, controllers -> tau_c, saturation: SC, clip)
    -> model (vessel plant, disturbances, sensors, actuators) + environment (current, wind,
    waves) -> engine (RK4 closed loop, accumulators)
    scenario (files, validation) -> study (sweeps, store) -> report (metrics, figures, HTML)
    -> cli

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
    "kernel": "engine.jit",
    "Backstepping": "control.controllers", "Controller": "control.controllers",
    "NO_DISTURBANCE": "model.disturbances", "PAPER_DISTURBANCE": "model.disturbances",
    "DisturbanceModel": "model.disturbances",
    "metrics_table": "report.metrics", "table3": "report.metrics",
    "ESO": "control.observers", "HGO": "control.observers", "NoObserver": "control.observers",
    "Observer": "control.observers", "ObserverKernels": "control.observers",
    "to_dataset": "report.results", "write_results": "report.results",
    "Arc": "guidance.path", "Line": "guidance.path", "Path": "guidance.path",
    "circle": "guidance.path", "paper_u_path": "guidance.path", "straight_line": "guidance.path",
    "SaturationKind": "control.saturation",
    "BaselineReading": "scenario.definition", "EsoGains": "scenario.definition",
    "Scenario": "scenario.definition", "Scheme": "scenario.definition",
    "Vessel": "scenario.definition", "paper_scenario": "scenario.definition",
    "run_scenario": "scenario.definition",
    "BatchResult": "engine.simulation", "DivergenceCriteria": "engine.options",
    "Run": "engine.simulation", "SimulationDiverged": "engine.simulation",
    "SimulationOptions": "engine.simulation", "simulate": "engine.simulation",
    "CYBERSHIP2_FU2021": "model.vessel", "CbarReading": "model.vessel",
    "VesselParameters": "model.vessel",
    "Conditions": "model.conditions", "Current": "environment.current",
    "Wind": "environment.wind", "Waves": "environment.waves", "Sensors": "model.sensors",
    "SensorChannel": "model.sensors", "Actuators": "model.actuators", "Hull": "model.geometry",
    "VirtualLeader": "guidance.formation", "LeaderFollower": "guidance.formation",
    "Follower": "guidance.formation", "Consensus": "guidance.formation",
    "Graph": "guidance.graph", "LEADER": "guidance.graph",
    "Network": "model.network", "BernoulliLoss": "model.network",
    "GilbertElliottLoss": "model.network", "EventTrigger": "model.network", "Link": "model.network",
    "Avoidance": "guidance.avoidance", "Obstacle": "guidance.avoidance",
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
    "paper_u_path", "Actuators", "Conditions", "Current", "Hull", "SensorChannel", "Sensors",
    "Waves", "Wind",
    "run_scenario", "simulate", "straight_line", "table3", "to_dataset", "write_results",
]  # fmt: skip

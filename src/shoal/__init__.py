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

from numba.core.errors import NumbaExperimentalFeatureWarning as _NumbaExperimental

# The engine passes observer and controller functions as first-class function
# values, a Numba feature still labelled experimental; the warning is noise here.
_warnings.filterwarnings("ignore", category=_NumbaExperimental)

from ._jit import kernel  # noqa: E402
from .controllers import Backstepping, Controller  # noqa: E402
from .disturbances import NO_DISTURBANCE, PAPER_DISTURBANCE, DisturbanceModel  # noqa: E402
from .metrics import metrics_table, table3  # noqa: E402
from .observers import ESO, HGO, NoObserver, Observer, ObserverKernels  # noqa: E402
from .output import to_dataset, write_results  # noqa: E402
from .path import Arc, Line, Path, circle, paper_u_path, straight_line  # noqa: E402
from .saturation import SaturationKind  # noqa: E402
from .scenarios import (  # noqa: E402
    BaselineReading,
    EsoGains,
    Scenario,
    Scheme,
    Vessel,
    paper_scenario,
    run_scenario,
)
from .simulation import (  # noqa: E402
    BatchResult,
    DivergenceCriteria,
    Run,
    SimulationDiverged,
    SimulationOptions,
    simulate,
)
from .vessel import CYBERSHIP2_FU2021, CbarReading, VesselParameters  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Arc", "Backstepping", "BaselineReading", "BatchResult", "CYBERSHIP2_FU2021", "CbarReading",
    "Controller", "DisturbanceModel", "DivergenceCriteria", "ESO", "EsoGains", "HGO", "Line",
    "NO_DISTURBANCE", "NoObserver", "Observer", "ObserverKernels", "PAPER_DISTURBANCE", "Path",
    "Run", "SaturationKind", "Scenario", "Scheme", "SimulationDiverged", "SimulationOptions",
    "Vessel", "VesselParameters", "circle", "kernel", "metrics_table", "paper_scenario",
    "paper_u_path",
    "run_scenario", "simulate", "straight_line", "table3", "to_dataset", "write_results",
]  # fmt: skip

"""Scenarios: a fleet, a leader path and the schemes to compare; the paper's as a preset.

A :class:`Scenario` is everything one experiment needs; :meth:`Scenario.runs`
turns it into one :class:`~shoal.engine.options.Run` per scheme, and
:func:`run_scenario` simulates them in one batch. :func:`paper_scenario` is
Fu et al. 2021, Section 4 (Eq. 31-41), with every choice the paper leaves open
a named argument (docs/reading-of-the-paper.md).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from shoal.control.controllers import Backstepping, Controller
from shoal.control.observers import ESO, HGO, NoObserver, Observer
from shoal.control.saturation import SaturationKind
from shoal.engine.options import Run, SimulationOptions
from shoal.engine.simulation import BatchResult, simulate
from shoal.guidance.avoidance import Avoidance
from shoal.guidance.formation import Consensus, FormationLaw, LeaderFollower, VirtualLeader
from shoal.guidance.path import Line, Path, paper_u_path
from shoal.model.conditions import Conditions
from shoal.model.disturbances import PAPER_DISTURBANCE, DisturbanceModel
from shoal.model.network import BernoulliLoss, Network
from shoal.model.vessel import CYBERSHIP2_FU2021, CbarReading, VesselParameters

__all__ = [
    "Scheme",
    "Vessel",
    "Scenario",
    "BaselineReading",
    "EsoGains",
    "paper_scenario",
    "paper_schemes",
    "run_scenario",
    "describe_scenario",
    "describe_cooperation",
    "PAPER_TAU_MAX",
]

PAPER_TAU_MAX = (10.0, 10.0, 5.0)
"""Default actuator limits (N, N, N m). The paper's Table 2 is lost
(docs/reading-of-the-paper.md#actuator-limits); with these the SC-ESO run is clipped only
briefly, like the paper's figures; (2, 2, 1.5) and (5, 5, 2.5) lose vessels 2 and 3
(see the README)."""


class BaselineReading(enum.StrEnum):
    """How the paper's undefined baselines ESO, HGO and none are built.

    See docs/reading-of-the-paper.md#baselines.
    """

    LITERAL = "literal"
    """S = identity in the baselines: the law of Eq. 17 without saturation constraint."""
    HARD_CLIP = "hard-clip"
    """S = a plain clip at p in the baselines."""
    OBSERVER_ONLY = "observer-only"
    """The SC function in every scheme; only the observer differs (ESO equals SC-ESO)."""

    @property
    def saturation(self) -> SaturationKind:
        return {
            BaselineReading.LITERAL: SaturationKind.IDENTITY,
            BaselineReading.HARD_CLIP: SaturationKind.CLIP,
            BaselineReading.OBSERVER_ONLY: SaturationKind.SC,
        }[self]


class EsoGains(enum.StrEnum):
    """Which ESO gains the paper scenario uses."""

    BANDWIDTH = "bandwidth"
    """lambda = delta^(1-beta) (3 w0, 3 w0^2, w0^3), w0 = 3 rad/s.

    See docs/reading-of-the-paper.md#eso-gains.
    """
    PRINTED = "printed"
    """(0.9, 3, 8.9) as printed in Eq. 40: not Hurwitz, the closed loop diverges."""


@dataclass(frozen=True)
class Scheme:
    """A named observer-controller pair."""

    name: str
    observer: Observer
    controller: Controller


@dataclass(frozen=True)
class Vessel:
    """One follower: its nominal parameters, plant parameters, initial state and offset.

    Attributes:
        nominal: the parameters the observer and controller believe.
        plant: the true parameters (default: nominal).
        eta0: initial [x, y, psi] (m, m, rad).
        nu0: initial [u, v, r] (m/s, m/s, rad/s).
        offset: formation offset eps in the leader frame (m, m, rad).
        tau_max: actuator limits (N, N, N m); tau_min = -tau_max.
        disturbance: tau_g and tau_d.
    """

    nominal: VesselParameters
    eta0: tuple[float, float, float]
    offset: tuple[float, float, float]
    tau_max: tuple[float, float, float] = PAPER_TAU_MAX
    nu0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    plant: VesselParameters | None = None
    disturbance: DisturbanceModel = PAPER_DISTURBANCE


@dataclass(frozen=True)
class Scenario:
    """A complete experiment.

    Attributes:
        name: a short identifier.
        vessels: the followers.
        path: the virtual leader's path.
        schemes: the observer-controller pairs to compare (one run each).
        options: integration and recording settings.
        cbar: the Cbar reading of the nominal model.
        description: free text.
        choices: the modelling choices the numbers depend on (for reports).
        reference: a :class:`shoal.report.metrics.Reference` to compare the results with
            (the paper's Table 3 and claim checks for the paper), or None.
        conditions: the sea, sensors, actuators and hulls of every run
            (:class:`shoal.model.conditions.Conditions`), or None: the paper's idealised
            world (exact measurements, the clip only, the disturbance model alone).
        formation: where each vessel's reference comes from (a
            :data:`shoal.guidance.formation.FormationLaw`), or None: the paper's virtual
            leader.
        network: the links between the vessels (:class:`shoal.model.network.Network`), or
            None: every message at once (needs a law that sends messages).
        avoidance: collision avoidance (:class:`shoal.guidance.avoidance.Avoidance`), or
            None.
    """

    name: str
    vessels: tuple[Vessel, ...]
    path: Path
    schemes: tuple[Scheme, ...]
    options: SimulationOptions = field(default_factory=SimulationOptions)
    cbar: CbarReading = CbarReading.KINEMATIC
    description: str = ""
    choices: dict = field(default_factory=dict)
    reference: Any = None
    conditions: Conditions | None = None
    formation: FormationLaw | None = None
    network: Network | None = None
    avoidance: Avoidance | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "vessels", tuple(self.vessels))
        object.__setattr__(self, "schemes", tuple(self.schemes))
        if not self.vessels:
            raise ValueError("a scenario needs at least one vessel")
        if not self.schemes:
            raise ValueError("a scenario needs at least one scheme")
        names = [s.name for s in self.schemes]
        if len(set(names)) != len(names):
            raise ValueError(f"scheme names must be unique, got {names}")

    def run_for(self, scheme: Scheme) -> Run:
        """The :class:`Run` of one scheme."""
        vs = self.vessels
        return Run(
            nominal=[v.nominal for v in vs],
            plant=[v.plant or v.nominal for v in vs],
            eta0=np.array([v.eta0 for v in vs], dtype=float),
            nu0=np.array([v.nu0 for v in vs], dtype=float),
            offsets=np.array([v.offset for v in vs], dtype=float),
            path=self.path,
            tau_max=np.array([v.tau_max for v in vs], dtype=float),
            observer=scheme.observer,
            controller=scheme.controller,
            disturbance=[v.disturbance for v in vs],
            cbar=self.cbar,
            label=scheme.name,
            conditions=self.conditions,
            formation=self.formation,
            network=self.network,
            avoidance=self.avoidance,
        )

    def runs(self) -> list[Run]:
        """One run per scheme, in order."""
        return [self.run_for(s) for s in self.schemes]

    def with_options(self, **changes) -> Scenario:
        """A copy with some :class:`SimulationOptions` fields changed."""
        return replace(self, options=replace(self.options, **changes))


def paper_schemes(
    baseline: BaselineReading = BaselineReading.LITERAL,
    eso: ESO | None = None,
    hgo_gain: float = 3.0,
    controller: Backstepping | None = None,
) -> tuple[Scheme, ...]:
    """The paper's four schemes: SC-ESO, ESO, HGO and without observer.

    SC-ESO always uses the SC function; the three baselines use the
    saturation of ``baseline`` (docs/reading-of-the-paper.md#baselines).
    """
    eso = eso or ESO.bandwidth()
    base = controller or Backstepping()
    sc = replace(base, saturation=SaturationKind.SC)
    other = replace(base, saturation=BaselineReading(baseline).saturation)
    return (
        Scheme("SC-ESO", eso, sc),
        Scheme("ESO", eso, other),
        Scheme("HGO", HGO(hgo_gain), other),
        Scheme("none", NoObserver(), other),
    )


def paper_scenario(
    *,
    baseline: BaselineReading | str = BaselineReading.LITERAL,
    eso_gains: EsoGains | str | Sequence[float] = EsoGains.BANDWIDTH,
    eso_bandwidth: float = 3.0,
    tau_max: Sequence[float] = PAPER_TAU_MAX,
    hgo_gain: float = 3.0,
    plant_scale: float = 1.05,
    cbar: CbarReading | str = CbarReading.KINEMATIC,
    options: SimulationOptions | None = None,
) -> Scenario:
    """Fu et al. 2021, Section 4: three followers on the U path, four schemes.

    Eq. 31-35 for the leader, offsets and initial states; Eq. 36-37 for the
    disturbances; Kp = Kq = 10, K = diag(0.65, 1, 1.2); SC w = 0.59, p = 0.6;
    ESO beta = 0.5, delta = 0.1; 100 pi s.

    Args:
        baseline: how the ESO, HGO and none baselines are built
            (docs/reading-of-the-paper.md#baselines).
        eso_gains: ``"bandwidth"`` (default), ``"printed"`` (0.9, 3, 8.9; diverges)
            or three explicit gains.
        eso_bandwidth: w0 (rad/s) of the bandwidth gains.
        tau_max: actuator limits (N, N, N m); the paper's Table 2 is lost.
        hgo_gain: HGO gain Y (1/s); not given by the paper.
        plant_scale: plant coefficients = plant_scale x Table 1 ("5% error").
        cbar: the Cbar reading ("kinematic" default, or "full").
        options: simulation options (default dt 0.01 s, 100 pi s).
    """
    from shoal.report.metrics import FU2021

    baseline = BaselineReading(baseline)
    if isinstance(eso_gains, str | EsoGains):
        eso_gains = EsoGains(eso_gains)
        eso = ESO.printed() if eso_gains is EsoGains.PRINTED else ESO.bandwidth(eso_bandwidth)
        gains_label = eso_gains.value
    else:
        eso = ESO(tuple(eso_gains))
        gains_label = "custom"
    cbar = CbarReading[cbar.upper()] if isinstance(cbar, str) else CbarReading(cbar)
    if not (plant_scale > 0 and math.isfinite(plant_scale)):
        raise ValueError(f"plant_scale must be a positive factor, got {plant_scale}")
    tau_max = tuple(float(t) for t in tau_max)
    if len(tau_max) != 3 or not all(t > 0 for t in tau_max):
        raise ValueError(f"tau_max must be three positive limits (N, N, N m), got {tau_max}")
    nominal = CYBERSHIP2_FU2021
    plant = nominal.scaled(plant_scale)
    deg = math.radians(1.0)
    vessels = tuple(
        Vessel(nominal=nominal, plant=plant, eta0=eta0, offset=eps, tau_max=tau_max)
        for eta0, eps in (
            ((-10.0, 46.0, deg), (0.0, 0.0, 0.0)),
            ((-15.0, 40.0, deg), (0.0, -5.0, 0.0)),
            ((-20.0, 60.0, deg), (0.0, 5.0, 0.0)),
        )
    )
    choices = {
        "baseline_reading": baseline.value,
        "eso_gains": gains_label,
        "eso_gains_values": list(eso.gains),
        "eso_bandwidth_rad_s": eso_bandwidth if gains_label == "bandwidth" else None,
        "tau_max": list(tau_max),
        "hgo_gain_Y": hgo_gain,
        "plant_scale": plant_scale,
        "cbar_reading": cbar.name.lower(),
        "leader_heading": "continuous (unwrapped atan2 of the path tangent)",
        "theta_hat": "-Mbar z3",
        "metrics_integration": "trapezoidal rule over every RK4 step",
    }
    return Scenario(
        name="paper",
        vessels=vessels,
        path=paper_u_path(),
        schemes=paper_schemes(baseline, eso, hgo_gain),
        options=options or SimulationOptions(),
        cbar=cbar,
        description=(
            "Fu, Wang, Ji, Wang 2021 (J. Mar. Sci. Eng. 9, 772), Section 4: three followers of "
            "a virtual leader on the U path, SC-ESO against ESO, HGO and no observer."
        ),
        choices=choices,
        reference=FU2021,
    )


def describe_scenario(scenario: Scenario) -> dict:
    """The scenario as resolved: every value, defaults filled in (for provenance)."""
    from dataclasses import asdict

    def vessel(v: Vessel) -> dict:
        return {
            "nominal": asdict(v.nominal),
            "plant": asdict(v.plant or v.nominal),
            "eta0": list(v.eta0),
            "nu0": list(v.nu0),
            "offset": list(v.offset),
            "tau_max": list(v.tau_max),
            "disturbance": {k: np.asarray(x).tolist() for k, x in asdict(v.disturbance).items()},
        }

    path = scenario.path
    out = {
        "name": scenario.name,
        "description": scenario.description,
        "vessels": [vessel(v) for v in scenario.vessels],
        "path": {
            "start": list(path.start),
            "speed": path.speed,
            "segments": [
                {"line": {"length": s.length}}
                if isinstance(s, Line)
                else {"arc": {"radius": s.radius, "angle": s.angle}}
                for s in path.segments
            ],
        },
        "schemes": [
            {"name": s.name, **s.observer.describe(), **s.controller.describe()}
            for s in scenario.schemes
        ],
        "options": asdict(scenario.options),
        "cbar": scenario.cbar.name.lower(),
        "choices": scenario.choices,
        "reference": scenario.reference.describe() if scenario.reference is not None else None,
    }
    # only where there are conditions: the paper's description (and its hash) stays as it was
    if scenario.conditions is not None:
        out["conditions"] = describe_conditions(scenario.conditions)
    # likewise only for a fleet that communicates or avoids
    if any(x is not None for x in (scenario.formation, scenario.network, scenario.avoidance)):
        out["cooperation"] = describe_cooperation(scenario)
    return out


_LAW_NAMES = {VirtualLeader: "virtual-leader", LeaderFollower: "leader-follower",
              Consensus: "consensus"}  # fmt: skip


def describe_cooperation(scenario: Scenario) -> dict:
    """The formation law, the network and the avoidance, every field as JSON data (None
    where the scenario has none). Vessels are numbered from 0 here, as in the Python API
    (the scenario file counts from 1); the graph's sender -1 is the virtual leader."""
    law, net = scenario.formation, scenario.network
    formation = None
    if law is not None:
        formation = {"law": _LAW_NAMES[type(law)], **_plain(law)}
        if isinstance(law, Consensus):
            formation["lambda2"] = law.graph.lambda2()
    network = None
    if net is not None:
        network = _plain(net)
        if net.loss is not None:
            model = "bernoulli" if isinstance(net.loss, BernoulliLoss) else "gilbert-elliott"
            network["loss"] = {"model": model, **network["loss"], "mean_loss": net.loss.mean_loss}
    avoidance = None
    if scenario.avoidance is not None:
        avoidance = {**_plain(scenario.avoidance), "collision": scenario.avoidance.collision}
    return {
        "vessel_numbering": "from 0 (the scenario file counts from 1)",
        "formation": formation,
        "network": network,
        "avoidance": avoidance,
    }


def _plain(x):
    """Dataclasses as dicts, tuples as lists, no limit (inf) as None (strict JSON)."""
    from dataclasses import fields, is_dataclass

    if is_dataclass(x) and not isinstance(x, type):
        return {f.name: _plain(getattr(x, f.name)) for f in fields(x)}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def describe_conditions(conditions: Conditions) -> dict:
    """Every field of ``conditions`` (sea, sensors, actuators, hulls, seed), as JSON data.

    Two scenarios whose seas differ in any value describe differently. No limit (inf, e.g.
    an actuator without a rate limit) is written as None (null), as strict JSON has no
    Infinity.
    """
    return _plain(conditions)


def run_scenario(scenario: Scenario) -> BatchResult:
    """Simulate every scheme of ``scenario`` in one batch."""
    return simulate(scenario.runs(), scenario.options)

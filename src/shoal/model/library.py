"""The vessel library: named plant parameter sets, each with its source, notes and hull.

Three models of the NTNU CyberShip II (a 1:70 supply-vessel model, L = 1.255 m) are in
circulation under the same name; they differ, and the library keeps them apart:

* ``cybership2-fu2021``: Table 1 of Fu, Wang, Ji, Wang 2021 (J. Mar. Sci. Eng. 9, 772), the
  paper shoal reproduces: the inertia of MSS ``initCS2.m`` (m23 = m xg = 1.0115) with the
  linear part of Skjetne et al. 2004's damping, the printed C(nu), d32 = +0.0313 as printed.
* ``cybership2-mss-initcs2``: the linear DP model of the Marine Systems Simulator (Fossen and
  Perez, MSS, ``SIMULINK/init/initCS2.m``, D. A. Sveen 2003; github.com/cybergalactic/MSS,
  commit 736a3d128ccd5ecb3736eba231bbf046de7bdafa, file last changed in ba70f73):
  m = 23.8, Iz = 1.76, xg = 0.0425, Xudot = -2, Yvdot = -10, Yrdot = 0, Nrdot = -1; Xu = -2,
  Yv = -7, Yr = -0.1, Nr = -0.5, and D(3,2) = -Yr.
* ``cybership2-skjetne2004``: Skjetne, Smogeli, Fossen 2004, "Modeling, identification, and
  adaptive maneuvering of CyberShip II", Modeling, Identification and Control 25(1):3-27,
  doi:10.4173/mic.2004.1.1: m = 23.8, Iz = 1.76, xg = 0.046 (m23 = 1.0948), the added
  masses above, and the nonlinear damping; values as typed in the implementations that cite
  the paper: MarWaltz/TUD_RL ``tud_rl/envs/FossenCS2.py`` (commit
  0719757e51ff7d10920659e4e965cdc83c22309f) and wutwwx/AFCS ``model/ASV/ASVModel/
  cybership2.m`` (commit 12f847d6b7cf0e18c60ecd5b4ac942e3dad2eaab), which agree digit for
  digit. C(nu) = C_RB + C_A (Fossen 2021, Handbook of Marine Craft Hydrodynamics and Motion
  Control, 2nd ed.).

Every set carries :data:`shoal.model.geometry.CYBERSHIP2_HULL`. ``source_values`` holds the
numbers as each source prints them; the tests rebuild the parameters from them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from shoal.model.geometry import CYBERSHIP2_HULL, Hull
from shoal.model.vessel import CYBERSHIP2_FU2021, VesselParameters

__all__ = [
    "LibraryEntry",
    "LIBRARY",
    "CYBERSHIP2_MSS_INITCS2",
    "CYBERSHIP2_SKJETNE2004",
    "library_entry",
    "differences",
]


@dataclass(frozen=True)
class LibraryEntry:
    """One named parameter set of the library.

    Attributes:
        name: the name scenario files use (``parameters = "NAME"``).
        parameters: the plant model (:class:`~shoal.model.vessel.VesselParameters`).
        hull: the vessel's dimensions and wind areas (:class:`~shoal.model.geometry.Hull`).
        title: one line on what the set is.
        source: the publication or file the numbers come from, with its commit for a file.
        notes: what differs from the other sets and why, in a few sentences.
        source_values: the numbers as the source prints them (name -> value, SI units).
    """

    name: str
    parameters: VesselParameters
    hull: Hull
    title: str
    source: str
    notes: tuple[str, ...] = ()
    source_values: dict[str, float] = field(default_factory=dict)


_MSS_COMMIT = "736a3d128ccd5ecb3736eba231bbf046de7bdafa"
_INITCS2_VALUES = {
    "m": 23.8,
    "Iz": 1.76,
    "xg": 0.0425,
    "Xudot": -2.0,
    "Yvdot": -10.0,
    "Yrdot": -0.0,
    "Nrdot": -1.0,
    "Xu": -2.0,
    "Yv": -7.0,
    "Yr": -0.1,
    "Nr": -0.5,
}
_INITCS2_SOURCE = (
    "MSS (Fossen and Perez, Marine Systems Simulator) SIMULINK/init/initCS2.m, 'The CybershipII "
    f"3DOF linear DP model' (D. A. Sveen, 2003), github.com/cybergalactic/MSS @ {_MSS_COMMIT[:7]}"
)
_v = _INITCS2_VALUES
CYBERSHIP2_MSS_INITCS2 = VesselParameters.from_derivatives(
    mass=_v["m"],
    iz=_v["Iz"],
    xg=_v["xg"],
    xudot=_v["Xudot"],
    yvdot=_v["Yvdot"],
    yrdot=_v["Yrdot"],
    # initCS2.m writes M(3,2) = m xg - Yrdot and D(3,2) = -Yr: it takes Nvdot = Yrdot, Nv = Yr
    nvdot=_v["Yrdot"],
    nrdot=_v["Nrdot"],
    xu=_v["Xu"],
    yv=_v["Yv"],
    yr=_v["Yr"],
    nv=_v["Yr"],
    nr=_v["Nr"],
    coriolis="full",
    source=_INITCS2_SOURCE,
)
"""MSS initCS2.m: M = [[25.8, 0, 0], [0, 33.8, 1.0115], [0, 1.0115, 2.76]], D = [[2, 0, 0],
[0, 7, 0.1], [0, 0.1, 0.5]], with the full C_RB + C_A of its m and xg."""

_SKJETNE_VALUES = {
    "m": 23.8,
    "Iz": 1.76,
    "xg": 0.046,
    "Xudot": -2.0,
    "Yvdot": -10.0,
    "Yrdot": -0.0,
    "Nvdot": -0.0,
    "Nrdot": -1.0,
    "Xu": -0.72253,
    "X|u|u": -1.32742,
    "Xuuu": -5.86643,
    "Yv": -0.88965,
    "Y|v|v": -36.47287,
    "Y|r|v": -0.805,
    "Yr": -7.250,
    "Y|v|r": -0.845,
    "Y|r|r": -3.450,
    "Nv": 0.03130,
    "N|v|v": 3.95645,
    "N|r|v": 0.130,
    "Nr": -1.900,
    "N|v|r": 0.080,
    "N|r|r": -0.750,
}
_SKJETNE_SOURCE = (
    "Skjetne, Smogeli, Fossen 2004, Modeling, Identification and Control 25(1):3-27, "
    "doi:10.4173/mic.2004.1.1; values as in MarWaltz/TUD_RL tud_rl/envs/FossenCS2.py @ 0719757 "
    "and wutwwx/AFCS model/ASV/ASVModel/cybership2.m @ 12f847d (identical)"
)
_s = _SKJETNE_VALUES
CYBERSHIP2_SKJETNE2004 = VesselParameters.from_derivatives(
    mass=_s["m"],
    iz=_s["Iz"],
    xg=_s["xg"],
    xudot=_s["Xudot"],
    yvdot=_s["Yvdot"],
    yrdot=_s["Yrdot"],
    nvdot=_s["Nvdot"],
    nrdot=_s["Nrdot"],
    xu=_s["Xu"],
    yv=_s["Yv"],
    yr=_s["Yr"],
    nv=_s["Nv"],
    nr=_s["Nr"],
    x_uu=_s["X|u|u"],
    x_uuu=_s["Xuuu"],
    y_vv=_s["Y|v|v"],
    y_rv=_s["Y|r|v"],
    y_vr=_s["Y|v|r"],
    y_rr=_s["Y|r|r"],
    n_vv=_s["N|v|v"],
    n_rv=_s["N|r|v"],
    n_vr=_s["N|v|r"],
    n_rr=_s["N|r|r"],
    coriolis="full",
    source=_SKJETNE_SOURCE,
)
"""Skjetne et al. 2004: M = [[25.8, 0, 0], [0, 33.8, 1.0948], [0, 1.0948, 2.76]], nonlinear
D(nu), C_RB + C_A."""

LIBRARY: dict[str, LibraryEntry] = {
    e.name: e
    for e in (
        LibraryEntry(
            name="cybership2-fu2021",
            parameters=CYBERSHIP2_FU2021,
            hull=CYBERSHIP2_HULL,
            title="CyberShip II as in Fu et al. 2021, Table 1 (the paper's fleet)",
            source=CYBERSHIP2_FU2021.source,
            notes=(
                "Inertia of MSS initCS2.m (m23 = m xg = 23.8 x 0.0425 = 1.0115) with the linear "
                "part of Skjetne et al. 2004's damping.",
                "d32 = +0.0313 as printed; Skjetne et al. 2004 give Nv = +0.0313, i.e. "
                "d32 = -Nv = -0.0313.",
                "C(nu) as printed in the paper: [[0, 0, -m22 v], [0, 0, m11 u], "
                "[m22 v, -m11 u, 0]] (no m23 r term).",
            ),
            source_values={
                "m11": 25.8,
                "m22": 33.8,
                "m33": 2.76,
                "m23": 1.0115,
                "m32": 1.0115,
                "d11": 0.72,
                "d22": 0.8896,
                "d33": 1.9,
                "d23": 7.25,
                "d32": 0.0313,
            },  # fmt: skip
        ),
        LibraryEntry(
            name="cybership2-mss-initcs2",
            parameters=CYBERSHIP2_MSS_INITCS2,
            hull=CYBERSHIP2_HULL,
            title="CyberShip II linear DP model of the MSS toolbox (initCS2.m)",
            source=_INITCS2_SOURCE,
            notes=(
                "A dynamic-positioning model: damping identified for low speed, much larger "
                "in surge and sway than Skjetne et al. 2004's linear terms (Xu = -2, Yv = -7).",
                "xg = 0.0425 m: m23 = 1.0115 (Skjetne et al. 2004: xg = 0.046, m23 = 1.0948).",
                "initCS2.m has no Coriolis matrix (DP); shoal adds C_RB + C_A from its m, xg "
                "and added masses, and takes D(3,2) = -Yr = 0.1 as the file does.",
            ),
            source_values=dict(_INITCS2_VALUES),
        ),
        LibraryEntry(
            name="cybership2-skjetne2004",
            parameters=CYBERSHIP2_SKJETNE2004,
            hull=CYBERSHIP2_HULL,
            title="CyberShip II maneuvering model of Skjetne et al. 2004 (nonlinear damping)",
            source=_SKJETNE_SOURCE,
            notes=(
                "xg = 0.046 m: m23 = m32 = 1.0948 (initCS2.m and Fu et al. 2021: 1.0115).",
                "d32 = -Nv = -0.0313 (Fu et al. 2021 print +0.0313).",
                "Nonlinear damping D(nu) and C = C_RB + C_A. The damping takes power out "
                "(nu^T D(nu) nu > 0) in surge always, in sway-yaw only where sqrt(v^2 + r^2) "
                "> 0.39 (m/s, rad/s): below, with v r < 0, the linear part's (D + D^T)/2 is "
                "indefinite, as for Fu et al. 2021's Table 1.",
            ),
            source_values=dict(_SKJETNE_VALUES),
        ),
    )
}
"""Every named parameter set, by name; :data:`shoal.model.vessel.PARAMETER_SETS` holds their
parameters."""


def library_entry(name: str) -> LibraryEntry:
    """The library entry ``name``; a ValueError naming the known sets if there is none."""
    try:
        return LIBRARY[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"no vessel parameter set named {str(name)[:80]!r}; expected one of "
            f"{', '.join(sorted(LIBRARY))}"
        ) from None


def differences(names: list[str] | None = None) -> dict[str, dict[str, float | str]]:
    """Each field of the parameter sets ``names`` (default: all) that is not the same in all
    of them: field -> {set name: value} (numbers, or ``coriolis``'s form)."""
    entries = [library_entry(n) for n in (names if names is not None else list(LIBRARY))]
    fields_ = ["coriolis", *entries[0].parameters.__dataclass_fields__]
    out: dict[str, dict[str, float | str]] = {}
    for f in dict.fromkeys(fields_):
        if f == "source":
            continue
        values = {e.name: getattr(e.parameters, f) for e in entries}
        if len(set(values.values())) > 1:
            out[f] = values
    return out

"""Waves: spectra, seeded components, first-order Froude-Krylov loads and the mean drift.

**Spectra** (omega in rad/s, S in m^2 s; Fossen 2021 'Handbook of Marine Craft Hydrodynamics
and Motion Control' 2nd ed., Sec. 10.2; MSS ``LIBRARY/environment/waveSpectrum.m``):

- Pierson-Moskowitz, ``S = A w^-5 exp(-B / w^4)``: from the wind speed V at 19.5 m,
  ``A = 8.1e-3 g^2, B = 0.74 (g / V)^4`` (MSS type 2); from Hs alone (fully developed sea),
  the same A with ``B = 4 A / Hs^2`` (so that m0 = Hs^2/16 exactly; Fossen's 0.0323 g^2/Hs^2
  rounds it); from Hs and Tp, the two-parameter form ``A = (5/16) Hs^2 w_p^4,
  B = (5/4) w_p^4`` with ``w_p = 2 pi / Tp`` (Bretschneider).
- ITTC (modified Pierson-Moskowitz by Hs and the modal period T0 = Tp):
  ``A = 487 Hs^2 / Tp^4, B = 1949 / Tp^4`` (ITTC; Lloyd 1998; MSS type 3).
- JONSWAP by Hs, Tp and gamma (DNV-RP-C205 Sec. 3.5.5; MSS type 7, as changed on
  2025-03-11): ``S = (1 - 0.287 ln gamma) alpha g^2 w^-5 exp(-1.25 (w_p/w)^4)
  gamma^exp(-(w - w_p)^2 / (2 sigma^2 w_p^2))``, ``alpha = (5/16) Hs^2 w_p^4 / g^2``,
  sigma = 0.07 below the peak and 0.09 above; gamma None: the DNV rule
  (:func:`dnv_gamma`). The factor 1 - 0.287 ln gamma is DNV's approximate normalisation:
  the integral is Hs^2/16 within about 1 % for 1 <= gamma <= 7.

**Components** (Fossen 2021 Ch. 10, the wave elevation as a sum of regular waves; MSS
``waveDirectionalSpectrum.m``): the sea is a sum of regular waves
``zeta = sum_i a_i cos(w_i t - k_i (x cos mu_i + y sin mu_i) + phi_i)`` with
``a_i = sqrt(2 E_i M(mu_i) dmu)``, a random frequency inside each of n_frequencies equal
intervals (as MSS), deep-water wave number ``k = w^2 / g``, a random phase and, with
spreading, the directions of n_directions equal intervals of [-pi/2, pi/2] about the mean,
weighted by ``M(mu) ~ cos^(2s)(mu - mean)`` normalised so that ``sum M dmu = 1``. The default
frequency band holds all but :data:`ENERGY_CUTOFF` of the spectrum's energy at each end.
E_i is the spectrum's energy over interval i, the integral of S dw: Fossen's and MSS's
``S(w_i) dw`` at the random frequency is the same as dw -> 0, but with a few frequencies it
makes the sea's variance depend on where the frequencies fall (JONSWAP, gamma = 5, 30
frequencies: m0 scatters by 9 % over seeds, from -28 % to +22 %); with E_i the realised
variance is the band's energy for every seed.

**First-order loads** (Froude-Krylov; Faltinsen 1990 'Sea loads on ships and offshore
structures', Ch. 3): the undisturbed pressure ``p = rho g a e^(-k z) cos(theta - k_x xi -
k_y eta)`` (z down), integrated over the four vertical faces of a box of the hull's length L,
beam B and draft T centred on the vessel, gives per component, with the wave's direction
relative to the bow ``beta = mu - psi``, ``k_x = k cos beta``, ``k_y = k sin beta``,
``theta = w t - k (x cos mu + y sin mu) + phi`` at the vessel's position (so the vessel's
motion makes the encounter frequency), ``D = (1 - e^(-k T)) / k``, ``f(u) = sin u / u``,
``s_x = k_x L / 2``, ``s_y = k_y B / 2``:

    X1 = -rho g a D L B k_x f(s_x) f(s_y) sin(theta)                         (N)
    Y1 = -rho g a D L B k_y f(s_x) f(s_y) sin(theta)                         (N)
    N1 =  rho g a D (L B / 2) [B k_x f(s_x) f'(s_y) - L k_y f(s_y) f'(s_x)] cos(theta) (N m)

(N about the box's centre, positive bow to starboard). For long waves X1 -> -V dp/dx and
Y1 -> -V dp/dy at the centre (V = L B T), the Froude-Krylov limit. f and f' use their series
near 0, so nothing divides by zero. The loads are summed over components, as Fossen
2021 Ch. 10 sums the force RAOs' (MSS ``waveForceRAO.m``). Diffraction and radiation
are not modelled.

**Second-order mean drift** per component: Faltinsen's (1990, Ch. 5) short-wave
asymptote ``F = (rho g / 2) a^2 integral over the illuminated waterline of sin^2(angle)
n dl``, evaluated on the box's rectangular waterline, with the energy reflected by each side
reduced by Ursell's (1947, 'The effect of a fixed vertical barrier on surface waves in deep
water', Proc. Camb. Phil. Soc. 43, 374-382) exact reflection coefficient of a surface-piercing
barrier of draft T, ``R^2 = pi^2 I1(kT)^2 / (pi^2 I1(kT)^2 + K1(kT)^2)``:

    Xd = (rho g / 2) a^2 R^2 B cos(beta) |cos(beta)|     (N)
    Yd = (rho g / 2) a^2 R^2 L sin(beta) |sin(beta)|     (N)
    Nd = 0                                               (N m)

The force pushes the vessel along the waves' travel and scales with a^2; it tends to the
full-reflection value 1/2 rho g a^2 per metre of exposed side in short waves (R -> 1) and
falls as (kT)^4 in long waves (R^2 ~ pi^2 (kT)^4 / 4), where a small vessel no longer
reflects the wave. Each side is treated as an isolated barrier at normal incidence (no
speed effect); on a box both the force's lines of action pass through the centre, so the
yaw moment is zero. (We did not use the Daidola et al. (1986) cubic fits in lambda/L as
coded in AFCS ``wavesSet.m``, which cites Fossen 2011 Sec. 9.7: we could not check the range
of lambda/L they were fitted on, a small vessel in ocean waves has lambda/L of 10 and more,
and there the cubics grow as (lambda/L)^3 (C_Y = 108 at lambda/L = 3); that code also
computes lambda as 2 pi w^2/g (1/m) instead of 2 pi g/w^2 and leaves g out of
1/2 rho L a^2 C, which is then a mass, not a force.)

**Kernel**: :func:`wave_vector` packs a vessel's numbers and :func:`wave_load` (compiled)
returns ``(X1, Y1, N1, Xd, Yd, Nd)`` in the body frame from the run's components;
:func:`froude_krylov_box` and :func:`mean_drift` are the NumPy references.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shoal.engine.jit import kernel
from shoal.environment._check import count, finite, positive

__all__ = [
    "Waves",
    "SPECTRA",
    "pierson_moskowitz",
    "ittc",
    "jonswap",
    "dnv_gamma",
    "hs_from_wind",
    "wind_from_hs",
    "elevation",
    "encounter_frequency",
    "froude_krylov_box",
    "mean_drift",
    "reflection_squared",
    "wave_vector",
    "wave_load",
    "WAVE_COMPONENT_SIZE",
    "VESSEL_COMPONENT_SIZE",
    "vessel_components",
    "WAVE_VESSEL_SIZE",
]

SPECTRA = ("jonswap", "pierson-moskowitz", "ittc")

# Columns of the components array (one row per regular wave).
C_A, C_OMEGA, C_K, C_COS, C_SIN, C_PHASE, C_KCOS, C_KSIN = range(8)
WAVE_COMPONENT_SIZE = 8
C_AMP, C_DRIFT = 8, 9  # a vessel's own factors (see vessel_components)
VESSEL_COMPONENT_SIZE = 10
"""Columns: amplitude a (m), frequency w (rad/s), wave number k (rad/m), cos mu, sin mu
(mu the direction travelled towards), phase (rad), k cos mu and k sin mu (rad/m)."""

# Entries of a vessel's wave vector.
W_LENGTH, W_BEAM, W_DRAFT, W_RHO_G, W_DRIFT = range(5)
WAVE_VESSEL_SIZE = 5
"""Entries: box length L, beam B, draft T (m), rho g (N/m^3), drift on (1.0) or off (0.0)."""

ENERGY_CUTOFF = 0.005
"""The default frequency band leaves out this fraction of the spectrum's energy (m0) below it
and the same above it (1 % in all)."""

PM_A = 8.1e-3  # Phillips' constant alpha of the Pierson-Moskowitz spectrum (A = alpha g^2)
PM_B = 0.74  # B = 0.74 (g / V_19.5)^4
_HS_PER_V2G = 2.0 * math.sqrt(PM_A / PM_B)  # Hs = 4 sqrt(A / 4B) = 0.2093 V^2/g

MAX_HS = 30.0  # m, above any sea measured
MAX_TP = 60.0  # s
MAX_STEEPNESS = 1.0 / 7.0  # Hs / lambda_p: the breaking limit of a regular wave (Stokes)
MAX_COMPONENTS = 20_000


def _positive_arg(name: str, value) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float | np.floating | np.integer)
        or not math.isfinite(value)
        or not value > 0
    ):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def _bretschneider(omega, A: float, B: float) -> np.ndarray:
    """A w^-5 exp(-B/w^4) (m^2 s), 0 at w <= 0."""
    w = np.asarray(omega, dtype=float)
    out = np.zeros(np.shape(w))
    pos = w > 0
    wp = w[pos]
    with np.errstate(over="ignore", under="ignore"):
        out[pos] = A * wp**-5 * np.exp(-B / wp**4)
    return out if np.ndim(omega) else float(out)


def hs_from_wind(speed, gravity: float = 9.81):
    """Significant wave height Hs (m) of the fully developed sea of a wind speed (m/s) at
    19.5 m: ``Hs = 2 sqrt(8.1e-3 / 0.74) V^2 / g = 0.2093 V^2 / g``, the Hs of
    :func:`pierson_moskowitz` (MSS ``vw2hs`` rounds the factor to 0.21)."""
    return _HS_PER_V2G * np.square(speed) / gravity


def wind_from_hs(hs, gravity: float = 9.81):
    """The wind speed (m/s, at 19.5 m) whose fully developed sea has significant height hs
    (m); the inverse of :func:`hs_from_wind`."""
    return np.sqrt(np.asarray(hs, dtype=float) * gravity / _HS_PER_V2G)


def pierson_moskowitz(omega, hs=None, tp=None, wind_speed=None, gravity: float = 9.81):
    """Pierson-Moskowitz spectrum S(omega) (m^2 s) at omega (rad/s).

    Give the wind speed at 19.5 m (m/s) alone (MSS type 2), Hs (m) alone (the fully
    developed sea of that height, with the same B = 4 A / Hs^2) or Hs and the peak period
    Tp (s) (the two-parameter form; see the module docstring).
    """
    g = _positive_arg("gravity", gravity)
    if wind_speed is not None:
        if hs is not None or tp is not None:
            raise ValueError("pierson_moskowitz: give wind_speed alone, or hs (and tp)")
        V = _positive_arg("wind_speed", wind_speed)
        return _bretschneider(omega, PM_A * g**2, PM_B * (g / V) ** 4)
    if hs is None:
        raise ValueError("pierson_moskowitz needs wind_speed, or hs (and optionally tp)")
    hs = _positive_arg("hs", hs)
    if tp is None:
        A = PM_A * g**2
        return _bretschneider(omega, A, 4.0 * A / hs**2)
    wp = 2.0 * math.pi / _positive_arg("tp", tp)
    return _bretschneider(omega, 5.0 / 16.0 * hs**2 * wp**4, 1.25 * wp**4)


def ittc(omega, hs, tp):
    """ITTC (modified Pierson-Moskowitz) spectrum S(omega) (m^2 s) by the significant height
    hs (m) and the peak (modal) period tp (s): A = 487 Hs^2/Tp^4, B = 1949/Tp^4 (MSS type 3)."""
    hs = _positive_arg("hs", hs)
    tp = _positive_arg("tp", tp)
    return _bretschneider(omega, 487.0 * hs**2 / tp**4, 1949.0 / tp**4)


def dnv_gamma(hs, tp) -> float:
    """The DNV rule for the JONSWAP peak enhancement (DNV-RP-C205 Sec. 3.5.5; MSS type 7): with
    ``k = Tp / sqrt(Hs)`` (s / m^0.5), gamma = 5 for k <= 3.6, exp(5.75 - 1.15 k) for
    3.6 < k < 5 and 1 for k >= 5."""
    k = _positive_arg("tp", tp) / math.sqrt(_positive_arg("hs", hs))
    if k <= 3.6:
        return 5.0
    if k < 5.0:
        return math.exp(5.75 - 1.15 * k)
    return 1.0


def jonswap(omega, hs, tp, gamma=None, gravity: float = 9.81):
    """JONSWAP spectrum S(omega) (m^2 s) by hs (m), the peak period tp (s) and the peak
    enhancement gamma in [1, 7] (None: :func:`dnv_gamma`), with DNV's normalising factor
    1 - 0.287 ln gamma (MSS ``waveSpectrum.m`` type 7)."""
    hs = _positive_arg("hs", hs)
    tp = _positive_arg("tp", tp)
    g = _positive_arg("gravity", gravity)
    if gamma is None:
        gamma = dnv_gamma(hs, tp)
    gamma = _positive_arg("gamma", gamma)
    if not 1.0 <= gamma <= 7.0:
        raise ValueError(f"gamma must be in [1, 7] (DNV-RP-C205), got {gamma!r}")
    w0 = 2.0 * math.pi / tp
    alpha = 5.0 / 16.0 * hs**2 * w0**4 / g**2
    w = np.asarray(omega, dtype=float)
    out = np.zeros(np.shape(w))
    pos = w > 0
    wp = w[pos]
    sigma = np.where(wp < w0, 0.07, 0.09)
    with np.errstate(over="ignore", under="ignore"):
        s1 = alpha * g**2 * wp**-5 * np.exp(-1.25 * (w0 / wp) ** 4)
        s2 = gamma ** np.exp(-((wp - w0) ** 2) / (2.0 * (sigma * w0) ** 2))
    out[pos] = (1.0 - 0.287 * math.log(gamma)) * s1 * s2
    return out if np.ndim(omega) else float(out)


def encounter_frequency(omega, speed, beta, gravity: float = 9.81):
    """Encounter frequency (rad/s) ``omega - omega^2 U cos(beta) / g`` of a wave
    of frequency omega (rad/s) met by a vessel at speed U (m/s), beta (rad) the angle from
    the vessel's course to the direction the wave travels (0: following sea, pi: head sea)
    (Fossen 2021 Ch. 10; MSS ``encounter.m``). Negative values: the vessel overtakes the
    wave."""
    omega = np.asarray(omega, dtype=float)
    return omega - omega**2 * speed * np.cos(beta) / gravity


def _check_angle(name: str, value) -> None:
    if abs(finite("Waves", name, value)) > 100.0:
        raise ValueError(f"Waves.{name} must be an angle in rad (|angle| <= 100), got {value!r}")


@dataclass(frozen=True)
class Waves:
    """An irregular sea state.

    Attributes:
        spectrum: "jonswap" (hs, tp, gamma), "pierson-moskowitz" (wind_speed alone, hs
            alone for the fully developed sea, or hs and tp) or "ittc" (modified
            Pierson-Moskowitz, hs and tp).
        hs: significant wave height H_s (m).
        tp: peak period T_p (s).
        wind_speed: wind speed (m/s) at 19.5 m that fixes a fully developed sea instead of
            hs and tp (Pierson-Moskowitz).
        gamma: JONSWAP peak enhancement in [1, 7]; None: the DNV rule from hs and tp.
        direction: mean direction the waves travel towards (rad, from north towards east).
        spreading: cos^(2s) directional spreading exponent s (in (0, 100]); None:
            long-crested waves.
        n_frequencies: number of frequencies of the sum of components.
        n_directions: number of directions (>= 2 with spreading, 1 without).
        drift: whether the second-order mean drift force acts.
        water_density: rho (kg/m^3).
        gravity: g (m/s^2).
        omega_min: lowest frequency of the components (rad/s); None: where the spectrum
            holds ENERGY_CUTOFF (0.5 %) of its energy below.
        omega_max: highest frequency (rad/s); None: 0.5 % of the energy above.
    """

    spectrum: str = "jonswap"
    hs: float | None = None
    tp: float | None = None
    wind_speed: float | None = None
    gamma: float | None = None
    direction: float = 0.0
    spreading: float | None = None
    n_frequencies: int = 30
    n_directions: int = 1
    drift: bool = True
    water_density: float = 1025.0
    gravity: float = 9.81
    omega_min: float | None = None
    omega_max: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.spectrum, str) or self.spectrum not in SPECTRA:
            raise ValueError(f"Waves.spectrum must be one of {SPECTRA}, got {self.spectrum!r}")
        for name in ("hs", "tp", "wind_speed", "gamma", "spreading", "omega_min", "omega_max"):
            if getattr(self, name) is not None:
                positive("Waves", name, getattr(self, name))
        _check_angle("direction", self.direction)
        count("Waves", "n_frequencies", self.n_frequencies, 1, 2000)
        count("Waves", "n_directions", self.n_directions, 1, 200)
        positive("Waves", "water_density", self.water_density)
        positive("Waves", "gravity", self.gravity)
        if not isinstance(self.drift, bool):
            raise ValueError(f"Waves.drift must be true or false, got {self.drift!r}")
        self._check_parameters()
        self._check_directions()
        lo, hi = self.omega_min, self.omega_max
        for name, value in (("omega_min", lo), ("omega_max", hi)):
            if value is not None and value > 100.0:
                raise ValueError(f"Waves.{name} must be at most 100 rad/s, got {value!r}")
        if lo is not None and hi is not None and not lo < hi:
            raise ValueError(
                f"Waves.omega_min ({lo}) must be below Waves.omega_max ({hi}); swap them"
            )
        if lo is not None or hi is not None:
            lo, hi = self.frequency_range()
            if not lo < hi:
                raise ValueError(
                    f"Waves.omega_min and Waves.omega_max give an empty band [{lo:.4g}, "
                    f"{hi:.4g}] rad/s with the spectrum's default for the other end: set both"
                )

    def _check_parameters(self) -> None:
        sp = self.spectrum
        if sp == "pierson-moskowitz":
            if self.wind_speed is not None:
                if self.hs is not None or self.tp is not None:
                    raise ValueError(
                        "Waves.wind_speed fixes the whole Pierson-Moskowitz sea: remove "
                        "Waves.hs and Waves.tp, or remove Waves.wind_speed"
                    )
                max_wind = float(wind_from_hs(MAX_HS, self.gravity))
                if self.wind_speed > max_wind:
                    raise ValueError(
                        f"Waves.wind_speed must be at most {max_wind:.3g} m/s (a fully developed "
                        f"sea of Hs = {MAX_HS} m), got {self.wind_speed!r}"
                    )
            elif self.hs is None:
                raise ValueError(
                    "Waves.spectrum 'pierson-moskowitz' needs Waves.wind_speed (m/s at 19.5 m), "
                    "or Waves.hs (m) with or without Waves.tp (s)"
                )
        else:
            for name, unit in (("hs", "m"), ("tp", "s")):
                if getattr(self, name) is None:
                    raise ValueError(f"Waves.spectrum {sp!r} needs Waves.{name} ({unit})")
            if self.wind_speed is not None:
                raise ValueError(
                    f"Waves.wind_speed is used by spectrum 'pierson-moskowitz' only, not {sp!r}: "
                    "remove it (give hs and tp)"
                )
        if self.gamma is not None:
            if sp != "jonswap":
                raise ValueError(
                    f"Waves.gamma is used by spectrum 'jonswap' only, not {sp!r}: remove it"
                )
            if not 1.0 <= self.gamma <= 7.0:
                raise ValueError(
                    f"Waves.gamma must be in [1, 7] (DNV-RP-C205), got {self.gamma!r}; "
                    "leave it out for the DNV rule"
                )
        if self.hs is not None and self.hs > MAX_HS:
            raise ValueError(f"Waves.hs must be at most {MAX_HS} m, got {self.hs!r}")
        if self.tp is not None and self.tp > MAX_TP:
            raise ValueError(f"Waves.tp must be at most {MAX_TP} s, got {self.tp!r}")
        if self.hs is not None and self.tp is not None:
            wavelength = self.gravity * self.tp**2 / (2.0 * math.pi)
            if self.hs / wavelength > MAX_STEEPNESS:
                tp_min = math.sqrt(self.hs / MAX_STEEPNESS * 2.0 * math.pi / self.gravity)
                raise ValueError(
                    f"Waves.hs = {self.hs} m with Waves.tp = {self.tp} s is steeper than a "
                    f"wave can stand (Hs / peak wavelength {self.hs / wavelength:.3g} > 1/7): "
                    f"raise Waves.tp to at least {tp_min:.3g} s or lower Waves.hs"
                )

    def _check_directions(self) -> None:
        if self.spreading is None:
            if self.n_directions != 1:
                raise ValueError(
                    f"Waves.n_directions is {self.n_directions} but long-crested waves (no "
                    "Waves.spreading) have one direction: set Waves.spreading (e.g. 2) or "
                    "n_directions = 1"
                )
        else:
            if self.spreading > 100.0:
                raise ValueError(
                    f"Waves.spreading must be at most 100, got {self.spreading!r}; leave it out "
                    "for long-crested waves"
                )
            if self.n_directions < 2:
                raise ValueError(
                    "Waves.spreading needs Waves.n_directions >= 2 (e.g. 16), got "
                    f"{self.n_directions}; or leave spreading out for long-crested waves"
                )
        n = self.n_frequencies * self.n_directions
        if n > MAX_COMPONENTS:
            raise ValueError(
                f"Waves.n_frequencies x Waves.n_directions = {n} components, more than "
                f"{MAX_COMPONENTS}: lower one of them"
            )

    @property
    def n_components(self) -> int:
        """Rows of :meth:`components`: n_frequencies x n_directions."""
        return self.n_frequencies * self.n_directions

    @property
    def peak_frequency(self) -> float:
        """The spectrum's peak frequency w_p (rad/s)."""
        if self.tp is not None:
            return 2.0 * math.pi / self.tp
        g = self.gravity
        if self.wind_speed is not None:
            B = PM_B * (g / self.wind_speed) ** 4
        else:
            B = 4.0 * PM_A * g**2 / self.hs**2
        return (0.8 * B) ** 0.25  # dS/dw = 0 at w^4 = 4B/5

    @property
    def significant_height(self) -> float:
        """Hs (m): hs, or that of the wind's fully developed sea."""
        if self.hs is not None:
            return float(self.hs)
        return float(hs_from_wind(self.wind_speed, self.gravity))

    def spectrum_density(self, omega) -> np.ndarray:
        """The wave spectrum S(omega) (m^2 s) at omega (rad/s)."""
        if self.spectrum == "jonswap":
            return jonswap(omega, self.hs, self.tp, self.gamma, self.gravity)
        if self.spectrum == "ittc":
            return ittc(omega, self.hs, self.tp)
        return pierson_moskowitz(omega, self.hs, self.tp, self.wind_speed, self.gravity)

    def frequency_range(self) -> tuple[float, float]:
        """(omega_min, omega_max) (rad/s) of the components: the fields where set, else the
        frequencies below and above which the spectrum holds ENERGY_CUTOFF of its energy."""
        lo, hi = self.omega_min, self.omega_max
        if lo is None or hi is None:
            # S is negligible below 0.2 w_p (exp(-1.25 * 625)) and holds ~1e-6 above 30 w_p.
            w = self.peak_frequency * np.geomspace(0.2, 30.0, 6000)
            s = self.spectrum_density(w)
            cum = np.concatenate([[0.0], np.cumsum(0.5 * (s[1:] + s[:-1]) * np.diff(w))])
            cum /= cum[-1]
            if lo is None:
                lo = float(np.interp(ENERGY_CUTOFF, cum, w))
            if hi is None:
                hi = float(np.interp(1.0 - ENERGY_CUTOFF, cum, w))
        return float(lo), float(hi)

    def directions(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(mu, M, dmu): the directions travelled towards (rad), the spreading function's
        values (1/rad, normalised so that sum M dmu = 1) and the interval (rad)."""
        if self.spreading is None:
            return np.array([float(self.direction)]), np.array([1.0]), 1.0
        n = self.n_directions
        dmu = math.pi / n
        offset = -0.5 * math.pi + (np.arange(n) + 0.5) * dmu
        M = np.cos(offset) ** (2.0 * self.spreading)
        M /= M.sum() * dmu
        return self.direction + offset, M, dmu

    def interval_energy(self) -> np.ndarray:
        """The spectrum's energy integral S dw (m^2) over each of the n_frequencies equal
        intervals of :meth:`frequency_range` (Simpson's rule, at least 16 panels an interval
        and 4096 in all)."""
        lo, hi = self.frequency_range()
        nf = self.n_frequencies
        m = max(16, 2 * math.ceil(2048 / nf))  # panels per interval (even)
        w = lo + (hi - lo) / nf * (np.arange(nf)[:, None] + np.arange(m + 1)[None, :] / m)
        S = self.spectrum_density(w)
        h = (hi - lo) / (nf * m)
        weights = np.ones(m + 1)
        weights[1:-1:2], weights[2:-1:2] = 4.0, 2.0
        return S @ weights * (h / 3.0)

    def components(self, rng: np.random.Generator) -> np.ndarray:
        """The seeded regular waves of one run, shape (n_frequencies * n_directions,
        WAVE_COMPONENT_SIZE), row ``i * n_directions + j`` for frequency i and direction j.

        ``rng`` draws n_frequencies uniform offsets (the frequency inside each interval) and
        then one uniform phase in [0, 2 pi) per row: the same generator state gives the same
        sea.
        """
        lo, hi = self.frequency_range()
        nf = self.n_frequencies
        dw = (hi - lo) / nf
        omega = lo + (np.arange(nf) + rng.uniform(size=nf)) * dw
        energy = self.interval_energy()
        mu, M, dmu = self.directions()
        nd = len(mu)
        out = np.empty((nf * nd, WAVE_COMPONENT_SIZE))
        k = omega**2 / self.gravity
        out[:, C_A] = np.sqrt(2.0 * np.outer(energy, M * dmu)).ravel()
        out[:, C_OMEGA] = np.repeat(omega, nd)
        out[:, C_K] = np.repeat(k, nd)
        out[:, C_COS] = np.tile(np.cos(mu), nf)
        out[:, C_SIN] = np.tile(np.sin(mu), nf)
        out[:, C_PHASE] = rng.uniform(0.0, 2.0 * math.pi, size=nf * nd)
        out[:, C_KCOS] = out[:, C_K] * out[:, C_COS]
        out[:, C_KSIN] = out[:, C_K] * out[:, C_SIN]
        return out


def elevation(components: np.ndarray, t, x=0.0, y=0.0) -> np.ndarray:
    """Wave elevation zeta (m, up) at times t (s) and earth positions x, y (m, broadcast with
    t): ``sum_i a_i cos(w_i t - k_i (x cos mu_i + y sin mu_i) + phi_i)``."""
    c = np.asarray(components, dtype=float)
    t, x, y = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (t, x, y)))
    flat = [v.ravel() for v in (t, x, y)]
    out = np.empty(flat[0].shape)
    step = max(1, 2_000_000 // max(1, len(c)))  # bound the temporary (components x times)
    for s in range(0, len(out), step):
        tt, xx, yy = (v[s : s + step] for v in flat)
        th = (
            np.outer(tt, c[:, C_OMEGA])
            - np.outer(xx, c[:, C_KCOS])
            - np.outer(yy, c[:, C_KSIN])
            + c[:, C_PHASE]
        )
        out[s : s + step] = np.cos(th) @ c[:, C_A]
    return out.reshape(t.shape)


def _sinc_np(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """f(u) = sin u / u and f'(u) = (u cos u - sin u) / u^2, series near 0."""
    u = np.asarray(u, dtype=float)
    small = np.abs(u) < 0.05
    us = np.where(small, 1.0, u)
    u2 = u * u
    f = np.where(small, 1.0 - u2 / 6.0 * (1.0 - u2 / 20.0 * (1.0 - u2 / 42.0)), np.sin(us) / us)
    df = np.where(
        small,
        -u / 3.0 * (1.0 - u2 / 10.0 * (1.0 - u2 / 28.0 * (1.0 - u2 / 54.0))),
        (us * np.cos(us) - np.sin(us)) / us**2,
    )
    return f, df


def _live(components) -> np.ndarray:
    c = np.asarray(components, dtype=float)
    return c[c[:, C_A] != 0.0]


def froude_krylov_box(components, length, beam, draft, t, x, y, psi, rho_g=1025.0 * 9.81,
                      per_component=False):  # fmt: skip
    """First-order Froude-Krylov loads (X1 (N), Y1 (N), N1 (N m), body frame) on a box of
    length, beam and draft (m) centred at the earth position (x, y) (m), heading psi (rad),
    at time t (s), summed over the components (the formula in the module docstring; NumPy
    reference of :func:`wave_load`). ``per_component``: arrays, one value per live row."""
    c = _live(components)
    a, k = c[:, C_A], c[:, C_K]
    cb = np.cos(np.arctan2(c[:, C_SIN], c[:, C_COS]) - psi)
    sb = np.sin(np.arctan2(c[:, C_SIN], c[:, C_COS]) - psi)
    th = c[:, C_OMEGA] * t - k * (c[:, C_COS] * x + c[:, C_SIN] * y) + c[:, C_PHASE]
    fx, dfx = _sinc_np(0.5 * k * cb * length)
    fy, dfy = _sinc_np(0.5 * k * sb * beam)
    amp = rho_g * a * (-np.expm1(-k * draft) / k)
    X = -amp * length * beam * k * cb * fx * fy * np.sin(th)
    Y = -amp * length * beam * k * sb * fx * fy * np.sin(th)
    N = amp * 0.5 * length * beam * k * np.cos(th) * (beam * cb * fx * dfy - length * sb * fy * dfx)
    if per_component:
        return X, Y, N
    return float(X.sum()), float(Y.sum()), float(N.sum())


def reflection_squared(kt) -> np.ndarray:
    """Ursell's (1947) energy reflection coefficient R^2 (-) of a fixed surface-piercing
    vertical barrier of draft T in deep water for the wave number k: kt = k T (-).
    ``R^2 = pi^2 I1^2 / (pi^2 I1^2 + K1^2)``, from the exponentially scaled Bessel functions
    so that no value overflows."""
    from scipy.special import i1e, k1e

    kt = np.asarray(kt, dtype=float)
    with np.errstate(over="ignore", divide="ignore", under="ignore"):
        ratio = k1e(kt) / (math.pi * i1e(kt))
        return 1.0 / (1.0 + ratio**2 * np.exp(-4.0 * kt))


def mean_drift(components, length, beam, draft, psi, rho_g=1025.0 * 9.81, per_component=False):
    """Second-order mean drift (Xd (N), Yd (N), Nd (N m), body frame) on the box of length,
    beam and draft (m) at heading psi (rad), summed over the components (module docstring;
    NumPy reference of :func:`wave_load`)."""
    c = _live(components)
    a, k = c[:, C_A], c[:, C_K]
    beta = np.arctan2(c[:, C_SIN], c[:, C_COS]) - psi
    cb, sb = np.cos(beta), np.sin(beta)
    q = 0.5 * rho_g * a**2 * reflection_squared(k * draft)
    X = q * beam * cb * np.abs(cb)
    Y = q * length * sb * np.abs(sb)
    N = np.zeros_like(X)
    if per_component:
        return X, Y, N
    return float(X.sum()), float(Y.sum()), 0.0


def wave_vector(waves: Waves, hull) -> np.ndarray:
    """A vessel's numbers for :func:`wave_load`, shape (WAVE_VESSEL_SIZE,): the box (the
    hull's length, beam and draft, m), rho g (N/m^3) and the drift switch."""
    out = np.empty(WAVE_VESSEL_SIZE)
    out[W_LENGTH] = hull.length
    out[W_BEAM] = hull.beam
    out[W_DRAFT] = hull.draft
    out[W_RHO_G] = waves.water_density * waves.gravity
    out[W_DRIFT] = 1.0 if waves.drift else 0.0
    return out


def vessel_components(comps: np.ndarray, wv: np.ndarray) -> np.ndarray:
    """The run's components with two columns of one vessel's factors that do not depend on
    its state, shape (n, VESSEL_COMPONENT_SIZE): C_AMP = rho g a (1 - e^(-kT)) / k (the
    Froude-Krylov depth factor) and C_DRIFT = rho g a^2 R^2(kT) / 2 (the drift per metre of
    side), so that :func:`wave_load` evaluates neither in every stage. Padding rows stay 0."""
    out = np.zeros((len(comps), VESSEL_COMPONENT_SIZE))
    out[:, :WAVE_COMPONENT_SIZE] = comps
    live = comps[:, C_A] != 0.0
    a = comps[live, C_A]
    k = comps[live, C_K]
    rho_g, draft = wv[W_RHO_G], wv[W_DRAFT]
    out[live, C_AMP] = rho_g * a * (-np.expm1(-k * draft) / k)
    out[live, C_DRIFT] = [0.5 * rho_g * ai * ai * _reflection2(ki * draft)
                          for ai, ki in zip(a, k, strict=True)]  # fmt: skip
    return out


@kernel
def _sinc_d(u):
    """(sin u / u, (u cos u - sin u) / u^2), series below |u| = 0.05 (no 0/0)."""
    u2 = u * u
    if abs(u) < 0.05:
        f = 1.0 - u2 / 6.0 * (1.0 - u2 / 20.0 * (1.0 - u2 / 42.0))
        df = -u / 3.0 * (1.0 - u2 / 10.0 * (1.0 - u2 / 28.0 * (1.0 - u2 / 54.0)))
        return f, df
    s = math.sin(u)
    return s / u, (u * math.cos(u) - s) / u2


@kernel
def _i1_series(x):
    """I1(x) for |x| <= 3.75 (Abramowitz & Stegun 9.8.3, relative error < 2e-8)."""
    t = (x / 3.75) ** 2
    return x * (
        0.5
        + t * (0.87890594 + t * (0.51498869 + t * (0.15084934
        + t * (0.02658733 + t * (0.00301532 + t * 0.00032411)))))
    )  # fmt: skip


@kernel
def _reflection2(x):
    """Ursell's R^2 at x = k T > 0 from I1 and K1 (Abramowitz & Stegun 9.8.3, 9.8.4, 9.8.7,
    9.8.8; relative error < 6e-7). Above 3.75 the scaled forms, whose 1/sqrt(x) cancels in
    the ratio; above 9.5, R^2 = 1/(1 + e^(-4x) (1 + O(1/x))) is 1 to double precision."""
    if x > 9.5:
        return 1.0
    if x <= 2.0:
        h = 0.25 * x * x
        k1 = (
            x * math.log(0.5 * x) * _i1_series(x)
            + 1.0
            + h * (0.15443144 + h * (-0.67278579 + h * (-0.18156897 + h * (-0.01919402
            + h * (-0.00110404 - h * 0.00004686)))))
        ) / x  # fmt: skip
        ratio = k1 / (math.pi * _i1_series(x))
        return 1.0 / (1.0 + ratio * ratio)
    h = 2.0 / x
    k1s = (
        1.25331414
        + h * (0.23498619 + h * (-0.03655620 + h * (0.01504268 + h * (-0.00780353
        + h * (0.00325614 - h * 0.00068245)))))
    )  # fmt: skip  # sqrt(x) e^x K1(x)
    if x <= 3.75:
        ratio = k1s * math.exp(-x) / (math.sqrt(x) * math.pi * _i1_series(x))
        return 1.0 / (1.0 + ratio * ratio)
    t = 3.75 / x
    i1s = (
        0.39894228
        + t * (-0.03988024 + t * (-0.00362018 + t * (0.00163801 + t * (-0.01031555
        + t * (0.02282967 + t * (-0.02895312 + t * (0.01787654 - t * 0.00420059)))))))
    )  # fmt: skip  # sqrt(x) e^-x I1(x)
    ratio = k1s / (math.pi * i1s)
    return 1.0 / (1.0 + ratio * ratio * math.exp(-4.0 * x))


@kernel
def wave_load(wv, comps, t, x, y, psi):
    """First-order Froude-Krylov and mean drift loads of the waves on one vessel:
    ``(X1, Y1, N1, Xd, Yd, Nd)`` (N, N, N m, N, N, N m) in the body frame, for the vessel's
    wave vector ``wv`` (:func:`wave_vector`), the run's components ``comps`` (rows with
    amplitude 0 are padding; with the columns of :func:`vessel_components`, their factors are
    read, not computed), time t (s), earth position (x, y) (m) and heading psi (rad).
    Formulas in the module docstring; no allocation."""
    L = wv[W_LENGTH]
    B = wv[W_BEAM]
    T = wv[W_DRAFT]
    rho_g = wv[W_RHO_G]
    drift = wv[W_DRIFT] != 0.0
    cp = math.cos(psi)
    sp = math.sin(psi)
    X1 = 0.0
    Y1 = 0.0
    N1 = 0.0
    Xd = 0.0
    Yd = 0.0
    own = comps.shape[1] > C_DRIFT
    for i in range(comps.shape[0]):
        a = comps[i, C_A]
        if a == 0.0:
            continue
        k = comps[i, C_K]
        cm = comps[i, C_COS]
        sm = comps[i, C_SIN]
        # the direction relative to the bow by angle addition: beta = mu - psi
        cb = cm * cp + sm * sp
        sb = sm * cp - cm * sp
        th = comps[i, C_OMEGA] * t - comps[i, C_KCOS] * x - comps[i, C_KSIN] * y + comps[i, C_PHASE]
        fx, dfx = _sinc_d(0.5 * k * cb * L)
        fy, dfy = _sinc_d(0.5 * k * sb * B)
        amp = comps[i, C_AMP] if own else rho_g * a * (-math.expm1(-k * T) / k)
        g = amp * L * B * k * fx * fy * math.sin(th)
        X1 -= g * cb
        Y1 -= g * sb
        N1 += amp * 0.5 * L * B * k * math.cos(th) * (B * cb * fx * dfy - L * sb * fy * dfx)
        if drift:
            q = comps[i, C_DRIFT] if own else 0.5 * rho_g * a * a * _reflection2(k * T)
            Xd += q * B * cb * abs(cb)
            Yd += q * L * sb * abs(sb)
    return X1, Y1, N1, Xd, Yd, 0.0

"""Wind: mean speed and direction, gusts and slow variation, and its loads on a vessel.

Sources (the code is shoal's own; the tables and formulas are typed from these):

- Fossen, T. I. (2021). *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed.,
  Wiley, Sec. 10.1 (wind forces and moments; relative wind; wind spectra).
- MSS (Marine Systems Simulator, github.com/cybergalactic/MSS, commit 736a3d1):
  ``LIBRARY/environment/isherwood72.m`` (Isherwood 1972 tables A0..A6, B0..B6, C0..C5),
  ``LIBRARY/environment/blendermann94.m`` (Blendermann 1994, BDATA rows of 17 vessel types),
  ``SIMULINK/mssSimulink.slx`` blocks "Wind gust" (Harris and NORSOK spectra, sum of
  sinusoids) and "Slowly-varying wind" (first-order Gauss-Markov).
- Isherwood, R. M. (1972). Wind resistance of merchant ships. RINA Trans. 115, 327-338.
- Blendermann, W. (1994). Parameter identification of wind loads on ships. J. Wind Eng.
  Ind. Aerodyn. 51, 339-351.
- NORSOK N-003 (2017), Sec. 6.3 (the NORSOK / API wind spectrum).

**Relative wind** (Fossen 2021, Sec. 10.1). The wind's earth-frame velocity is
``V_w [cos beta_w, sin beta_w]`` (north, east), beta_w the direction the air moves
**towards**. In the body frame of a vessel heading psi with velocity over ground (u, v)::

    u_rw = u - V_w cos(beta_w - psi),   v_rw = v - V_w sin(beta_w - psi)
    V_rw = sqrt(u_rw^2 + v_rw^2),       gamma_rw = -atan2(v_rw, u_rw)

gamma_rw is the angle of attack: 0 is wind on the bow (a head wind), +pi/2 wind on the port
beam (air moving towards starboard), -pi/2 wind on the starboard beam, +-pi a wind from astern.
The loads are ``X = q A_Fw C_X``, ``Y = q A_Lw C_Y``, ``N = q A_Lw L_oa C_N`` with
``q = 0.5 rho_a V_rw^2``; C_X is even in gamma_rw and C_Y, C_N are odd, so a head wind pushes
the vessel back (X < 0) and a wind from starboard pushes it to port (Y < 0).

**Deliberate departures from MSS** (each makes the loads mirror-symmetric, port against
starboard, and correct for any input angle):

- ``isherwood72.m`` takes the sign of Y and N from the raw input angle, so 315 deg and -45 deg
  (the same wind) give opposite Y and N; and it folds the angle into [0, 180] deg only when
  *every* element of a vector exceeds 180 deg, so a vector with mixed angles above 180 deg
  gives NaN. shoal wraps every angle into [-pi, pi) first and takes the sign of the wrapped
  angle. MSS returns the folded (unsigned) CY and CN and applies the sign in tau; shoal's
  CY and CN carry the sign (CY(-g) = -CY(g)), so tau = q A C for both models.
- ``blendermann94.m`` computes C_N = (s_L/L_oa - 0.18 (gamma - pi/2)) C_Y with the signed angle,
  which is not mirrored for negative angles (at -45 deg C_N = -0.351, at +45 deg +0.131 for
  the research vessel); shoal uses |gamma|, C_N(-g) = -C_N(g). The bow/stern choice of
  CD_l_AF uses the wrapped angle (MSS uses the raw one).
- ``blendermann94.m``'s header calls s_H the horizontal and s_L the vertical distance, but its
  formulas (and Blendermann's) use s_H, the centroid's height above the waterline, in the
  roll coefficient C_K = kappa (s_H / H_m) C_Y and s_L, the centroid's longitudinal position
  from the main section, in the yaw coefficient: shoal follows the formulas
  (:attr:`Hull.centroid_height` is s_H, :attr:`Hull.centroid_offset` is s_L).

**Wind series**: ``V_w(t) = max(0, U + gust(t) + x_V(t))``, ``beta_w(t) = beta + x_beta(t)``.
The gust is a sum of ``gust_components`` sinusoids ``sqrt(2 S(f_k) df_k) cos(2 pi f_k t +
phi_k)`` (MSS "Wind gust"); the band [gust_min_frequency, gust_max_frequency] (default
[1e-3, 1] Hz) is cut into intervals of equal width on a log scale (the spectra span three
decades: equal widths would give the energetic low decade a few components), f_k is drawn
uniformly inside its interval (so the record does not repeat) and phi_k uniformly in
[0, 2 pi). MSS's Simulink default band [1e-4, 0.1] Hz suits ships; shoal's vessels are
metre-scale models whose surge, sway and yaw respond up to about 1 Hz, while components below
1e-3 Hz (periods over 17 min) are a constant offset over a run, which the slow part covers.
x_V and x_beta are first-order Gauss-Markov processes
(:func:`shoal.environment.processes.gauss_markov`, started from their stationary
distribution, saturated at 3 standard deviations as MSS saturates its integrators). Each of
the three parts draws from its own child of the run's generator, so switching one on or off
leaves the others' realisation unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shoal.engine.jit import kernel
from shoal.environment._check import count, finite, non_negative, positive
from shoal.environment.processes import gauss_markov
from shoal.model.geometry import Hull

__all__ = [
    "Wind",
    "WIND_SIZE",
    "BLENDERMANN_TYPES",
    "ISHERWOOD_ANGLES",
    "isherwood72",
    "isherwood_tables",
    "blendermann94",
    "relative_wind",
    "harris_spectrum",
    "norsok_spectrum",
    "wind_vector",
    "wind_load",
]

GUST_SPECTRA = ("harris", "norsok")
COEFFICIENTS = ("isherwood", "blendermann")

MAX_SPEED = 100.0
"""The largest mean wind speed accepted (m/s): above any recorded gust on Earth."""

# --- Isherwood (1972), typed from MSS LIBRARY/environment/isherwood72.m @736a3d1 -----------
# Rows: relative wind angle 0, 10, ..., 180 deg. Columns A0..A6 (CX), B0..B6 (CY), C0..C5 (CN).
_ISHERWOOD_A = np.array([
    [2.152, -5.00, 0.243, -0.164, 0.0, 0.0, 0.0],
    [1.714, -3.33, 0.145, -0.121, 0.0, 0.0, 0.0],
    [1.818, -3.97, 0.211, -0.143, 0.0, 0.0, 0.033],
    [1.965, -4.81, 0.243, -0.154, 0.0, 0.0, 0.041],
    [2.333, -5.99, 0.247, -0.190, 0.0, 0.0, 0.042],
    [1.726, -6.54, 0.189, -0.173, 0.348, 0.0, 0.048],
    [0.913, -4.68, 0.0, -0.104, 0.482, 0.0, 0.052],
    [0.457, -2.88, 0.0, -0.068, 0.346, 0.0, 0.043],
    [0.341, -0.91, 0.0, -0.031, 0.0, 0.0, 0.032],
    [0.355, 0.0, 0.0, 0.0, -0.247, 0.0, 0.018],
    [0.601, 0.0, 0.0, 0.0, -0.372, 0.0, -0.020],
    [0.651, 1.29, 0.0, 0.0, -0.582, 0.0, -0.031],
    [0.564, 2.54, 0.0, 0.0, -0.748, 0.0, -0.024],
    [-0.142, 3.58, 0.0, 0.047, -0.700, 0.0, -0.028],
    [-0.677, 3.64, 0.0, 0.069, -0.529, 0.0, -0.032],
    [-0.723, 3.14, 0.0, 0.064, -0.475, 0.0, -0.032],
    [-2.148, 2.56, 0.0, 0.081, 0.0, 1.27, -0.027],
    [-2.707, 3.97, -0.175, 0.126, 0.0, 1.81, 0.0],
    [-2.529, 3.76, -0.174, 0.128, 0.0, 1.55, 0.0],
])  # fmt: skip
_ISHERWOOD_B = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.096, 0.22, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.176, 0.71, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.225, 1.38, 0.0, 0.023, 0.0, -0.29, 0.0],
    [0.329, 1.82, 0.0, 0.043, 0.0, -0.59, 0.0],
    [1.164, 1.26, 0.121, 0.0, -0.242, -0.95, 0.0],
    [1.163, 0.96, 0.101, 0.0, -0.177, -0.88, 0.0],
    [0.916, 0.53, 0.069, 0.0, 0.0, -0.65, 0.0],
    [0.844, 0.55, 0.082, 0.0, 0.0, -0.54, 0.0],
    [0.889, 0.0, 0.138, 0.0, 0.0, -0.66, 0.0],
    [0.799, 0.0, 0.155, 0.0, 0.0, -0.55, 0.0],
    [0.797, 0.0, 0.151, 0.0, 0.0, -0.55, 0.0],
    [0.996, 0.0, 0.184, 0.0, -0.212, -0.66, 0.34],
    [1.014, 0.0, 0.191, 0.0, -0.280, -0.69, 0.44],
    [0.784, 0.0, 0.166, 0.0, -0.209, -0.53, 0.38],
    [0.536, 0.0, 0.176, -0.029, -0.163, 0.0, 0.27],
    [0.251, 0.0, 0.106, -0.022, 0.0, 0.0, 0.0],
    [0.125, 0.0, 0.046, -0.012, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
])  # fmt: skip
_ISHERWOOD_C = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0596, 0.061, 0.0, 0.0, 0.0, -0.074],
    [0.1106, 0.204, 0.0, 0.0, 0.0, -0.170],
    [0.2258, 0.245, 0.0, 0.0, 0.0, -0.380],
    [0.2017, 0.457, 0.0, 0.0067, 0.0, -0.472],
    [0.1759, 0.573, 0.0, 0.0118, 0.0, -0.523],
    [0.1925, 0.480, 0.0, 0.0115, 0.0, -0.546],
    [0.2133, 0.315, 0.0, 0.0081, 0.0, -0.526],
    [0.1827, 0.254, 0.0, 0.0053, 0.0, -0.443],
    [0.2627, 0.0, 0.0, 0.0, 0.0, -0.508],
    [0.2102, 0.0, -0.0195, 0.0, 0.0335, -0.492],
    [0.1567, 0.0, -0.0258, 0.0, 0.0497, -0.457],
    [0.0801, 0.0, -0.0311, 0.0, 0.0740, -0.396],
    [-0.0189, 0.0, -0.0488, 0.0101, 0.1128, -0.420],
    [0.0256, 0.0, -0.0422, 0.0100, 0.0889, -0.463],
    [0.0552, 0.0, -0.0381, 0.0109, 0.0689, -0.476],
    [0.0881, 0.0, -0.0306, 0.0091, 0.0366, -0.415],
    [0.0851, 0.0, -0.0122, 0.0025, 0.0, -0.220],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
])  # fmt: skip
ISHERWOOD_ANGLES = np.deg2rad(np.arange(0.0, 181.0, 10.0))
"""The 19 table angles of Isherwood's coefficients, 0, 10, ..., 180 deg (rad)."""

# --- Blendermann (1994), typed from MSS LIBRARY/environment/blendermann94.m @736a3d1 --------
# Columns: CD_t, CD_l_AF(bow, gamma = 0), CD_l_AF(stern, gamma = pi), delta, kappa.
# The drilling vessel's CD_l_AF are the means of Blendermann's ranges, as in MSS.
BLENDERMANN_TYPES = (
    "car carrier",
    "cargo vessel loaded",
    "cargo vessel container on deck",
    "container ship loaded",
    "destroyer",
    "diving support vessel",
    "drilling vessel",
    "ferry",
    "fishing vessel",
    "liquefied natural gas tanker",
    "offshore supply vessel",
    "passenger liner",
    "research vessel",
    "speed boat",
    "tanker loaded",
    "tanker in ballast",
    "tender",
)
"""Blendermann's 17 vessel types, in MSS's order (MSS's vessel_no is the index + 1)."""

_BLENDERMANN_DATA = np.array([
    [0.95, 0.55, 0.60, 0.80, 1.2],
    [0.85, 0.65, 0.55, 0.40, 1.7],
    [0.85, 0.55, 0.50, 0.40, 1.4],
    [0.90, 0.55, 0.55, 0.40, 1.4],
    [0.85, 0.60, 0.65, 0.65, 1.1],
    [0.90, 0.60, 0.80, 0.55, 1.7],
    [1.00, 0.5 * (0.70 + 1.00), 0.5 * (0.75 + 1.10), 0.10, 1.7],
    [0.90, 0.45, 0.50, 0.80, 1.1],
    [0.95, 0.70, 0.70, 0.40, 1.1],
    [0.70, 0.60, 0.65, 0.50, 1.1],
    [0.90, 0.55, 0.80, 0.55, 1.2],
    [0.90, 0.40, 0.40, 0.80, 1.2],
    [0.85, 0.55, 0.65, 0.60, 1.4],
    [0.90, 0.55, 0.60, 0.60, 1.1],
    [0.70, 0.90, 0.55, 0.40, 3.1],
    [0.70, 0.75, 0.55, 0.40, 2.2],
    [0.85, 0.55, 0.55, 0.65, 1.1],
])  # fmt: skip

# --- The kernel's per-vessel vector ------------------------------------------------------------
# [0] model (0 Isherwood, 1 Blendermann); [1] 0.5 rho_a A_Fw; [2] 0.5 rho_a A_Lw;
# [3] 0.5 rho_a A_Lw L_oa; Isherwood: [4:23] CX, [23:42] CY, [42:61] CN at 0..180 deg (this
# hull's combination of the tables, CY and CN for positive angles); Blendermann: [4] CD_t,
# [5] CD_l_AF bow, [6] CD_l_AF stern, [7] delta, [8] kappa, [9] A_Fw / A_Lw, [10] s_L / L_oa,
# [11] s_H / H_m (H_m = A_Lw / L_oa), the rest 0.
WIND_SIZE = 61
"""Length of :func:`wind_vector`'s array."""
_ISHERWOOD = 0.0
_BLENDERMANN = 1.0


def _blendermann_index(vessel_type, owner: str) -> int:
    """The row of a Blendermann vessel type; case, commas and extra spaces are ignored
    ("Tanker, loaded" is "tanker loaded")."""
    if isinstance(vessel_type, str):
        key = " ".join(vessel_type.replace(",", " ").lower().split())
        key = key.replace("liquified", "liquefied")  # MSS's spelling
        if key in BLENDERMANN_TYPES:
            return BLENDERMANN_TYPES.index(key)
    shown = repr(vessel_type) if len(repr(vessel_type)) <= 80 else repr(vessel_type)[:77] + "..."
    raise ValueError(
        f"{owner} must be one of Blendermann's vessel types {', '.join(BLENDERMANN_TYPES)}; "
        f"got {shown}"
    )


@dataclass(frozen=True)
class Wind:
    """Wind over the sea at 10 m height.

    Attributes:
        speed: mean wind speed U_10 (m/s), 0..100.
        direction: mean direction beta_w (rad, earth frame, from north towards east), the
            direction the air moves **towards** (a wind "from the north" has direction pi).
        gust: gust spectrum, "harris" or "norsok", or None for no gusts.
        gust_components: number of sinusoids summed for the gusts.
        gust_min_frequency: lower end of the gust band (Hz), > 0.
        gust_max_frequency: upper end of the gust band (Hz), above the lower end; at most
            half the sampling rate of the grid the series is made on.
        slow_speed_std: standard deviation (m/s) of the slowly varying speed
            (first-order Gauss-Markov, :mod:`shoal.environment.processes`); 0: none.
        slow_speed_time_constant: its correlation time (s).
        slow_direction_std: standard deviation (rad) of the slowly varying direction; 0: none.
        slow_direction_time_constant: its correlation time (s).
        coefficients: "isherwood" (Isherwood 1972, merchant ships) or "blendermann"
            (Blendermann 1994, by vessel type).
        blendermann_type: the Blendermann vessel type (with coefficients = "blendermann"),
            one of :data:`BLENDERMANN_TYPES`.
        air_density: rho_a (kg/m^3), 0..5.
    """

    speed: float
    direction: float = 0.0
    gust: str | None = None
    gust_components: int = 100
    slow_speed_std: float = 0.0
    slow_speed_time_constant: float = 10.0
    slow_direction_std: float = 0.0
    slow_direction_time_constant: float = 10.0
    coefficients: str = "isherwood"
    blendermann_type: str = "research vessel"
    air_density: float = 1.224
    gust_min_frequency: float = 1.0e-3
    gust_max_frequency: float = 1.0

    def __post_init__(self) -> None:
        if non_negative("Wind", "speed", self.speed) > MAX_SPEED:
            raise ValueError(f"Wind.speed must be at most {MAX_SPEED} m/s, got {self.speed!r}")
        if abs(finite("Wind", "direction", self.direction)) > 100.0:
            raise ValueError(f"Wind.direction must be an angle in rad, got {self.direction!r}")
        if self.gust is not None and (
            not isinstance(self.gust, str) or self.gust not in GUST_SPECTRA
        ):
            raise ValueError(f"Wind.gust must be one of {GUST_SPECTRA} or None, got {self.gust!r}")
        count("Wind", "gust_components", self.gust_components, 1, 10_000)
        low = positive("Wind", "gust_min_frequency", self.gust_min_frequency)
        high = positive("Wind", "gust_max_frequency", self.gust_max_frequency)
        if not high > low:
            raise ValueError(
                f"Wind.gust_max_frequency ({high} Hz) must be above Wind.gust_min_frequency "
                f"({low} Hz)"
            )
        if high > 1.0e3:
            raise ValueError(f"Wind.gust_max_frequency must be at most 1000 Hz, got {high!r}")
        if non_negative("Wind", "slow_speed_std", self.slow_speed_std) > MAX_SPEED:
            raise ValueError(
                f"Wind.slow_speed_std must be at most {MAX_SPEED} m/s, got {self.slow_speed_std!r}"
            )
        positive("Wind", "slow_speed_time_constant", self.slow_speed_time_constant)
        if non_negative("Wind", "slow_direction_std", self.slow_direction_std) > 10.0:
            raise ValueError(
                f"Wind.slow_direction_std must be at most 10 rad, got {self.slow_direction_std!r}"
            )
        positive("Wind", "slow_direction_time_constant", self.slow_direction_time_constant)
        if not isinstance(self.coefficients, str) or self.coefficients not in COEFFICIENTS:
            raise ValueError(
                f"Wind.coefficients must be one of {COEFFICIENTS}, got {self.coefficients!r}"
            )
        _blendermann_index(self.blendermann_type, "Wind.blendermann_type")
        if positive("Wind", "air_density", self.air_density) > 5.0:
            raise ValueError(
                f"Wind.air_density must be at most 5 kg/m^3 (air is about 1.2), got "
                f"{self.air_density!r}"
            )

    @property
    def varies(self) -> bool:
        """Whether the wind's speed or direction changes in time."""
        return self.gust is not None or self.slow_speed_std > 0 or self.slow_direction_std > 0

    def gust_waves(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The gust's components: frequencies f_k (Hz), amplitudes sqrt(2 S(f_k) df_k) (m/s)
        and phases (rad), each shape (gust_components,); zero amplitudes without a gust
        spectrum. Draws 2 gust_components uniforms from ``rng`` (frequencies, then phases)."""
        n = self.gust_components
        edges = np.geomspace(self.gust_min_frequency, self.gust_max_frequency, n + 1)
        width = np.diff(edges)
        f = edges[:-1] + rng.random(n) * width
        phase = 2.0 * math.pi * rng.random(n)
        if self.gust is None:
            return f, np.zeros(n), phase
        spectrum = harris_spectrum if self.gust == "harris" else norsok_spectrum
        amplitude = np.sqrt(2.0 * spectrum(f, self.speed) * width)
        return f, amplitude, phase

    def series(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Wind speed and direction on the uniform grid ``t`` (s, from 0).

        Args:
            t: the grid (s), uniform, shape (n,).
            rng: the run's seeded generator; the gusts, the slow speed and the slow direction
                each draw from their own child of it (``rng.spawn(3)``).

        Returns:
            shape (n, 2): column 0 the speed V_w(t) >= 0 (m/s), column 1 the direction
            beta_w(t) (rad, towards, from north towards east).
        """
        t = np.asarray(t, dtype=float)
        n = len(t)
        h = float(t[1] - t[0]) if n > 1 else 1.0
        gust_rng, speed_rng, direction_rng = rng.spawn(3)
        out = np.empty((n, 2))
        out[:, 0] = self.speed
        out[:, 1] = self.direction
        if self.gust is not None:
            nyquist = 0.5 / h
            if self.gust_max_frequency > nyquist:
                raise ValueError(
                    f"Wind.gust_max_frequency ({self.gust_max_frequency} Hz) is above the "
                    f"Nyquist frequency ({nyquist:g} Hz) of the wind series' grid (interval "
                    f"{h:g} s): lower it or make the series interval at most "
                    f"{0.5 / self.gust_max_frequency:g} s"
                )
            f, amplitude, phase = self.gust_waves(gust_rng)
            omega_t = 2.0 * math.pi * t
            for k in range(len(f)):  # one component at a time: memory O(n), not O(n K)
                out[:, 0] += amplitude[k] * np.cos(f[k] * omega_t + phase[k])
        if self.slow_speed_std > 0:
            out[:, 0] += gauss_markov(n, h, self.slow_speed_time_constant, self.slow_speed_std,
                                      speed_rng, limit=3.0 * self.slow_speed_std)  # fmt: skip
        # A negative sum would be a wind blowing the other way: the speed stops at 0.
        np.maximum(out[:, 0], 0.0, out=out[:, 0])
        if self.slow_direction_std > 0:
            out[:, 1] += gauss_markov(n, h, self.slow_direction_time_constant,
                                      self.slow_direction_std, direction_rng,
                                      limit=3.0 * self.slow_direction_std)  # fmt: skip
        return out


# --- Spectra -----------------------------------------------------------------------------------


def harris_spectrum(
    f: np.ndarray, mean_speed: float, kappa: float = 0.0026, length: float = 1800.0
) -> np.ndarray:
    """Harris (1971) wind gust spectrum (Fossen 2021, Sec. 10.1; MSS "Wind gust", Harris)::

        S(f) = 4 kappa L U_10 / (2 + (L f / U_10)^2)^(5/6)

    Args:
        f: frequency (Hz), >= 0.
        mean_speed: mean wind speed U_10 at 10 m (m/s), >= 0 (0 gives S = 0).
        kappa: sea-surface drag coefficient (MSS default 0.0026).
        length: scaling length L (m) (MSS default 1800).

    Returns:
        S(f) ((m/s)^2 / Hz), the one-sided spectrum of the speed's gust component.
    """
    f = np.asarray(f, dtype=float)
    if mean_speed <= 0:
        return np.zeros_like(f)
    with np.errstate(over="ignore"):  # a tiny speed: x overflows to inf and S to 0, its limit
        x = length * f / mean_speed
        return 4.0 * kappa * length * mean_speed / (2.0 + x * x) ** (5.0 / 6.0)


def norsok_spectrum(f: np.ndarray, mean_speed: float, z: float = 10.0) -> np.ndarray:
    """NORSOK N-003 / API wind spectrum (Fossen 2021, Sec. 10.1; MSS "Wind gust", NORSOK)::

        S(f) = 320 (U_0 / 10)^2 (z / 10)^0.45 / (1 + x^n)^(5 / (3 n)),
        x = 172 f (z / 10)^(2/3) (U_0 / 10)^(-3/4),   n = 0.468

    Args:
        f: frequency (Hz), >= 0.
        mean_speed: 1-hour mean wind speed U_0 at 10 m (m/s), >= 0 (0 gives S = 0).
        z: height above the sea surface (m).

    Returns:
        S(f) ((m/s)^2 / Hz).
    """
    f = np.asarray(f, dtype=float)
    u = mean_speed / 10.0
    if u <= 0:  # also a subnormal speed whose tenth rounds to 0: S is 0 to double precision
        return np.zeros_like(f)
    n = 0.468
    with np.errstate(over="ignore"):  # a tiny speed: the denominator overflows, S -> 0
        x = 172.0 * f * (z / 10.0) ** (2.0 / 3.0) * u**-0.75
        return 320.0 * u**2 * (z / 10.0) ** 0.45 / (1.0 + x**n) ** (5.0 / (3.0 * n))


# --- Coefficients (NumPy) ----------------------------------------------------------------------


def _wrap(gamma) -> np.ndarray:
    """Angle wrapped into [-pi, pi) (rad)."""
    return np.mod(np.asarray(gamma, dtype=float) + math.pi, 2.0 * math.pi) - math.pi


def _tau(air_density, V_r, hull: Hull, cx, cy, cn) -> np.ndarray:
    """[X, Y, N] = q [A_Fw C_X, A_Lw C_Y, A_Lw L_oa C_N], q = 0.5 rho_a V_r^2; shape (..., 3)."""
    q = 0.5 * air_density * np.asarray(V_r, dtype=float) ** 2
    parts = (q * cx * hull.frontal_area, q * cy * hull.lateral_area,
             q * cn * hull.lateral_area * hull.length)  # fmt: skip
    return np.stack(np.broadcast_arrays(*parts), axis=-1)


def isherwood_tables(hull: Hull) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Isherwood's C_X, C_Y and C_N for ``hull`` at the 19 table angles 0..180 deg (C_Y, C_N for
    positive angles, a wind on the port side): the tables' columns combined with the hull's
    ratios (Isherwood 1972; MSS ``isherwood72.m``). Shape (19,) each, dimensionless."""
    L, B, A_L, A_F = hull.length, hull.beam, hull.lateral_area, hull.frontal_area
    common = [1.0, 2.0 * A_L / L**2, 2.0 * A_F / B**2, L / B, hull.lateral_perimeter / L,
              hull.lateral_centroid / L]  # fmt: skip
    cx = -(_ISHERWOOD_A @ np.array([*common, float(hull.masts)]))
    cy = _ISHERWOOD_B @ np.array([*common, hull.superstructure_area / A_L])
    cn = _ISHERWOOD_C @ np.array(common)
    return cx, cy, cn


def isherwood72(gamma_r, V_r, hull: Hull, air_density: float = 1.224):
    """Isherwood (1972) wind load and coefficients (MSS ``isherwood72.m``, made symmetric).

    Args:
        gamma_r: relative wind angle gamma_rw (rad, any value; 0 wind on the bow), scalar or
            array.
        V_r: relative wind speed V_rw (m/s), scalar or array broadcasting with gamma_r.
        hull: the vessel's geometry (length, beam, frontal_area, lateral_area,
            superstructure_area, lateral_perimeter, lateral_centroid, masts).
        air_density: rho_a (kg/m^3).

    Returns:
        (tau, CX, CY, CN): tau shape gamma's shape + (3,), [X (N), Y (N), N (N m)] in the
        body frame; CX even, CY and CN odd in gamma (signed, unlike MSS's).
    """
    g = _wrap(gamma_r)
    a = np.abs(g)
    s = np.sign(g)
    tx, ty, tn = isherwood_tables(hull)
    cx = np.interp(a, ISHERWOOD_ANGLES, tx)
    cy = s * np.interp(a, ISHERWOOD_ANGLES, ty)
    cn = s * np.interp(a, ISHERWOOD_ANGLES, tn)
    tau = _tau(air_density, V_r, hull, cx, cy, cn)
    return tau, cx, cy, cn


def blendermann94(
    gamma_r, V_r, hull: Hull, vessel_type: str = "research vessel", air_density: float = 1.224
):
    """Blendermann (1994) wind load and coefficients (MSS ``blendermann94.m``, made symmetric).

    Args:
        gamma_r: relative wind angle gamma_rw (rad, any value; 0 wind on the bow).
        V_r: relative wind speed V_rw (m/s).
        hull: the vessel's geometry (length, frontal_area, lateral_area, centroid_height s_H,
            centroid_offset s_L).
        vessel_type: one of :data:`BLENDERMANN_TYPES` (case and commas ignored).
        air_density: rho_a (kg/m^3).

    Returns:
        (tau, CX, CY, CK, CN): tau shape gamma's shape + (3,), [X (N), Y (N), N (N m)];
        CK the roll coefficient (shoal's vessels move in 3 DOF: not in tau).
    """
    row = _blendermann_index(vessel_type, "vessel_type")
    cdt, bow, stern, delta, kappa = _BLENDERMANN_DATA[row]
    g = _wrap(gamma_r)
    a = np.abs(g)
    cdl_af = np.where(a <= 0.5 * math.pi, bow, stern)
    cdl = cdl_af * hull.frontal_area / hull.lateral_area
    den = 1.0 - 0.5 * delta * (1.0 - cdl / cdt) * np.sin(2.0 * g) ** 2
    cx = -cdl_af * np.cos(g) / den
    cy = cdt * np.sin(g) / den
    h_m = hull.lateral_area / hull.length
    ck = kappa * (hull.centroid_height / h_m) * cy
    cn = (hull.centroid_offset / hull.length - 0.18 * (a - 0.5 * math.pi)) * cy
    tau = _tau(air_density, V_r, hull, cx, cy, cn)
    return tau, cx, cy, ck, cn


def relative_wind(speed, direction, psi, u, v):
    """Relative wind speed and angle of attack (Fossen 2021, Sec. 10.1).

    Args:
        speed: wind speed V_w (m/s).
        direction: wind direction beta_w (rad), the direction the air moves towards, from north
            towards east.
        psi: heading (rad).
        u, v: the vessel's surge and sway velocity over ground (m/s).

    Returns:
        (V_rw, gamma_rw): the speed of the air relative to the vessel (m/s) and the angle of
        attack -atan2(v_rw, u_rw) (rad, in [-pi, pi]; 0 wind on the bow, -pi/2 wind on the
        starboard beam), NumPy arrays (scalars give 0-d arrays).
    """
    u_rw = np.asarray(u, dtype=float) - speed * np.cos(np.subtract(direction, psi))
    v_rw = np.asarray(v, dtype=float) - speed * np.sin(np.subtract(direction, psi))
    return np.hypot(u_rw, v_rw), -np.arctan2(v_rw, u_rw)


# --- Kernel ------------------------------------------------------------------------------------


def wind_vector(wind: Wind, hull: Hull) -> np.ndarray:
    """What :func:`wind_load` needs for one vessel, shape (WIND_SIZE,) float64 (layout in the
    module's source): the model, the dynamic-pressure areas and the coefficients (Isherwood:
    this hull's C_X, C_Y, C_N tables at 0..180 deg; Blendermann: the type's 5 constants and
    the hull's ratios)."""
    w = np.zeros(WIND_SIZE)
    half_rho = 0.5 * wind.air_density
    w[1] = half_rho * hull.frontal_area
    w[2] = half_rho * hull.lateral_area
    w[3] = half_rho * hull.lateral_area * hull.length
    if wind.coefficients == "isherwood":
        w[0] = _ISHERWOOD
        w[4:23], w[23:42], w[42:61] = isherwood_tables(hull)
    else:
        w[0] = _BLENDERMANN
        w[4:9] = _BLENDERMANN_DATA[_blendermann_index(wind.blendermann_type,
                                                      "Wind.blendermann_type")]  # fmt: skip
        w[9] = hull.frontal_area / hull.lateral_area
        w[10] = hull.centroid_offset / hull.length
        w[11] = hull.centroid_height * hull.length / hull.lateral_area
    return w


@kernel
def wind_load(w, speed, direction, psi, u, v):
    """Body-frame wind load (X (N), Y (N), N (N m)) on one vessel.

    Args:
        w: the vessel's :func:`wind_vector`.
        speed: wind speed V_w at this time (m/s).
        direction: wind direction beta_w at this time (rad, towards, from north to east).
        psi: heading (rad).
        u, v: surge and sway velocity over ground (m/s).
    """
    ang = direction - psi
    u_r = u - speed * math.cos(ang)
    v_r = v - speed * math.sin(ang)
    q = u_r * u_r + v_r * v_r  # V_rw^2; w holds 0.5 rho_a A
    gamma = -math.atan2(v_r, u_r)
    a = abs(gamma)
    if w[0] == 0.0:  # Isherwood: interpolate this hull's tables at |gamma|, sign for Y and N
        s = 1.0 if gamma > 0.0 else (-1.0 if gamma < 0.0 else 0.0)
        x = a * (18.0 / math.pi)
        # A NaN state gives i = 17 (the comparison is false), never an index outside the table.
        i = int(x) if x < 17.0 else 17
        f = x - i
        cx = w[4 + i] + f * (w[5 + i] - w[4 + i])
        cy = w[23 + i] + f * (w[24 + i] - w[23 + i])
        cn = w[42 + i] + f * (w[43 + i] - w[42 + i])
        return w[1] * q * cx, w[2] * q * cy * s, w[3] * q * cn * s
    cdl_af = w[5] if a <= 0.5 * math.pi else w[6]
    s2 = math.sin(2.0 * gamma)
    den = 1.0 - 0.5 * w[7] * (1.0 - cdl_af * w[9] / w[4]) * s2 * s2
    cx = -cdl_af * math.cos(gamma) / den
    cy = w[4] * math.sin(gamma) / den
    cn = (w[10] - 0.18 * (a - 0.5 * math.pi)) * cy
    return w[1] * q * cx, w[2] * q * cy, w[3] * q * cn

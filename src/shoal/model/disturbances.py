"""Model uncertainty tau_g and environmental disturbance tau_d (Fu et al. 2021, Eq. 36-37).

Both enter the plant as ``M nu_dot = tau + tau_d - tau_g - C(nu) nu - D nu``.
Each channel (surge N, sway N, yaw N m) is a polynomial in the body velocities
plus, for tau_d, sinusoids in time::

    tau_g[j] = sum_k G[j, k] * phi_k(u, v, r)
    tau_d[j] = sum_k Dc[j, k] * phi_k(u, v, r) + sum_l A[j, l] sin(w[j, l] t + phase[j, l])

with the monomial basis ``phi`` = MONOMIALS below. The paper's Eq. 36-37 is
:data:`PAPER_DISTURBANCE`; any amplitude, frequency or phase is data, so that
sweeps and scenario files can vary it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from shoal.engine.jit import kernel

__all__ = ["MONOMIALS", "DisturbanceModel", "PAPER_DISTURBANCE", "NO_DISTURBANCE"]

MONOMIALS: tuple[str, ...] = (
    "u", "v", "r", "u^2", "v^2", "r^2", "u*v", "u*r", "v*r", "u^3", "v^3", "r^3",
)  # fmt: skip
"""Names of the velocity monomials phi_k, in the order of the coefficient columns."""

N_MONO = len(MONOMIALS)
N_SINE = 2  # sinusoids per channel
# Layout of the disturbance vector used by the kernels.
DIST_G = 0
DIST_D = 3 * N_MONO
DIST_SINE = 6 * N_MONO  # then per channel, per term: omega, A cos(phase), A sin(phase)
DIST_NET = DIST_SINE + 3 * N_SINE * 3  # then Dc - G, the net velocity coefficients
DIST_SIZE = DIST_NET + 3 * N_MONO


@dataclass(frozen=True)
class DisturbanceModel:
    """Coefficients of tau_g and tau_d.

    Attributes:
        g: (3, 12) coefficients of tau_g on :data:`MONOMIALS`.
        d: (3, 12) coefficients of the velocity part of tau_d.
        sine_amplitude: (3, 2) amplitudes of the sinusoids of tau_d (N, N, N m).
        sine_omega: (3, 2) their angular frequencies (rad/s).
        sine_phase: (3, 2) their phases (rad).
    """

    g: np.ndarray = field(default_factory=lambda: np.zeros((3, N_MONO)))
    d: np.ndarray = field(default_factory=lambda: np.zeros((3, N_MONO)))
    sine_amplitude: np.ndarray = field(default_factory=lambda: np.zeros((3, N_SINE)))
    sine_omega: np.ndarray = field(default_factory=lambda: np.zeros((3, N_SINE)))
    sine_phase: np.ndarray = field(default_factory=lambda: np.zeros((3, N_SINE)))

    def __post_init__(self) -> None:
        for name, shape in (
            ("g", (3, N_MONO)),
            ("d", (3, N_MONO)),
            ("sine_amplitude", (3, N_SINE)),
            ("sine_omega", (3, N_SINE)),
            ("sine_phase", (3, N_SINE)),
        ):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != shape:
                raise ValueError(
                    f"DisturbanceModel.{name} must have shape {shape}, got {arr.shape}"
                )
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"DisturbanceModel.{name} must be finite")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def from_terms(
        cls,
        g: dict[tuple[int, str], float] | None = None,
        d: dict[tuple[int, str], float] | None = None,
        sines: dict[int, list[tuple[float, float, float]]] | None = None,
    ) -> DisturbanceModel:
        """Build from ``{(channel, monomial): coefficient}`` and ``{channel: [(A, w, phase)]}``."""
        G = np.zeros((3, N_MONO))
        Dc = np.zeros((3, N_MONO))
        amp = np.zeros((3, N_SINE))
        om = np.zeros((3, N_SINE))
        ph = np.zeros((3, N_SINE))
        for target, terms in ((G, g or {}), (Dc, d or {})):
            for (ch, mono), coef in terms.items():
                if mono not in MONOMIALS:
                    raise ValueError(f"unknown monomial {mono!r}; expected one of {MONOMIALS}")
                target[ch, MONOMIALS.index(mono)] = coef
        for ch, lst in (sines or {}).items():
            if len(lst) > N_SINE:
                raise ValueError(f"at most {N_SINE} sinusoids per channel, got {len(lst)}")
            for k, (a, w, p) in enumerate(lst):
                amp[ch, k], om[ch, k], ph[ch, k] = a, w, p
        return cls(G, Dc, amp, om, ph)

    def vector(self) -> np.ndarray:
        """The kernels' flat disturbance vector."""
        a, ph = self.sine_amplitude, self.sine_phase
        sine = np.stack([self.sine_omega, a * np.cos(ph), a * np.sin(ph)], axis=-1)
        net = self.d - self.g
        return np.concatenate([self.g.ravel(), self.d.ravel(), sine.ravel(), net.ravel()])

    def tau_g(self, nu: np.ndarray) -> np.ndarray:
        """tau_g(nu) (Eq. 36)."""
        return self.g @ monomials(nu)

    def tau_d(self, nu: np.ndarray, t: float) -> np.ndarray:
        """tau_d(nu, t) (Eq. 37)."""
        sines = np.sum(self.sine_amplitude * np.sin(self.sine_omega * t + self.sine_phase), axis=1)
        return self.d @ monomials(nu) + sines


def monomials(nu: np.ndarray) -> np.ndarray:
    """phi(u, v, r) in the order of :data:`MONOMIALS`."""
    u, v, r = nu
    return np.array([u, v, r, u * u, v * v, r * r, u * v, u * r, v * r, u**3, v**3, r**3])


PAPER_DISTURBANCE = DisturbanceModel.from_terms(
    g={(0, "v^3"): 1.0, (0, "u"): 0.01, (1, "u*r"): 1.0, (1, "u"): 0.02,
       (2, "u*r"): 1.0, (2, "r^2"): 0.2},
    d={(0, "v^3"): 1.0, (0, "u"): 0.51, (1, "u*r"): 1.0, (1, "u"): 0.62,
       (2, "u*r"): 0.4, (2, "v^2"): 0.15},
    sines={0: [(0.09, 0.5, math.pi / 2), (0.06, 0.5, 0.0)], 1: [(0.09, 0.5, 0.0)],
           2: [(0.04, 0.5, 0.0)]},
)  # fmt: skip
"""Eq. 36-37: tau_g = [v^3 + 0.01u, ur + 0.02u, ur + 0.2r^2];
tau_d = [v^3 + 0.51u + 0.09 cos 0.5t + 0.06 sin 0.5t, ur + 0.62u + 0.09 sin 0.5t,
0.4ur + 0.15v^2 + 0.04 sin 0.5t]."""

NO_DISTURBANCE = DisturbanceModel()
"""tau_g = tau_d = 0."""


@kernel
def velocity_disturbance(dist, u, v, r):
    """The velocity part of tau_d - tau_g (N, N, N m): sum_k (Dc - G)[j, k] phi_k(u, v, r)."""
    phi = (u, v, r, u * u, v * v, r * r, u * v, u * r, v * r, u * u * u, v * v * v, r * r * r)
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    for k in range(N_MONO):
        a0 += dist[DIST_NET + k] * phi[k]
        a1 += dist[DIST_NET + N_MONO + k] * phi[k]
        a2 += dist[DIST_NET + 2 * N_MONO + k] * phi[k]
    return a0, a1, a2


@kernel
def time_disturbance(dist, t, out):
    """Write the sinusoids of tau_d at time t (N, N, N m) into out (3,).

    Terms are stored as (omega, A cos phase, A sin phase), so that
    A sin(omega t + phase) = A cos(phase) sin(omega t) + A sin(phase) cos(omega t)
    needs one sine and cosine per distinct frequency (usually one for all).
    """
    last_omega = np.nan
    sw = 0.0
    cw = 1.0
    for j in range(3):
        acc = 0.0
        for k in range(N_SINE):
            base = DIST_SINE + (j * N_SINE + k) * 3
            ac = dist[base + 1]
            as_ = dist[base + 2]
            if ac != 0.0 or as_ != 0.0:
                omega = dist[base]
                if omega != last_omega:
                    sw = math.sin(omega * t)
                    cw = math.cos(omega * t)
                    last_omega = omega
                acc += ac * sw + as_ * cw
        out[j] = acc


@kernel(_nrt=True)
def net_disturbance(dist, u, v, r, t):
    """tau_d(nu, t) - tau_g(nu) (N, N, N m) from the flat disturbance vector."""
    tp = np.empty(3)
    time_disturbance(dist, t, tp)
    a0, a1, a2 = velocity_disturbance(dist, u, v, r)
    return a0 + tp[0], a1 + tp[1], a2 + tp[2]

"""Seeded random processes for slowly varying environmental quantities.

First-order Gauss-Markov process (Fossen 2021, Sec. 10.1 and 10.3; the structure of MSS's
Simulink "Slowly-varying wind" block, x_dot = (w - x) / T)::

    dx/dt = -x / T + sqrt(2 sigma^2 / T) w(t)

with w unit white noise: a stationary process of variance sigma^2 and autocorrelation
sigma^2 exp(-|tau| / T) (correlation time T). Sampled exactly on a grid of step h::

    x[k+1] = a x[k] + sigma sqrt(1 - a^2) n[k],   a = exp(-h / T),  n[k] ~ N(0, 1)

optionally saturated at +-limit (as MSS's saturated integrators), which makes the variance
smaller than sigma^2 when the limit is within a few sigma.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["gauss_markov"]


def gauss_markov(
    n: int,
    h: float,
    time_constant: float,
    sigma: float,
    rng: np.random.Generator,
    *,
    x0: float | None = None,
    limit: float = math.inf,
) -> np.ndarray:
    """``n`` samples, ``h`` seconds apart, of a first-order Gauss-Markov process.

    Args:
        n: number of samples (the first is at time 0).
        h: sample interval (s), > 0.
        time_constant: correlation time T (s), > 0.
        sigma: stationary standard deviation (units of the process), >= 0.
        rng: the seeded generator (its state advances by n - 1 normals, or n if x0 is None).
        x0: the value at time 0; None draws it from the stationary distribution.
        limit: saturation: every sample is clipped to [-limit, limit].

    Returns:
        shape (n,) float64.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"h must be a positive interval in seconds, got {h}")
    if not (time_constant > 0 and math.isfinite(time_constant)):
        raise ValueError(f"time_constant must be positive (s), got {time_constant}")
    if not (sigma >= 0 and math.isfinite(sigma)):
        raise ValueError(f"sigma must be >= 0, got {sigma}")
    if not (limit > 0):
        raise ValueError(f"limit must be positive, got {limit}")
    a = math.exp(-h / time_constant)
    b = sigma * math.sqrt(1.0 - a * a)
    start = sigma * rng.standard_normal() if x0 is None else float(x0)
    noise = rng.standard_normal(n - 1)
    x = np.empty(n)
    x[0] = min(max(start, -limit), limit)
    for k in range(n - 1):  # a recursion: ~1 us a sample, grids are at most ~1e5 samples
        x[k + 1] = min(max(a * x[k] + b * noise[k], -limit), limit)
    return x

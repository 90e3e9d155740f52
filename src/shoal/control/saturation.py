"""Saturation functions: the generalized SC function (Fu et al. 2021, Eq. 12) and the clip (Eq. 38).

The generalized saturation-constraint (SC) function with 0 < w < p::

    s(e) = e                                              |e| <= w
    s(e) =  w + (e - w) / sqrt(1 + ((e - w) / (p - w))^2)     e > w
    s(e) = -w + (e + w) / sqrt(1 + ((e + w) / (p - w))^2)     e < -w

is odd, strictly increasing, C1 and bounded, |s| < p; its derivative is 1 in
the band and (1 + ((|e| - w) / (p - w))^2)^(-3/2) outside. The controller uses
it in place of its error terms; :class:`SaturationKind` also offers the
identity (no saturation) and a plain clip at p, for the baseline readings of
docs/reading-of-the-paper.md#baselines. The actuator clip of Eq. 38 is applied by the plant.
"""

from __future__ import annotations

import enum
import math

import numpy as np

from shoal.engine.jit import kernel

__all__ = ["SaturationKind", "sc", "sc_prime", "saturate", "actuator_clip"]


class SaturationKind(enum.IntEnum):
    """The function S applied to the controller's error terms."""

    IDENTITY = 0
    """S(e) = e: no saturation constraint."""
    SC = 1
    """The generalized SC function of Eq. 12."""
    CLIP = 2
    """S(e) = clip(e, -p, p), S' = 1 inside and 0 outside (a hard saturation)."""


@kernel
def _root(q):
    """sqrt(1 + q^2) for q >= 0, without overflow of q^2 for huge q."""
    if q < 1e150:
        return math.sqrt(1.0 + q * q)
    return q


@kernel
def sc(e, w, p):
    """Generalized SC function s(e) of Eq. 12 (units of e), 0 < w < p.

    Written as w + (p - w) q / sqrt(1 + q^2) with q = (|e| - w) / (p - w), which
    equals Eq. 12 and stays monotone and at most p over all finite floats.
    """
    a = abs(e)
    if a <= w:
        return e
    q = (a - w) / (p - w)
    return math.copysign(min(w + (p - w) * (q / _root(q)), p), e)


@kernel
def sc_prime(e, w, p):
    """ds/de of Eq. 12: 1 for |e| <= w, (1 + ((|e| - w)/(p - w))^2)^(-3/2) outside."""
    a = abs(e)
    if a <= w:
        return 1.0
    q = (a - w) / (p - w)
    rs = 1.0 / _root(q)
    return rs * rs * rs


@kernel
def _clip_pair(e, p):
    """(clip(e, -p, p), 1 inside the band else 0): the CLIP kind."""
    if e > p:
        return p, 0.0
    if e < -p:
        return -p, 0.0
    return e, 1.0


@kernel
def saturate(kind, e, w, p):
    """(S(e), S'(e)) for a :class:`SaturationKind` code ``kind``."""
    if kind == 1:
        return sc(e, w, p), sc_prime(e, w, p)
    if kind == 2:
        return _clip_pair(e, p)
    return e, 1.0


@kernel
def saturate_fast(kind, e, w, p, inv_pw):
    """(S(e), S'(e)) like :func:`saturate`, with inv_pw = 1 / (p - w) precomputed.

    Outside the band the SC function and its slope share one square root:
    with g = 1 + ((|e| - w) inv_pw)^2, s = +/-(w + (|e| - w) / sqrt(g)) and
    s' = g^(-3/2).
    """
    if kind == 1:
        a = abs(e)
        if a <= w:
            return e, 1.0
        q = (a - w) * inv_pw
        rs = 1.0 / _root(q)
        return math.copysign(min(w + (p - w) * (q * rs), p), e), rs * rs * rs
    if kind == 2:
        return _clip_pair(e, p)
    return e, 1.0


@kernel
def saturate_value(kind, e, w, p, inv_pw):
    """S(e) alone (see :func:`saturate_fast`)."""
    if kind == 1:
        a = abs(e)
        if a <= w:
            return e
        q = (a - w) * inv_pw
        return math.copysign(min(w + (p - w) * (q / _root(q)), p), e)
    if kind == 2:
        return min(max(e, -p), p)
    return e


def actuator_clip(tau_c: np.ndarray, tau_min: np.ndarray, tau_max: np.ndarray) -> np.ndarray:
    """Eq. 38: tau = min(max(tau_c, tau_min), tau_max), componentwise (N, N, N m)."""
    return np.minimum(np.maximum(tau_c, tau_min), tau_max)

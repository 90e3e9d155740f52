"""A counter-based normal generator for the compiled loop: the n-th normal of a stream is a
pure function of (key, stream, n).

Inside the engine, random numbers (sensor noise and bias walks) must not depend on the
thread that advances a run, on the order runs are made in, or on how the loop is cut into
chunks; a stateful generator per thread would break all three. Here every value is hashed
from its coordinates: ``key`` (a run's and vessel's seed, from NumPy's ``SeedSequence``),
``stream`` (which quantity) and ``n`` (which sample), with the SplitMix64 finaliser
(Steele, Lea, Flood 2014, "Fast splittable pseudorandom number generators", OOPSLA; the
mixing function of ``java.util.SplittableRandom``), and two uniforms become one normal by
the Box-Muller transform.
"""

from __future__ import annotations

import math

import numpy as np

from shoal.engine.jit import kernel

__all__ = ["normal", "uniform", "key_parts", "stream_keys"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_S32 = np.uint64(32)
_TWO_M53 = 1.0 / 9007199254740992.0  # 2^-53


@kernel(inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@kernel(inline="always")
def _bits(key_lo, key_hi, stream, n):
    """64 random bits for (key, stream, n); the key is given as two 32-bit halves (floats)."""
    key = (np.uint64(key_hi) << _S32) | np.uint64(key_lo)
    z = _mix(key + _GOLDEN * np.uint64(stream + 1))
    return _mix(z + _GOLDEN * np.uint64(n + 1))


@kernel
def uniform(key_lo, key_hi, stream, n):
    """A uniform number in (0, 1) for (key, stream, n)."""
    b = _bits(key_lo, key_hi, stream, 2 * n)
    return (float(b >> _S11) + 0.5) * _TWO_M53


@kernel
def normal(key_lo, key_hi, stream, n):
    """A standard normal number for (key, stream, n) (Box-Muller of two hashed uniforms)."""
    b1 = _bits(key_lo, key_hi, stream, 2 * n)
    b2 = _bits(key_lo, key_hi, stream, 2 * n + 1)
    u1 = (float(b1 >> _S11) + 0.5) * _TWO_M53
    u2 = (float(b2 >> _S11) + 0.5) * _TWO_M53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def key_parts(key: int) -> tuple[float, float]:
    """A 64-bit key as two exactly representable float halves (low, high)."""
    key = int(key) & (2**64 - 1)
    return float(key & 0xFFFFFFFF), float(key >> 32)


def stream_keys(seed: int, *path: int, n: int = 1) -> np.ndarray:
    """``n`` 64-bit keys for the seed and the path (e.g. run, purpose), from NumPy's
    SeedSequence (independent streams for distinct paths)."""
    ss = np.random.SeedSequence([int(seed), *map(int, path)])
    return ss.generate_state(n, dtype=np.uint64)

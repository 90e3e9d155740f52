"""Seeds and the design of a sweep: grids, lists and random draws. A sample s draws from
SeedSequence([seed, s]) (vectorised here, bit for bit NumPy's SeedSequence and PCG64), or from a
Latin hypercube; uniforms map to distributions by their inverse CDF.
"""

from __future__ import annotations

import math

import numpy as np

from shoal.study.spec import _LHS_TAG

__all__ = [
    "sample_seed",
    "sample_seeds",
    "sea_seed",
    "network_seed",
]

# ---------------------------------------------------------------------------
# Seeds and the design
# ---------------------------------------------------------------------------


def sample_seed(seed: int, sample: int) -> int:
    """The seed of Monte-Carlo sample ``sample`` of a sweep with ``seed`` (63 bits)."""
    state = np.random.SeedSequence([int(seed), int(sample)]).generate_state(1, dtype=np.uint64)
    return int(state[0] >> np.uint64(1))


_SEA_TAG = 0x5EA5EED  # entropy word of the seas: a stream apart from the sample's draws


def sea_seed(sample_seed: int) -> int:
    """``environment.seed`` of a sample of a sweep that sets ``"environment.seed" = "sample"``:
    derived from the sample's seed (the results' ``seed`` column) through its own
    SeedSequence, so the sea and the sensor noise share no stream with the sample's draws
    (63 bits)."""
    state = np.random.SeedSequence([int(sample_seed), _SEA_TAG]).generate_state(1, np.uint64)
    return int(state[0] >> np.uint64(1))


_NETWORK_TAG = 0x11E7_5EED  # entropy word of the networks: apart from the seas and the draws


def network_seed(sample_seed: int) -> int:
    """``network.seed`` of a sample of a sweep that sets ``"network.seed" = "sample"``: each
    sample its own losses and delays, from the sample's seed (the results' ``seed`` column)
    through a SeedSequence of its own, apart from the sea's (:func:`sea_seed`) and the
    sample's draws (63 bits)."""
    state = np.random.SeedSequence([int(sample_seed), _NETWORK_TAG]).generate_state(1, np.uint64)
    return int(state[0] >> np.uint64(1))


# NumPy's SeedSequence (pool of 4 uint32 words) and PCG64 (128-bit LCG, XSL-RR output),
# written out in vectorised uint arithmetic so that a million samples' seeds and draws
# cost a second, not a Generator each. The tests check them bit for bit against NumPy's.
_U32 = np.uint32
_U64 = np.uint64
_LOW32 = _U64(0xFFFFFFFF)
_SS_INIT_A, _SS_MULT_A = 0x43B0D7E5, 0x931E8875
_SS_INIT_B, _SS_MULT_B = 0x8B51F9DD, 0x58F38DED
_SS_MIX_L, _SS_MIX_R = 0xCA01F9DD, 0x4973F715
_PCG_MULT = (0x2360ED051FC65DA4, 0x4385DF649FCCF645)  # PCG_DEFAULT_MULTIPLIER_128 (high, low)
_BLOCK = 1 << 13  # samples per block: 64 KiB arrays stay in cache (measured best, 4-16 Ki)


def _uint32_words(n: int) -> list[int]:
    """The uint32 words SeedSequence makes of a non-negative int (little end first)."""
    words = []
    while True:
        words.append(n & 0xFFFFFFFF)
        n >>= 32
        if not n:
            return words


def _seed_sequence_state(entropy: list, n_words: int) -> list[np.ndarray]:
    """``SeedSequence(entropy).generate_state(n_words, uint32)``, one column per sample.

    ``entropy`` holds at most 4 uint32 words, each a scalar or an array over samples.
    """
    hash_a = [_SS_INIT_A]

    def hashmix(value):
        value = value ^ _U32(hash_a[0])
        hash_a[0] = (hash_a[0] * _SS_MULT_A) & 0xFFFFFFFF
        value = value * _U32(hash_a[0])
        return value ^ (value >> _U32(16))

    def mix(x, y):
        r = _U32(_SS_MIX_L) * x - _U32(_SS_MIX_R) * y
        return r ^ (r >> _U32(16))

    shape = np.broadcast_shapes(*(np.shape(e) for e in entropy))
    words = [np.broadcast_to(np.asarray(e, dtype=_U32), shape) for e in entropy]
    words += [np.zeros(shape, _U32)] * (4 - len(words))  # the pool is hashed out with zeros
    with np.errstate(over="ignore"):
        pool = [hashmix(w) for w in words]
        for src in range(4):
            for dst in range(4):
                if src != dst:
                    pool[dst] = mix(pool[dst], hashmix(pool[src]))
        hash_b, out = _SS_INIT_B, []
        for i in range(n_words):
            value = pool[i % 4] ^ _U32(hash_b)
            hash_b = (hash_b * _SS_MULT_B) & 0xFFFFFFFF
            value = value * _U32(hash_b)
            out.append(value ^ (value >> _U32(16)))
    return out


def _join64(words: list[np.ndarray], i: int) -> np.ndarray:
    return words[2 * i].astype(_U64) | (words[2 * i + 1].astype(_U64) << _U64(32))


def sample_seeds(seed: int, samples: np.ndarray) -> np.ndarray:
    """:func:`sample_seed` of many samples at once (uint64; the same numbers, bit for bit)."""
    samples = np.asarray(samples, dtype=np.int64)
    if samples.size and not (samples.min() >= 0 and samples.max() < 2**32):
        raise ValueError("sample indices must be in [0, 2^32)")
    entropy = [_U32(w) for w in _uint32_words(int(seed))] + [samples.astype(_U32)]
    state = _seed_sequence_state(entropy, 2)
    return _join64(state, 0) >> _U64(1)


def _mul128(hi, lo, const):
    """(hi, lo) * const mod 2^128, for uint64 arrays and a (high, low) constant."""
    c_hi, c_lo = _U64(const[0]), _U64(const[1])
    a0, a1 = lo & _LOW32, lo >> _U64(32)
    b0, b1 = c_lo & _LOW32, c_lo >> _U64(32)
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> _U64(32)) + (p01 & _LOW32) + (p10 & _LOW32)
    top = p11 + (p01 >> _U64(32)) + (p10 >> _U64(32)) + (mid >> _U64(32))
    return top + hi * c_lo + lo * c_hi, lo * c_lo


def _add128(a_hi, a_lo, b_hi, b_lo):
    lo = a_lo + b_lo
    return a_hi + b_hi + (lo < a_lo).astype(_U64), lo


def _pcg64_uniforms(seeds: np.ndarray, d: int) -> np.ndarray:
    """``default_rng(seed).random(d)`` for each seed (a 63-bit uint64), as columns (d, n)."""
    n = seeds.shape[0]
    # default_rng(seed): PCG64(SeedSequence(seed)), seeded with generate_state(4, uint64)
    # as (state high, state low, increment high, increment low)
    entropy = [(seeds & _LOW32).astype(_U32), (seeds >> _U64(32)).astype(_U32)]
    words = _seed_sequence_state(entropy, 8)
    s_hi, s_lo, i_hi, i_lo = (_join64(words, i) for i in range(4))
    with np.errstate(over="ignore"):
        inc_hi = (i_hi << _U64(1)) | (i_lo >> _U64(63))
        inc_lo = (i_lo << _U64(1)) | _U64(1)
        zero = np.zeros(n, _U64)
        hi, lo = _add128(zero, zero, inc_hi, inc_lo)  # srandom: state 0, one step ...
        hi, lo = _add128(hi, lo, s_hi, s_lo)  # ... plus the seed, one more step
        hi, lo = _add128(*_mul128(hi, lo, _PCG_MULT), inc_hi, inc_lo)
        out = np.empty((d, n))
        for j in range(d):
            hi, lo = _add128(*_mul128(hi, lo, _PCG_MULT), inc_hi, inc_lo)
            x, rot = hi ^ lo, hi >> _U64(58)
            x = (x >> rot) | (x << ((_U64(64) - rot) & _U64(63)))
            out[j] = (x >> _U64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)
    return out


def _ndtri(p: np.ndarray) -> np.ndarray:
    from scipy.special import ndtri

    return ndtri(p)


def _ndtr(x: float) -> float:
    return 0.5 * math.erfc(-x / math.sqrt(2.0))


# ---------------------------------------------------------------------------
# Uniforms of the design
# ---------------------------------------------------------------------------


def _uniforms(seed: int, n: int, d: int, sampling: str) -> np.ndarray:
    """(n, d) uniforms in [0, 1): per sample from its own seed, or a Latin hypercube."""
    if d == 0:
        return np.zeros((n, 0))
    if sampling == "independent":  # default_rng(sample_seed(seed, s)).random(d), vectorised
        out = np.empty((n, d), order="F")  # column-major: each parameter's draws contiguous
        for start in range(0, n, _BLOCK):
            block = np.arange(start, min(start + _BLOCK, n))
            out[start : start + block.size] = _pcg64_uniforms(sample_seeds(seed, block), d).T
        return out
    rng = np.random.default_rng([int(seed), _LHS_TAG, int(n)])
    u = np.empty((n, d), order="F")
    for j in range(d):
        u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return u

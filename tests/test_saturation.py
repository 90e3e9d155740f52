"""The generalized SC function of Eq. 12, the CLIP and IDENTITY kinds, and the actuator clip.

Reference: docs/reading-of-the-paper.md#sc-function. Every property is checked against the formula
or against its own mathematical consequence, never against the code's output.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from shoal.control.saturation import (
    SaturationKind,
    actuator_clip,
    saturate,
    saturate_fast,
    saturate_value,
    sc,
    sc_prime,
)

EPS = np.finfo(float).eps


@st.composite
def band(draw):
    """(w, p) with 0 < w < p and p - w not too small relative to p."""
    w = draw(st.floats(1e-3, 10.0))
    gap = draw(st.floats(1e-4, 10.0)) * w
    return w, w + gap


def q_range(w, p, qmax):
    """Strategy for e with (|e| - w) / (p - w) <= qmax, both signs."""
    lim = w + qmax * (p - w)
    return st.floats(-lim, lim)


def sc_formula(e, w, p):
    """Eq. 12 typed out from docs/reading-of-the-paper.md#sc-function."""
    if abs(e) <= w:
        return e
    if e > w:
        return w + (e - w) / math.sqrt(1 + ((e - w) / (p - w)) ** 2)
    return -w + (e + w) / math.sqrt(1 + ((e + w) / (p - w)) ** 2)


@given(band(), st.data())
def test_sc_matches_eq12(wp, data):
    w, p = wp
    e = data.draw(q_range(w, p, 1e6))
    assert sc(e, w, p) == pytest.approx(sc_formula(e, w, p), rel=1e-14, abs=1e-300)


@given(band(), st.data())
def test_sc_is_identity_inside_band(wp, data):
    w, p = wp
    e = data.draw(st.floats(-w, w))
    assert sc(e, w, p) == e
    assert sc_prime(e, w, p) == 1.0


@given(band(), st.data())
def test_sc_bounded_strictly_below_p(wp, data):
    # p - s = (p - w) (1 - q / sqrt(1 + q^2)) >= (p - w) / (2 (1 + q^2)) which, for q <= 1e3
    # and p - w >= 1e-4 w, is far above one ulp of p: the strict bound is resolvable.
    w, p = wp
    e = data.draw(q_range(w, p, 1e3))
    assert abs(sc(e, w, p)) < p


@given(st.floats(-1e150, 1e150))
def test_sc_never_exceeds_p_for_paper_band(e):
    # With the paper's band the bound |s| <= p holds for any e short of overflow in q^2.
    assert abs(sc(e, 0.59, 0.6)) <= 0.6


@given(band(), st.data())
def test_sc_is_odd(wp, data):
    w, p = wp
    e = data.draw(q_range(w, p, 1e8))
    assert sc(-e, w, p) == -sc(e, w, p)
    assert sc_prime(-e, w, p) == sc_prime(e, w, p)


@given(band(), st.data())
def test_sc_strictly_increasing(wp, data):
    w, p = wp
    e1 = data.draw(q_range(w, p, 1e4))
    e2 = data.draw(q_range(w, p, 1e4))
    assume(e1 != e2)
    e1, e2 = min(e1, e2), max(e1, e2)
    # Mean value theorem: s(e2) - s(e1) >= (e2 - e1) min s' on [e1, e2], and s' is
    # smallest at the largest |e|. Require that lower bound to exceed the rounding error
    # of s (a few ulps of p) before asking for strict order.
    smin = sc_prime(max(abs(e1), abs(e2)), w, p)
    assume((e2 - e1) * smin > 64 * EPS * p)
    assert sc(e1, w, p) < sc(e2, w, p)
    # and never decreasing, whatever the resolution
    assert sc(e1, w, p) <= sc(e2, w, p)


@given(band(), st.data())
def test_sc_prime_in_unit_interval(wp, data):
    w, p = wp
    e = data.draw(q_range(w, p, 1e90))
    d = sc_prime(e, w, p)
    assert 0.0 < d <= 1.0


@given(band(), st.data())
def test_sc_prime_matches_central_difference(wp, data):
    w, p = wp
    gap = p - w
    e = data.draw(q_range(w, p, 50.0))
    h = 1e-5 * gap
    # away from the knees, where s'' jumps
    assume(abs(abs(e) - w) > 10 * h)
    fd = (sc(e + h, w, p) - sc(e - h, w, p)) / (2 * h)
    # central-difference error h^2 |s'''| / 6 with |s'''| <= ~10 / gap^2, plus rounding
    # ~ eps (|e| + p) / h
    tol = 1e-8 + 4 * EPS * (abs(e) + p) / h
    assert fd == pytest.approx(sc_prime(e, w, p), abs=tol)


@given(band())
def test_sc_is_c1_at_the_knees(wp):
    w, p = wp
    for sign in (1.0, -1.0):
        knee = sign * w
        for side in (1.0, -1.0):
            e = knee + side * 1e-9 * w
            assert sc_prime(e, w, p) == pytest.approx(1.0, abs=1e-8)
            assert sc(e, w, p) == pytest.approx(e, abs=1e-12 * w)
    # the derivative just outside the band tends to 1
    assert sc_prime(w * (1 + 1e-12), w, p) == pytest.approx(1.0, abs=1e-9)
    assert sc_prime(-w * (1 + 1e-12), w, p) == pytest.approx(1.0, abs=1e-9)


def test_sc_paper_values():
    # w = 0.59, p = 0.6: one band-width past the knee, q = 1: s = w + gap / sqrt(2)
    w, p = 0.59, 0.6
    assert sc(0.6, w, p) == pytest.approx(0.59 + 0.01 / math.sqrt(2), rel=1e-13)
    assert sc_prime(0.6, w, p) == pytest.approx(2**-1.5, rel=1e-12)
    assert sc(5.0, w, p) == pytest.approx(0.6, abs=1e-5)
    assert sc(5.0, w, p) < 0.6


def test_sc_monotone_for_huge_arguments():
    w, p = 0.59, 0.6
    values = [sc(e, w, p) for e in (10.0, 1e10, 1e100, 1e160, 1e300)]
    assert all(a <= b for a, b in zip(values, values[1:], strict=False))
    assert sc(1e300, w, p) > w + 0.5 * (p - w)
    # and the controller's fast variant
    assert saturate_value(1, 1e300, w, p, 1.0 / (p - w)) > w + 0.5 * (p - w)


def test_sc_never_above_p():
    w, p = 0.7422256652670648, 3.8953175001962537
    assert sc(1.5382385303756975e78, w, p) <= p


# ---------------------------------------------------------------------------
# saturate(kind, ...): SC, CLIP and IDENTITY
# ---------------------------------------------------------------------------


@given(band(), st.data())
def test_saturate_sc_kind(wp, data):
    w, p = wp
    e = data.draw(q_range(w, p, 1e6))
    s, ds = saturate(int(SaturationKind.SC), e, w, p)
    assert s == sc(e, w, p)
    assert ds == sc_prime(e, w, p)


@pytest.mark.parametrize("kind", list(SaturationKind))
@given(wp=band(), data=st.data())
def test_fast_variants_match_saturate(kind, wp, data):
    # the controller calls saturate_fast / saturate_value with 1 / (p - w) precomputed
    w, p = wp
    e = data.draw(q_range(w, p, 1e6))
    inv = 1.0 / (p - w)
    s, ds = saturate(int(kind), e, w, p)
    sf, dsf = saturate_fast(int(kind), e, w, p, inv)
    assert sf == pytest.approx(s, rel=1e-14, abs=1e-300)
    assert dsf == pytest.approx(ds, rel=1e-12, abs=1e-300)
    assert saturate_value(int(kind), e, w, p, inv) == pytest.approx(s, rel=1e-14, abs=1e-300)


@given(band(), st.floats(-1e6, 1e6))
def test_saturate_clip_kind(wp, e):
    w, p = wp
    s, ds = saturate(int(SaturationKind.CLIP), e, w, p)
    assert s == min(max(e, -p), p)
    assert ds == (1.0 if abs(e) <= p else 0.0)


@given(band(), st.floats(-1e6, 1e6))
def test_saturate_identity_kind(wp, e):
    w, p = wp
    assert saturate(int(SaturationKind.IDENTITY), e, w, p) == (e, 1.0)


def test_saturation_kind_codes():
    # The controller parameter vector stores the kind as a float code.
    assert int(SaturationKind.IDENTITY) == 0
    assert int(SaturationKind.SC) == 1
    assert int(SaturationKind.CLIP) == 2


# ---------------------------------------------------------------------------
# actuator clip (Eq. 38)
# ---------------------------------------------------------------------------


@given(
    st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3),
    st.lists(st.floats(0.1, 100.0), min_size=3, max_size=3),
    st.lists(st.floats(0.1, 100.0), min_size=3, max_size=3),
)
def test_actuator_clip(tau_c, lo, hi):
    tau_c = np.array(tau_c)
    tau_min, tau_max = -np.array(lo), np.array(hi)
    tau = actuator_clip(tau_c, tau_min, tau_max)
    for j in range(3):
        expected = tau_min[j] if tau_c[j] < tau_min[j] else min(tau_c[j], tau_max[j])
        assert tau[j] == expected
    assert np.all(tau >= tau_min) and np.all(tau <= tau_max)


def test_actuator_clip_broadcasts_over_vessels():
    tau_c = np.array([[12.0, -3.0, 0.5], [-20.0, 20.0, -6.0]])
    lim = np.array([10.0, 10.0, 5.0])
    out = actuator_clip(tau_c, -lim, lim)
    np.testing.assert_array_equal(out, [[10.0, -3.0, 0.5], [-10.0, 10.0, -5.0]])

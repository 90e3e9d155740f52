"""Waves: spectra against their integrals, peaks and MSS's own values; seeded components and
their elevation statistics; the Froude-Krylov closed form against direct quadrature of the
pressure; encounter frequency; the mean drift; the compiled load against the NumPy reference;
validation of every field."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import dblquad, quad
from scipy.signal import welch

from shoal.environment import waves as wm
from shoal.environment.waves import Waves
from shoal.model.geometry import CYBERSHIP2_HULL, Hull

G = 9.81
RHO_G = 1025.0 * G

# (spectrum, parameters, relative tolerance of m0 = Hs^2/16): the exact forms integrate to
# Hs^2/16; ITTC's rounded 487/1949 to 487/(4*1949) Hs^2 = 0.99949 Hs^2/16; JONSWAP's
# 1 - 0.287 ln(gamma) is DNV's approximate normalisation (2 % at gamma = 7).
SEAS = [
    ("jonswap", dict(hs=2.0, tp=8.0), 1e-4),  # DNV rule: gamma = 1
    ("jonswap", dict(hs=3.0, tp=7.0), 0.01),  # DNV rule: gamma = 3.0
    ("jonswap", dict(hs=4.0, tp=7.0), 0.01),  # DNV rule: gamma = 5
    ("jonswap", dict(hs=1.5, tp=6.0, gamma=3.3), 0.01),
    ("jonswap", dict(hs=1.5, tp=6.0, gamma=7.0), 0.02),
    ("ittc", dict(hs=2.0, tp=8.0), 6e-4),
    ("pierson-moskowitz", dict(wind_speed=12.0), 1e-5),
    ("pierson-moskowitz", dict(hs=2.0), 1e-5),
    ("pierson-moskowitz", dict(hs=0.3, tp=2.5), 1e-5),
]


def _m0(waves: Waves) -> float:
    wp = waves.peak_frequency
    f = waves.spectrum_density
    return quad(f, 0.0, wp, limit=200)[0] + quad(f, wp, 60.0 * wp, limit=400)[0]


@pytest.mark.parametrize("spectrum, params, rtol", SEAS)
def test_spectrum_integrates_to_hs2_over_16_and_peaks_at_tp(spectrum, params, rtol):
    waves = Waves(spectrum=spectrum, **params)
    hs = waves.significant_height
    assert _m0(waves) == pytest.approx(hs**2 / 16.0, rel=rtol)
    wp = waves.peak_frequency
    if waves.tp is not None:
        assert wp == pytest.approx(2 * math.pi / waves.tp, rel=1e-15)
    # the peak, located on a fine grid, is at w_p (ITTC's rounded B moves it by 1e-4)
    w = wp * np.linspace(0.8, 1.25, 90001)
    s = waves.spectrum_density(w)
    assert w[np.argmax(s)] == pytest.approx(wp, rel=2e-4 if spectrum == "ittc" else 1e-5)


def test_wind_and_hs_give_the_same_fully_developed_sea():
    hs = float(wm.hs_from_wind(12.0))
    assert hs == pytest.approx(2.0 * math.sqrt(8.1e-3 / 0.74) * 144 / G)
    assert float(wm.wind_from_hs(hs)) == pytest.approx(12.0)
    w = np.linspace(0.2, 3.0, 50)
    np.testing.assert_allclose(
        wm.pierson_moskowitz(w, wind_speed=12.0), wm.pierson_moskowitz(w, hs=hs), rtol=1e-12
    )


@pytest.mark.parametrize(
    "hs, tp, gamma",
    [(1.0, 3.0, 5.0), (1.0, 3.6, 5.0), (1.0, 4.0, math.exp(5.75 - 4.6)), (4.0, 18.0, 1.0),
     (1.0, 5.0, 1.0), (1.0, 7.0, 1.0), (2.0, 8.0, 1.0)],
)  # fmt: skip
def test_dnv_gamma_rule(hs, tp, gamma):
    """DNV-RP-C205 (MSS waveSpectrum.m type 7), k = Tp / sqrt(Hs): 5 up to 3.6,
    exp(5.75 - 1.15 k) to 5, then 1."""
    assert wm.dnv_gamma(hs, tp) == pytest.approx(gamma, rel=1e-14)


def test_dnv_gamma_is_continuous_at_5_and_falls_between():
    ks = np.linspace(3.6, 5.0, 50)
    g = [wm.dnv_gamma(1.0, k) for k in ks]
    assert all(a > b for a, b in zip(g[1:-1], g[2:], strict=False))
    assert wm.dnv_gamma(1.0, 5.0 - 1e-9) == pytest.approx(1.0, abs=1e-8)


# MSS LIBRARY/environment/waveSpectrum.m (file at commit 04bf3d6c96f3decf9d1dcf1600805409ddfb1064,
# repository HEAD 736a3d128ccd5ecb3736eba231bbf046de7bdafa), run unmodified in GNU Octave 7.3:
# S = waveSpectrum(type, parameters, W, 0), values printed with %.17g.
MSS_OMEGA = [0.3, 0.5, 0.8, 1.0, 1.2, 1.6, 2.5]
MSS_VALUES = {
    "type 2, V20 = 12": (
        lambda w: wm.pierson_moskowitz(w, wind_speed=12.0),
        [6.101947150979145e-16, 0.12599810978973267, 1.0615449252821558, 0.56012501978514073,
         0.26711306474521018, 0.070683972679889767, 0.0079149543777457497],
    ),
    "type 3, Hs = 2, T0 = 8": (
        lambda w: wm.ittc(w, 2.0, 8.0),
        [6.014928614626716e-24, 0.0075157607523447011, 0.45421507818800555,
         0.29551438573166933, 0.1519375055657784, 0.042179045362207152,
         0.0048110371621221488],
    ),
    "type 7, Hs = 2, w0 = 2 pi/8, gamma = 3.3": (
        lambda w: wm.jonswap(w, 2.0, 8.0, 3.3),
        [4.0529742136596314e-24, 0.0049567280323133929, 0.96133482782940383,
         0.19663734349837275, 0.099894194369117922, 0.027729586056052098,
         0.0031628189752273906],
    ),
    "type 7, Hs = 2, w0 = 2 pi/8, gamma = 0 (DNV)": (
        lambda w: wm.jonswap(w, 2.0, 8.0),
        [6.1656798612182625e-24, 0.0075405233919044528, 0.45447905638300801,
         0.29560100883304963, 0.1519663252513038, 0.042184267970296382,
         0.0048115108145803248],
    ),
    "type 7, Hs = 3, w0 = 2 pi/7, gamma = 0 (DNV)": (
        lambda w: wm.jonswap(w, 3.0, 7.0),
        [1.6065391178128494e-41, 9.1870663962430622e-05, 0.73070341144681539,
         0.9083019284702758, 0.33949147465765261, 0.10516508954291046,
         0.012517584418464902],
    ),
    "type 7, Hs = 1, w0 = 2 pi/4.2, gamma = 0 (DNV)": (
        lambda w: wm.jonswap(w, 1.0, 4.2),
        [0.0, 1.1530081704798299e-42, 8.0849896678108532e-07, 0.0021998111957530655,
         0.022993683189435583, 0.083640716553425379, 0.010048908927749407],
    ),
    "type 7, Hs = 4, w0 = 2 pi/7, gamma = 0 (DNV)": (
        lambda w: wm.jonswap(w, 4.0, 7.0),
        [2.2480340867175891e-41, 0.0001285548431894703, 1.1900433391170759,
         1.5950053645351976, 0.47526958152882393, 0.14715776503906508,
         0.017515886257649271],
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(MSS_VALUES))
def test_spectra_match_mss_wavespectrum(case):
    f, expected = MSS_VALUES[case]
    np.testing.assert_allclose(f(np.array(MSS_OMEGA)), expected, rtol=1e-12, atol=1e-300)


def test_spectra_are_vectorised_and_zero_at_zero():
    w = np.array([[0.0, 0.5], [1.0, 2.0]])
    for waves in (Waves(hs=2.0, tp=8.0), Waves(spectrum="ittc", hs=2.0, tp=8.0),
                  Waves(spectrum="pierson-moskowitz", wind_speed=10.0)):  # fmt: skip
        s = waves.spectrum_density(w)
        assert s.shape == (2, 2) and s[0, 0] == 0.0 and np.all(np.isfinite(s))
        assert waves.spectrum_density(1.0) == pytest.approx(s[1, 0])


def test_default_band_holds_all_but_the_cutoff():
    for spectrum, params, _ in SEAS:
        waves = Waves(spectrum=spectrum, **params)
        lo, hi = waves.frequency_range()
        m0 = _m0(waves)
        f = waves.spectrum_density
        assert quad(f, 0.0, lo, limit=200)[0] / m0 == pytest.approx(wm.ENERGY_CUTOFF, rel=1e-3)
        assert quad(f, hi, 60 * hi, limit=400)[0] / m0 == pytest.approx(wm.ENERGY_CUTOFF, rel=2e-3)


def test_components_are_seeded_and_laid_out():
    waves = Waves(hs=1.0, tp=5.0, spreading=2.0, n_frequencies=40, n_directions=9, direction=0.7)
    a = waves.components(np.random.default_rng(7))
    b = waves.components(np.random.default_rng(7))
    c = waves.components(np.random.default_rng(8))
    assert a.shape == (360, wm.WAVE_COMPONENT_SIZE) and waves.n_components == 360
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    lo, hi = waves.frequency_range()
    dw = (hi - lo) / 40
    omega = a[::9, wm.C_OMEGA]
    cell = np.floor((omega - lo) / dw)
    np.testing.assert_array_equal(cell, np.arange(40))  # one random frequency per interval
    assert len(np.unique(omega)) == 40
    np.testing.assert_allclose(a[:, wm.C_K], a[:, wm.C_OMEGA] ** 2 / G)
    mu = np.arctan2(a[:, wm.C_SIN], a[:, wm.C_COS])
    np.testing.assert_allclose(np.hypot(a[:, wm.C_COS], a[:, wm.C_SIN]), 1.0)
    np.testing.assert_allclose(a[:, wm.C_KCOS], a[:, wm.C_K] * a[:, wm.C_COS])
    np.testing.assert_allclose(a[:, wm.C_KSIN], a[:, wm.C_K] * a[:, wm.C_SIN])
    assert np.all((a[:, wm.C_PHASE] >= 0) & (a[:, wm.C_PHASE] < 2 * math.pi))
    # the spreading's weights sum to one: each frequency carries its interval's energy
    e = (0.5 * a[:, wm.C_A] ** 2).reshape(40, 9).sum(axis=1)
    exact = [quad(waves.spectrum_density, lo + i * dw, lo + (i + 1) * dw)[0] for i in range(40)]
    np.testing.assert_allclose(e, exact, rtol=1e-9)
    assert e.sum() == pytest.approx((1 - 2 * wm.ENERGY_CUTOFF) * _m0(waves), rel=1e-5)
    # the directions span [-pi/2, pi/2] about the mean, symmetric, cos^(2s) weighted
    off = np.angle(np.exp(1j * (mu[:9] - 0.7)))
    np.testing.assert_allclose(off, -np.pi / 2 + (np.arange(9) + 0.5) * np.pi / 9, atol=1e-12)
    w = a[:9, wm.C_A] ** 2
    np.testing.assert_allclose(w / w.max(), np.cos(off) ** 4 / np.cos(off).max() ** 4)
    # long-crested: every component travels towards the mean direction
    lc = Waves(hs=1.0, tp=5.0, direction=-2.0).components(np.random.default_rng(0))
    np.testing.assert_allclose(np.arctan2(lc[:, wm.C_SIN], lc[:, wm.C_COS]), -2.0)


def test_elevation_statistics_match_the_spectrum():
    waves = Waves(hs=1.2, tp=6.0, n_frequencies=600)
    comps = waves.components(np.random.default_rng(3))
    dt = 0.25
    t = np.arange(0.0, 12000.0, dt)
    zeta = wm.elevation(comps, t, 3.0, -4.0)
    # the record's variance is that of the components (random phases) and of the spectrum
    # (all but 1 % of m0 lies in the band)
    var = zeta.var()
    assert var == pytest.approx(0.5 * np.sum(comps[:, wm.C_A] ** 2), rel=0.02)
    assert var == pytest.approx(0.99 * 1.2**2 / 16, rel=0.02)
    assert 4 * math.sqrt(var) == pytest.approx(1.2, rel=0.02)
    # a Welch estimate of the spectrum: S(w) = P(f) / 2 pi, over bands about the peak
    f, P = welch(zeta, fs=1 / dt, nperseg=4096)
    w, Sw = 2 * math.pi * f, P / (2 * math.pi)
    wp = waves.peak_frequency
    for lo, hi in ((0.8 * wp, 0.95 * wp), (0.95 * wp, 1.1 * wp), (1.1 * wp, 1.4 * wp),
                   (1.4 * wp, 2.0 * wp)):  # fmt: skip
        sel = (w >= lo) & (w < hi)
        est = Sw[sel].mean()
        exact = waves.spectrum_density(w[sel]).mean()
        assert est == pytest.approx(exact, rel=0.1), (lo, hi)
    # elevation follows a crest: one regular wave travelling towards mu
    one = np.zeros((1, wm.WAVE_COMPONENT_SIZE))
    one[0, [wm.C_A, wm.C_OMEGA, wm.C_K, wm.C_COS, wm.C_SIN, wm.C_PHASE]] = (
        0.5,
        1.0,
        1 / G,
        0.6,
        0.8,
        0,
    )
    one[0, wm.C_KCOS], one[0, wm.C_KSIN] = 0.6 / G, 0.8 / G
    c = G / 1.0  # phase speed w / k
    ts = np.linspace(0, 10, 11)
    np.testing.assert_allclose(wm.elevation(one, ts, 0.6 * c * ts, 0.8 * c * ts), 0.5)


def _one(a=0.2, omega=2.0, mu=0.3, phase=0.4):
    out = np.zeros((1, wm.WAVE_COMPONENT_SIZE))
    k = omega**2 / G
    out[0] = [a, omega, k, math.cos(mu), math.sin(mu), phase, k * math.cos(mu), k * math.sin(mu)]
    return out


def _fk_quadrature(comp, L, B, T, t, x0, y0, psi):
    """Loads from -integral p n dS over the box's four vertical faces, the pressure taken in
    earth coordinates."""
    a, omega, k, cm, sm, ph = comp[:6]

    def p(xi, eta, z):
        X = x0 + xi * math.cos(psi) - eta * math.sin(psi)
        Y = y0 + xi * math.sin(psi) + eta * math.cos(psi)
        return RHO_G * a * math.exp(-k * z) * math.cos(omega * t - k * (X * cm + Y * sm) + ph)

    def face(f, lo, hi):
        return dblquad(f, lo, hi, 0.0, T, epsabs=1e-11, epsrel=1e-11)[0]

    bow = face(lambda z, eta: p(L / 2, eta, z), -B / 2, B / 2)
    stern = face(lambda z, eta: p(-L / 2, eta, z), -B / 2, B / 2)
    stbd = face(lambda z, xi: p(xi, B / 2, z), -L / 2, L / 2)
    port = face(lambda z, xi: p(xi, -B / 2, z), -L / 2, L / 2)
    Fx = -bow + stern
    Fy = -stbd + port
    # N = integral (xi dFy - eta dFx)
    n_ends = face(lambda z, eta: eta * (p(L / 2, eta, z) - p(-L / 2, eta, z)), -B / 2, B / 2)
    n_sides = face(lambda z, xi: -xi * (p(xi, B / 2, z) - p(xi, -B / 2, z)), -L / 2, L / 2)
    return Fx, Fy, n_ends + n_sides


@pytest.mark.parametrize(
    "omega, mu, psi, t, x, y",
    [(2.0, 0.3, 0.4, 1.3, 2.0, -1.0), (5.0, 2.5, -0.7, 0.2, -3.0, 0.5),
     (8.0, -1.2, 0.1, 4.0, 0.3, 0.7), (3.0, 0.0, 0.0, 0.7, 0.0, 0.0),
     (6.0, math.pi / 2, 0.0, 2.1, 1.0, 1.0)],
)  # fmt: skip
def test_froude_krylov_closed_form_equals_quadrature_of_the_pressure(omega, mu, psi, t, x, y):
    L, B, T = 1.255, 0.29, 0.08
    comp = _one(omega=omega, mu=mu)
    closed = wm.froude_krylov_box(comp, L, B, T, t, x, y, psi, RHO_G)
    numeric = _fk_quadrature(comp[0], L, B, T, t, x, y, psi)
    scale = RHO_G * 0.2 * L * B  # the size of the loads
    np.testing.assert_allclose(closed, numeric, rtol=1e-7, atol=1e-9 * scale)


def test_froude_krylov_long_wave_limit_is_minus_volume_times_the_pressure_gradient():
    L, B, T = 2.0, 1.0, 0.3
    for omega in (0.05, 0.1, 0.2):
        comp = _one(a=0.5, omega=omega, mu=0.8, phase=1.1)
        k = omega**2 / G
        psi, t = 0.3, 2.0
        X, Y, N = wm.froude_krylov_box(comp, L, B, T, t, 0.0, 0.0, psi, RHO_G)
        # grad p at the centre, surface pressure: rho g a k sin(theta) (cos beta, sin beta)
        theta = omega * t + 1.1
        gx = RHO_G * 0.5 * k * math.sin(theta) * math.cos(0.8 - psi)
        gy = RHO_G * 0.5 * k * math.sin(theta) * math.sin(0.8 - psi)
        V = L * B * T
        rel = k * max(L, B, T)  # the relative size of the neglected terms
        assert X == pytest.approx(-V * gx, rel=2 * rel)
        assert Y == pytest.approx(-V * gy, rel=2 * rel)
        assert abs(N) < rel * V * math.hypot(gx, gy) * L


def test_sinc_branches_join_without_a_jump():
    for u in (0.05, -0.05):
        below = wm._sinc_d(u * (1 - 1e-12))
        above = wm._sinc_d(u * (1 + 1e-12))
        np.testing.assert_allclose(below, above, rtol=1e-9)
    f, df = wm._sinc_np(np.array([0.0, 1e-300, 0.049999, 0.050001, 3.0]))
    np.testing.assert_allclose(f[2:], np.sin([0.049999, 0.050001, 3.0]) / [0.049999, 0.050001, 3.0])
    assert f[0] == 1.0 and df[0] == 0.0 and np.all(np.isfinite(df))
    # head and beam seas put an argument exactly at 0: no nan
    for mu in (0.0, math.pi, math.pi / 2):
        assert np.all(np.isfinite(wm.wave_load(_wv(), _one(mu=mu), 1.0, 0.0, 0.0, 0.0)))


def test_encounter_frequency_formula():
    assert wm.encounter_frequency(1.0, 0.0, 0.3) == 1.0
    assert wm.encounter_frequency(1.0, 2.0, math.pi) == pytest.approx(1 + 2 / G)  # head sea
    assert wm.encounter_frequency(1.0, 2.0, 0.0) == pytest.approx(1 - 2 / G)  # following
    assert wm.encounter_frequency(1.0, 2.0, math.pi / 2) == pytest.approx(1.0)


def _upcrossing_frequency(t, s):
    i = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
    tc = t[i] - s[i] * (t[i + 1] - t[i]) / (s[i + 1] - s[i])
    return 2 * math.pi / np.mean(np.diff(tc))


@pytest.mark.parametrize("mu, speed", [(math.pi, 1.5), (0.0, 1.5), (2.0, 2.0), (0.0, 6.0)])
def test_load_on_a_moving_vessel_oscillates_at_the_encounter_frequency(mu, speed):
    omega, course = 2.0, 0.4
    comp = _one(a=0.1, omega=omega, mu=mu, phase=0.2)
    wv = _wv()
    t = np.arange(0.0, 200.0, 0.005)
    x, y = speed * np.cos(course) * t, speed * np.sin(course) * t
    X = np.array(
        [wm.wave_load(wv, comp, ti, xi, yi, course)[0] for ti, xi, yi in zip(t, x, y, strict=True)]
    )
    expected = abs(float(wm.encounter_frequency(omega, speed, mu - course)))
    assert _upcrossing_frequency(t, X) == pytest.approx(expected, rel=1e-5)
    assert _upcrossing_frequency(t, X) != pytest.approx(omega, rel=1e-2)


def _wv(hull=CYBERSHIP2_HULL, drift=True):
    return wm.wave_vector(Waves(hs=0.1, tp=2.0, drift=drift), hull)


def test_mean_drift_pushes_along_the_waves_and_scales_with_a_squared():
    L, B, T = 1.255, 0.29, 0.08
    for mu in np.linspace(-math.pi, math.pi, 13):
        for psi in (0.0, 0.9, -2.0):
            comp = _one(a=0.05, omega=6.0, mu=mu)
            X, Y, N = wm.mean_drift(comp, L, B, T, psi, RHO_G)
            beta = mu - psi
            # earth-frame force along the waves' travel, each body component with its sign
            fe = X * math.cos(psi) - Y * math.sin(psi), X * math.sin(psi) + Y * math.cos(psi)
            assert fe[0] * math.cos(mu) + fe[1] * math.sin(mu) > 0
            for f, c in ((X, math.cos(beta)), (Y, math.sin(beta))):
                assert f == 0 or np.sign(f) == np.sign(c)
            assert N == 0.0
            X2, Y2, _ = wm.mean_drift(_one(a=0.1, omega=6.0, mu=mu), L, B, T, psi, RHO_G)
            np.testing.assert_allclose((X2, Y2), (4 * X, 4 * Y), rtol=1e-12, atol=1e-15)
    # head sea: all along -x; beam sea from port: all along +y
    X, Y, _ = wm.mean_drift(_one(a=0.05, omega=6.0, mu=math.pi), L, B, T, 0.0, RHO_G)
    assert X < 0 and abs(Y) < 1e-12 * abs(X)
    X, Y, _ = wm.mean_drift(_one(a=0.05, omega=6.0, mu=math.pi / 2), L, B, T, 0.0, RHO_G)
    assert Y > 0 and abs(X) < 1e-12 * Y


def test_mean_drift_limits_short_and_long_waves():
    L, B, T = 1.255, 0.29, 0.5
    short = _one(a=0.01, omega=40.0, mu=math.pi / 2)  # kT = 81: full reflection
    _, Y, _ = wm.mean_drift(short, L, B, T, 0.0, RHO_G)
    assert Y == pytest.approx(0.5 * RHO_G * 0.01**2 * L, rel=1e-12)
    # Ursell's reflection: R^2 -> pi^2 (kT)^4 / 4 for long waves, and R^2(1) from the Bessel
    # functions I1(1) = 0.565159104, K1(1) = 0.601907230 (Abramowitz & Stegun Table 9.8)
    for kt in (1e-3, 1e-2):
        assert wm.reflection_squared(kt) == pytest.approx(math.pi**2 * kt**4 / 4, rel=kt)
    i1, k1 = 0.565159104, 0.601907230
    r2 = math.pi**2 * i1**2 / (math.pi**2 * i1**2 + k1**2)
    assert float(wm.reflection_squared(1.0)) == pytest.approx(r2, rel=1e-8)
    assert float(wm.reflection_squared(800.0)) == 1.0
    r2 = wm.reflection_squared(np.geomspace(1e-4, 50, 200))
    assert np.all(np.diff(r2) >= 0) and np.all(np.diff(r2[r2 < 0.999]) > 0)


def _random_components(rng, n, pad):
    c = np.zeros((n + pad, wm.WAVE_COMPONENT_SIZE))
    omega = rng.uniform(0.3, 12.0, n)
    mu = rng.uniform(-math.pi, math.pi, n)
    k = omega**2 / G
    c[:n] = np.column_stack(
        [
            rng.uniform(0.0, 0.3, n),
            omega,
            k,
            np.cos(mu),
            np.sin(mu),
            rng.uniform(0, 2 * math.pi, n),
            k * np.cos(mu),
            k * np.sin(mu),
        ]
    )
    c[n:, 1:] = rng.normal(size=(pad, wm.WAVE_COMPONENT_SIZE - 1))  # padding: amplitude 0
    return c  # fmt: skip


def test_compiled_load_equals_the_numpy_reference():
    rng = np.random.default_rng(11)
    hulls = [CYBERSHIP2_HULL, Hull(length=2.0, beam=1.08, draft=0.4, frontal_area=0.5,
                                   lateral_area=1.0)]  # fmt: skip
    for hull in hulls:
        for _ in range(20):
            comps = _random_components(rng, 25, 5)
            t, x, y, psi = rng.uniform(0, 100), *rng.uniform(-50, 50, 2), rng.uniform(-4, 4)
            got = wm.wave_load(_wv(hull), comps, t, x, y, psi)
            L, B, T = hull.length, hull.beam, hull.draft
            fk = wm.froude_krylov_box(comps, L, B, T, t, x, y, psi, RHO_G)
            md = wm.mean_drift(comps, L, B, T, psi, RHO_G)
            scale = RHO_G * 0.3 * L * B
            np.testing.assert_allclose(got[:3], fk, rtol=1e-10, atol=1e-12 * scale)
            np.testing.assert_allclose(got[3:], md, rtol=2e-6, atol=1e-12 * scale)
            # padding rows change nothing; drift off gives zero drift
            assert wm.wave_load(_wv(hull), comps[:25].copy(), t, x, y, psi) == got
            off = wm.wave_load(_wv(hull, drift=False), comps, t, x, y, psi)
            assert off[:3] == got[:3] and off[3:] == (0.0, 0.0, 0.0)
    kts = np.geomspace(1e-5, 200, 400)
    np.testing.assert_allclose([wm._reflection2(v) for v in kts], wm.reflection_squared(kts),
                               rtol=2e-6)  # fmt: skip


def test_wave_vector():
    wv = wm.wave_vector(Waves(hs=1.0, tp=5.0, water_density=1000.0, gravity=9.8, drift=False),
                       CYBERSHIP2_HULL)  # fmt: skip
    assert wv.shape == (wm.WAVE_VESSEL_SIZE,) and wv.dtype == np.float64 and wv.flags.c_contiguous
    assert list(wv) == [1.255, 0.29, 0.08, 9800.0, 0.0]


# --- validation -------------------------------------------------------------------------

FIELD_BAD = {
    "hs": [float("nan"), float("inf"), -1.0, 0.0, "2", True, 31.0, [1.0]],
    "tp": [float("nan"), -1.0, 0.0, "8", 61.0, 0.3],  # 0.3 s with hs = 2 m: too steep
    "gamma": [0.5, 7.5, float("nan"), -2.0, "3.3", 0.0],
    "direction": [float("nan"), float("inf"), 101.0, "north", None],
    "n_frequencies": [0, 2001, 2.5, "30", True, None, -3],
    "water_density": [0.0, -1025.0, float("nan"), "sea", None],
    "gravity": [0.0, -9.81, float("inf"), None],
    "omega_min": [0.0, -1.0, float("nan"), 101.0, 50.0],  # 50: above the default omega_max
    "omega_max": [0.0, -1.0, float("inf"), 101.0, 0.01],  # 0.01: below the default omega_min
    "drift": [1, 0, "yes", None],
    "spectrum": ["bretschneider", "", None, 3, "JONSWAP"],
    "wind_speed": [5.0],  # not with jonswap
    "spreading": [float("nan"), -1.0, 0.0, 101.0],
    "n_directions": [0, 201, 4],  # 4: without spreading
}


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(FIELD_BAD)).flatmap(
    lambda f: st.tuples(st.just(f), st.sampled_from(FIELD_BAD[f]))))  # fmt: skip
def test_bad_field_raises_value_error_naming_it(case):
    field, bad = case
    base = dict(spectrum="jonswap", hs=2.0, tp=8.0)
    if field == "n_directions" and bad != 4:
        base["spreading"] = 2.0
    with pytest.raises(ValueError, match=f"Waves\\.{field}"):
        Waves(**{**base, field: bad})


@pytest.mark.parametrize(
    "kwargs, field",
    [(dict(spectrum="jonswap", hs=2.0), "tp"), (dict(spectrum="ittc", tp=8.0), "hs"),
     (dict(spectrum="pierson-moskowitz"), "wind_speed"),
     (dict(spectrum="pierson-moskowitz", wind_speed=10.0, hs=2.0), "wind_speed"),
     (dict(spectrum="pierson-moskowitz", wind_speed=37.6), "wind_speed"),
     (dict(spectrum="ittc", hs=2.0, tp=8.0, gamma=3.3), "gamma"),
     (dict(spectrum="jonswap", hs=2.0, tp=8.0, spreading=2.0), "n_directions"),
     (dict(hs=2.0, tp=8.0, spreading=2.0, n_directions=200, n_frequencies=2000), "n_frequencies"),
     (dict(hs=2.0, tp=8.0, omega_min=2.0, omega_max=1.0), "omega_min"),
     (dict(hs=10.0, tp=6.0), "tp")],
)  # fmt: skip
def test_each_spectrum_says_what_it_needs(kwargs, field):
    with pytest.raises(ValueError, match=f"Waves\\.{field}"):
        Waves(**kwargs)


def test_spectrum_functions_reject_bad_arguments():
    for call, name in ((lambda: wm.jonswap(1.0, 2.0, 8.0, gamma=8.0), "gamma"),
                       (lambda: wm.jonswap(1.0, -2.0, 8.0), "hs"),
                       (lambda: wm.ittc(1.0, 2.0, float("nan")), "tp"),
                       (lambda: wm.pierson_moskowitz(1.0), "wind_speed"),
                       (lambda: wm.pierson_moskowitz(1.0, wind_speed=0.0), "wind_speed"),
                       (lambda: wm.dnv_gamma(0.0, 8.0), "hs")):  # fmt: skip
        with pytest.raises(ValueError, match=name):
            call()


@settings(max_examples=25, deadline=None)
@given(
    spectrum=st.sampled_from(wm.SPECTRA),
    hs=st.floats(0.01, 30.0),
    steep=st.floats(0.005, 0.999 / 7),
    spreading=st.one_of(st.none(), st.floats(0.5, 100.0)),
    seed=st.integers(0, 2**32),
    by_wind=st.booleans(),
)
def test_any_valid_sea_gives_finite_components_and_loads(
    spectrum, hs, steep, spreading, seed, by_wind
):
    tp = math.sqrt(hs / steep * 2 * math.pi / G)
    if tp > wm.MAX_TP:
        return
    nd = 1 if spreading is None else 7
    sea = dict(hs=hs, tp=tp)
    if by_wind:  # the fully developed sea of the wind that raises this hs
        spectrum, sea = "pierson-moskowitz", dict(wind_speed=float(wm.wind_from_hs(hs)))
    waves = Waves(spectrum=spectrum, **sea, spreading=spreading, n_directions=nd,
                  n_frequencies=12)  # fmt: skip
    assert waves.significant_height == pytest.approx(hs)
    comps = waves.components(np.random.default_rng(seed))
    assert np.all(np.isfinite(comps)) and np.all(comps[:, wm.C_A] >= 0)
    # the band's energy, whatever the seed (JONSWAP's normalisation is within 2 %)
    energy = 0.5 * np.sum(comps[:, wm.C_A] ** 2)
    assert energy == pytest.approx((1 - 2 * wm.ENERGY_CUTOFF) * hs**2 / 16, rel=0.02)
    loads = wm.wave_load(wm.wave_vector(waves, CYBERSHIP2_HULL), comps, 3.0, 1.0, 2.0, 0.5)
    assert np.all(np.isfinite(loads))


def test_vessel_components_give_the_same_loads():
    """The engine's per-vessel columns (depth factor and drift, computed once) give the loads
    computed in every call, to rounding."""
    waves = wm.Waves(hs=0.04, tp=1.1, direction=0.3, spreading=2.0, n_directions=3)
    comps = waves.components(np.random.default_rng(4))
    wv = wm.wave_vector(waves, CYBERSHIP2_HULL)
    own = wm.vessel_components(comps, wv)
    for t, x, y, psi in ((0.0, 0.0, 0.0, 0.0), (3.3, 1.5, -2.0, 2.1), (10.0, -4.0, 7.0, -1.0)):
        a = wm.wave_load(wv, comps, t, x, y, psi)
        b = wm.wave_load(wv, own, t, x, y, psi)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-14)

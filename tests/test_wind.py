"""Wind: Isherwood and Blendermann coefficients against MSS, symmetry and signs, the relative
wind, the gust spectra and series, the slow Gauss-Markov part, the compiled load against the
NumPy reference, and the validation of :class:`shoal.environment.wind.Wind`.

Reference values: MSS (github.com/cybergalactic/MSS) commit
736a3d128ccd5ecb3736eba231bbf046de7bdafa, ``LIBRARY/environment/isherwood72.m`` and
``LIBRARY/environment/blendermann94.m`` run unmodified in GNU Octave 7.3.0, V_r = 20 m/s, with
the geometry of MSS ``mssExamples/exWindForce.m`` (Isherwood: L_oa 100, B 30, A_Lw 900, A_Fw 300,
A_SS 100, S 100, C 50, M 2; Blendermann: A_Fw 160.7, A_Lw 434.8, L_oa 55, s_L 1.48, s_H 5.1),
printed with %.17g. For negative angles MSS's isherwood72 returns the folded (unsigned) CY and
CN, and blendermann94's CN (and so tauN) is not mirrored (a known MSS defect, see
:mod:`shoal.environment.wind`): those columns are compared only where MSS is right.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shoal.environment.wind import (
    BLENDERMANN_TYPES,
    ISHERWOOD_ANGLES,
    WIND_SIZE,
    Wind,
    blendermann94,
    harris_spectrum,
    isherwood72,
    isherwood_tables,
    norsok_spectrum,
    relative_wind,
    wind_load,
    wind_vector,
)
from shoal.model.geometry import CYBERSHIP2_HULL, Hull

ISHERWOOD_HULL = Hull(length=100.0, beam=30.0, draft=6.0, frontal_area=300.0, lateral_area=900.0,
                      superstructure_area=100.0, lateral_perimeter=100.0, lateral_centroid=50.0,
                      masts=2)  # fmt: skip
BLENDERMANN_HULL = Hull(length=55.0, beam=12.0, draft=4.0, frontal_area=160.7, lateral_area=434.8,
                        centroid_height=5.1, centroid_offset=1.48)  # fmt: skip
MSS_TYPES = {1: "car carrier", 7: "drilling vessel", 13: "research vessel", 15: "tanker, loaded"}
ISHERWOOD_MSS = [  # angle (deg), CX, CY, CN, tauX (N), tauY (N), tauN (N m)
    (0, -0.8673333333333334, 0, 0, -63696.960000000006, 0, 0),
    (
        10,
        -0.80793333333333317,
        0.1356,
        0.033580000000000006,
        -59334.623999999982,
        29875.391999999996,
        739834.56000000006,
    ),
    (
        25,
        -0.83163333333333345,
        0.35443333333333332,
        0.071110000000000007,
        -61075.152000000009,
        78088.752000000008,
        1566695.5199999998,
    ),
    (
        45,
        -0.70613333333333317,
        0.62969999999999993,
        0.063583333333333297,
        -51858.431999999986,
        138735.50399999999,
        1400867.9999999991,
    ),
    (
        90,
        -0.14399999999999999,
        0.65100000000000002,
        0.0086999999999999855,
        -10575.359999999999,
        143428.32000000001,
        191678.3999999997,
    ),
    (
        135,
        0.24086666666666662,
        0.5140555555555556,
        -0.11338333333333334,
        17689.247999999996,
        113256.72000000002,
        -2498061.5999999996,
    ),
    (
        172.5,
        0.77968333333333262,
        0.086749999999999994,
        -0.018525000000000014,
        57259.943999999945,
        19112.759999999995,
        -408142.80000000028,
    ),
    (
        180,
        0.76653333333333318,
        0,
        -2.659909329831104e-17,
        56294.207999999991,
        0,
        -5.8603122354838878e-10,
    ),
    (
        -45,
        -0.70613333333333317,
        0.62969999999999993,
        0.063583333333333297,
        -51858.431999999986,
        -138735.50399999999,
        -1400867.9999999991,
    ),
    (
        -90,
        -0.14399999999999999,
        0.65100000000000002,
        0.0086999999999999855,
        -10575.359999999999,
        -143428.32000000001,
        -191678.3999999997,
    ),
    (
        -135,
        0.24086666666666662,
        0.5140555555555556,
        -0.11338333333333334,
        17689.247999999996,
        -113256.72000000002,
        2498061.5999999996,
    ),
]
BLENDERMANN_MSS = [  # vessel_no, angle (deg), CX, CY, CK, CN, tauX (N), tauY (N), tauN (N m)
    (13, 0, -0.55000000000000004, 0, 0, 0, -21636.648000000001, 0, 0),
    (
        13,
        10,
        -0.55650333060666235,
        0.1516501258801197,
        0.13696643153892132,
        0.042194600734159329,
        -21892.484863934507,
        16141.493814559095,
        247013.4037429968,
    ),
    (
        13,
        25,
        -0.57556345142710785,
        0.41478399705708269,
        0.37462206909916362,
        0.095861813553219322,
        -22642.297818533509,
        44149.210454118707,
        561189.16739950096,
    ),
    (
        13,
        45,
        -0.50393426969919297,
        0.7788075077169343,
        0.70339859310128805,
        0.13105831954202188,
        -19824.451652033644,
        82895.523466183091,
        767234.69438363262,
    ),
    (
        13,
        90,
        -3.3677786976552219e-17,
        0.84999999999999998,
        0.76769779208831634,
        0.022872727272727274,
        -1.324862585873899e-12,
        90473.183999999994,
        133900.31232,
    ),
    (
        13,
        135,
        0.58565948343467156,
        0.76586240141457063,
        0.69170691130520201,
        -0.087662585243989996,
        23039.469256250577,
        81517.658778661542,
        -513189.67795086536,
    ),
    (
        13,
        172.5,
        0.65386552762085404,
        0.11257011588915064,
        0.10167038755673746,
        -0.026146920067908301,
        25722.651382666718,
        11981.855067929942,
        -153067.91890416917,
    ),
    (
        13,
        180,
        0.65000000000000002,
        1.0409497792752501e-16,
        9.4015864379344678e-17,
        -2.6631060389711799e-17,
        25570.583999999999,
        1.1079769519426954e-11,
        -1.5590214761346222e-10,
    ),
    (
        13,
        -45,
        -0.50393426969919297,
        -0.7788075077169343,
        -0.70339859310128805,
        -0.3512609545743906,
        -19824.451652033644,
        -82895.523466183091,
        -2056333.3336909958,
    ),
    (
        13,
        -90,
        -3.3677786976552219e-17,
        -0.84999999999999998,
        -0.76769779208831634,
        -0.50353640327196558,
        -1.324862585873899e-12,
        -90473.183999999994,
        -2947776.2253126483,
    ),
    (
        13,
        -135,
        0.58565948343467156,
        -0.76586240141457063,
        -0.69170691130520201,
        -0.56196489212106604,
        23039.469256250577,
        -81517.658778661542,
        -3289825.1997088408,
    ),
    (7, 0, -0.84999999999999998, 0, 0, 0, -33438.455999999998, 0, 0),
    (
        7,
        10,
        -0.84045802503324663,
        0.17434755996036688,
        0.19120890976794144,
        0.048509855424175255,
        -33063.080811671891,
        18557.386908523888,
        283983.83430384041,
    ),
    (
        7,
        25,
        -0.78618235244552881,
        0.43129747253136741,
        0.47300873913657437,
        0.09967828602627303,
        -30927.910588501538,
        45906.888930665118,
        583531.35904150538,
    ),
    (
        7,
        45,
        -0.62238367140642104,
        0.732216084007554,
        0.8030295300345035,
        0.12321787933578665,
        -24484.175307578902,
        77936.377054323399,
        721335.60330353328,
    ),
    (
        7,
        90,
        -5.2047488963762507e-17,
        1,
        1.0967111315547378,
        0.02690909090909091,
        -2.0475149054414805e-12,
        106439.03999999999,
        157529.77919999999,
    ),
    (
        7,
        135,
        0.67632921126195811,
        0.73116671487779272,
        0.80187867522878442,
        -0.083691227500077667,
        26606.358320350224,
        77824.683211545984,
        -489940.76513414265,
    ),
    (
        7,
        172.5,
        0.91911249538972783,
        0.1308145465749638,
        0.1434657693980485,
        -0.03038459600044615,
        36157.297336634845,
        13923.774755474435,
        -177875.89759914306,
    ),
    (
        7,
        180,
        0.92500000000000004,
        1.2246467991473532e-16,
        1.3430837768477815e-16,
        -3.1330659282013884e-17,
        36388.908000000003,
        1.3035022964031711e-11,
        -1.8341429130995558e-10,
    ),
    (
        7,
        -45,
        -0.62238367140642104,
        -0.732216084007554,
        -0.8030295300345035,
        -0.33024709966804433,
        -24484.175307578902,
        -77936.377054323399,
        -1933315.1338298025,
    ),
    (
        7,
        -90,
        -5.2047488963762507e-17,
        -1,
        -1.0967111315547378,
        -0.59239576855525367,
        -2.0475149054414805e-12,
        -106439.03999999999,
        -3467972.029779586,
    ),
    (
        7,
        -135,
        0.67632921126195811,
        -0.73116671487779272,
        -0.80187867522878442,
        -0.53650632710247559,
        26606.358320350224,
        -77824.683211545984,
        -3140787.0125892418,
    ),
    (1, 0, -0.55000000000000004, 0, 0, 0, -21636.648000000001, 0, 0),
    (
        1,
        10,
        -0.56232601218915368,
        0.17126470092361396,
        0.13258440278493203,
        0.047652091505942087,
        -22121.545430873506,
        18229.250352196581,
        278962.35806365468,
    ),
    (
        1,
        25,
        -0.61124606836514062,
        0.49232233920183444,
        0.38113086332874296,
        0.1137819024444091,
        -24046.029132000876,
        52402.317155197627,
        666096.00560561067,
    ),
    (
        1,
        45,
        -0.56726099039621258,
        0.97981443795709411,
        0.75852240068159571,
        0.16488391859255211,
        -22315.684315153147,
        104290.50815429265,
        965254.73035361676,
    ),
    (
        1,
        90,
        -3.3677786976552219e-17,
        0.94999999999999996,
        0.73544158233670642,
        0.025563636363636365,
        -1.324862585873899e-12,
        101117.08799999999,
        149653.29023999997,
    ),
    (
        1,
        135,
        0.61188571466232722,
        0.9688190482153517,
        0.75001033033414743,
        -0.11089352636101837,
        24071.19240795857,
        103120.16942575574,
        -649187.02684448182,
    ),
    (
        1,
        172.5,
        0.60734185201509883,
        0.12660028020297534,
        0.098007484628154312,
        -0.029405738644718082,
        23892.439759488694,
        13475.2122885357,
        -172145.52255090815,
    ),
    (
        1,
        180,
        0.59999999999999998,
        1.1634144591899854e-16,
        9.0065617976851209e-17,
        -2.9764126317913188e-17,
        23603.615999999998,
        1.2383271815830122e-11,
        -1.742435767444578e-10,
    ),
    (
        1,
        -45,
        -0.56726099039621258,
        -0.97981443795709411,
        -0.75852240068159571,
        -0.44191992420760184,
        -22315.684315153147,
        -104290.50815429265,
        -2587064.2869241443,
    ),
    (
        1,
        -90,
        -3.3677786976552219e-17,
        -0.94999999999999996,
        -0.73544158233670642,
        -0.56277598012749097,
        -1.324862585873899e-12,
        -101117.08799999999,
        -3294573.4282906069,
    ),
    (
        1,
        -135,
        0.61188571466232722,
        -0.9688190482153517,
        -0.75001033033414743,
        -0.71088787086240679,
        24071.19240795857,
        -103120.16942575574,
        -4161642.2387231207,
    ),
    (15, 0, -0.90000000000000002, 0, 0, 0, -35405.423999999999, 0, 0),
    (
        15,
        10,
        -0.89734469388312577,
        0.12306472929891256,
        0.24611530672003082,
        0.034241099946925521,
        -35300.965956758082,
        13098.891644436128,
        200452.43937921416,
    ),
    (
        15,
        25,
        -0.86921526031005769,
        0.31525023636382149,
        0.63046422040055417,
        0.072858305998623252,
        -34194.372042831063,
        33554.932518338253,
        426523.24805858347,
    ),
    (
        15,
        45,
        -0.71102629794997274,
        0.55302045396108979,
        1.1059773131137662,
        0.093062702465433036,
        -27971.319504521234,
        58862.966219982591,
        544802.75906244793,
    ),
    (
        15,
        90,
        -5.5109105961630896e-17,
        0.69999999999999996,
        1.399919503219871,
        0.018836363636363637,
        -2.167956958702744e-12,
        74507.327999999994,
        110270.84544,
    ),
    (
        15,
        135,
        0.4532317154177079,
        0.57684036507708281,
        1.1536143961655412,
        -0.066026635571017386,
        17829.845616234761,
        61398.334692054217,
        -386529.64375349187,
    ),
    (
        15,
        172.5,
        0.55052848625257067,
        0.092245300264929928,
        0.18447999274464078,
        -0.021426028334574913,
        21657.438310944926,
        9818.5012047108867,
        -125431.12378197239,
    ),
    (
        15,
        180,
        0.55000000000000004,
        8.572527594031472e-17,
        1.7144069386821678e-16,
        -2.1931461497409717e-17,
        21636.648000000001,
        9.1245160748221967e-12,
        -1.2839000391696891e-10,
    ),
    (
        15,
        -45,
        -0.71102629794997274,
        -0.55302045396108979,
        -1.1059773131137662,
        -0.24942555205584774,
        -27971.319504521234,
        -58862.966219982591,
        -1460173.8971761954,
    ),
    (
        15,
        -90,
        -5.5109105961630896e-17,
        -0.69999999999999996,
        -1.399919503219871,
        -0.41467703798867755,
        -2.167956958702744e-12,
        -74507.327999999994,
        -2427580.4208457107,
    ),
    (
        15,
        -135,
        0.4532317154177079,
        -0.57684036507708281,
        -1.1536143961655412,
        -0.42326667679844138,
        17829.845616234761,
        -61398.334692054217,
        -2477865.4308329006,
    ),
]
# MSS isherwood72 at 315 deg (the same wind as -45 deg): tauY, tauN with the sign of +45 deg.
ISHERWOOD_MSS_315 = (138735.50399999999, 1400867.9999999991)


def _close(got, ref, scale):
    """Equal to rounding: relative 1e-12 of the value, or 1e-12 of the row's scale."""
    return abs(got - ref) <= 1e-12 * max(abs(ref), scale)


@pytest.mark.parametrize("row", ISHERWOOD_MSS, ids=lambda r: f"{r[0]}deg")
def test_isherwood_equals_mss(row):
    deg, *ref = row
    tau, cx, cy, cn = isherwood72(math.radians(deg), 20.0, ISHERWOOD_HULL)
    sign = -1.0 if deg < 0 else 1.0  # MSS's CY, CN are folded (unsigned)
    got = [cx, sign * cy, sign * cn, *tau]
    for g, r, scale in zip(got, ref, [1, 1, 1, 6e4, 1.4e5, 2.5e6], strict=True):
        assert _close(float(g), r, scale), (deg, got, ref)


@pytest.mark.parametrize("row", BLENDERMANN_MSS, ids=lambda r: f"{r[0]}-{r[1]}deg")
def test_blendermann_equals_mss(row):
    no, deg, *ref = row
    tau, cx, cy, ck, cn = blendermann94(math.radians(deg), 20.0, BLENDERMANN_HULL, MSS_TYPES[no])
    got = [cx, cy, ck, cn, *tau]
    for k, (g, r, scale) in enumerate(zip(got, ref, [1, 1, 1, 1, 4e4, 1.1e5, 3e6], strict=True)):
        if deg < 0 and k in (3, 6):
            continue  # MSS's CN is not mirrored for negative angles
        assert _close(float(g), r, scale), (no, deg, k, got, ref)


def test_the_mss_defects_are_fixed():
    """Where MSS is wrong shoal gives the mirrored value of MSS's correct positive angle."""
    plus = isherwood72(math.radians(45.0), 20.0, ISHERWOOD_HULL)[0]
    for angle in (-45.0, 315.0, -405.0):
        tau = isherwood72(math.radians(angle), 20.0, ISHERWOOD_HULL)[0]
        np.testing.assert_allclose(tau, plus * [1, -1, -1], rtol=1e-12)
    # MSS at 315 deg: the sign of +45 deg (wrong); shoal: the sign of -45 deg.
    assert isherwood72(math.radians(315.0), 20.0, ISHERWOOD_HULL)[0][1] == pytest.approx(
        -ISHERWOOD_MSS_315[0], rel=1e-12
    )
    # MSS gives NaN for a vector with mixed angles above 180 deg.
    tau, cx, _, _ = isherwood72(np.radians([10.0, 315.0]), 20.0, ISHERWOOD_HULL)
    assert np.all(np.isfinite(tau))
    assert cx[1] == pytest.approx(isherwood72(math.radians(45.0), 20.0, ISHERWOOD_HULL)[1])
    # Blendermann's CN mirrored: MSS has CN(-45) = -0.3513 but CN(+45) = +0.1311.
    cn_plus = blendermann94(math.radians(45.0), 20.0, BLENDERMANN_HULL)[4]
    cn_minus = blendermann94(math.radians(-45.0), 20.0, BLENDERMANN_HULL)[4]
    assert cn_plus == pytest.approx(0.13105831954202188, rel=1e-12)
    assert cn_minus == pytest.approx(-cn_plus, rel=1e-12)


def test_table_angles_need_no_interpolation():
    """At the 19 table angles the combined tables are the coefficients themselves."""
    cx, cy, cn = isherwood_tables(ISHERWOOD_HULL)
    tau, gx, gy, gn = isherwood72(ISHERWOOD_ANGLES, 20.0, ISHERWOOD_HULL)
    np.testing.assert_allclose(np.stack([gx, gy, gn]), np.stack([cx, cy, cn]), atol=1e-15)
    # By hand from the typed table at 0 deg: CX = -(A0 + A1 2 A_L/L^2 + A2 2 A_F/B^2 + A3 L/B)
    h = ISHERWOOD_HULL
    by_hand = -(2.152 - 5.00 * 2 * 900 / 100**2 + 0.243 * 2 * 300 / 30**2 - 0.164 * 100 / 30)
    assert cx[0] == pytest.approx(by_hand, rel=1e-14)
    assert tau[0, 0] == pytest.approx(0.5 * 1.224 * 400 * h.frontal_area * by_hand, rel=1e-14)


# --- symmetry and signs --------------------------------------------------------------------------

hulls = st.builds(
    Hull,
    length=st.floats(0.5, 300.0),
    beam=st.floats(0.1, 60.0),
    draft=st.floats(0.05, 20.0),
    frontal_area=st.floats(0.01, 3000.0),
    lateral_area=st.floats(0.05, 9000.0),
    superstructure_area=st.floats(0.0, 1000.0),
    lateral_perimeter=st.floats(0.0, 600.0),
    lateral_centroid=st.just(0.0),
    masts=st.integers(0, 5),
    centroid_height=st.floats(0.0, 30.0),
    centroid_offset=st.floats(-20.0, 20.0),
)
angles = st.floats(-20.0, 20.0, allow_nan=False)
models = st.sampled_from(["isherwood", *BLENDERMANN_TYPES])


def _numpy_load(model, gamma, speed, hull):
    if model == "isherwood":
        return isherwood72(gamma, speed, hull)[0]
    return blendermann94(gamma, speed, hull, model)[0]


@settings(max_examples=150)
@given(hull=hulls, gamma=angles, speed=st.floats(0.0, 60.0), model=models)
def test_port_mirrors_starboard(hull, gamma, speed, model):
    """A wind at -gamma is the mirror image of one at +gamma: X equal, Y and N opposite; and
    gamma + 2 pi is the same wind."""
    plus = _numpy_load(model, gamma, speed, hull)
    minus = _numpy_load(model, -gamma, speed, hull)
    turned = _numpy_load(model, gamma + 2 * math.pi, speed, hull)
    scale = 1e-9 * (1.0 + np.abs(plus).max())
    np.testing.assert_allclose(minus, plus * [1, -1, -1], atol=scale)
    np.testing.assert_allclose(turned, plus, atol=scale)


@pytest.mark.parametrize("model", ["isherwood", "research vessel", "tanker loaded"])
def test_signs_a_head_wind_pushes_back_a_starboard_wind_pushes_to_port(model):
    """Vessel at rest heading north (psi = 0). Head wind: the air moves south (beta_w = pi),
    gamma = 0, X < 0. Wind from starboard (from the east): the air moves west
    (beta_w = -pi/2), gamma = -pi/2, Y < 0. The same with the vessel heading east (its
    starboard is south: the air moves north). A vessel moving at 5 m/s in still air meets a
    head wind. Wind on the starboard bow turns the bow to port (N < 0) for these hulls."""
    hull = ISHERWOOD_HULL if model == "isherwood" else BLENDERMANN_HULL
    coefficients = "isherwood" if model == "isherwood" else "blendermann"
    vessel_type = "research vessel" if model == "isherwood" else model
    w = wind_vector(Wind(10.0, coefficients=coefficients, blendermann_type=vessel_type), hull)

    V, g = relative_wind(10.0, math.pi, 0.0, 0.0, 0.0)
    assert (float(V), float(g)) == pytest.approx((10.0, 0.0), abs=1e-12)
    X, Y, N = wind_load(w, 10.0, math.pi, 0.0, 0.0, 0.0)
    assert X < 0 and abs(Y) < 1e-9 * abs(X) and abs(N) < 1e-9 * abs(X) * hull.length

    for beta, psi in ((-math.pi / 2, 0.0), (0.0, math.pi / 2)):
        V, g = relative_wind(10.0, beta, psi, 0.0, 0.0)
        assert (float(V), float(g)) == pytest.approx((10.0, -math.pi / 2), abs=1e-12)
        X, Y, N = wind_load(w, 10.0, beta, psi, 0.0, 0.0)
        assert Y < 0

    V, g = relative_wind(0.0, 1.234, 0.3, 5.0, 0.0)
    assert (float(V), float(g)) == pytest.approx((5.0, 0.0), abs=1e-12)
    assert wind_load(w, 0.0, 1.234, 0.3, 5.0, 0.0)[0] < 0

    # From the starboard bow (from the north-east): the air moves south-west.
    X, Y, N = wind_load(w, 10.0, -3 * math.pi / 4, 0.0, 0.0, 0.0)
    assert X < 0 and Y < 0 and N < 0


def test_relative_wind_by_hand():
    """psi = 0, vessel u = 2, v = 1; wind 3 m/s towards the east (beta_w = pi/2):
    u_rw = 2 - 0 = 2, v_rw = 1 - 3 = -2: V_rw = sqrt(8), gamma_rw = -atan2(-2, 2) = pi/4 (the
    air comes from ahead and from port)."""
    V, g = relative_wind(3.0, math.pi / 2, 0.0, 2.0, 1.0)
    assert float(V) == pytest.approx(math.sqrt(8.0), rel=1e-15)
    assert float(g) == pytest.approx(math.pi / 4, rel=1e-15)


# --- the compiled load --------------------------------------------------------------------------


@settings(max_examples=200)
@given(
    hull=hulls,
    model=models,
    speed=st.floats(0.0, 60.0),
    direction=angles,
    psi=angles,
    u=st.floats(-10.0, 10.0),
    v=st.floats(-10.0, 10.0),
    rho=st.floats(1.0, 1.4),
)
def test_kernel_equals_numpy(hull, model, speed, direction, psi, u, v, rho):
    coefficients = "isherwood" if model == "isherwood" else "blendermann"
    wind = Wind(speed, coefficients=coefficients, blendermann_type=model if coefficients ==
                "blendermann" else "research vessel", air_density=rho)  # fmt: skip
    w = wind_vector(wind, hull)
    assert w.shape == (WIND_SIZE,)
    V, g = relative_wind(speed, direction, psi, u, v)
    if model == "isherwood":
        ref = isherwood72(g, V, hull, rho)[0]
    else:
        ref = blendermann94(g, V, hull, model, rho)[0]
    got = np.array(wind_load(w, speed, direction, psi, u, v))
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9 * (1.0 + np.abs(ref).max()))


def test_kernel_with_a_nan_state_gives_nan_not_a_crash():
    for coefficients in ("isherwood", "blendermann"):
        w = wind_vector(Wind(5.0, coefficients=coefficients), CYBERSHIP2_HULL)
        out = wind_load(w, 5.0, 0.3, math.nan, math.nan, 0.0)
        assert all(math.isnan(x) for x in out)


def test_cybership_loads_are_model_sized():
    """5 m/s beam wind on the 1.255 m CyberShip II hull: Y = q A_Lw C_Y, a fraction of a
    newton (C_Y ~ 0.6 .. 1)."""
    w = wind_vector(Wind(5.0), CYBERSHIP2_HULL)
    Y = wind_load(w, 5.0, -math.pi / 2, 0.0, 0.0, 0.0)[1]
    q_area = 0.5 * 1.224 * 25.0 * CYBERSHIP2_HULL.lateral_area
    assert -1.2 * q_area < Y < -0.4 * q_area


# --- spectra and gusts ----------------------------------------------------------------------------


def test_spectra_by_hand():
    """Harris at L f / U = sqrt(62): (2 + 62)^(5/6) = 32, S = 4 kappa L U / 32. NORSOK at
    z = 10, U = 10 and x = 1 (f = 1/172): S = 320 / 2^(5 / (3 * 0.468))."""
    f = math.sqrt(62.0) * 10.0 / 1800.0
    assert harris_spectrum(f, 10.0) == pytest.approx(4 * 0.0026 * 1800 * 10 / 32, rel=1e-13)
    assert norsok_spectrum(1 / 172, 10.0) == pytest.approx(320 / 2 ** (5 / 1.404), rel=1e-13)
    assert harris_spectrum(0.01, 0.0) == 0.0 and norsok_spectrum(0.01, 0.0) == 0.0


@pytest.mark.parametrize("speed", [5e-324, 1e-310, 1e-300, 1e-12])
def test_spectra_at_tiny_speeds_are_small_and_finite(speed):
    """A subnormal speed (found by hypothesis: U_0 / 10 rounds to 0, and 0 ** -0.75 raised)
    gives S ~ 0, with no error or warning."""
    f = np.geomspace(1e-3, 1.0, 50)
    with np.errstate(divide="raise", invalid="raise", over="raise"):
        for spectrum in (harris_spectrum, norsok_spectrum):
            s = spectrum(f, speed)
            assert np.all(np.isfinite(s)) and np.all(s >= 0) and np.all(s <= 1e-6)


def _band_integral(spectrum, low, high, speed):
    f = np.geomspace(low, high, 200_001)
    return float(np.trapezoid(spectrum(f, speed), f))


@pytest.mark.parametrize("kind", ["harris", "norsok"])
def test_gust_variance_and_spectrum(kind):
    """A 18 h record at 2 Hz: the variance of the speed is the spectrum's integral over the
    band, and the periodogram's power in each decade is the spectrum's integral there."""
    spectrum = harris_spectrum if kind == "harris" else norsok_spectrum
    wind = Wind(10.0, gust=kind)
    h = 0.5
    t = np.arange(2**17) * h
    speed = wind.series(t, np.random.default_rng(7))[:, 0]
    assert speed.mean() == pytest.approx(10.0, abs=0.05)
    total = _band_integral(spectrum, 1e-3, 1.0, 10.0)
    assert speed.var() == pytest.approx(total, rel=0.05)
    x = speed - speed.mean()
    power = 2.0 * np.abs(np.fft.rfft(x)) ** 2 / len(x) ** 2  # one-sided, per frequency bin
    freq = np.fft.rfftfreq(len(x), h)
    for low, high in ((1e-3, 1e-2), (1e-2, 1e-1), (1e-1, 1.0)):
        band = (freq >= low) & (freq < high)
        expected = _band_integral(spectrum, low, high, 10.0)
        assert power[band].sum() == pytest.approx(expected, rel=0.08), (low, high)
    # Nothing outside the band (leakage aside).
    assert power[freq > 1.05].sum() < 1e-3 * total


def test_gust_components_carry_the_band_integral():
    """sum A_k^2 / 2 = sum S(f_k) df_k, an unbiased estimate of the band integral."""
    wind = Wind(8.0, gust="harris", gust_components=400, gust_min_frequency=1e-2,
                gust_max_frequency=0.5)  # fmt: skip
    f, amplitude, phase = wind.gust_waves(np.random.default_rng(3))
    edges = np.geomspace(1e-2, 0.5, 401)
    assert np.all((f >= edges[:-1]) & (f <= edges[1:]))  # one in each log-spaced interval
    # drawn inside the interval (not its midpoint), so a record does not repeat
    other = wind.gust_waves(np.random.default_rng(4))[0]
    assert np.all(f != other) and not np.allclose(f, 0.5 * (edges[:-1] + edges[1:]))
    assert np.all((phase >= 0) & (phase < 2 * math.pi))
    expected = _band_integral(harris_spectrum, 1e-2, 0.5, 8.0)
    assert float(np.sum(amplitude**2) / 2) == pytest.approx(expected, rel=0.01)


# --- slow variation ----------------------------------------------------------------------------


def _autocorrelation(x, lag):
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


def test_slow_speed_and_direction_are_gauss_markov():
    """Long seeded record (40 000 correlation times): the variance is sigma^2 (less the
    3-sigma saturation's ~0.5 %) and the autocorrelation at lag T is exp(-1)."""
    wind = Wind(20.0, slow_speed_std=1.5, slow_speed_time_constant=5.0,
                slow_direction_std=0.2, slow_direction_time_constant=10.0)  # fmt: skip
    h = 0.5
    t = np.arange(400_000) * h
    out = wind.series(t, np.random.default_rng(11))
    speed, direction = out[:, 0], out[:, 1]
    assert speed.mean() == pytest.approx(20.0, abs=0.05)
    assert speed.var() == pytest.approx(1.5**2, rel=0.04)
    assert _autocorrelation(speed, int(5.0 / h)) == pytest.approx(math.exp(-1), abs=0.02)
    assert direction.var() == pytest.approx(0.2**2, rel=0.04)
    assert _autocorrelation(direction, int(10.0 / h)) == pytest.approx(math.exp(-1), abs=0.02)
    assert np.abs(speed - 20.0).max() <= 3 * 1.5 + 1e-12


def test_speed_is_never_negative():
    out = Wind(0.5, gust="harris", slow_speed_std=2.0).series(
        np.arange(20_000) * 0.1, np.random.default_rng(0)
    )
    assert out[:, 0].min() == 0.0 and np.all(out[:, 0] >= 0)


# --- reproducibility ---------------------------------------------------------------------------


def test_reproducible_by_seed_and_parts_independent():
    t = np.arange(5000) * 0.1
    both = Wind(20.0, gust="norsok", slow_speed_std=1.0, slow_direction_std=0.1)
    a = both.series(t, np.random.default_rng(42))
    np.testing.assert_array_equal(a, both.series(t, np.random.default_rng(42)))
    assert not np.array_equal(a, both.series(t, np.random.default_rng(43)))
    # Each part draws from its own child generator: switching the gust off leaves the slow
    # parts as they were, and the sum is the parts' sum.
    slow = Wind(20.0, slow_speed_std=1.0, slow_direction_std=0.1).series(
        t, np.random.default_rng(42))  # fmt: skip
    gust = Wind(20.0, gust="norsok").series(t, np.random.default_rng(42))
    np.testing.assert_array_equal(a[:, 1], slow[:, 1])
    np.testing.assert_allclose(a[:, 0], slow[:, 0] + gust[:, 0] - 20.0, rtol=1e-13)
    assert np.all(gust[:, 1] == 0.0)
    steady = Wind(7.0, direction=1.0).series(t, np.random.default_rng(0))
    assert np.all(steady == [7.0, 1.0]) and not Wind(7.0).varies


def test_gust_above_the_grid_nyquist_is_refused():
    wind = Wind(10.0, gust="harris", gust_max_frequency=1.0)
    with pytest.raises(ValueError, match=r"Wind.gust_max_frequency .* Nyquist"):
        wind.series(np.arange(100) * 1.0, np.random.default_rng(0))


# --- validation ----------------------------------------------------------------------------------

BAD = {
    "speed": [-1.0, math.nan, math.inf, 101.0, "10", True, None],
    "direction": [math.nan, math.inf, 1e3, "north"],
    "gust": ["karman", 1, "Harris "],
    "gust_components": [0, 10_001, 2.5, True, "100"],
    "gust_min_frequency": [0.0, -1.0, math.nan],
    "gust_max_frequency": [0.0, 1e-4, math.inf, 2e3],
    "slow_speed_std": [-0.1, math.nan, 1e3],
    "slow_speed_time_constant": [0.0, -5.0, math.inf],
    "slow_direction_std": [-0.1, 11.0],
    "slow_direction_time_constant": [0.0, math.nan],
    "coefficients": ["fossen", None, 3],
    "blendermann_type": ["submarine", "", None, 13],
    "air_density": [0.0, -1.2, 6.0, math.nan],
}


@settings(max_examples=120)
@given(data=st.data())
def test_bad_values_name_the_field(data):
    field = data.draw(st.sampled_from(sorted(BAD)))
    value = data.draw(st.sampled_from(BAD[field]))
    kwargs = {"speed": 10.0, field: value}
    with pytest.raises(ValueError) as info:
        Wind(**kwargs)
    named = "Wind.gust_m" if field.startswith("gust_m") else f"Wind.{field}"
    assert named in str(info.value)
    assert "Traceback" not in str(info.value)


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_any_float_speed_is_accepted_or_named(value):
    try:
        Wind(value)
    except ValueError as e:
        assert "Wind.speed" in str(e)
    else:
        assert 0.0 <= value <= 100.0


def test_blendermann_type_names():
    assert len(BLENDERMANN_TYPES) == 17
    ref = blendermann94(0.7, 10.0, BLENDERMANN_HULL, "tanker loaded")[0]
    for spelling in ("Tanker, loaded", "  TANKER   loaded ", "tanker,loaded"):
        np.testing.assert_array_equal(blendermann94(0.7, 10.0, BLENDERMANN_HULL, spelling)[0], ref)
    assert Wind(1.0, blendermann_type="Liquified natural gas tanker")
    with pytest.raises(ValueError, match="vessel_type must be one of .*research vessel"):
        blendermann94(0.7, 10.0, BLENDERMANN_HULL, "submarine")

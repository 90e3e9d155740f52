"""The vessel library and the extended plant (full C_RB + C_A, Skjetne 2004 nonlinear damping).

Checked against truth that does not come from shoal's code:

* the sources' numbers, typed here as data with the file and commit they come from: MSS
  SIMULINK/init/initCS2.m (github.com/cybergalactic/MSS
  @ 736a3d128ccd5ecb3736eba231bbf046de7bdafa)
  and MarWaltz/TUD_RL tud_rl/envs/FossenCS2.py @ 0719757e51ff7d10920659e4e965cdc83c22309f (the
  same numbers in wutwwx/AFCS model/ASV/ASVModel/cybership2.m
  @ 12f847d6b7cf0e18c60ecd5b4ac942e3dad2eaab);
* energy: C(nu) does no work (nu^T C(nu) nu = 0, C skew-symmetric), so nu . (C nu + D nu) is
  the damping's power; and Fossen's 3-DOF identity C_RB + C_A = [[0, 0, -m22 v - m23 r], [0, 0,
  m11 u], [m22 v + m23 r, -m11 u, 0]] for a symmetric M;
* free decay: u(t) = u0 exp(-d11 t / m11) for linear surge damping, and an independent NumPy
  model of Skjetne et al. 2004 (written here from the source's formulas) integrated by SciPy.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from typer.testing import CliRunner

import shoal
from shoal import NoObserver, Run, SimulationOptions, simulate, straight_line
from shoal.control.controllers import Controller
from shoal.model import library
from shoal.model.disturbances import DisturbanceModel
from shoal.model.geometry import CYBERSHIP2_HULL
from shoal.model.library import LIBRARY, differences, library_entry
from shoal.model.vessel import (
    CYBERSHIP2_FU2021,
    EXTENDED,
    MODEL_SIZE,
    NONLINEAR_DAMPING,
    PARAMETER_SETS,
    VesselParameters,
    added_mass_coriolis_matrix,
    coriolis_matrix,
    damping_matrix,
    damping_problem,
    mass_matrix,
    model_vector,
    rigid_body_coriolis_matrix,
    rigid_body_forces,
)

SKJETNE = library.CYBERSHIP2_SKJETNE2004
INITCS2 = library.CYBERSHIP2_MSS_INITCS2

# MSS SIMULINK/init/initCS2.m @ 736a3d1 (lines 'm = 23.8;' .. 'D = [...]'), typed from the file.
INITCS2_FILE = {
    "m": 23.8, "Iz": 1.76, "xg": 0.0425, "Xudot": -2.0, "Yvdot": -10.0, "Yrdot": -0.0,
    "Nrdot": -1.0, "Xu": -2.0, "Yv": -7.0, "Yr": -0.1, "Nr": -0.5,
}  # fmt: skip
# What the file's M = [m-Xudot 0 0; 0 m-Yvdot m*xg-Yrdot; 0 m*xg-Yrdot Iz-Nrdot] and
# D = [-Xu 0 0; 0 -Yv -Yr; 0 -Yr -Nr] evaluate to (by hand: 23.8 * 0.0425 = 1.0115).
INITCS2_M = [[25.8, 0, 0], [0, 33.8, 1.0115], [0, 1.0115, 2.76]]
INITCS2_D = [[2.0, 0, 0], [0, 7.0, 0.1], [0, 0.1, 0.5]]

# TUD_RL tud_rl/envs/FossenCS2.py @ 0719757, CyberShipII.__init__ (Skjetne et al. 2004).
TUD_RL = {
    "m": 23.8, "I_z": 1.76, "x_g": 0.046, "X_u": -0.72253, "X_lulu": -1.32742,
    "X_uuu": -5.86643, "Y_v": -0.88965, "Y_lvlv": -36.47287, "X_dotu": -2.0, "Y_dotv": -10.0,
    "Y_dotr": -0.0, "N_dotv": -0.0, "N_dotr": -1.0, "Y_lrlv": -0.805, "Y_r": -7.250,
    "Y_lvlr": -0.845, "Y_lrlr": -3.450, "N_lrlv": 0.130, "N_r": -1.900, "N_lvlr": 0.080,
    "N_lrlr": -0.750, "N_lvlv": 3.95645, "N_v": 0.03130,
}  # fmt: skip

NAMES = ["cybership2-fu2021", "cybership2-mss-initcs2", "cybership2-skjetne2004"]
velocity = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3).map(np.array)


# ---------------------------------------------------------------------------
# The library against its sources
# ---------------------------------------------------------------------------


def test_library_names_sources_and_hull():
    assert list(LIBRARY) == NAMES
    assert set(NAMES) <= set(PARAMETER_SETS)
    for name in NAMES:
        e = library_entry(name)
        assert PARAMETER_SETS[name] is e.parameters
        assert e.hull is CYBERSHIP2_HULL
        assert e.source and e.notes and e.source_values
    assert PARAMETER_SETS["cybership2-fu2021"] is CYBERSHIP2_FU2021
    assert "736a3d1" in library_entry("cybership2-mss-initcs2").source
    assert "0719757" in SKJETNE.source and "10.4173/mic.2004.1.1" in SKJETNE.source
    with pytest.raises(ValueError, match="cybership2-skjetne2004"):
        library_entry("cybership3")


def test_initcs2_equals_the_mss_file():
    assert library_entry("cybership2-mss-initcs2").source_values == INITCS2_FILE
    np.testing.assert_allclose(mass_matrix(INITCS2), INITCS2_M, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(damping_matrix(INITCS2), INITCS2_D, rtol=1e-15, atol=1e-15)
    assert (INITCS2.mass, INITCS2.xg, INITCS2.coriolis) == (23.8, 0.0425, "full")
    assert not INITCS2.nonlinear_damping


def test_skjetne_mass_matrix_from_the_rigid_body_and_added_masses():
    np.testing.assert_allclose(
        mass_matrix(SKJETNE), [[25.8, 0, 0], [0, 33.8, 1.0948], [0, 1.0948, 2.76]], rtol=1e-14
    )
    t = TUD_RL
    assert (SKJETNE.mass, SKJETNE.xg) == (t["m"], t["x_g"])
    added = SKJETNE.added_masses()
    for key, src in (("Xudot", "X_dotu"), ("Yvdot", "Y_dotv"), ("Yrdot", "Y_dotr")):
        assert added[key] == pytest.approx(t[src], abs=1e-12)
    assert added["Nvdot"] == pytest.approx(t["N_dotv"], abs=1e-12)


def test_skjetne_damping_equals_the_implementation_that_cites_it():
    t, p = TUD_RL, SKJETNE
    linear = {"d11": -t["X_u"], "d22": -t["Y_v"], "d23": -t["Y_r"], "d32": -t["N_v"],
              "d33": -t["N_r"]}  # fmt: skip
    assert {k: getattr(p, k) for k in linear} == linear
    nonlinear = {"x_uu": "X_lulu", "x_uuu": "X_uuu", "y_vv": "Y_lvlv", "y_rv": "Y_lrlv",
                 "y_vr": "Y_lvlr", "y_rr": "Y_lrlr", "n_vv": "N_lvlv", "n_rv": "N_lrlv",
                 "n_vr": "N_lvlr", "n_rr": "N_lrlr"}  # fmt: skip
    assert {k: getattr(p, k) for k in NONLINEAR_DAMPING} == {k: t[v] for k, v in nonlinear.items()}


def test_the_differences_the_sources_show():
    diff = differences()
    assert diff["m23"] == {"cybership2-fu2021": 1.0115, "cybership2-mss-initcs2": 1.0115,
                           "cybership2-skjetne2004": pytest.approx(1.0948)}  # fmt: skip
    assert diff["d32"]["cybership2-fu2021"] == 0.0313  # as Fu et al. print it
    assert diff["d32"]["cybership2-skjetne2004"] == -0.0313  # -Nv
    assert diff["coriolis"]["cybership2-fu2021"] == "printed"
    assert "m11" not in diff and "m33" not in diff  # the same in all three
    assert set(differences(["cybership2-fu2021", "cybership2-fu2021"])) == set()


# ---------------------------------------------------------------------------
# Energy: C(nu) does no work, the damping's power, Fossen's 3-DOF identity
# ---------------------------------------------------------------------------


@given(nu=velocity)
def test_coriolis_does_no_work(nu):
    for p in PARAMETER_SETS.values():
        C = coriolis_matrix(p, nu)
        np.testing.assert_allclose(C + C.T, 0.0, atol=0)  # skew-symmetric
        assert abs(nu @ C @ nu) <= 1e-12 * (1 + nu @ nu) * np.abs(C).max()


@given(nu=velocity)
def test_full_coriolis_is_fossens_three_dof_form(nu):
    """C_RB + C_A for M = M^T depends on M only (the rigid-body and added parts sum to M)."""
    u, v, r = nu
    for p in (SKJETNE, INITCS2):
        expected = [
            [0, 0, -p.m22 * v - p.m23 * r],
            [0, 0, p.m11 * u],
            [p.m22 * v + p.m23 * r, -p.m11 * u, 0],
        ]
        full = rigid_body_coriolis_matrix(p, nu) + added_mass_coriolis_matrix(p, nu)
        np.testing.assert_allclose(full, expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(coriolis_matrix(p, nu), expected, rtol=1e-12, atol=1e-12)
        # the rigid-body part alone, as printed in the source (m = 23.8)
        np.testing.assert_allclose(
            rigid_body_coriolis_matrix(p, nu)[2],
            [23.8 * (p.xg * r + v), -23.8 * u, 0],
            rtol=1e-12,
            atol=1e-12,
        )


def _power_by_hand(nu):
    """nu^T D(nu) nu of Skjetne et al. 2004, from TUD_RL's numbers and _D_of_nu's formulas."""
    t = TUD_RL
    u, v, r = nu
    d11 = -t["X_u"] - t["X_lulu"] * abs(u) - t["X_uuu"] * u**2
    d22 = -t["Y_v"] - t["Y_lvlv"] * abs(v) - t["Y_lrlv"] * abs(r)
    d23 = -t["Y_r"] - t["Y_lvlr"] * abs(v) - t["Y_lrlr"] * abs(r)
    d32 = -t["N_v"] - t["N_lvlv"] * abs(v) - t["N_lrlv"] * abs(r)
    d33 = -t["N_r"] - t["N_lvlr"] * abs(v) - t["N_lrlr"] * abs(r)
    return d11 * u * u + d22 * v * v + (d23 + d32) * v * r + d33 * r * r


@given(
    u=st.floats(-3.0, 3.0),
    radius=st.floats(0.4, 1.5),
    angle=st.floats(0.0, 2 * math.pi),
)
def test_skjetne_damping_is_dissipative_above_its_threshold(u, radius, angle):
    """Surge damping takes power out at every speed; sway-yaw where sqrt(v^2 + r^2) >= 0.4
    (m/s, rad/s), up to 1.5."""
    v, r = radius * math.cos(angle), radius * math.sin(angle)
    nu = np.array([u, v, r])
    power = nu @ damping_matrix(SKJETNE, nu) @ nu
    assert power == pytest.approx(_power_by_hand(nu), rel=1e-12, abs=1e-12)
    assert power > 0
    # the compiled forces: C does no work, so their power is the damping's
    f = rigid_body_forces(model_vector(SKJETNE), u, v, r)
    assert np.dot(nu, f) == pytest.approx(power, rel=1e-9, abs=1e-9)


def test_linear_cybership_damping_feeds_energy_in_at_low_speed_and_is_reported():
    """(D + D^T)/2 of Table 1 has ((7.25 + 0.0313)/2)^2 = 13.25 > 0.8896 * 1.9 = 1.69: at
    v = 0.1, r = -0.05 the power is 0.8896e-2 - 7.2813 * 0.5e-2 + 1.9 * 0.25e-2 < 0."""
    nu = np.array([0.0, 0.1, -0.05])
    by_hand = 0.8896 * 0.01 + (7.25 + 0.0313) * 0.1 * -0.05 + 1.9 * 0.0025
    assert by_hand < 0
    assert nu @ damping_matrix(CYBERSHIP2_FU2021) @ nu == pytest.approx(by_hand, rel=1e-12)
    assert _power_by_hand([0.0, 0.03, -0.04]) < 0  # Skjetne's set too, below its threshold
    for p in (CYBERSHIP2_FU2021, SKJETNE):
        problem = damping_problem(p)
        assert problem is not None and "feeds energy in" in problem and "d22 d33" in problem
    assert damping_problem(INITCS2) is None  # 0.1^2 < 7 * 0.5
    assert damping_problem(SKJETNE, envelope=(2.0, 0.0, 0.0)) is None  # surge alone


# ---------------------------------------------------------------------------
# The compiled forces equal the NumPy matrices; the paper's arithmetic unchanged
# ---------------------------------------------------------------------------


@st.composite
def extended_params(draw):
    m11, m22, m33 = (draw(st.floats(1.0, 100.0)) for _ in range(3))
    m23 = draw(st.floats(-0.9, 0.9)) * math.sqrt(m22 * m33)
    mass = draw(st.floats(0.1, 1.0)) * min(m11, m22)
    nonlinear = {n: draw(st.floats(-50.0, 50.0)) for n in NONLINEAR_DAMPING}
    lin = [draw(st.floats(-10.0, 10.0)) for _ in range(5)]
    return VesselParameters(
        m11, m22, m33, m23, m23, *lin,
        coriolis=draw(st.sampled_from(["printed", "full"])), mass=mass,
        xg=draw(st.floats(-0.5, 0.5)), **nonlinear,
    )  # fmt: skip


@settings(max_examples=200)
@given(p=extended_params(), nu=velocity)
def test_compiled_forces_equal_the_matrices(p, nu):
    m = model_vector(p)
    assert m.shape == (MODEL_SIZE,) and m[EXTENDED] == float(p.extended)
    expected = (coriolis_matrix(p, nu) + damping_matrix(p, nu)) @ nu
    scale = (np.abs(mass_matrix(p)).max() + 200) * 10
    np.testing.assert_allclose(rigid_body_forces(m, *nu), expected, rtol=0, atol=1e-12 * scale)


@given(nu=velocity)
def test_library_sets_compiled_forces_equal_the_matrices(nu):
    for p in PARAMETER_SETS.values():
        f = rigid_body_forces(model_vector(p), *nu)
        expected = (coriolis_matrix(p, nu) + damping_matrix(p, nu)) @ nu
        np.testing.assert_allclose(f, expected, rtol=1e-12, atol=1e-12)


@given(nu=velocity, scale=st.floats(0.5, 2.0))
def test_paper_model_keeps_its_arithmetic_bit_for_bit(nu, scale):
    p = CYBERSHIP2_FU2021.scaled(scale)
    m = model_vector(p)
    assert m[EXTENDED] == 0.0 and not np.any(m[16:])
    u, v, r = (float(x) for x in nu)
    printed = (
        -m[1] * v * r + m[5] * u,
        m[0] * u * r + m[6] * v + m[8] * r,
        (m[1] - m[0]) * u * v + m[9] * v + m[7] * r,
    )
    assert rigid_body_forces(m, u, v, r) == printed  # exactly
    np.testing.assert_array_equal(m[:16], model_vector(p)[:16])


# ---------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------

_FU = CYBERSHIP2_FU2021.coefficients()


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"coriolis": "fossen"}, "coriolis must be one of 'printed', 'full'"),
        ({"coriolis": "full"}, "needs the rigid-body mass: give mass"),
        ({"coriolis": "full", "mass": 30.0}, "mass = 30 kg exceeds m11"),
        ({"mass": -1.0}, "mass .* must be >= 0"),
        ({"x_uu": math.nan}, "x_uu must be finite"),
        ({"n_rr": "1"}, "n_rr must be a number"),
        ({"xg": math.inf}, "xg must be finite"),
    ],
)
def test_invalid_extended_parameters_name_the_field(change, match):
    with pytest.raises(ValueError, match=match):
        VesselParameters(**{**_FU, **change})


def test_from_derivatives_rejects_unknown_coefficients():
    with pytest.raises(ValueError, match="unknown damping coefficient.*x_vv"):
        VesselParameters.from_derivatives(
            mass=1, iz=1, xg=0, xudot=0, yvdot=0, yrdot=0, nvdot=0, nrdot=0, xu=0, yv=0, yr=0,
            nv=0, nr=0, x_vv=1.0,
        )  # fmt: skip


def test_scaled_keeps_xg_and_the_form():
    p = SKJETNE.scaled(1.05)
    assert p.xg == SKJETNE.xg and p.coriolis == "full"
    assert p.mass == pytest.approx(23.8 * 1.05) and p.y_vv == pytest.approx(-36.47287 * 1.05)
    assert p.m23 == pytest.approx(p.mass * p.xg - 1.05 * SKJETNE.added_masses()["Yrdot"])


def test_table_round_trips_through_a_scenario_file(tmp_path):
    """A set given as a table in a scenario file is the set (coriolis and all)."""
    from shoal.scenario.files import load_scenario

    rows = "\n".join(f"{k} = {v!r}" for k, v in SKJETNE.table().items()).replace("'", '"')
    path = tmp_path / "s.toml"
    path.write_text(
        'name = "t"\n[path]\nstart = [0, 0, 0]\n[[path.segments]]\ntype = "line"\nlength = 10\n'
        + "[[vessels]]\neta0 = [0, 0, 0]\noffset = [0, 0, 0]\n[vessels.plant]\n"
        + rows
        + "\n"
    )
    sc = load_scenario(path)
    plant = sc.vessels[0].plant
    assert {k: getattr(plant, k) for k in SKJETNE.table()} == SKJETNE.table()
    bad = path.read_text().replace("mass = 23.8", "mass = 0.0")
    path.write_text(bad)
    with pytest.raises(ValueError, match=r"vessels\.1\.plant.*needs the rigid-body mass"):
        load_scenario(path)


# ---------------------------------------------------------------------------
# Free decay of an uncontrolled vessel through shoal.simulate
# ---------------------------------------------------------------------------


@shoal.kernel
def _zero_control(p, m, t, meas, ref, theta_hat, out):
    for k in range(6):
        out[k] = 0.0


class _NoControl(Controller):
    """tau = 0: the vessel coasts."""

    name = "coast"
    n_parameters = 0

    def parameters(self):
        return np.zeros(0)

    def kernel(self):
        return _zero_control


def _coast(p, nu0, t_end, dt=0.01):
    run = Run(
        nominal=[CYBERSHIP2_FU2021],
        plant=[p],
        eta0=np.zeros((1, 3)),
        nu0=np.array([nu0], dtype=float),
        offsets=np.zeros((1, 3)),
        path=straight_line(length=1000.0),
        tau_max=np.full(3, 1e9),
        observer=NoObserver(),
        controller=_NoControl(),
        disturbance=DisturbanceModel(),
    )
    opts = SimulationOptions(dt=dt, t_end=t_end, record_interval=0.1, transient=0.0)
    res = simulate(run, opts)
    assert not res.diverged.any()
    return res.time, res.channel("eta")[0, :, 0], res.channel("nu")[0, :, 0]


@pytest.mark.parametrize("name", ["cybership2-fu2021", "cybership2-mss-initcs2"])
def test_linear_surge_decay_is_the_exponential(name):
    p = PARAMETER_SETS[name]
    t, eta, nu = _coast(p, [1.0, 0.0, 0.0], 20.0)
    k = p.d11 / p.m11
    np.testing.assert_allclose(nu[:, 0], np.exp(-k * t), rtol=0, atol=1e-10)
    np.testing.assert_allclose(eta[:, 0], (1 - np.exp(-k * t)) / k, rtol=0, atol=1e-9)
    np.testing.assert_allclose(nu[:, 1:], 0.0, atol=0)


def _skjetne_rhs(_t, y):
    """Skjetne et al. 2004 in 3 DOF, from TUD_RL's numbers: M nu_dot = -(C_RB + C_A + D) nu."""
    s = TUD_RL
    m, xg = s["m"], s["x_g"]
    M = np.array(
        [[m - s["X_dotu"], 0, 0], [0, m - s["Y_dotv"], m * xg - s["Y_dotr"]],
         [0, m * xg - s["N_dotv"], s["I_z"] - s["N_dotr"]]]
    )  # fmt: skip
    psi, (u, v, r) = y[2], y[3:]
    c_rb = np.array([[0, 0, -m * (xg * r + v)], [0, 0, m * u], [m * (xg * r + v), -m * u, 0]])
    a13 = s["Y_dotv"] * v + 0.5 * (s["N_dotv"] + s["Y_dotr"]) * r
    c_a = np.array([[0, 0, a13], [0, 0, -s["X_dotu"] * u], [-a13, s["X_dotu"] * u, 0]])
    d = np.array(
        [[-s["X_u"] - s["X_lulu"] * abs(u) - s["X_uuu"] * u * u, 0, 0],
         [0, -s["Y_v"] - s["Y_lvlv"] * abs(v) - s["Y_lrlv"] * abs(r),
          -s["Y_r"] - s["Y_lvlr"] * abs(v) - s["Y_lrlr"] * abs(r)],
         [0, -s["N_v"] - s["N_lvlv"] * abs(v) - s["N_lrlv"] * abs(r),
          -s["N_r"] - s["N_lvlr"] * abs(v) - s["N_lrlr"] * abs(r)]]
    )  # fmt: skip
    nu = y[3:]
    nu_dot = np.linalg.solve(M, -(c_rb + c_a + d) @ nu)
    c, sn = math.cos(psi), math.sin(psi)
    return [c * u - sn * v, sn * u + c * v, r, *nu_dot]


def test_skjetne_free_decay_matches_an_independent_model():
    nu0 = [1.2, -0.3, 0.4]
    t, eta, nu = _coast(SKJETNE, nu0, 15.0)
    ref = solve_ivp(
        _skjetne_rhs, (0.0, t[-1]), [0, 0, 0, *nu0], t_eval=t, method="DOP853",
        rtol=1e-12, atol=1e-13,
    )  # fmt: skip
    assert ref.success
    np.testing.assert_allclose(nu, ref.y[3:].T, rtol=0, atol=1e-8)
    np.testing.assert_allclose(eta, ref.y[:3].T, rtol=0, atol=1e-8)
    assert abs(nu[-1]).max() < 0.1 * abs(nu[0]).max()  # it does decay
    # and it is not the paper's model: the printed C and linear D coast elsewhere
    _, _, nu_fu = _coast(CYBERSHIP2_FU2021, nu0, 15.0)
    assert np.abs(nu_fu - nu).max() > 0.05


# ---------------------------------------------------------------------------
# shoal show vessels / vessel NAME
# ---------------------------------------------------------------------------


def _cli(*args):
    from shoal.cli.main import app

    return CliRunner().invoke(app, list(args), catch_exceptions=False)


def test_show_vessels_lists_every_set_and_marks_differences(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path))
    res = _cli("show", "vessels")
    assert res.exit_code == 0, res.output
    out = res.output
    for name in NAMES:
        assert name in out
    rows = {line.split("│")[1].strip(): line for line in out.splitlines() if line.count("│") > 5}
    assert rows["m23"].rstrip().endswith("* │")  # 1.0115 vs 1.0948
    assert "1.0948" in rows["m23"] and "1.0115" in rows["m23"]
    assert not rows["m11"].rstrip().endswith("* │")  # 25.8 in all three
    assert "-0.0313" in rows["d32"] and " 0.0313" in rows["d32"]
    assert "initCS2.m" in out and "10.4173/mic.2004.1.1" in out
    assert "NOT dissipative" in out


def test_show_vessel_gives_provenance_and_hull(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path))
    res = _cli("show", "vessel", "cybership2-skjetne2004")
    assert res.exit_code == 0, res.output
    out = " ".join(res.output.split())
    assert "M = [25.8, 0, 0; 0, 33.8, 1.0948; 0, 1.0948, 2.76]" in out
    assert "C(nu) = C_RB(nu) + C_A(nu), m = 23.8 kg, xg = 0.046 m" in out
    assert "Y|v|v = -36.4729" in out and "hull: length = 1.255" in out
    assert "d32 = -Nv = -0.0313" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("show", "vessel", "[red]x"), "no vessel parameter set named '[red]x'"),
        (("show", "vessel"), "needs a name"),
        (("show", "vessels", "extra"), "takes no name"),
        (("show", "paper", "cybership2-fu2021"), "shoal show vessel NAME"),
    ],
)
def test_show_vessel_bad_input_exits_2(args, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path))
    res = _cli(*args)
    assert res.exit_code == 2
    assert message in " ".join(res.output.split())


def test_show_scenario_still_works(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path))
    res = _cli("show", "paper")
    assert res.exit_code == 0
    assert 'parameters = "cybership2-fu2021"' in res.output


def test_a_sweep_scales_a_named_sets_nonlinear_damping(tmp_path):
    """A sweep path into a library set expands it to its table, the extended fields kept."""
    from shoal.study.sweep import load_sweep

    (tmp_path / "s.toml").write_text(
        'name = "s"\n[path]\nstart = [0, 0, 0]\n[[path.segments]]\ntype = "line"\nlength = 10\n'
        '[fleet]\nparameters = "cybership2-skjetne2004"\nplant_scale = 1.0\n'
        "[[vessels]]\neta0 = [0, 0, 0]\noffset = [0, 0, 0]\n"
    )
    (tmp_path / "w.toml").write_text(
        'name = "w"\nscenario = "s.toml"\n[[parameters]]\npath = "vessels.*.plant.y_vv"\n'
        'operation = "scale"\nvalues = [1.0, 1.5]\n'
    )
    sw = load_sweep(tmp_path / "w.toml", check_cases=False)
    a, b = (sw.scenario(i).vessels[0].plant for i in range(2))
    assert a == dataclasses.replace(SKJETNE, source=a.source)
    assert b.y_vv == pytest.approx(1.5 * SKJETNE.y_vv) and b.coriolis == "full"
    assert b.mass == SKJETNE.mass and b.n_rr == SKJETNE.n_rr

"""Validation rules tested where they must fail: each rule of the scenario loader that the
other files test only on one level (fleet or vessel) or only where it passes.

A rule removed for one vessel (plant and plant_scale together) went unnoticed before:
here each rule that is applied per vessel is also broken per vessel, and each bound is
tested on both sides.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shoal.scenario.bundled import bundled_path
from shoal.scenario.files import parse_scenario
from shoal.scenario.schema import ScenarioFileError

PAPER = bundled_path("paper").read_text(encoding="utf-8")
SYMMETRIC = (
    "{ m11 = 25.8, m22 = 33.8, m33 = 2.76, m23 = 1.0115, m32 = 1.0115, d11 = 0.72, "
    "d22 = 0.8896, d33 = 1.9, d23 = 7.25, d32 = 0.0313 }"
)
ASYMMETRIC = SYMMETRIC.replace("m23 = 1.0115, m32 = 1.0115", "m23 = 1.2, m32 = 0.8")
INDEFINITE = SYMMETRIC.replace("m23 = 1.0115, m32 = 1.0115", "m23 = 40, m32 = 0")


def _edit(text: str, old: str, new: str, count: int = 1) -> str:
    assert text.count(old) >= count, old
    return text.replace(old, new, count)


def _vessel(n: int, extra: str, text: str = PAPER) -> str:
    """The paper with lines added to its n-th [[vessels]] table (1-based)."""
    parts = text.split("[[vessels]]\n")
    parts[n] = extra + "\n" + parts[n]
    return "[[vessels]]\n".join(parts)


def _problems(text: str, overrides=None) -> list[tuple[str, str]]:
    with pytest.raises(ScenarioFileError) as info:
        parse_scenario(text, "t.toml", overrides=overrides)
    return info.value.problems


P = PAPER
MUST_FAIL = [
    # (rule, file text, overrides, field named, words in the message)
    ("plant and plant_scale on one vessel", _vessel(2, 'plant = "cybership2-fu2021"\n'
                                                      "plant_scale = 1.1"), None,
     "vessels.2.plant", "not both"),
    ("plant and plant_scale on the last vessel", _vessel(3, 'plant = "cybership2-fu2021"\n'
                                                         "plant_scale = 1.1"), None,
     "vessels.3.plant", "not both"),
    ("asymmetric nominal parameters of one vessel", _vessel(2, f"parameters = {ASYMMETRIC}"),
     None, "vessels.2.parameters", "not symmetric"),
    ("indefinite plant of one vessel", _vessel(1, f"plant = {INDEFINITE}"), None,
     "vessels.1.plant", "not positive definite"),
    ("unknown parameter set of one vessel", _vessel(3, 'parameters = "cybership9"'), None,
     "vessels.3.parameters", "unknown parameter set"),
    ("plant scale of one vessel that underflows", _vessel(2, "plant_scale = 1e-300"), None,
     "vessels.2.plant_scale", "not a vessel"),
    ("a vessel without an offset", _edit(P, "offset = [0.0, -5.0, 0.0]\n", ""), None,
     "vessels.2.offset", "required"),
    ("one offset too few in formation.offsets",
     _edit(_edit(_edit(_edit(P, "offset = [0.0, 0.0, 0.0]\n", ""), "offset = [0.0, -5.0, 0.0]\n",
                       ""), "offset = [0.0, 5.0, 0.0]\n", ""),
           "[eso]", "[formation]\noffsets = [[0, 0, 0], [0, -5, 0]]\n\n[eso]"),
     None, "formation.offsets", "one offset per vessel"),
    ("offsets closer than min_separation (not on one spot)",
     _edit(P, "offset = [0.0, 5.0, 0.0]", "offset = [0.0, -4.5, 0.0]"),
     {"formation.min_separation": 1.0}, "vessels.3.offset", "0.5 m apart"),
    ("starts closer than min_separation", _edit(P, "eta0 = [-20.0, 60.0", "eta0 = [-15.2, 40.0"),
     {"formation.min_separation": 1.0}, "vessels.3.eta0", "same spot as vessel 2"),
    ("records too large to hold", P,
     {"simulation.record_interval": 0.01, "simulation.t_end": 1e5},
     "simulation.record_interval", "GiB"),
    ("w above p on the last axis only", P, {"sc.w": [0.59, 0.59, 0.7]}, "sc.w", "below sc.p"),
    ("duplicate scheme names", _edit(P, '"HGO", "none"]', '"HGO", "SC-ESO"]'), None,
     "schemes.4", "duplicate scheme name"),
    ("a gap just above the tolerance",
     _edit(P, 'start = [125.6637, 10.0, "-pi"]', 'start = [125.6637, 10.02, "-pi"]'), None,
     "path.segments.3.start", "a path with a gap"),
    ("a kink just above the tolerance",
     _edit(P, 'start = [125.6637, 10.0, "-pi"]', 'start = [125.6637, 10.0, -3.1]'), None,
     "path.segments.3.start", "kink"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("text", "overrides", "field", "words"),
    [r[1:] for r in MUST_FAIL],
    ids=[r[0] for r in MUST_FAIL],
)
def test_rule_must_fail(text, overrides, field, words):
    problems = _problems(text, overrides)
    fields = [f for f, _ in problems]
    assert field in fields, problems
    message = dict(problems)[field]
    assert words in message, message


PASSES = [
    # the other side of a bound: each of these loads
    ("gap within the tolerance", _edit(P, 'start = [125.6637, 10.0, "-pi"]',
                                       'start = [125.6637, 10.005, "-pi"]'), None),
    ("kink within the tolerance", _edit(P, 'start = [125.6637, 10.0, "-pi"]',
                                        'start = [125.6637, 10.0, "-3.14159"]'), None),
    ("asymmetric plant of one vessel", _vessel(2, f"plant = {ASYMMETRIC}"), None),
    ("plant of one vessel beside the fleet's plant_scale", _vessel(2, f"plant = {SYMMETRIC}"),
     None),
    ("offsets exactly min_separation apart",
     _edit(P, "offset = [0.0, 5.0, 0.0]", "offset = [0.0, -4.0, 0.0]"),
     {"formation.min_separation": 1.0}),
]  # fmt: skip


@pytest.mark.parametrize(("text", "overrides"), [r[1:] for r in PASSES], ids=[r[0] for r in PASSES])
def test_other_side_of_the_rule_loads(text, overrides):
    parse_scenario(text, "t.toml", overrides=overrides)


def test_vessel_plant_wins_over_fleet_plant_scale():
    scen = parse_scenario(_vessel(2, f"plant = {SYMMETRIC}"), "t.toml")
    scales = [v.plant.m11 / v.nominal.m11 for v in scen.vessels]
    assert scales == pytest.approx([1.05, 1.0, 1.05], rel=1e-12)
    scen = parse_scenario(_vessel(3, "plant_scale = 0.9"), "t.toml")
    assert [v.plant.m11 / v.nominal.m11 for v in scen.vessels] == pytest.approx([1.05, 1.05, 0.9])


# ---------------------------------------------------------------------------
# defaults: a file that gives only what the paper's scenario must is the paper's scenario
# ---------------------------------------------------------------------------

MINIMAL = """
name = "minimal"
[simulation]
t_end = "100 pi"
[fleet]
plant_scale = 1.05
[path]
start = [0.0, 50.0, 0.0]
[[path.segments]]
type = "line"
length = "40 pi"
[[path.segments]]
type = "arc"
radius = 20.0
angle = "-pi"
[[path.segments]]
type = "line"
length = "40 pi"
[[vessels]]
eta0 = [-10.0, 46.0, "1 deg"]
offset = [0.0, 0.0, 0.0]
[[vessels]]
eta0 = [-15.0, 40.0, "1 deg"]
offset = [0.0, -5.0, 0.0]
[[vessels]]
eta0 = [-20.0, 60.0, "1 deg"]
offset = [0.0, 5.0, 0.0]
"""


def test_file_defaults_are_the_python_defaults():
    # every default of the file format (schemes, gains, limits, thresholds, divergence
    # criteria, ...) is the Python API's, which are the paper's where it gives them
    import shoal
    from shoal.scenario.definition import describe_scenario

    ours = describe_scenario(parse_scenario(MINIMAL, "minimal.toml"))
    preset = describe_scenario(shoal.paper_scenario())
    for key in ("name", "description", "reference"):
        ours.pop(key), preset.pop(key)
    assert ours == preset


# ---------------------------------------------------------------------------
# more rules, both sides
# ---------------------------------------------------------------------------


def test_problem_count_is_in_words():
    one = _problems(P, {"hgo.gain": -1.0})
    two = _problems(P, {"hgo.gain": -1.0, "eso.bandwidth": -1.0})
    assert len(one) == 1 and len(two) == 2
    with pytest.raises(ScenarioFileError) as info:
        parse_scenario(P, "t.toml", overrides={"hgo.gain": -1.0})
    assert str(info.value).startswith("t.toml: 1 problem\n")
    with pytest.raises(ScenarioFileError) as info:
        parse_scenario(P, "t.toml", overrides={"hgo.gain": -1.0, "eso.bandwidth": -1.0})
    assert str(info.value).startswith("t.toml: 2 problems\n")


OWN_REFERENCE = """
[reference]
title = "Lab trial 12"
schemes = ["SC-ESO", "ESO"]
rows = [{ signal = "y", vessel = 2, method = "IAE", values = VALUES }]
"""


def _own_reference(values: str) -> str:
    return P.split("[reference]")[0] + OWN_REFERENCE.replace("VALUES", values)


def test_reference_rows_need_one_value_per_scheme():
    parse_scenario(_own_reference("[1.5, 2.5]"), "t.toml")
    fields = [f for f, _ in _problems(_own_reference("[1.5, 2.5, 3.5]"))]
    assert fields == ["reference.rows.1.values"]
    fields = [f for f, _ in _problems(_own_reference("[1.5]"))]
    assert fields == ["reference.rows.1.values"]


def test_nominal_symmetry_has_a_rounding_tolerance():
    # a symmetric matrix written with rounding (1e-12 relative) is symmetric; 1e-6 is not
    near = SYMMETRIC.replace("m32 = 1.0115", "m32 = 1.011500000001")
    parse_scenario(_vessel(2, f"parameters = {near}"), "t.toml")
    off = SYMMETRIC.replace("m32 = 1.0115", "m32 = 1.0116")
    assert [f for f, _ in _problems(_vessel(2, f"parameters = {off}"))] == ["vessels.2.parameters"]


def test_path_start_bounds_in_python():
    from shoal.guidance.path import MAX_LENGTH, MAX_TURN, Line
    from shoal.guidance.path import Path as LeaderPath

    LeaderPath(start=(MAX_LENGTH, -MAX_LENGTH, MAX_TURN), segments=(Line(1.0),))
    for start in ((0.0, 0.0, 1.01 * MAX_TURN), (0.0, 2 * MAX_LENGTH, 0.0), (0.0, 0.0)):
        with pytest.raises(ValueError, match="path start"):
            LeaderPath(start=start, segments=(Line(1.0),))


@pytest.mark.parametrize("name", ["g", "d", "sine_amplitude", "sine_omega", "sine_phase"])
@pytest.mark.parametrize("delta", [(1, 0), (-1, 0), (0, 1), (0, -1)])
def test_disturbance_arrays_of_another_shape_are_refused(name, delta):
    from shoal.model.disturbances import N_MONO, N_SINE, DisturbanceModel

    shape = (3, N_MONO) if name in ("g", "d") else (3, N_SINE)
    bad = (shape[0] + delta[0], shape[1] + delta[1])
    DisturbanceModel(**{name: np.zeros(shape)})
    with pytest.raises(ValueError, match=f"DisturbanceModel.{name} must have shape"):
        DisturbanceModel(**{name: np.zeros(bad)})


def test_record_interval_tolerance_holds_where_the_quotient_overflows():
    # dt = m 2^-1074 (subnormal): record_interval / dt overflows and is compared exactly.
    # Within 1e-6 of a whole multiple is a multiple there too; 0.22 off is not.
    from shoal.engine.options import SimulationOptions

    m, s = 1048573, 1040
    dt = m * 2.0**-1074
    near = pow(2, -s, m) * 2.0 ** (s - 1074)  # 1/m (9.5e-7) above a whole multiple of dt
    far = (pow(2, -s, m) + 2) * 2.0 ** (s - 1074)  # 0.22 off
    assert math.isinf(near / dt)
    with pytest.raises(ValueError, match=r"^t_end / dt = .* steps"):
        SimulationOptions(dt=dt, t_end=1.0, record_interval=near)
    with pytest.raises(ValueError, match="must be a whole multiple of dt"):
        SimulationOptions(dt=dt, t_end=1.0, record_interval=far)

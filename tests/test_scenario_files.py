"""Scenario files: the bundled ones validate, run and form up; bad input names its field.

paper.toml must resolve to exactly ``shoal.paper_scenario()`` (same resolved
description, same numbers); every class of bad input in the table below must
be rejected with a :class:`ScenarioFileError` naming the file and the field;
and generated malformed files must never raise anything else.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shoal
from shoal.engine.progress import simulate_chunked
from shoal.scenario.bundled import bundled_path, bundled_scenarios
from shoal.scenario.definition import describe_scenario
from shoal.scenario.files import load_scenario, parse_scenario, read_spec, resolve
from shoal.scenario.schema import ScenarioFileError, parse_quantity
from shoal.scenario.toml import dump_spec, to_toml

REPO = Path(__file__).resolve().parent.parent
BUNDLED = ("circle", "paper", "wedge5", "zigzag")
PAPER_TEXT = (REPO / "scenarios" / "paper.toml").read_text()
PAPER_DATA = tomllib.loads(PAPER_TEXT)


def test_bundled_scenarios_are_the_repository_folder():
    files = bundled_scenarios()
    assert set(BUNDLED) <= set(files)
    # one copy only: the installed package data is the scenarios/ folder itself
    for name in BUNDLED:
        assert files[name].resolve() == (REPO / "scenarios" / f"{name}.toml").resolve()


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenario_validates_and_round_trips(name):
    spec = read_spec(bundled_path(name))
    scenario = resolve(spec, name)
    assert scenario.name == name
    # `shoal show` output is a file that resolves to the same scenario
    again = resolve(read_spec("shown.toml", text=dump_spec(spec)), "shown.toml")
    assert describe_scenario(again) == describe_scenario(scenario)


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenario_runs_briefly(name):
    scenario = load_scenario(name, {"simulation.t_end": 10.0, "simulation.record_interval": 1.0})
    result = shoal.run_scenario(scenario)
    assert not result.diverged.any()
    assert len(result.runs) == len(scenario.schemes)
    assert result.records.shape[1] == 11


@pytest.mark.parametrize("name", ["circle", "zigzag", "wedge5"])
def test_bundled_scenario_forms_up_within_the_limits(name):
    """SC-ESO over the whole path: every vessel in formation by 120 s, forces within limits."""
    scenario = load_scenario(name, {"schemes": ["SC-ESO"], "simulation.record_interval": 0})
    result = shoal.run_scenario(scenario)
    mt = shoal.metrics_table(result)
    assert not result.diverged.any()
    assert (mt["time_to_formation"] < 120).all(), mt["time_to_formation"].tolist()
    for ch in "uvr":
        assert (mt[f"peak_tau_{ch}"] <= mt[f"tau_max_{ch}"] + 1e-12).all()
        assert (mt[f"saturated_fraction_{ch}"] < 0.02).all()
    assert (mt["min_distance"] > 2.0).all()


def test_paper_toml_resolves_to_the_preset():
    from_file = load_scenario(REPO / "scenarios" / "paper.toml")
    preset = shoal.paper_scenario()
    assert describe_scenario(from_file) == describe_scenario(preset)
    assert from_file.options == preset.options
    assert from_file.path == preset.path
    assert from_file.vessels == preset.vessels
    assert from_file.schemes == preset.schemes
    assert from_file.choices == preset.choices


def test_paper_toml_gives_the_preset_numbers():
    """The full 100 pi s paper run from the file equals the preset, bit for bit."""
    a = shoal.run_scenario(load_scenario("paper"))
    b = shoal.run_scenario(shoal.paper_scenario())
    assert np.array_equal(a.records, b.records, equal_nan=True)
    assert np.array_equal(a.accumulators, b.accumulators, equal_nan=True)
    assert shoal.table3(a).equals(shoal.table3(b))


def test_chunked_simulation_equals_one_batch():
    scenario = load_scenario("paper", {"simulation.t_end": 30.0})
    calls = []
    a = simulate_chunked(scenario.runs(), scenario.options, lambda d, n: calls.append((d, n)))
    b = shoal.simulate(scenario.runs(), scenario.options)
    assert calls[-1] == (4, 4) and len(calls) >= 2
    assert np.array_equal(a.records, b.records, equal_nan=True)
    assert np.array_equal(a.accumulators, b.accumulators, equal_nan=True)
    assert [r.label for r in a.runs] == [r.label for r in b.runs]


def test_overrides_match_the_preset_options():
    sc = load_scenario("paper", {"fleet.tau_max": [5, 5, 2.5], "baseline": "hard-clip"})
    preset = shoal.paper_scenario(tau_max=(5, 5, 2.5), baseline="hard-clip")
    assert describe_scenario(sc) == describe_scenario(preset)


@pytest.mark.parametrize(
    ("text", "value"),
    [("40 pi", 40 * math.pi), ("-pi", -math.pi), ("pi/2", math.pi / 2), ("1 deg", math.radians(1)),
     ("2.5", 2.5), ("-60 deg", -math.radians(60)), ("1e3", 1000.0), ("100*pi", 100 * math.pi)],
)  # fmt: skip
def test_quantities(text, value):
    assert parse_quantity(text) == value


def _edit(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


P = PAPER_TEXT
BAD_INPUTS = [
    # (case, file text, field named, words expected in the message)
    ("wrong type", _edit(P, "radius = 20.0", 'radius = "twenty"'), "path.segments.2.radius",
     "expected a number"),
    ("unknown key", _edit(P, "gain = 3.0", "gian = 3.0"), "hgo.gian", "did you mean 'gain'"),
    ("unknown top-level key", "colour = 'red'\n" + P, "colour", "unknown key"),
    ("missing field", _edit(P, 'eta0 = [-15.0, 40.0, "1 deg"]\n', ""), "vessels.2.eta0",
     "required"),
    ("missing path", P.split("[path]")[0] + "# Table 1 for" + P.split("# Table 1 for")[1], "path",
     "required"),
    ("negative mass", _edit(P, 'parameters = "cybership2-fu2021"',
                            "parameters = { m11 = -25.8, m22 = 33.8, m33 = 2.76, m23 = 1.0115, "
                            "m32 = 1.0115, d11 = 0.72, d22 = 0.8896, d33 = 1.9, d23 = 7.25, "
                            "d32 = 0.0313 }"), "fleet.parameters.m11", "> 0"),
    ("singular mass matrix", _edit(P, 'parameters = "cybership2-fu2021"',
                                   "parameters = { m11 = 25.8, m22 = 1.0, m33 = 1.0, m23 = 2.0, "
                                   "m32 = 2.0, d11 = 0.72, d22 = 0.8896, d33 = 1.9, d23 = 7.25, "
                                   "d32 = 0.0313 }"), "fleet.parameters", "invertible"),
    ("unknown parameter set", _edit(P, '"cybership2-fu2021"', '"cybership3"'),
     "fleet.parameters", "cybership2-fu2021"),
    ("w >= p", _edit(P, "w = 0.59", "w = 0.6"), "sc.w", "below sc.p"),
    ("zero step", _edit(P, "dt = 0.01 ", "dt = 0.0 "), "simulation.dt", "> 0"),
    ("negative step", _edit(P, "dt = 0.01 ", "dt = -0.01 "), "simulation.dt", "> 0"),
    ("record interval not a multiple",
     _edit(P, "record_interval = 0.05", "record_interval = 0.033"), "simulation.record_interval",
     "multiple"),
    ("too many steps", _edit(P, "dt = 0.01 ", "dt = 1e-7 "), "simulation.dt", "steps"),
    ("path with a gap", _edit(P, 'start = [125.6637, 10.0, "-pi"]', 'start = [120.0, 10.0, "-pi"]'),
     "path.segments.3.start", "a path with a gap"),
    ("path with a kink", _edit(P, 'start = [125.6637, 10.0, "-pi"]', "start = [125.6637, 10.0, 0]"),
     "path.segments.3.start", "kink"),
    ("unknown segment type", _edit(P, 'type = "arc"', 'type = "spline"'), "path.segments.2",
     "type = 'line'"),
    ("zero arc angle", _edit(P, 'angle = "-pi"', "angle = 0"), "path.segments.2.angle", "non-zero"),
    ("two vessels on one spot", _edit(P, "offset = [0.0, 5.0, 0.0]", "offset = [0.0, -5.0, 0.0]"),
     "vessels.3.offset", "same spot as vessel 2"),
    ("two vessels start on one spot", _edit(P, "eta0 = [-20.0, 60.0", "eta0 = [-15.0, 40.0"),
     "vessels.3.eta0", "same spot"),
    ("offset twice", _edit(P, "[eso]", "[formation]\noffsets = [[0, 0, 0], [0, -5, 0], [0, 5, 0]]"
                           "\n\n[eso]"), "vessels.1.offset", "formation.offsets"),
    ("negative limit", _edit(P, "tau_max = [10.0, 10.0, 5.0]", "tau_max = [10.0, -10.0, 5.0]"),
     "fleet.tau_max.2", "> 0"),
    ("vector too short", _edit(P, "k = [0.65, 1.0, 1.2]", "k = [0.65, 1.0]"), "controller.k",
     "3 values"),
    ("boolean for a number", _edit(P, "speed = 1.0", "speed = true"), "path.speed", "boolean"),
    ("infinite number", _edit(P, "speed = 1.0", "speed = inf"), "path.speed", "finite"),
    ("unknown scheme", _edit(P, '"HGO", "none"]', '"HGO", "LQR"]'), "schemes.4", "'SC-ESO'"),
    ("duplicate scheme", _edit(P, '"HGO", "none"]', '"HGO", "ESO"]'), "schemes.4", "duplicate"),
    ("bad baseline", _edit(P, 'baseline = "literal"', 'baseline = "loose"'), "baseline",
     "'hard-clip'"),
    ("beta out of range", _edit(P, "beta = 0.5", "beta = 1.5"), "eso.beta", "< 1"),
    ("bad gains", _edit(P, 'gains = "bandwidth"', 'gains = "fast"'), "eso.gains", "'printed'"),
    ("unknown monomial", _edit(P, 'disturbance = "paper"', 'disturbance = { tau_g = { surge = '
                               '{ "w^3" = 1.0 } } }'), "fleet.disturbance.tau_g.surge.w^3",
     "unknown monomial"),
    ("plant twice",
     _edit(P, "plant_scale = 1.05", 'plant_scale = 1.05\nplant = "cybership2-fu2021"'),
     "fleet.plant", "not both"),
    ("bad name", _edit(P, 'name = "paper"', 'name = "my paper/run"'), "name", "folder-safe"),
    ("not TOML", _edit(P, "[hgo]", "[hgo"), "(toml)", "not valid TOML"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("case", "text", "field", "words"), BAD_INPUTS, ids=[c[0] for c in BAD_INPUTS]
)
def test_bad_input_names_file_and_field(case, text, field, words):
    with pytest.raises(ScenarioFileError) as info:
        parse_scenario(text, source="my-scenario.toml")
    err = info.value
    assert err.source == "my-scenario.toml"
    assert str(err).startswith("my-scenario.toml:")
    assert field in err.fields, (case, err.problems)
    message = dict(err.problems)[field]
    assert words in message, (case, message)


def test_every_problem_is_reported_at_once():
    text = _edit(_edit(P, "w = 0.59", "w = 0.7"), "dt = 0.01 ", "dt = -1 ")
    text = _edit(text, "gain = 3.0", "gian = 3.0")
    with pytest.raises(ScenarioFileError) as info:
        parse_scenario(text)
    assert {"simulation.dt", "hgo.gian"} <= set(info.value.fields)


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(ScenarioFileError, match="no such file"):
        load_scenario(tmp_path / "absent.toml")
    with pytest.raises(ScenarioFileError, match="bundled"):
        load_scenario("no-such-scenario")


def test_explicit_disturbance_terms_equal_the_preset():
    """wedge5's fleet disturbance is Eq. 36-37 term by term with doubled sinusoids."""
    sc = load_scenario("wedge5")
    dist = sc.vessels[0].disturbance
    paper = shoal.PAPER_DISTURBANCE
    assert np.array_equal(dist.g, paper.g) and np.array_equal(dist.d, paper.d)
    assert np.allclose(dist.sine_amplitude, 2 * paper.sine_amplitude)
    assert np.allclose(dist.sine_phase, paper.sine_phase)
    assert sc.vessels[4].nominal.m11 == 33.54


# ---------------------------------------------------------------------------
# Malformed files: only ScenarioFileError, never anything else
# ---------------------------------------------------------------------------

_scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["pi", "-pi/2", "1 deg", "40 pi", "paper", "none", "line", "arc", "SC-ESO"]),
)
_values = st.recursive(
    _scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.sampled_from(["type", "length", "radius", "angle", "m11", "x", "w"]),
                      inner, max_size=3),
    ),
    max_leaves=8,
)  # fmt: skip


def _paths(data, prefix=()):
    yield prefix
    if isinstance(data, dict):
        for k, v in data.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield from _paths(v, (*prefix, i))


def _mutate(data, path, op, value, key):
    data = copy.deepcopy(data)
    if not path:
        return data if op != "add" else {**data, key: value}
    parent = data
    for p in path[:-1]:
        parent = parent[p]
    last = path[-1]
    if op == "delete":
        del parent[last]
    elif op == "replace":
        parent[last] = value
    elif op == "add" and isinstance(parent[last], dict):
        parent[last][key] = value
    return data


@st.composite
def malformed_paper(draw):
    data = PAPER_DATA
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(data))
        path = draw(st.sampled_from(paths))
        op = draw(st.sampled_from(["delete", "replace", "add"]))
        key = draw(st.sampled_from(["extra", "gain", "dt", "offset", "type", "w"]))
        data = _mutate(data, path, op, draw(_values), key)
    return data


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(malformed_paper())
def test_malformed_files_raise_only_the_validation_error(data):
    try:
        text = to_toml(data)
    except TypeError:
        return  # a value TOML cannot hold (only None here)
    try:
        parse_scenario(text, source="fuzz.toml")
    except ScenarioFileError as err:
        assert err.problems and all(isinstance(f, str) and m for f, m in err.problems)


@settings(max_examples=150, deadline=None)
@given(st.text(max_size=200))
def test_random_text_raises_only_the_validation_error(text):
    with pytest.raises(ScenarioFileError):
        parse_scenario(text, source="random.toml")

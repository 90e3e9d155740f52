"""The scenario file's sea, sensors, actuators and hulls: [environment], [sensors.*],
[actuators], fleet.hull / vessels.N.hull, how they resolve to shoal.model.conditions, how bad
values are reported, how sweeps reach them, and the shipped files that use them.

Expected values are written out here from the file's text (degrees converted by hand,
Froude scaling computed from the full-scale sea state), not read back from the loader.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shoal.environment.current import Current
from shoal.environment.waves import Waves
from shoal.environment.wind import Wind
from shoal.model.actuators import Actuators
from shoal.model.conditions import Conditions
from shoal.model.geometry import CYBERSHIP2_HULL, Hull
from shoal.model.sensors import SensorChannel, Sensors
from shoal.scenario.conditions import (
    ActuatorsSpec,
    CurrentSpec,
    HullSpec,
    SensorSpec,
    WavesSpec,
    WindSpec,
)
from shoal.scenario.definition import describe_scenario, paper_scenario
from shoal.scenario.files import load_scenario, parse_scenario, read_spec
from shoal.scenario.schema import ScenarioFileError
from shoal.scenario.toml import dump_spec, to_toml
from shoal.study.sampling import sample_seed, sea_seed
from shoal.study.spec import SweepFileError
from shoal.study.sweep import load_sweep

ROOT = Path(__file__).resolve().parent.parent
DEG = math.pi / 180

BASE = {
    "name": "sea",
    "schemes": ["SC-ESO", "ESO"],
    "simulation": {"dt": 0.01, "t_end": 20.0},
    "path": {"start": [0.0, 50.0, 0.0], "segments": [{"type": "line", "length": 20.0}]},
    "vessels": [
        {"eta0": [-5.0, 50.0, 0.0], "offset": [0.0, 0.0, 0.0]},
        {"eta0": [-5.0, 44.0, 0.0], "offset": [0.0, -5.0, 0.0]},
    ],
}

FULL = """
name = "sea"
schemes = ["SC-ESO", "ESO"]
[simulation]
dt = 0.01
t_end = 20
[path]
start = [0, 50, 0]
[[path.segments]]
type = "line"
length = 20
[fleet]
hull = "cybership2"
[[vessels]]
eta0 = [-5, 50, 0]
offset = [0, 0, 0]
[[vessels]]
eta0 = [-5, 44, 0]
offset = [0, -5, 0]
hull = { length = 2.0, beam = 0.5, draft = 0.1, frontal_area = 0.1, lateral_area = 0.3, masts = 1 }
[environment]
seed = 42
series_interval = 0.2
[environment.current]
speed = 0.2
direction = "30 deg"
speed_std = 0.02
speed_time_constant = 50
direction_std = "2 deg"
direction_limit = "10 deg"
[environment.wind]
speed = 8
direction = "pi"
gust = "norsok"
gust_components = 50
slow_speed_std = 0.5
coefficients = "blendermann"
blendermann_type = "research vessel"
air_density = 1.2
[environment.waves]
spectrum = "jonswap"
hs = 0.03
tp = 0.95
gamma = 3.3
direction = "-45 deg"
spreading = 2
n_frequencies = 40
n_directions = 5
drift = false
[sensors.position]
noise_std = 0.007
bias_walk = 0.0005
rate = 20
latency = 0.02
[sensors.heading]
noise_std = "0.2 deg"
[sensors.yaw_rate]
noise_std = 0.01
rate = 100
[actuators]
time_constant = [0.1, 0.1, 0.2]
rate_limit = [20, 20, "none"]
dead_band = 0.05
"""


def _text(data: dict) -> str:
    return to_toml(data)


def _with(**sections) -> dict:
    data = copy.deepcopy(BASE)
    for key, value in sections.items():
        data[key] = value
    return data


def _problems(data: dict | str) -> list[tuple[str, str]]:
    text = data if isinstance(data, str) else _text(data)
    with pytest.raises(ScenarioFileError) as info:
        parse_scenario(text, "sea.toml")
    return info.value.problems


# ---------------------------------------------------------------------------
# Every section resolves to the dataclasses' values
# ---------------------------------------------------------------------------


def test_every_section_resolves_to_the_dataclass_values():
    c = parse_scenario(FULL).conditions
    assert c == Conditions(
        current=Current(
            speed=0.2,
            direction=30 * DEG,
            speed_std=0.02,
            speed_time_constant=50.0,
            direction_std=2 * DEG,
            direction_limit=10 * DEG,
        ),
        wind=Wind(
            speed=8.0,
            direction=math.pi,
            gust="norsok",
            gust_components=50,
            slow_speed_std=0.5,
            coefficients="blendermann",
            blendermann_type="research vessel",
            air_density=1.2,
        ),
        waves=Waves(
            spectrum="jonswap",
            hs=0.03,
            tp=0.95,
            gamma=3.3,
            direction=-45 * DEG,
            spreading=2.0,
            n_frequencies=40,
            n_directions=5,
            drift=False,
        ),
        sensors=Sensors(
            position=SensorChannel(noise_std=0.007, bias_walk=0.0005, rate=20.0, latency=0.02),
            heading=SensorChannel(noise_std=0.2 * DEG),
            velocity=SensorChannel(),
            yaw_rate=SensorChannel(noise_std=0.01, rate=100.0),
        ),
        actuators=Actuators(
            time_constant=(0.1, 0.1, 0.2),
            rate_limit=(20.0, 20.0, math.inf),
            dead_band=(0.05, 0.05, 0.05),
        ),
        hull=(
            CYBERSHIP2_HULL,
            Hull(
                length=2.0,
                beam=0.5,
                draft=0.1,
                frontal_area=0.1,
                lateral_area=0.3,
                masts=1,
                source="given in the scenario file",
            ),
        ),
        seed=42,
        series_interval=0.2,
    )
    assert c.hulls(2)[1].length == 2.0


def test_every_run_carries_the_conditions():
    scenario = parse_scenario(FULL)
    assert all(run.conditions is scenario.conditions for run in scenario.runs())


def test_an_omitted_key_is_the_models_default():
    data = _with(
        environment={"current": {"speed": 0.3}, "wind": {"speed": 5}, "waves": {"hs": 1, "tp": 8}},
        sensors={"velocity": {}},
        actuators={},
    )
    c = parse_scenario(_text(data)).conditions
    assert c.current == Current(speed=0.3)
    assert c.wind == Wind(speed=5.0)
    assert c.waves == Waves(hs=1.0, tp=8.0)
    assert c.sensors == Sensors()
    assert c.actuators == Actuators()
    assert (c.seed, c.series_interval, c.hull) == (0, 0.1, CYBERSHIP2_HULL)


@pytest.mark.parametrize(
    "spec, model",
    [
        (CurrentSpec, Current),
        (WindSpec, Wind),
        (WavesSpec, Waves),
        (SensorSpec, SensorChannel),
        (ActuatorsSpec, Actuators),
        (HullSpec, Hull),
    ],
)
def test_one_key_per_dataclass_field(spec, model):
    """A field added to a model needs its key in the file (and the reverse)."""
    assert list(spec.model_fields) == [f.name for f in dataclasses.fields(model)]


@pytest.mark.parametrize(
    "sections",
    [
        {"environment": {}},
        {"sensors": {}},
        {"actuators": {"time_constant": 0.1}},
        {"fleet": {"hull": "cybership2"}},
    ],
)
def test_any_section_makes_conditions(sections):
    data = _with(**sections)
    assert isinstance(parse_scenario(_text(data)).conditions, Conditions)


def test_one_hull_for_all_and_one_per_vessel():
    data = _with(fleet={"hull": "cybership2"})
    assert parse_scenario(_text(data)).conditions.hull == CYBERSHIP2_HULL
    data["vessels"][1]["hull"] = dict(dataclasses.asdict(CYBERSHIP2_HULL), beam=0.3)
    hulls = parse_scenario(_text(data)).conditions.hulls(2)
    assert hulls[0] == CYBERSHIP2_HULL and hulls[1].beam == 0.3 and hulls[1].length == 1.255


def test_pierson_moskowitz_from_the_wind_speed():
    data = _with(environment={"waves": {"spectrum": "pierson-moskowitz", "wind_speed": 10}})
    assert parse_scenario(_text(data)).conditions.waves == Waves(
        spectrum="pierson-moskowitz", wind_speed=10.0
    )


def test_pierson_moskowitz_from_hs_alone():
    data = _with(environment={"waves": {"spectrum": "pierson-moskowitz", "hs": 2.0}})
    assert parse_scenario(_text(data)).conditions.waves == Waves(
        spectrum="pierson-moskowitz", hs=2.0
    )


def test_the_models_own_rules_name_their_field():
    # Hs 1 m at Tp 1 s is steeper than a wave can stand (the model's rule, after the file's)
    ((field, msg),) = _problems(_with(environment={"waves": {"hs": 1.0, "tp": 1.0}}))
    assert field == "environment.waves.hs" and "steeper" in msg


def test_shoal_show_writes_the_sections_back():
    spec = read_spec("sea.toml", text=FULL)
    again = parse_scenario(dump_spec(spec))
    assert again.conditions == parse_scenario(FULL).conditions


# ---------------------------------------------------------------------------
# Bad values: one problem per bad field, naming it
# ---------------------------------------------------------------------------

_NEG = st.floats(max_value=-1e-9, min_value=-1e12) | st.sampled_from([-1, -0.5])
_NONFINITE = st.sampled_from([math.nan, math.inf, -math.inf])
_TEXT = st.sampled_from(["fast", "", "1 m", "deg pi"])
_NOT_POS = _NEG | st.just(0.0) | _NONFINITE | _TEXT | st.just(True)
_NOT_NONNEG = _NEG | _NONFINITE | _TEXT | st.just(False)
_NOT_ANGLE = (
    st.floats(min_value=100.001, max_value=1e12)
    | st.sampled_from(["40 pi", "-6000 deg"])
    | _NONFINITE
    | _TEXT
)
_NOT_COUNT = st.sampled_from([0, -3, 1.5, "ten", 10**9, True])

BAD = {
    ("environment", "seed"): st.sampled_from([-1, 1.5, "sample", "one", 2**63]),
    ("environment", "series_interval"): _NOT_POS,
    ("environment.current", "speed"): _NOT_NONNEG,
    ("environment.current", "direction"): _NOT_ANGLE,
    ("environment.current", "speed_std"): _NOT_NONNEG,
    ("environment.current", "direction_time_constant"): _NOT_POS,
    ("environment.wind", "speed"): _NOT_NONNEG,
    ("environment.wind", "direction"): _NOT_ANGLE,
    ("environment.wind", "gust"): st.sampled_from(["harrys", "", 3]),
    ("environment.wind", "gust_components"): _NOT_COUNT,
    ("environment.wind", "coefficients"): st.sampled_from(["ish", 1]),
    ("environment.wind", "air_density"): _NOT_POS | st.just(6.0),
    ("environment.wind", "blendermann_type"): st.sampled_from(["yacht", "", 13]),
    ("environment.wind", "gust_max_frequency"): _NOT_POS | st.just(2000.0),
    ("environment.waves", "spectrum"): st.sampled_from(["bretschneider", 7]),
    ("environment.waves", "hs"): _NOT_POS,
    ("environment.waves", "n_frequencies"): _NOT_COUNT,
    ("environment.waves", "gamma"): st.sampled_from([0.5, 8.0, "x", -1]),
    ("environment.waves", "omega_max"): _NOT_POS | st.just(101.0),
    ("environment.waves", "drift"): st.sampled_from([1, "yes"]),
    ("sensors.position", "noise_std"): _NOT_NONNEG,
    ("sensors.heading", "bias_walk"): _NOT_NONNEG,
    ("sensors.velocity", "rate"): _NOT_POS,
    ("sensors.yaw_rate", "latency"): _NOT_NONNEG,
    ("actuators", "time_constant"): _NOT_NONNEG | st.just([0.1, 0.1]),
    ("actuators", "rate_limit"): _NOT_POS | st.just([1, 2, 3, 4]),
    ("actuators", "dead_band"): _NOT_NONNEG,
}

GOOD = {
    "environment": {"seed": 1, "series_interval": 0.1},
    "environment.current": {"speed": 0.2, "direction": 1.0},
    "environment.wind": {"speed": 8.0, "direction": 0.5},
    "environment.waves": {"hs": 0.03, "tp": 1.0},
    "sensors.position": {"noise_std": 0.01},
    "sensors.heading": {"noise_std": 0.001},
    "sensors.velocity": {"noise_std": 0.01},
    "sensors.yaw_rate": {"noise_std": 0.01},
    "actuators": {"time_constant": 0.1},
}


def _nested(flat: dict[str, dict]) -> dict:
    out: dict = {}
    for dotted, table in flat.items():
        node = out
        for part in dotted.split("."):
            node = node.setdefault(part, {})
        node.update(table)
    return out


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_each_bad_value_is_one_problem_naming_its_field(data):
    keys = data.draw(st.lists(st.sampled_from(sorted(BAD)), min_size=1, max_size=6, unique=True))
    flat = copy.deepcopy(GOOD)
    for section, key in keys:
        flat[section][key] = data.draw(BAD[(section, key)], label=f"{section}.{key}")
    problems = _problems(_with(**_nested(flat)))
    # a single number for three axes is checked per axis (as tau_max and the gains): its
    # problems name field.1 .. field.3
    fields = {re.sub(r"\.[123]$", "", f) for f, _ in problems}
    assert fields == {f"{s}.{k}" for s, k in keys}, problems
    assert len(problems) <= sum(3 if s == "actuators" else 1 for s, _ in keys), problems
    assert all(msg.strip() for _, msg in problems)


def test_a_seed_of_sample_says_where_it_belongs():
    (problem,) = _problems(_with(environment={"seed": "sample"}))
    assert problem[0] == "environment.seed" and "sweep" in problem[1]


@pytest.mark.parametrize(
    "table, field, words",
    [
        ({"environment": {"colour": 1}}, "environment.colour", "unknown key"),
        (
            {"environment": {"wind": {"speed": 1, "sped": 2}}},
            "environment.wind.sped",
            "did you mean 'speed'",
        ),
        ({"sensors": {"gps": {"rate": 1}}}, "sensors.gps", "position, heading, velocity"),
        (
            {"sensors": {"position": {"noise": 1}}},
            "sensors.position.noise",
            "did you mean 'noise_std'",
        ),
        ({"actuators": {"lag": 0.1}}, "actuators.lag", "time_constant"),
        (
            {"fleet": {"hull": dict(dataclasses.asdict(CYBERSHIP2_HULL), mass=1)}},
            "fleet.hull.mass",
            "unknown key",
        ),
    ],
)
def test_unknown_keys(table, field, words):
    problems = _problems(_with(**table))
    assert [f for f, _ in problems] == [field]
    assert words in problems[0][1]


def test_missing_required_keys():
    problems = _problems(_with(environment={"current": {}, "wind": {"direction": 1}}))
    assert sorted(f for f, _ in problems) == ["environment.current.speed", "environment.wind.speed"]
    assert all("required" in m for _, m in problems)


# ---------------------------------------------------------------------------
# Sample rates and latencies: whole numbers of dt
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "channel, dt, bad, field, words",
    [
        ({"rate": 30}, 0.01, True, "rate", "3.33333 steps"),
        ({"rate": 200}, 0.01, True, "rate", "0.5 steps"),
        ({"rate": 0.01}, 0.01, True, "rate", "longer than t_end"),
        ({"latency": 0.015}, 0.01, True, "latency", "1.5 steps"),
        ({"latency": 25}, 0.01, True, "latency", "below t_end"),
        ({"rate": 25, "latency": 0.03}, 0.01, False, None, None),
        ({"rate": 100}, 0.01, False, None, None),
        ({"rate": 30, "latency": 0.1}, 1 / 300, False, None, None),
        ({"rate": 3}, 0.1, True, "rate", "whole number of steps"),
    ],
)
def test_rate_and_latency_are_whole_steps_of_dt(channel, dt, bad, field, words):
    data = _with(sensors={"heading": channel})
    data["simulation"].update(dt=dt, record_interval=0.0)
    if not bad:
        got = parse_scenario(_text(data)).conditions.sensors.heading
        assert got == SensorChannel(**channel)
        return
    problems = _problems(data)
    assert [f for f, _ in problems] == [f"sensors.heading.{field}"]
    assert words in problems[0][1]


def test_rate_message_suggests_a_rate_that_fits():
    ((_, msg),) = _problems(_with(sensors={"position": {"rate": 30}}))
    assert "whole multiple of dt" in msg and "33.3333 Hz" in msg


# ---------------------------------------------------------------------------
# Values that need more than one field to see
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "waves, fields",
    [
        ({"hs": 1.0}, ["environment.waves.tp"]),
        ({"spectrum": "ittc", "tp": 8}, ["environment.waves.hs"]),
        ({"hs": 1, "tp": 8, "wind_speed": 10}, ["environment.waves.wind_speed"]),
        (
            {"spectrum": "pierson-moskowitz", "hs": 1, "wind_speed": 10},
            ["environment.waves.hs"],
        ),
        ({"spectrum": "ittc", "hs": 1, "tp": 8, "gamma": 3.3}, ["environment.waves.gamma"]),
        ({"hs": 1, "tp": 8, "n_directions": 10}, ["environment.waves.n_directions"]),
        ({"hs": 1, "tp": 8, "spreading": 2}, ["environment.waves.spreading"]),
    ],
)
def test_a_sea_state_needs_its_parameters(waves, fields):
    assert [f for f, _ in _problems(_with(environment={"waves": waves}))] == fields


def test_a_rate_limit_needs_a_lag_on_that_axis():
    ((field, msg),) = _problems(
        _with(actuators={"time_constant": [0.1, 0, 0], "rate_limit": [5, 5, "none"]})
    )
    assert field == "actuators.rate_limit" and "sway" in msg and "surge" not in msg
    ok = _with(actuators={"time_constant": [0.1, 0, 0], "rate_limit": [5, "none", "none"]})
    assert parse_scenario(_text(ok)).conditions.actuators.rate_limit == (5.0, math.inf, math.inf)


def test_a_dead_band_at_the_limit_is_refused():
    ((field, msg),) = _problems(_with(actuators={"dead_band": [1, 10, 5]}))
    assert field == "actuators.dead_band" and "sway" in msg and "yaw" in msg


def test_hull_problems_name_the_hull_field():
    bad = dict(dataclasses.asdict(CYBERSHIP2_HULL), lateral_centroid=2.0)  # past the length
    data = _with(fleet={"hull": "kon-tiki"})
    data["vessels"][1]["hull"] = bad
    fields = sorted(f for f, _ in _problems(data))
    assert fields == ["fleet.hull", "vessels.2.hull.lateral_centroid"]


def test_the_gust_band_fits_the_wind_series():
    wind = {"speed": 8, "gust": "harris", "gust_max_frequency": 2.0}
    ok = _with(environment={"series_interval": 0.25, "wind": wind})
    assert parse_scenario(_text(ok)).conditions.wind.gust_max_frequency == 2.0
    ((field, msg),) = _problems(_with(environment={"series_interval": 0.5, "wind": wind}))
    assert field == "environment.wind.gust_max_frequency" and "1 Hz" in msg and "0.25 s" in msg
    low = dict(wind, gust_min_frequency=3.0, gust_max_frequency=1.0)
    ((field, _),) = _problems(_with(environment={"wind": low}))
    assert field == "environment.wind.gust_max_frequency"


def test_series_interval_bounds_the_series_as_the_engine():
    from shoal.engine.world import MAX_SERIES_POINTS as ENGINE_MAX
    from shoal.scenario.conditions import MAX_SERIES_POINTS

    assert MAX_SERIES_POINTS == ENGINE_MAX
    # t_end = 20 s: the engine's grid has ceil(t_end / h) + 2 points
    ok = _with(environment={"series_interval": 20 / (ENGINE_MAX - 2)})
    assert parse_scenario(_text(ok)).conditions is not None
    data = _with(environment={"series_interval": 20 / (ENGINE_MAX - 1)})
    ((field, msg),) = _problems(data)
    assert field == "environment.series_interval" and "grid points" in msg


# ---------------------------------------------------------------------------
# The paper is unchanged; different seas never look the same
# ---------------------------------------------------------------------------


def test_the_paper_has_no_conditions_and_describes_as_before():
    loaded = load_scenario(ROOT / "scenarios" / "paper.toml")
    assert loaded.conditions is None and paper_scenario().conditions is None
    assert all(run.conditions is None for run in loaded.runs())
    described = describe_scenario(loaded)
    assert "conditions" not in described
    assert described == describe_scenario(paper_scenario())


def _digest(scenario) -> str:
    from shoal.report.results import _jsonable

    return json.dumps(_jsonable(describe_scenario(scenario)), sort_keys=True, allow_nan=False)


@pytest.mark.parametrize(
    "path, value",
    [
        ("environment.seed", 43),
        ("environment.waves.hs", 0.031),
        ("environment.current.direction", "31 deg"),
        ("environment.wind.gust", "harris"),
        ("sensors.position.rate", 10),
        ("sensors.velocity.noise_std", 0.001),
        ("actuators.rate_limit", [20, 20, 9]),
        ("vessels.2.hull.beam", 0.6),
    ],
)
def test_two_seas_that_differ_describe_differently(path, value):
    base = parse_scenario(FULL)
    other = parse_scenario(FULL, overrides={path: value})
    assert other.conditions != base.conditions
    assert _digest(other) != _digest(base)  # strict JSON too: no limit is written null


def test_the_description_holds_every_field():
    described = describe_scenario(parse_scenario(FULL))["conditions"]
    assert set(described) == {f.name for f in dataclasses.fields(Conditions)}
    for name in ("current", "wind", "waves", "actuators"):
        model = getattr(parse_scenario(FULL).conditions, name)
        assert set(described[name]) == {f.name for f in dataclasses.fields(model)}
    assert described["actuators"]["rate_limit"] == [20.0, 20.0, None]
    assert [h["length"] for h in described["hull"]] == [1.255, 2.0]


# ---------------------------------------------------------------------------
# Sweeps by dotted path
# ---------------------------------------------------------------------------


def _sweep(tmp_path: Path, body: str, scenario: dict | str | None = None):
    text = scenario if isinstance(scenario, str) else _text(scenario or _with(**_nested(GOOD)))
    (tmp_path / "sea.toml").write_text(text)
    (tmp_path / "sweep.toml").write_text('name = "s"\nscenario = "sea.toml"\n' + body)
    return load_sweep(tmp_path / "sweep.toml")


def test_a_sweep_over_wave_height_makes_points_with_those_values(tmp_path):
    sweep = _sweep(
        tmp_path,
        '[[parameters]]\npath = "environment.waves.hs"\nvalues = [0.01, 0.02, 0.04]\n',
    )
    hs = [sweep.scenario(case).conditions.waves.hs for case in range(sweep.n_cases)]
    assert hs == [0.01, 0.02, 0.04]
    assert all(sweep.scenario(c).conditions.waves.tp == 1.0 for c in range(3))


@pytest.mark.parametrize(
    "path, operation, values, get, expected",
    [
        ("environment.current.direction", "set", '["10 deg", 2]', "current.direction",
         [10 * DEG, 2.0]),
        ("environment.wind.speed", "scale", "[0.5, 2]", "wind.speed", [4.0, 16.0]),
        ("environment.seed", "set", "[7, 8]", "seed", [7, 8]),
        ("sensors.position.noise_std", "add", "[0.001, 0.002]", "sensors.position.noise_std",
         [0.011, 0.012]),
        ("actuators.time_constant", "scale", "[2, 3]", "actuators.time_constant",
         [(0.2, 0.2, 0.2), (0.30000000000000004,) * 3]),
        ("actuators.time_constant.3", "set", "[0.5, 0.7]", "actuators.time_constant",
         [(0.1, 0.1, 0.5), (0.1, 0.1, 0.7)]),
        ("fleet.hull.length", "scale", "[2, 0.5]", "hull.length", [2.51, 0.6275]),
        ("vessels.*.hull.beam", "set", "[0.3, 0.4]", "hull", None),
        ("sensors.heading.rate", "set", "[10, 20]", "sensors.heading.rate", [10.0, 20.0]),
    ],
)  # fmt: skip
def test_sweepable_by_dotted_path(tmp_path, path, operation, values, get, expected):
    sweep = _sweep(
        tmp_path,
        f'[[parameters]]\npath = "{path}"\noperation = "{operation}"\nvalues = {values}\n',
    )
    got = []
    for case in range(sweep.n_cases):
        value = sweep.scenario(case).conditions
        for part in get.split("."):
            value = getattr(value, part)
        got.append(value)
    if expected is None:  # one beam for both vessels, from the default hull's other values
        assert [h.beam for h in got] == [0.3, 0.4]
        assert all(h.length == CYBERSHIP2_HULL.length for h in got)
    else:
        assert got == pytest.approx(expected) if get != "seed" else got == expected


def test_a_bad_value_at_one_point_names_the_parameter_and_the_field(tmp_path):
    with pytest.raises(SweepFileError) as info:
        _sweep(
            tmp_path,
            '[[parameters]]\npath = "sensors.position.rate"\nvalues = [20, 30]\n',
        )
    ((field, msg),) = info.value.problems
    assert field == "parameters.1" and "30" in msg and "sensors.position.rate" in msg
    assert "whole number of steps" in msg


def test_a_seed_per_sample_gives_each_sample_its_own_sea(tmp_path):
    sweep = _sweep(
        tmp_path,
        'samples = 4\nseed = 11\n[set]\n"environment.seed" = "sample"\n'
        '[[parameters]]\npath = "environment.wind.speed"\n'
        'distribution = "uniform"\nlow = 4\nhigh = 10\n',
    )
    seeds = [sweep.scenario(case).conditions.seed for case in range(4)]
    assert seeds == [sea_seed(sample_seed(11, s)) for s in range(4)]
    assert len(set(seeds)) == 4 and all(0 <= s < 2**63 for s in seeds)
    # every scheme of a case runs in the same sea; the chunk's rows record the sample seed
    task = sweep.chunk_task(0)
    assert [case[3] for case in task.cases] == [sample_seed(11, s) for s in range(4)]
    runs = [sweep.scenario(0).run_for(s) for s in sweep.scenario(0).schemes]
    assert len({run.conditions.seed for run in runs}) == 1
    # the sea's seed stream is apart from the sample's draws: not the sample's seed itself
    assert not set(seeds) & {sample_seed(11, s) for s in range(4)}


def test_a_seed_per_sample_with_a_grid_keeps_the_sea_across_points(tmp_path):
    sweep = _sweep(
        tmp_path,
        'samples = 2\n[set]\n"environment.seed" = "sample"\n'
        '[[parameters]]\npath = "environment.waves.hs"\nvalues = [0.01, 0.02]\n',
    )
    seeds = [sweep.scenario(c).conditions.seed for c in range(sweep.n_cases)]
    assert seeds[0] == seeds[2] and seeds[1] == seeds[3] and seeds[0] != seeds[1]


# ---------------------------------------------------------------------------
# The shipped files
# ---------------------------------------------------------------------------


def test_paper_at_sea_loads_with_its_sea():
    scenario = load_scenario(ROOT / "scenarios" / "paper-at-sea.toml")
    paper = paper_scenario()
    c = scenario.conditions
    # the paper's fleet, path and schemes
    assert [s.name for s in scenario.schemes] == [s.name for s in paper.schemes]
    assert [(v.eta0, v.offset, v.plant) for v in scenario.vessels] == [
        (v.eta0, v.offset, v.plant) for v in paper.vessels
    ]
    assert scenario.path.duration == pytest.approx(paper.path.duration)
    # at sea: WMO sea state 4 (Hs 2.0 m, Tp 8.0 s) Froude-scaled to 1:70
    assert c.waves.spectrum == "jonswap"
    assert c.waves.hs == pytest.approx(2.0 / 70, rel=1e-3)
    assert c.waves.tp == pytest.approx(8.0 / math.sqrt(70), rel=1e-3)
    assert c.current.speed == 0.2
    assert (c.wind.speed, c.wind.gust, c.wind.coefficients) == (8.0, "harris", "isherwood")
    assert not c.sensors.exact
    assert all(getattr(c.sensors, n).noise_std > 0 for n in Sensors.CHANNELS)
    assert scenario.options.control_period == 0.05
    assert c.actuators.time_constant == (0.1, 0.1, 0.1)
    assert c.hull == CYBERSHIP2_HULL


def test_the_sea_state_monte_carlo_loads(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path))
    sweep = load_sweep(ROOT / "sweeps" / "paper-at-sea-monte-carlo.toml")
    assert sweep.scheme_names == ("SC-ESO", "ESO", "HGO", "none")
    assert [p.name for p in sweep.random_parameters] == [
        "environment.waves.hs",
        "environment.wind.speed",
        "environment.current.direction",
    ]
    assert sweep.n_runs <= 100  # a few minutes on two cores
    seas = {sweep.scenario(c).conditions.seed for c in range(sweep.samples)}
    assert len(seas) == sweep.samples
    assert not any(tmp_path.iterdir())  # loading writes nothing


# ---------------------------------------------------------------------------
# End to end through the engine (one compiled kernel: SC-ESO at sea, 20 Hz control)
# ---------------------------------------------------------------------------

AT_SEA = ROOT / "scenarios" / "paper-at-sea.toml"
# the wind's and the waves' loads land in their own modules; until then the engine cannot
# run them, and these runs leave them out (the current, the sensors and the lag stay)
_LOADS = {
    "environment.wind": None if not hasattr(Wind, "series") else "keep",
    "environment.waves": None if not hasattr(Waves, "components") else "keep",
}
BRIEF = {k: v for k, v in _LOADS.items() if v is None} | {
    "simulation.t_end": 2.0,
    "simulation.record_interval": 0.5,
    "schemes": ["SC-ESO"],
}


def test_paper_at_sea_runs_briefly_in_its_conditions():
    from shoal.engine.simulation import simulate

    scenario = load_scenario(AT_SEA, BRIEF)
    calm = dataclasses.replace(scenario, conditions=None)
    result = simulate(scenario.runs() + calm.runs(), scenario.options)
    assert not result.diverged.any()
    at_sea, idealised = result.records[0], result.records[1]
    assert at_sea.shape == idealised.shape and (at_sea != idealised).any()


def test_a_sea_per_sample_is_the_run_with_that_seed(tmp_path):
    """A sweep's sample with "environment.seed" = "sample" gives the numbers of the scenario
    run directly with environment.seed = sea_seed(its row's seed)."""
    from shoal.engine.simulation import simulate
    from shoal.report.metrics import metrics_table
    from shoal.study.execution import run_chunk

    data = tomllib.loads(AT_SEA.read_text())
    for key, value in BRIEF.items():  # wind and waves stay where the engine can run them
        if key.startswith("environment.") and value is None:
            data["environment"].pop(key.split(".")[1])
    sweep = _sweep(
        tmp_path,
        'samples = 2\nseed = 3\nschemes = ["SC-ESO"]\nmetrics = ["iae_position"]\n'
        '[set]\n"environment.seed" = "sample"\n"simulation.t_end" = 2.0\n',
        scenario=to_toml(data),
    )
    table = run_chunk(sweep.chunk_task(0)).to_pandas()
    assert sorted(set(table["sample"])) == [0, 1]
    per_sample = table.groupby("sample")["iae_position"].apply(list)
    assert per_sample[0] != per_sample[1]  # two seas
    for sample in (0, 1):
        seed = int(table.loc[table["sample"] == sample, "seed"].iloc[0])
        assert seed == sample_seed(3, sample)
        overrides = {k: v for k, v in BRIEF.items() if k.startswith("environment.")}
        direct = load_scenario(
            AT_SEA,
            overrides | {"environment.seed": sea_seed(seed), "simulation.t_end": 2.0},
        )
        result = simulate([direct.run_for(direct.schemes[0])], direct.options)
        expected = metrics_table(result)["iae_position"].tolist()
        assert per_sample[sample] == expected  # bit for bit

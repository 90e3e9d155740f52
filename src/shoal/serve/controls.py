"""The tuning page's controls and how a setting of them becomes a scenario.

A *setting* maps each control's key (:data:`CONTROLS`) to its value (a float, or a tuple of
three floats for the surge, sway and yaw axes) and ``"schemes"`` to the scheme names compared.
:class:`Tuning` holds the scenario file the server was started with, read once; its
:meth:`Tuning.apply` turns a setting into dotted overrides of that file (the ones ``shoal run
--set`` and sweeps use) and validates the result exactly as a file is validated
(:func:`shoal.scenario.files.read_spec` and :func:`~shoal.scenario.files.resolve`). So an
out-of-range value gets the file's message, with its dotted field, and the control it came from.

Only the controls whose value differs from the file's become overrides: the page's first
setting is the file, unchanged.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shoal.scenario.files import read_spec, resolve
from shoal.scenario.schema import ScenarioFile, ScenarioFileError, clip_text
from shoal.scenario.toml import dump_spec

__all__ = [
    "AXES",
    "CONTROLS",
    "MAX_DISTURBANCE_SCALE",
    "Applied",
    "Control",
    "SettingError",
    "Tuning",
]

AXES = ("surge", "sway", "yaw")
MAX_DISTURBANCE_SCALE = 100.0
"""Largest factor on tau_d the page accepts (100 x the paper's sea is far past any use)."""


@dataclass(frozen=True)
class Control:
    """One control of the page.

    Attributes:
        key: the setting's key.
        label: the name on the page.
        path: the dotted path in the scenario file it sets ("" for the disturbance scale,
            which sets every vessel's disturbance table).
        axes: 3 for a value per axis (surge, sway, yaw), 1 for one value.
        unit: the unit shown beside it.
        help: one line for the page.
    """

    key: str
    label: str
    path: str
    axes: int
    unit: str
    help: str


CONTROLS: tuple[Control, ...] = (
    Control("kp", "Kp", "controller.kp", 3, "1/s", "backstepping gain on the pose error (Eq. 13)"),
    Control("kq", "Kq", "controller.kq", 3, "1/s", "gain on the velocity error (Eq. 15)"),
    Control("k", "K", "controller.k", 3, "1/s", "gain of the force law (Eq. 17)"),
    Control("sc_w", "SC band w", "sc.w", 3, "", "linear band of the SC function (Eq. 12), < p"),
    Control("sc_p", "SC bound p", "sc.p", 3, "", "bound of the SC function (Eq. 12), > w"),
    Control("eso_bandwidth", "ESO omega0", "eso.bandwidth", 1, "rad/s",
            "bandwidth of the ESO gains (Eq. 9)"),
    Control("hgo_gain", "HGO gain Y", "hgo.gain", 1, "1/s", "gain of the HGO (Eq. 42)"),
    Control("tau_max", "actuator limits", "fleet.tau_max", 3, "N, N, N m",
            "the plant clips the force at these (Eq. 38), every vessel"),
    Control("disturbance_scale", "disturbance scale", "", 1, "x tau_d",
            "factor on the environment tau_d (velocity terms and sinusoids), every vessel; "
            "tau_g (the model error) is kept"),
)  # fmt: skip
_BY_KEY = {c.key: c for c in CONTROLS}


class SettingError(ValueError):
    """A setting the scenario validation refused: ``problems`` are (control, field, message).

    ``control`` is the page's name of the control (with the axis), or ``""`` when the
    problem is not one control's; ``field`` the dotted field of the scenario file.
    """

    def __init__(self, problems: list[tuple[str, str, str]]):
        self.problems = problems
        n = len(problems)
        lines = [f"{c + ': ' if c else ''}{f}: {m}" for c, f, m in problems]
        super().__init__(f"{n} problem{'s' if n != 1 else ''}\n" + "\n".join(lines))


@dataclass(frozen=True)
class Applied:
    """A setting applied: the validated file, the scenario and the overrides that made it."""

    setting: dict
    spec: ScenarioFile
    scenario: Any
    overrides: dict = field(default_factory=dict)


def _float_or_none(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v)


class Tuning:
    """The scenario the page tunes, read once when the server starts.

    Args:
        path: the scenario file (already found: a path, not a bundled name).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.source = str(self.path)
        spec = read_spec(self.path)  # ScenarioFileError: the server does not start
        self.base_spec = spec
        self.base_scenario = resolve(spec, self.source)
        # The file with every default filled in (plug-in files made absolute): every
        # setting starts from this text, so the file is read once, at the start.
        self.base_text = dump_spec(spec)
        self._raw = tomllib.loads(self.base_text)
        self.scheme_names = [s if isinstance(s, str) else s.name for s in spec.schemes]
        self._disturbances = [
            _table(v.disturbance) for v in self.base_scenario.vessels
        ]  # resolved, so that "paper" and "none" become numbers to scale
        self.initial = self._initial(spec)
        self.notes = self._notes(spec)

    # -- the setting the file gives

    def _initial(self, spec: ScenarioFile) -> dict:
        return {
            "kp": tuple(spec.controller.kp),
            "kq": tuple(spec.controller.kq),
            "k": tuple(spec.controller.k),
            "sc_w": tuple(spec.sc.w),
            "sc_p": tuple(spec.sc.p),
            "eso_bandwidth": float(spec.eso.bandwidth),
            "hgo_gain": float(spec.hgo.gain),
            "tau_max": tuple(spec.fleet.tau_max),
            "disturbance_scale": 1.0,
            "schemes": tuple(self.scheme_names),
        }

    def _notes(self, spec: ScenarioFile) -> list[str]:
        """What the controls do not reach in this file, one line each."""
        notes = []
        own = [i + 1 for i, v in enumerate(spec.vessels) if v.tau_max is not None]
        if own:
            notes.append(
                f"vessels {', '.join(map(str, own))} give their own tau_max; a change of the "
                "actuator limits sets every vessel's"
            )
        if spec.eso.gains != "bandwidth":
            notes.append(
                f"the file gives the ESO gains as {clip_text(repr(spec.eso.gains))}; a change of "
                "omega0 switches to bandwidth gains"
            )
        for ref in spec.schemes:
            if isinstance(ref, str):
                continue
            for attr, what in (("gains", "Kp, Kq, K"), ("sc", "SC w, p"), ("eso", "ESO"),
                               ("hgo", "HGO gain")):  # fmt: skip
                if getattr(ref, attr) is not None:
                    notes.append(
                        f"scheme {clip_text(repr(ref.name))} has its own {attr} values: the "
                        f"{what} controls do not change it"
                    )
        return notes

    # -- a setting into overrides

    def check_values(self, setting: Mapping[str, Any]) -> list[tuple[str, str, str]]:
        """Problems the scenario validation cannot name: missing or non-numeric values."""
        problems = []
        for c in CONTROLS:
            value = setting.get(c.key, self.initial[c.key])
            values = value if c.axes == 3 else (value,)
            if c.axes == 3 and (not isinstance(value, list | tuple) or len(value) != 3):
                problems.append((c.label, c.path, f"expected 3 numbers; got {value!r}"))
                continue
            for j, v in enumerate(values):
                where = f"{c.label} ({AXES[j]})" if c.axes == 3 else c.label
                field_ = f"{c.path}.{j + 1}" if c.axes == 3 else c.path or "disturbance scale"
                if _float_or_none(v) is None:
                    problems.append((where, field_, f"expected a number; got {clip_text(repr(v))}"))
        scale = _float_or_none(setting.get("disturbance_scale", 1.0))
        if scale is not None and not (0 <= scale <= MAX_DISTURBANCE_SCALE):
            problems.append((
                "disturbance scale", "vessels.*.disturbance",
                f"expected a number from 0 to {MAX_DISTURBANCE_SCALE:g} (a factor on tau_d); "
                f"got {scale!r}",
            ))  # fmt: skip
        names = setting.get("schemes", self.initial["schemes"])
        if not names:
            problems.append(("schemes", "schemes", "expected at least one scheme to compare"))
        unknown = [n for n in names if n not in self.scheme_names]
        if unknown:
            problems.append((
                "schemes", "schemes",
                f"no scheme {', '.join(clip_text(repr(n)) for n in unknown)} in this file; "
                f"expected names from: {', '.join(self.scheme_names)}",
            ))  # fmt: skip
        return problems

    def overrides(self, setting: Mapping[str, Any]) -> dict:
        """The dotted overrides of the file that ``setting`` means (only what differs)."""
        out: dict = {}
        for c in CONTROLS:
            value = setting.get(c.key, self.initial[c.key])
            if c.axes == 3:
                value = tuple(float(v) for v in value)
            else:
                value = float(value)
            if value == self.initial[c.key]:
                continue
            if c.key == "disturbance_scale":
                for i, table in enumerate(self._disturbances):
                    out[f"vessels.{i + 1}.disturbance"] = _scaled(table, value)
                continue
            out[c.path] = list(value) if c.axes == 3 else value
            if c.key == "tau_max":
                out["vessels.*.tau_max"] = None  # the control sets every vessel's
            if c.key == "eso_bandwidth" and self.base_spec.eso.gains != "bandwidth":
                out["eso.gains"] = "bandwidth"
        given = set(setting.get("schemes", self.initial["schemes"]))
        names = tuple(n for n in self.scheme_names if n in given)  # in the file's order
        if names != self.initial["schemes"]:
            raw = self._raw["schemes"]
            out["schemes"] = [raw[self.scheme_names.index(n)] for n in names]
            ref = self.base_spec.reference
            if ref is not None and ref.schemes is not None and not set(ref.schemes) <= set(names):
                # a reference table of schemes not compared has nothing to stand beside
                out["reference"] = None
        return out

    def apply(self, setting: Mapping[str, Any]) -> Applied:
        """Validate ``setting`` as the file would be; raise :class:`SettingError` with every
        problem, each naming the control, the dotted field and the fix."""
        problems = self.check_values(setting)
        if problems:
            raise SettingError(problems)
        overrides = self.overrides(setting)
        try:
            spec = read_spec(self.source, text=self.base_text, overrides=overrides)
            scenario = resolve(spec, self.source)
        except ScenarioFileError as exc:
            raise SettingError([(control_of(f), f, m) for f, m in exc.problems]) from None
        full = dict(self.initial)
        full.update({k: setting[k] for k in setting if k in full})
        return Applied(full, spec, scenario, overrides)


def control_of(field_: str) -> str:
    """The page's name of the control behind a dotted field of the file ("" if none)."""
    parts = field_.split(".")
    for c in CONTROLS:
        if c.path and field_.startswith(c.path):
            rest = parts[len(c.path.split(".")) :]
            if c.axes == 3 and rest and rest[0].isdigit() and 1 <= int(rest[0]) <= 3:
                return f"{c.label} ({AXES[int(rest[0]) - 1]})"
            return c.label
    if len(parts) >= 3 and parts[0] == "vessels" and parts[2] == "disturbance":
        return "disturbance scale"
    if len(parts) >= 3 and parts[0] == "vessels" and parts[2] == "tau_max":
        return "actuator limits"
    if parts[0] == "schemes":
        return "schemes"
    return ""


def _table(model) -> dict:
    from shoal.study.paths import disturbance_table

    return disturbance_table(model)


def _scaled(table: dict, scale: float) -> dict:
    """A disturbance table with tau_d (velocity terms and sinusoid amplitudes) times ``scale``."""
    if not math.isfinite(scale):
        raise ValueError(f"disturbance scale must be finite, got {scale!r}")
    return {
        "tau_g": table["tau_g"],
        "tau_d": {
            c: {m: v * scale for m, v in terms.items()} for c, terms in table["tau_d"].items()
        },
        "sines": {
            c: [{**s, "amplitude": s["amplitude"] * scale} for s in lst]
            for c, lst in table["sines"].items()
        },
    }

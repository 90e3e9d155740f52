"""Writing a scenario back as TOML with every default filled in (shoal show), re-readable by the
loader.
"""

from __future__ import annotations

import json
import math
import re

from shoal.scenario.files import resolve
from shoal.scenario.schema import ScenarioFile

__all__ = [
    "dump_spec",
]

# ---------------------------------------------------------------------------
# Writing TOML
# ---------------------------------------------------------------------------


def dump_spec(spec: ScenarioFile) -> str:
    """The scenario as TOML with every default filled in (re-readable by :func:`read_spec`)."""
    data = spec.model_dump(mode="json", exclude_none=True)
    if spec.simulation.t_end is None:
        data["simulation"]["t_end"] = resolve(spec).options.t_end
    data["formation"].setdefault("law", spec.formation.law_name)  # omitted: the virtual leader
    return to_toml(data)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def to_toml(data: dict, prefix: str = "") -> str:
    """``data`` as TOML: scalars and short lists inline, nested dicts as [tables]."""
    lines, tables = [], []
    for k, v in data.items():
        if isinstance(v, dict) and v and any(isinstance(x, dict | list) for x in v.values()):
            tables.append((k, v))
        elif isinstance(v, dict) and not prefix:
            tables.append((k, v))
        elif _is_table_array(v):
            tables.append((k, v))
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{prefix}{_toml_key(k)}"
        if isinstance(v, dict):
            out += f"\n[{name}]\n" + to_toml(v, name + ".")
        else:
            for item in v:
                out += f"\n[[{name}]]\n" + to_toml(item, name + ".")
    return out

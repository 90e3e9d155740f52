"""The bundled scenario files (the package data shoal.bundled_scenarios) and how a command-line
argument names one of them or a file.
"""

from __future__ import annotations

import contextlib
import importlib.resources
from pathlib import Path as FilePath

from shoal.scenario.schema import ScenarioFileError

__all__ = [
    "bundled_scenarios",
    "bundled_path",
    "find_scenario",
]

# ---------------------------------------------------------------------------
# Bundled scenarios
# ---------------------------------------------------------------------------


def _bundle():
    return importlib.resources.files("shoal.bundled_scenarios")


def bundled_scenarios() -> dict[str, FilePath]:
    """The scenario files shipped with shoal: name -> path."""
    out = {}
    for item in sorted(_bundle().iterdir(), key=lambda p: p.name):
        if item.name.endswith(".toml"):
            out[item.name[: -len(".toml")]] = FilePath(str(item))
    return out


def bundled_path(name: str) -> FilePath:
    """The path of a bundled scenario (``"paper"`` -> ``.../paper.toml``)."""
    files = bundled_scenarios()
    if name not in files:
        raise ScenarioFileError(
            name,
            [("(file)", f"no bundled scenario of this name; expected one of {', '.join(files)}")],
        )
    return files[name]


def find_scenario(name_or_path: str | FilePath) -> FilePath:
    """The scenario file that ``name_or_path`` means: a file, or a bundled scenario.

    An argument is a path only when it names an existing file, or says it is
    one: a :class:`pathlib.Path`, a string with a path separator, starting
    with ``./`` or ending in ``.toml``. Otherwise it is the name of a bundled
    scenario (``shoal scenarios``), even where a folder of that name exists in
    the current folder. ``bundled:NAME`` always means the bundled scenario
    (for when a file named NAME exists here).

    Raises:
        ScenarioFileError: neither a file nor a bundled scenario of this name.
    """
    import os  # here: this function is the only user in this module

    text = str(name_or_path)
    if text.startswith("bundled:") and not isinstance(name_or_path, FilePath):
        return bundled_path(text[len("bundled:") :])
    p = FilePath(name_or_path)
    explicit = (
        isinstance(name_or_path, FilePath)
        or "/" in text
        or (os.sep != "/" and os.sep in text)
        or text.endswith(".toml")
    )
    try:
        is_file = p.is_file()
    except (OSError, ValueError):  # a name too long for the file system, or with a NUL
        is_file = False
    if explicit or is_file:
        return p
    files = bundled_scenarios()
    if text in files:
        return files[text]
    hint = ""
    with contextlib.suppress(OSError, ValueError):
        if p.is_dir():
            hint = f"; {text}/ here is a folder, and a scenario is a file"
    raise ScenarioFileError(
        text,
        [
            (
                "(file)",
                "no such file, and no bundled scenario of this name; bundled: "
                + ", ".join(files)
                + hint,
            )
        ],
    )

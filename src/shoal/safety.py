"""Output folders that shoal may write, replace or remove, and how it knows.

shoal replaces or removes a folder only when the folder carries a marker
file that shoal wrote, :data:`MARKER` (JSON: the shoal version, what wrote
it, the kind of folder and when). Every output target is checked before any
work starts (:func:`check_output_target`), so that a bad target costs one
line and exit code 2, not minutes of simulation and a traceback.

Kinds of folder:

* ``"results"``: a ``shoal run`` results folder;
* ``"sweep"``: a ``shoal sweep`` results folder.

A folder of one kind is never replaced by a command writing the other.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

__all__ = [
    "MARKER",
    "KINDS",
    "OutputTargetError",
    "check_output_target",
    "write_marker",
    "read_marker",
    "is_shoal_folder",
]

MARKER = ".shoal-folder.json"
"""Name of the marker file shoal writes into every folder it creates."""

KINDS = ("results", "sweep")
_KIND_TEXT = {"results": "`shoal run` results", "sweep": "`shoal sweep` results"}

# Pseudo-filesystems: writing results there is never what the user meant.
_PSEUDO_ROOTS = ("/proc", "/sys", "/dev", "/run")


class OutputTargetError(ValueError):
    """An output folder shoal must not (or cannot) write; the message names it and the fix."""


def _show(path: Path | str, limit: int = 120) -> str:
    text = str(path)
    return text if len(text) <= limit else f"{text[: limit - 3]}... ({len(text)} characters)"


def read_marker(folder: str | os.PathLike) -> dict | None:
    """The marker of ``folder`` as a dict, or None if it has none (or an unreadable one)."""
    path = Path(folder) / MARKER
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("written_by") != "shoal":
        return None
    return data


def is_shoal_folder(folder: str | os.PathLike, kind: str | None = None) -> bool:
    """True if ``folder`` carries shoal's marker (of ``kind``, when given)."""
    marker = read_marker(folder)
    return marker is not None and (kind is None or marker.get("kind") == kind)


def write_marker(folder: str | os.PathLike, kind: str, command: str) -> Path:
    """Write shoal's marker into ``folder`` (which must exist)."""
    from . import __version__

    if kind not in KINDS:  # pragma: no cover (a programming error)
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    path = Path(folder) / MARKER
    record = {
        "written_by": "shoal",
        "kind": kind,
        "command": command,
        "shoal_version": __version__,
        "pid": os.getpid(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    path.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    return path


def _forbidden(target: Path) -> str | None:
    """Why ``target`` (absolute, resolved) may never be an output folder, or None."""
    if target == Path(target.anchor):
        return "it is the root of the filesystem"
    try:
        home = Path.home().resolve()
    except (OSError, RuntimeError):  # pragma: no cover (no home folder)
        home = None
    if home is not None and target == home:
        return "it is your home folder"
    cwd = Path.cwd().resolve()
    if target == cwd:
        return "it is the current folder"
    if target in cwd.parents:
        return "it holds the current folder"
    for root in _PSEUDO_ROOTS:
        if target == Path(root) or Path(root) in target.parents:
            return f"it is under {root}, a system pseudo-filesystem"
    return None


def check_output_target(folder: str | os.PathLike, kind: str, *, option: str = "--output") -> Path:
    """Check, before any work, that shoal may write ``folder`` as a folder of ``kind``.

    Refused: ``.``, ``..``, the home folder, ``/`` and every ancestor of the
    current folder; anything under a pseudo-filesystem; an existing file; a
    mount point; a name longer than the filesystem allows; a parent that is
    not a writable folder; an existing non-empty folder without shoal's
    marker, or with the marker of another kind.

    Returns:
        the folder as given (not resolved), for messages and writing.

    Raises:
        OutputTargetError: the message names the folder, the reason and the fix.
    """
    if kind not in KINDS:  # pragma: no cover (a programming error)
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    folder = Path(folder)
    shown = _show(folder)
    fix = f"choose another folder with {option}"
    if str(folder) == "" or "\x00" in str(folder):
        raise OutputTargetError(f"output folder {shown!r}: not a usable name; {fix}")
    try:
        max_name = os.pathconf(_existing_ancestor(folder), "PC_NAME_MAX")
    except (OSError, ValueError):
        max_name = 255
    for part in folder.parts:
        if len(os.fsencode(part)) > max_name:
            raise OutputTargetError(
                f"output folder {shown}: the name {_show(part, 40)!r} is "
                f"{len(os.fsencode(part))} bytes long, over this filesystem's "
                f"{max_name}; {fix}"
            )
    try:
        target = folder.resolve()
    except (OSError, RuntimeError) as exc:
        raise OutputTargetError(
            f"output folder {shown}: cannot be resolved ({exc}); {fix}"
        ) from None
    why = _forbidden(target)
    if why is not None:
        raise OutputTargetError(
            f"output folder {shown}: refused, {why} (shoal writes a results folder by "
            f"replacing it whole); {fix}, e.g. {option} shoal-results/NAME"
        )
    if target.exists() or target.is_symlink():
        if not target.is_dir():
            raise OutputTargetError(f"output folder {shown}: exists and is not a folder; {fix}")
        if os.path.ismount(target):
            raise OutputTargetError(f"output folder {shown}: is a mount point; {fix}")
        marker = read_marker(target)
        if marker is None:
            try:
                empty = not any(target.iterdir())
            except OSError as exc:
                raise OutputTargetError(
                    f"output folder {shown}: cannot be read ({exc}); {fix}"
                ) from None
            if not empty:
                raise OutputTargetError(
                    f"output folder {shown}: exists and was not written by shoal (it has no "
                    f"{MARKER}); shoal never replaces what it did not write: {fix}, or move "
                    "that folder away yourself"
                )
        elif marker.get("kind") != kind:
            raise OutputTargetError(
                f"output folder {shown}: holds "
                f"{_KIND_TEXT.get(marker.get('kind'), 'other shoal output')}, not "
                f"{_KIND_TEXT[kind]}; {fix}"
            )
        if not os.access(target, os.W_OK | os.X_OK):
            raise OutputTargetError(f"output folder {shown}: not writable; {fix}")
    parent = _existing_ancestor(target)
    if not parent.is_dir():
        raise OutputTargetError(f"output folder {shown}: {_show(parent)} is not a folder; {fix}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputTargetError(f"output folder {shown}: {_show(parent)} is not writable; {fix}")
    return folder


def _existing_ancestor(path: Path) -> Path:
    """The nearest existing folder at or above ``path``'s parent."""
    p = Path(os.path.abspath(path)).parent
    while not p.exists() and p != p.parent:
        p = p.parent
    return p

"""The page's current setting as a scenario file (the "export scenario" button).

The file is the scenario the page ran, with every default filled in (as ``shoal show``
writes it), so ``shoal run FILE`` gives the page's numbers. It is named
``NAME-tuned-HASH``, HASH the first 8 hex digits of the SHA-256 of the tuned file: its results
go to ``shoal-results/NAME-tuned-HASH/``, never into the folder of the untuned scenario or of
another setting. The page offers it as a download; nothing is written on the server's disk.
"""

from __future__ import annotations

import hashlib

from shoal.scenario.toml import dump_spec
from shoal.serve.controls import Applied

__all__ = ["export_name", "export_text"]

_NAME_ROOM = 80 - len("-tuned-12345678")  # scenario names are at most 80 characters


def export_name(applied: Applied) -> str:
    """The exported scenario's name: the file's name, ``-tuned-`` and 8 hex digits."""
    body = dump_spec(applied.spec).encode("utf-8")
    digest = hashlib.sha256(body).hexdigest()[:8]
    return f"{applied.spec.name[:_NAME_ROOM]}-tuned-{digest}"


def export_text(applied: Applied, source: str) -> tuple[str, str]:
    """(file name, TOML text) of the setting ``applied`` of the scenario file ``source``."""
    name = export_name(applied)
    changes = applied.overrides
    spec = applied.spec.model_copy(update={"name": name})
    lines = [
        f"# exported by shoal serve from {source}",
        "# every default filled in; `shoal run` on this file gives the page's numbers",
    ]
    if changes:
        lines.append("# changed on the page (dotted paths of the file):")
        for key, value in changes.items():
            shown = "removed" if value is None else repr(value)
            if len(shown) > 200:
                shown = shown[:200] + "..."
            lines.append(f"#   {key} = {shown}".replace("\n", " "))
    else:
        lines.append("# no value changed on the page")
    return f"{name}.toml", "\n".join(lines) + "\n" + dump_spec(spec)

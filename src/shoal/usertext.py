"""User text is data: how shoal puts names, paths and values into Rich, matplotlib and HTML.

Scheme, scenario, vessel, parameter and folder names, sweep values, descriptions
and error messages come from the user. Each of shoal's three renderers reads
some characters as code, so every piece of user text goes through one of these:

* :func:`plain` for Rich (the terminal): ``[red]`` and ``[/]`` are markup to
  Rich, so a name like ``[/red]`` crashes the print (``MarkupError``) and
  ``run[old]`` loses ``[old]``. The consoles of shoal are also made with
  ``emoji=False``, so that ``:ship:`` stays text (see :func:`console`).
* :func:`mathtext_safe` for matplotlib: an even number of ``$`` makes a label
  mathtext, and ``SC $\\frac{$`` then fails inside the mathtext parser;
  :func:`figure_text` turns off ``text.usetex`` (which a user's matplotlibrc may
  turn on, making every label LaTeX) while figures are made and saved.
* :func:`html_text` for the HTML report: ``<``, ``>``, ``&`` and both quotes.

The tests (``tests/test_user_text.py``) check with generated labels that each
renderer shows the text exactly as given.
"""

from __future__ import annotations

import html
from collections.abc import Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.markup import escape

__all__ = ["plain", "mathtext_safe", "html_text", "figure_text", "console"]


def plain(text: object) -> str:
    """``str(text)`` escaped for Rich markup: printed by Rich, it reads exactly ``str(text)``.

    Whatever comes after it: Rich reads backslashes only just before a tag, so
    ``rich.markup.escape`` alone doubles a trailing backslash for a tag that may
    follow, and Rich then shows two when text follows. Here the trailing
    backslashes are doubled and closed by an empty tag pair of the null style.
    """
    s = str(text)
    body = s.rstrip("\\")
    tail = len(s) - len(body)
    return escape(body) + ("\\" * (2 * tail) + "[none][/none]" if tail else "")


def mathtext_safe(text: object) -> str:
    r"""``str(text)`` for a matplotlib label, title or legend: drawn, it reads exactly so.

    matplotlib parses a string with an even number of unescaped ``$`` as
    mathtext, and shows ``\$`` as ``$`` in other strings. Every ``$`` becomes
    ``\$``: the count of unescaped dollars is then 0, so nothing is parsed, and
    undoing ``\$`` gives back the original text (a backslash before a ``$``
    included). Needs ``text.parse_math`` on, which :func:`figure_text` ensures.
    """
    return str(text).replace("$", r"\$")


def html_text(text: object) -> str:
    """``str(text)`` escaped for HTML text and attribute values (quotes included)."""
    return html.escape(str(text), quote=True)


@contextmanager
def figure_text() -> Iterator[None]:
    """matplotlib settings under which :func:`mathtext_safe` holds: no LaTeX, math parsing on.

    Text artists read these when they are made and tick labels when they are
    drawn, so both the making and the saving of a figure belong inside.
    """
    import matplotlib

    with matplotlib.rc_context({"text.usetex": False, "text.parse_math": True}):
        yield


def console(width: int | None = None) -> Console:
    """A Rich console for shoal's output: markup for shoal's own styles, no emoji codes.

    ``width`` applies when the output is not a terminal (a pipe, a file, a test).
    """
    return Console(width=None if Console().is_terminal else width, emoji=False)

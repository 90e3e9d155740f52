"""User text is data (issue 7, section 2): names, paths and values reach Rich, matplotlib
and HTML verbatim, and never as markup, mathtext or HTML.

The labels mix Rich markup (``[/red]``, ``[link=x]``), bracketed words (``run[old]``),
mathtext (``SC $\\frac{$``), HTML (``<script>``, ``&amp;``), emoji codes (``:ship:``) and
unicode. The pure functions get many generated labels; the figures, the report and
the commands a few, on one tiny run (3 schemes x 3 vessels, 2 s) made once.
"""

from __future__ import annotations

import dataclasses
import json
from html.parser import HTMLParser
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from matplotlib.figure import Figure
from matplotlib.text import Text
from rich.console import Console
from rich.text import Text as RichText
from typer.testing import CliRunner

import shoal.cli.main
import shoal.cli.sweep
from shoal.cli.main import app
from shoal.report.results import load_results
from shoal.usertext import figure_text, html_text, mathtext_safe, plain

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.filterwarnings("ignore:Glyph .* missing from font")  # rare unicode
runner = CliRunner()

PIECES = (
    "[/red]", "[bold]", "[/]", "[link=x]", "[path]", "run[old]", "[red]x[/red]", "\\[b]",
    "$\\frac{$", "$", "\\$", "$x^$", "$$", "\\", "<script>alert(1)</script>", "&amp;", "&",
    "\"'", "<b>", ":ship:", ":red_circle:", "é", "船", "🚢", "_", "%", "{}", "#", " ",
)  # fmt: skip
CHARS = st.characters(blacklist_categories=("Cc", "Cs", "Zl", "Zp"))
labels = st.lists(
    st.one_of(st.sampled_from(PIECES), st.text(CHARS, min_size=1, max_size=3)),
    min_size=1,
    max_size=5,
).map("".join)
"""Labels of user text: markup, mathtext, HTML, unicode, in any mix (no control characters)."""
names = labels.map(str.strip).filter(bool)
"""Labels as names: no surrounding blanks (a file's names may be checked for them)."""

HARD = ("[/red]", "run[old]", "SC $\\frac{$", "<script>x</script> &amp; \"'", "a:ship:b")
"""One of each kind, for the slow cases."""


def _console() -> Console:
    return Console(record=True, width=100_000, emoji=False, force_terminal=False)


# ---------------------------------------------------------------------------
# The three escapes, on many labels
# ---------------------------------------------------------------------------


@given(labels, labels)
def test_plain_is_read_back_verbatim_by_rich(a, b):
    markup = f"[bold]{plain(a)}[/bold] and [red]{plain(b)}[/red]{plain(a)}, {plain(b)} end"
    want = f"{a} and {b}{a}, {b} end"
    assert RichText.from_markup(markup, emoji=False).plain == want
    console = _console()
    console.print(markup)
    assert console.export_text() == want + "\n"


@pytest.mark.parametrize("text", ["a\\", "a\\\\", "\\", "[/red]\\", "run[old]\\\\\\"])
@pytest.mark.parametrize("template", ["{}", "{}, b", "[bold]{}[/bold]", "{}[red]x[/red]", "{}[x]"])
def test_plain_with_trailing_backslashes(text, template):
    want = RichText.from_markup(template.format("Q")).plain.replace("Q", text)
    assert RichText.from_markup(template.format(plain(text))).plain == want


@given(st.lists(labels, min_size=1, max_size=3))
def test_plain_in_table_cells_title_and_headers(cells):
    from rich.table import Table

    table = Table(title=plain(cells[0]))
    for c in cells:
        table.add_column(plain(c))
    table.add_row(*(plain(c) for c in cells))
    console = _console()
    console.print(table)
    out = console.export_text()
    for c in cells:
        assert c in out


def test_shoal_consoles_leave_emoji_codes_as_text():
    for console in (shoal.cli.main.console, shoal.cli.sweep.console):
        with console.capture() as cap:
            console.print(plain(":ship: [/red]"))
        assert cap.get() == ":ship: [/red]\n"


@settings(max_examples=150)
@given(labels)
def test_mathtext_safe_draws_verbatim(label):
    fig = Figure(figsize=(2, 1))
    with figure_text():
        t = fig.text(0.1, 0.5, mathtext_safe(label))
        fig.canvas.draw()  # mathtext parsing (or LaTeX) happens here
    assert t._preprocess_math(t.get_text()) == (label, False)


def test_figure_text_turns_off_a_users_usetex():
    with matplotlib.rc_context({"text.usetex": True, "text.parse_math": False}):
        with figure_text():
            t = Figure().text(0, 0, mathtext_safe("SC $\\frac{$"))
    assert not t.get_usetex()
    assert t._preprocess_math(t.get_text()) == ("SC $\\frac{$", False)


class _Page(HTMLParser):
    """Every start tag and attribute, and the text of each element by tag."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tags, self.attrs, self.stack, self.text = [], [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.attrs.extend(attrs)
        if tag not in ("meta", "img"):
            self.stack.append(tag)

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, f"</{tag}> closes {self.stack[-1:]}"
        self.stack.pop()

    def handle_data(self, data):
        self.text.append((tuple(self.stack), data))

    def texts(self, tag: str) -> list[str]:
        return [d for where, d in self.text if where and where[-1] == tag]


def _parse(page: str) -> _Page:
    p = _Page()
    p.feed(page)
    p.close()
    return p


@given(labels)
def test_html_text_is_parsed_back_verbatim(label):
    p = _parse(f'<p title="{html_text(label)}">{html_text(label)}</p>')
    assert p.tags == ["p"]
    assert p.attrs == [("title", label)]
    assert "".join(p.texts("p")) == label


# ---------------------------------------------------------------------------
# Help texts: Typer renders them as Rich markup
# ---------------------------------------------------------------------------


def test_every_help_text_is_shown_verbatim():
    import typer.main

    group = typer.main.get_command(app)
    seen = 0
    for name, command in group.commands.items():
        for text in [command.help or "", *(getattr(p, "help", None) or "" for p in command.params)]:
            assert RichText.from_markup(text).plain == text, f"shoal {name}: {text!r}"
            seen += 1
    assert seen > 40


# ---------------------------------------------------------------------------
# End to end: one tiny run with a scheme named [/red] and one named SC $\frac{$
# ---------------------------------------------------------------------------

RED, MATH = "[/red]", "SC $\\frac{$"


def _scenario_text(schemes: list[str], description: str = "tiny") -> str:
    """zigzag.toml with SC-ESO and two schemes of the file given the names ``schemes``."""
    text = (REPO / "scenarios" / "zigzag.toml").read_text(encoding="utf-8")
    a = '{ name = "SC-HGO", observer = "hgo", saturation = "sc" }'
    b = '{ name = "SC-none", observer = "none", saturation = "sc" }'
    assert a in text and b in text
    text = text.replace(a, a.replace('"SC-HGO"', json.dumps(schemes[0], ensure_ascii=False)))
    text = text.replace(b, b.replace('"SC-none"', json.dumps(schemes[1], ensure_ascii=False)))
    lines = [
        f"description = {json.dumps(description, ensure_ascii=False)}"
        if line.startswith("description = ")
        else line
        for line in text.splitlines()
    ]
    return "\n".join(lines) + "\n"


@pytest.fixture
def at_home(tmp_path, monkeypatch):
    """HOME and the working folder in tmp_path; the consoles wide enough not to wrap."""
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(shoal.cli.main.console, "width", 100_000)
    monkeypatch.setattr(shoal.cli.sweep.console, "width", 100_000)
    return tmp_path


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """`shoal run` of zigzag with schemes [/red] and SC $\\frac{$, 2 s, into a folder [/x]."""
    home = tmp_path_factory.mktemp("home")
    mp = pytest.MonkeyPatch()
    mp.setenv("HOME", str(home))
    mp.chdir(home)
    mp.setattr(shoal.cli.main.console, "width", 100_000)
    try:
        (home / "tiny.toml").write_text(_scenario_text([RED, MATH]), encoding="utf-8")
        out = home / "[" / "x]"  # --output '[/x]'
        res = runner.invoke(
            app, ["run", "tiny.toml", "--t-end", "2", "--output", "[/x]"], catch_exceptions=False
        )
    finally:
        mp.undo()
    return res, out


def test_run_prints_the_scheme_names_and_the_folder(tiny):
    res, out = tiny
    assert res.exit_code == 0, res.output
    rows = [line for line in res.output.splitlines() if line.startswith("│")]
    firsts = [line.split("│")[1].strip() for line in rows]
    assert firsts.count(RED) == 3 and firsts.count(MATH) == 3  # one row per vessel
    written = [line for line in res.output.splitlines() if line.startswith("results written to")]
    assert len(written) == 1 and written[0].endswith("[/x]"), written
    assert (out / "metrics.csv").is_file()


def test_plot_with_a_mathtext_label(tiny, at_home):
    _, out = tiny
    figs = at_home / "figs"
    with matplotlib.rc_context({"text.usetex": True}):  # as a user's matplotlibrc may say
        res = runner.invoke(app, ["plot", str(out), "--output", str(figs), "--scheme", MATH])
    assert res.exit_code == 0, res.output
    assert len(list(figs.glob("*.png"))) == 13
    assert str(figs / "fig09_surge_sway_forces.png") in res.output


def _rename(results, schemes: list[str], name: str, description: str = ""):
    """The tiny results with other scheme labels and scenario name (no engine run)."""
    old = results.dataset.scheme.values.tolist()
    to = dict(zip(old, schemes, strict=True))
    prov = json.loads(json.dumps(results.provenance))
    prov["scenario"]["name"] = name
    prov["scenario"]["description"] = description
    prov["scenario_toml"] = description
    return dataclasses.replace(
        results,
        dataset=results.dataset.assign_coords(scheme=schemes),
        metrics=results.metrics.assign(scheme=results.metrics["scheme"].map(to)),
        provenance=prov,
    )


def _figure_texts(fig) -> list[str]:
    """Every text of a drawn figure, as shown (mathtext would raise while drawing)."""
    with figure_text():
        fig.canvas.draw()
    shown = []
    for t in fig.findobj(Text):
        s, math = t._preprocess_math(t.get_text())
        if math and s.startswith("$\\mathdefault{"):
            continue  # matplotlib's own tick labels of a log axis (10^-2)
        assert not math, f"{t.get_text()!r} was parsed as mathtext"
        shown.append(s)
    return shown


def _check_figures(results, schemes, main, every=True):
    """Draw the figures (``every``, or those with scheme names) and find the names in them."""
    import matplotlib.pyplot as plt

    from shoal.report.figures import make_figures

    seen, names = (
        {},
        ("fig04_formation", "fig05_schemes", "fig06_y_errors", "fig09_surge_sway_forces"),
    )
    for fo in make_figures(results, main):
        try:
            if every or fo.stem in names:
                seen[fo.stem] = _figure_texts(fo.figure)
        finally:
            plt.close(fo.figure)
    assert len(seen) == (13 if every else 4)
    assert [s for s in seen["fig05_schemes"] if s in schemes] == schemes  # panel titles
    assert set(schemes) <= set(seen["fig06_y_errors"])  # the legend, every label
    assert any(main in s for s in seen["fig09_surge_sway_forces"])  # the title


def test_figures_of_the_run_show_the_names(tiny):
    _, out = tiny
    res = load_results(out)
    _check_figures(res, ["SC-ESO", RED, MATH], MATH)


distinct3 = st.lists(names, min_size=3, max_size=3, unique=True)


@settings(max_examples=3, suppress_health_check=list(HealthCheck))
@given(distinct3)
def test_figures_with_generated_scheme_names(tiny, schemes):
    _, out = tiny
    res = _rename(load_results(out), schemes, "x")
    _check_figures(res, schemes, schemes[2], every=False)


def test_animation_title(tiny, at_home, monkeypatch):
    import shoal.report.animation

    _, out = tiny
    res = _rename(load_results(out), ["SC-ESO", RED, MATH], "run[old] $x^$")
    closed, titles = [], []
    real_close = shoal.report.animation.plt.close
    monkeypatch.setattr(shoal.report.animation.plt, "close", lambda fig: closed.append(fig))
    try:
        files = shoal.report.animation.animate_results(res, at_home, MATH, "gif", frames=3, dpi=30)
    finally:
        for fig in closed:
            titles += [ax.get_title() for ax in fig.axes]
            real_close(fig)
    assert [f.name for f in files] == ["animation.gif"]
    shown = [Text(text=t)._preprocess_math(t) for t in titles]
    assert shown == [(f"run[old] $x^$: {MATH} (hulls not to scale)", False)]


# ---------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------

ALLOWED_TAGS = {
    "html", "head", "meta", "title", "style", "body", "h1", "h2", "p", "code", "ul", "li",
    "div", "b", "table", "thead", "tbody", "tr", "th", "td", "figure", "img", "figcaption",
    "pre", "details", "summary",
}  # fmt: skip


def _check_report(page: str, schemes: list[str], name: str, description: str) -> None:
    p = _parse(page)
    assert set(p.tags) <= ALLOWED_TAGS, set(p.tags) - ALLOWED_TAGS
    assert not p.stack
    assert p.texts("h1") == [f"shoal report: {name}"]
    assert p.texts("title") == [f"shoal report: {name}"]
    assert description in p.texts("p")
    assert any(description in t for t in p.texts("pre"))  # the scenario file
    cells = p.texts("td")
    for s in schemes:
        assert cells.count(s) >= 3, s  # the metrics table: one row per vessel
    attrs = {k for k, _ in p.attrs}
    assert attrs <= {"lang", "charset", "name", "content", "class", "id", "alt", "src"}, attrs


@settings(max_examples=40, suppress_health_check=list(HealthCheck))
@given(distinct3, labels, labels)
def test_report_html_with_generated_text(tiny, monkeypatch, schemes, name, description):
    import shoal.report.figures
    from shoal.report.html import build_report

    _, out = tiny
    monkeypatch.setattr(shoal.report.figures, "make_figures", lambda *a, **k: iter(()))  # fast
    res = _rename(load_results(out), schemes, name, description)
    _check_report(build_report(res), schemes, name, description)


def test_report_command_with_figures(tiny, at_home):
    _, out = tiny
    page = at_home / "r.html"
    res = runner.invoke(app, ["report", str(out), "--output", str(page), "--scheme", MATH])
    assert res.exit_code == 0, res.output
    # zigzag declares no reference: no claim checks of the paper (tests/test_tables.py
    # checks a claim naming a scheme like this one, printed as text)
    assert "pass:" not in res.output
    text = page.read_text(encoding="utf-8")
    _check_report(text, ["SC-ESO", RED, MATH], "zigzag", "tiny")
    titles = [v for k, v in _parse(text).attrs if k == "alt"]
    assert f"Formation trajectories ({MATH}); rhombi every 25 s" in titles


# ---------------------------------------------------------------------------
# The commands' messages, with generated text
# ---------------------------------------------------------------------------


@settings(max_examples=25, suppress_health_check=list(HealthCheck))
@given(distinct3.filter(lambda s: "SC-ESO" not in s), labels)
def test_validate_prints_the_scheme_names(at_home, schemes, description):
    path = at_home / "v.toml"
    path.write_text(_scenario_text(schemes[:2], description), encoding="utf-8")
    res = runner.invoke(app, ["validate", str(path)])
    assert res.exit_code == 0, res.output
    assert f"schemes SC-ESO, {schemes[0]}, {schemes[1]}, path" in res.output


@settings(max_examples=25, suppress_health_check=list(HealthCheck))
@given(labels.filter(lambda s: s not in ("SC-ESO", RED, MATH)))
def test_unknown_scheme_is_named_in_the_error(tiny, at_home, label):
    _, out = tiny
    res = runner.invoke(app, ["plot", str(out), f"--scheme={label}", "--output", "f"])
    assert res.exit_code == 2, res.output
    assert f"no scheme {label!r} in these results" in res.output
    assert not (at_home / "f").exists()


def test_bad_input_keeps_brackets(at_home):
    res = runner.invoke(app, ["run", "run[old].toml"])
    assert res.exit_code == 2
    assert "run[old].toml" in res.output
    res = runner.invoke(app, ["plot", "[path]"])
    assert res.exit_code == 2 and "[path]: no such results folder" in res.output
    res = runner.invoke(app, ["[/red]"])  # Typer's own message
    assert res.exit_code == 2 and "No such command '[/red]'" in res.output


# ---------------------------------------------------------------------------
# Sweeps: a value "[/bold]", a folder [/x]
# ---------------------------------------------------------------------------

SWEEP = """
name = "w"
scenario = "paper"
schemes = ["SC-ESO"]
metrics = ["iae_y"]

[set]
simulation.t_end = 2

[[parameters]]
path = "description"
values = ["[/bold]", "run[old]"]
"""


def test_sweep_with_a_markup_value(at_home):
    (at_home / "w.toml").write_text(SWEEP, encoding="utf-8")
    check = runner.invoke(app, ["sweep", "w.toml", "--check"])
    assert check.exit_code == 0, check.output
    assert "2: '[/bold]', 'run[old]'" in check.output
    res = runner.invoke(app, ["sweep", "w.toml", "--output", "[/x]"])
    assert res.exit_code == 0, res.output
    assert "next: shoal summarize [/x]" in res.output
    res = runner.invoke(app, ["summarize", "[/x]", "--by", "description"])
    assert res.exit_code == 0, res.output
    rows = [[c.strip() for c in line.split("│")[1:3]] for line in res.output.splitlines()
            if line.startswith("│")]  # fmt: skip
    assert rows == [["SC-ESO", "[/bold]"], ["SC-ESO", "run[old]"]]
    assert "figure: [/x]/_summary/distributions.png" in res.output
    bad = runner.invoke(app, ["summarize", "[/x]", "--metric", "[/red]"])
    assert bad.exit_code == 2 and "not a column of these results: [/red]" in bad.output


@settings(max_examples=4, suppress_health_check=list(HealthCheck))
@given(st.lists(names, min_size=2, max_size=2, unique=True), names, names, names)
def test_sweep_figures_with_generated_names(schemes, metric, px, py):
    from shoal.report.sweep_figures import distribution_figure, heatmap_figure

    assume(len({metric, px, py, "scheme", "run", "diverged"}) == 6)
    rng = np.random.default_rng(0)
    rows = [
        {"run": r, "scheme": s, px: a, py: b, "diverged": False, metric: rng.uniform(1, 2)}
        for r, (s, a, b) in enumerate((s, a, b) for s in schemes for a in (1, 2) for b in (3, 4))
    ]
    df = pd.DataFrame(rows)
    shown = _figure_texts(distribution_figure(df, [metric], schemes))
    assert set(schemes) <= set(shown) and metric in shown
    shown = _figure_texts(heatmap_figure(df, px, py, metric, schemes))
    assert {*schemes, px, py, f"mean {metric}"} <= set(shown)

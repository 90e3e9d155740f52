"""``shoal show vessels`` and ``shoal show vessel NAME``: the vessel library as Rich output.

The library's sets (:mod:`shoal.model.library`) side by side with the coefficients that differ
marked, or one set with its provenance, notes, the numbers its source prints, the damping check
and the hull.
"""

from __future__ import annotations

from dataclasses import fields

from rich.console import Console
from rich.table import Table

from shoal.usertext import plain

# (field, symbol in the sources, unit)
ROWS = (
    ("m11", "m - Xudot", "kg"),
    ("m22", "m - Yvdot", "kg"),
    ("m33", "Iz - Nrdot", "kg m^2"),
    ("m23", "m xg - Yrdot", "kg m"),
    ("m32", "m xg - Nvdot", "kg m"),
    ("d11", "-Xu", "kg/s"),
    ("d22", "-Yv", "kg/s"),
    ("d33", "-Nr", "kg m^2/s"),
    ("d23", "-Yr", "kg m/s"),
    ("d32", "-Nv", "kg m/s"),
    ("coriolis", "C(nu)", ""),
    ("mass", "m", "kg"),
    ("xg", "xg", "m"),
    ("x_uu", "X|u|u", "kg/m"),
    ("x_uuu", "Xuuu", "kg s/m^2"),
    ("y_vv", "Y|v|v", "kg/m"),
    ("y_rv", "Y|r|v", "kg"),
    ("y_vr", "Y|v|r", "kg"),
    ("y_rr", "Y|r|r", "kg m"),
    ("n_vv", "N|v|v", "kg"),
    ("n_rv", "N|r|v", "kg m"),
    ("n_vr", "N|v|r", "kg m"),
    ("n_rr", "N|r|r", "kg m^2"),
)


def _value(v) -> str:
    return v if isinstance(v, str) else f"{v:.6g}"


def _damping_line(params) -> str:
    from shoal.model.vessel import damping_problem

    problem = damping_problem(params)
    if problem is None:
        return "dissipative over |u| <= 2 m/s, |v| <= 1 m/s, |r| <= 1 rad/s"
    return "NOT dissipative everywhere: " + problem


def show_library(console: Console) -> None:
    """Print every parameter set of the library: a row per coefficient, a column per set,
    ``*`` where the sets differ; then each set's title, source and damping check."""
    from shoal.model.library import LIBRARY, differences

    entries = list(LIBRARY.values())
    diff = differences()
    table = Table(title=f"Vessel parameter sets ({len(entries)}; * = differs between sets)")
    table.add_column("field")
    table.add_column("symbol")
    table.add_column("unit")
    for i, e in enumerate(entries, 1):
        table.add_column(f"[{i}] {plain(e.name)}", justify="right")
    table.add_column("*")
    for name, symbol, unit in ROWS:
        values = [_value(getattr(e.parameters, name)) for e in entries]
        table.add_row(name, plain(symbol), plain(unit), *values, "*" if name in diff else "")
    console.print(table)
    for i, e in enumerate(entries, 1):
        console.print(f"[bold][{i}] {plain(e.name)}[/bold]: {plain(e.title)}")
        console.print(f"    source: {plain(e.source)}")
        console.print(f"    damping: {plain(_damping_line(e.parameters))}")
    console.print(
        'A scenario file uses a set by name: parameters = "NAME" (or plant = "NAME"); '
        "shoal show vessel NAME shows one set with its notes and hull."
    )


def show_vessel(console: Console, name: str) -> None:
    """Print the library's set ``name`` with its provenance; ValueError for an unknown name."""
    from shoal.model.library import library_entry
    from shoal.model.vessel import damping_matrix, mass_matrix

    e = library_entry(name)
    p = e.parameters
    console.print(f"[bold]{plain(e.name)}[/bold]: {plain(e.title)}")
    console.print(f"source: {plain(e.source)}")
    for note in e.notes:
        console.print(f"  - {plain(note)}")
    table = Table(title=f"{plain(e.name)}: the plant model")
    for col in ("field", "symbol", "value", "unit"):
        table.add_column(col, justify="right" if col == "value" else "left")
    for field, symbol, unit in ROWS:
        table.add_row(field, plain(symbol), _value(getattr(p, field)), plain(unit))
    console.print(table)

    def matrix(a) -> str:
        return "[" + "; ".join(", ".join(f"{x:.6g}" for x in row) for row in a) + "]"

    console.print(f"M = {matrix(mass_matrix(p))}")
    more = " (plus the nonlinear terms above)" if p.nonlinear_damping else ""
    console.print(f"D(0) = {matrix(damping_matrix(p, [0.0, 0.0, 0.0]))}{more}")
    if p.coriolis == "full":
        added = ", ".join(f"{k} = {v:.6g}" for k, v in p.added_masses().items())
        console.print(f"C(nu) = C_RB(nu) + C_A(nu), m = {p.mass:g} kg, xg = {p.xg:g} m, {added}")
    else:
        console.print("C(nu) = [[0, 0, -m22 v], [0, 0, m11 u], [m22 v, -m11 u, 0]] (as printed)")
    console.print(f"damping: {plain(_damping_line(p))}")
    if e.source_values:
        values = ", ".join(f"{k} = {v:g}" for k, v in e.source_values.items())
        console.print(f"as the source prints them: {plain(values)}")
    hull = e.hull
    dims = ", ".join(
        f"{f.name} = {getattr(hull, f.name):g}" for f in fields(hull) if f.name != "source"
    )
    console.print(f"hull: {plain(dims)} (m, m^2)")
    console.print(f"hull source: {plain(hull.source)}")

"""``shoal serve [FILE]``: the live tuning page of one scenario file, on 127.0.0.1 by default.

The server reads FILE once, at the start (a bad file: exit 2 with every problem, as ``shoal
run``), compiles the engine if needed, prints the page's address and serves until Ctrl-C or
SIGTERM. The page has no input for a path; nothing is written on the server's disk (the export
is a download).
"""

from __future__ import annotations

import ipaddress
import socket
from typing import Annotated

import typer

from shoal.usertext import plain


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _free_port(host: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def serve(
    file: Annotated[
        str | None,
        typer.Argument(
            help="Scenario file, or the name of a bundled scenario (default: paper).",
            show_default=False,
        ),
    ] = None,
    host: Annotated[
        str,
        typer.Option(
            help="Address to listen on. The default, 127.0.0.1, is this machine only; any other "
            "lets whoever reaches it use the page (a warning says so)."
        ),
    ] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port (0: a free one, printed).")] = 5006,
) -> None:
    """Serve the live tuning page of a scenario: change gains, limits, the disturbance and the
    schemes; every change reruns it and redraws the figures and the metrics table.

    FILE is read once, at the start. The page's export is a download (a scenario file that
    `shoal run` accepts); nothing is written on this machine. Ctrl-C stops the server.
    """
    from shoal.cli.main import EXIT_BAD_INPUT, _bad_input, _say_which_scenario, console
    from shoal.scenario.bundled import find_scenario
    from shoal.scenario.schema import ScenarioFileError
    from shoal.serve.controls import Tuning

    if not 0 <= port <= 65535:
        raise _bad_input(f"--port must be from 0 to 65535, got {port}")
    if ":" in host:  # Bokeh's check of the page's origin reads host:port, not IPv6 addresses
        raise _bad_input(
            f"--host {plain(host)}: an IPv6 address is not supported by the page's server; "
            "give an IPv4 address (127.0.0.1, the default) or a host name"
        )
    try:
        path = find_scenario(file if file is not None else "paper")
        if file is not None:
            _say_which_scenario(file, path)
        tuning = Tuning(path)
    except ScenarioFileError as exc:
        console.print(f"[red]bad input:[/red] {plain(str(exc))}")
        raise typer.Exit(EXIT_BAD_INPUT) from None
    try:
        import panel  # noqa: F401 (the page's library, an optional extra)
    except ImportError:
        raise _bad_input(
            "shoal serve needs Panel, which is not installed: pip install 'shoal[serve]' "
            "(or pip install panel)"
        ) from None
    if not _is_loopback(host):
        console.print(
            f"[yellow]warning:[/yellow] listening on {plain(host)}, not 127.0.0.1: whoever "
            "can reach this machine there can use the page and run simulations on it"
        )
    try:
        if port == 0:
            port = _free_port(host)
        from shoal.engine.simulation import kernels_to_compile
        from shoal.serve.app import make_server
        from shoal.serve.views import outcome_of

        first = tuning.apply({})
        n_compile = kernels_to_compile(first.scenario.runs(), first.scenario.options)
        if n_compile:
            console.print(
                f"compiling {n_compile} scheme kernel{'s' * (n_compile > 1)} (the first run of "
                "a scheme after an install or an edit, about 15 s each; cached on disk) ..."
            )
        outcome_of(first, 0)  # compiled (or loaded) before the first page
        server = make_server(tuning, host, port)
    except OSError as exc:
        raise _bad_input(
            f"--host {host} --port {port}: cannot listen there ({exc.strerror or exc}); "
            "give another --port (0 picks a free one) or --host"
        ) from None
    server.start()
    console.print(
        f"shoal serve: {plain(tuning.base_scenario.name)} ({plain(str(path))}) on "
        f"http://{plain(host)}:{server.port}/ (Ctrl-C to stop)",
        soft_wrap=True,
    )
    try:
        server.io_loop.start()
    finally:
        server.stop()


def register(app: typer.Typer) -> None:
    """Add ``shoal serve`` to the command line."""
    app.command("serve")(serve)

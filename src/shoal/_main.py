"""The ``shoal`` console script: signal handlers first, then the command line.

SIGINT and SIGTERM are turned into :class:`shoal.safety.Interrupted` before
anything heavy (numpy, numba, xarray, the CLI) is imported, so that a signal
at any moment, imports included, ends with one line and exit code 130
(SIGINT) or 143 (SIGTERM), never a traceback. Output is written whole or not
at all (:mod:`shoal.safety`), so the line can say what was written.
"""

from __future__ import annotations

import signal
import sys


def _early(signum, frame):  # noqa: ARG001 (the signal module's signature)
    # Until shoal.safety is imported (a few ms): nothing has been written yet.
    print(
        f"shoal: interrupted by {signal.Signals(signum).name}; nothing was written (any "
        "existing output was left as it was)",
        file=sys.stderr,
    )
    raise SystemExit(128 + signum)


__all__ = ["main", "console"]


class InterruptedExit(SystemExit):
    """The command ended on SIGINT or SIGTERM (its code is 130 or 143), its line printed."""


# The commands whose every output goes through shoal.safety's whole-or-nothing writes.
_WHOLE_OR_NOTHING = ("run", "plot", "report", "animate")


def main(argv: list[str] | None = None) -> int:
    """Run the ``shoal`` command line; return (or exit with) its exit code."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, _early)
    from shoal import safety  # after the handlers, on purpose

    safety.install_signal_handlers()
    try:
        from shoal.cli.main import app

        try:
            app(args=argv, prog_name="shoal")
        except SystemExit as end:
            # a signal raised inside a finalizer was dropped by Python: the command went
            # on to its end, but it was interrupted all the same
            lost = safety.lost_interrupt()
            if lost is not None and end.code in (0, None):
                raise safety.Interrupted(lost) from None
            raise
        lost = safety.lost_interrupt()
        if lost is not None:
            raise safety.Interrupted(lost)
    except safety.Interrupted as exc:
        # A second signal must not interrupt the message or the exit.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        args = sys.argv[1:] if argv is None else argv
        command = next((a for a in args if not a.startswith("-")), None)
        done = safety.written_paths()
        if command == "sweep":  # chunks are written one by one, each whole; a rerun resumes
            what = "the chunks finished so far are kept; run the same command again to finish"
        elif command not in _WHOLE_OR_NOTHING:
            what = "stopped"
        elif done:
            what = "written whole before the signal: " + ", ".join(map(str, done))
        else:
            what = "nothing was written (any existing output was left as it was)"
        try:
            sys.stdout.flush()
        except (OSError, ValueError):
            pass
        print(f"shoal: interrupted by {exc.name}; {what}", file=sys.stderr, flush=True)
        raise InterruptedExit(exc.exit_code) from None
    finally:
        # The command is over (done, failed or interrupted): a signal from now on
        # must not kill the exit. Python resets its own handlers to the default
        # (terminate) while it shuts down, but leaves ignored signals ignored.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return 0


if __name__ == "__main__":  # pragma: no cover
    main()


def console() -> None:
    """The ``shoal`` console script and ``python -m shoal``: :func:`main`, and after an
    interrupt an immediate exit with its code.

    By then the command has unwound (its whole-or-nothing writes cleaned up, its writer
    thread waited for) and its line is printed; what is left is the interpreter's own
    teardown, which can crash while native libraries' threads (Numba's pool, HDF5) are
    still winding down ("free(): double free detected", exit -6 instead of 143), so it is
    skipped.
    """
    try:
        main()
    except SystemExit as end:
        # a command that caught the interrupt itself (shoal tune puts its trial back and
        # exits with 130 or 143) ends the same way: seen once as exit -6 ("PyThreadState_Get:
        # the function must be called with the GIL held ... finalizing")
        if not isinstance(end, InterruptedExit) and end.code not in (130, 143):
            raise
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        import os

        os._exit(end.code)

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

from . import safety

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Run the ``shoal`` command line; return (or exit with) its exit code."""
    safety.install_signal_handlers()
    try:
        from .cli import app

        app(args=argv, prog_name="shoal")
    except safety.Interrupted as exc:
        # A second signal must not interrupt the message or the exit.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        done = safety.written_paths()
        if done:
            what = "written whole before the signal: " + ", ".join(map(str, done))
        else:
            what = "nothing was written (any existing output was left as it was)"
        try:
            sys.stdout.flush()
        except (OSError, ValueError):
            pass
        print(f"shoal: interrupted by {exc.name}; {what}", file=sys.stderr, flush=True)
        raise SystemExit(exc.exit_code) from None
    return 0


if __name__ == "__main__":  # pragma: no cover
    main()

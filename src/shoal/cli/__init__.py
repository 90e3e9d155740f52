"""The ``shoal`` command line (``shoal COMMAND --help`` for each command)."""

from shoal.cli.main import app

__all__ = ["app"]

"""``python -m shoal``: the same as the ``shoal`` command."""

from shoal._main import console

console()

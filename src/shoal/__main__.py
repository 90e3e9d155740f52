"""``python -m shoal``: the same as the ``shoal`` command."""

from ._main import main

main()

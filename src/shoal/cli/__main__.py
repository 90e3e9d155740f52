"""``python -m shoal.cli``: the same as the ``shoal`` command."""

from shoal._main import main

main()

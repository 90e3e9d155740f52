"""``shoal serve [FILE]``: the live tuning page.

* :mod:`shoal.serve.controls`: the page's controls, a setting of them and how a setting becomes
  dotted overrides of the scenario file, validated as a file is (:class:`Tuning`);
* :mod:`shoal.serve.export`: the current setting as a scenario file that ``shoal run`` accepts;
* :mod:`shoal.serve.app`: the Panel page (controls, figures, metrics table, export) and
  :func:`~shoal.serve.app.serve`, the local server.
"""

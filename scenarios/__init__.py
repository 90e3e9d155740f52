"""shoal's bundled scenario files, installed as the package ``shoal.bundled_scenarios``.

This folder is their only copy: ``shoal scenarios`` lists them and ``shoal run NAME``
runs one (see ``shoal.scenario.files``).
"""

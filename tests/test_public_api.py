"""The lazy public API: every name it lists resolves."""

from __future__ import annotations

import shoal


def test_every_public_name_resolves():
    missing = []
    for name in shoal.__all__:
        try:
            getattr(shoal, name)
        except AttributeError as exc:
            missing.append(f"{name}: {exc}")
    assert not missing


def test_star_import():
    namespace: dict = {}
    exec("from shoal import *", namespace)
    assert "simulate" in namespace and "DivergenceCriteria" in namespace

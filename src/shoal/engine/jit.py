"""The one Numba decorator of shoal's compiled code, and where its cache lives.

``error_model="numpy"`` lets a division by zero give inf/nan instead of a
checked exception (the engine's divergence check catches non-finite values),
which removes a branch from every division in the hot loop.

Numba checks a cached function against its own source file only, not against
the functions it calls; after an edit to one module, a kernel cached from
another would run stale code. So shoal's cache lives in a folder named by a
hash of the sources of shoal's compiled modules (``~/.cache/shoal/numba/<hash>``, or
``$SHOAL_CACHE_DIR/<hash>``), unless ``NUMBA_CACHE_DIR`` is set.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba
from numba import njit

__all__ = ["kernel", "cache_dir"]


# The modules that hold compiled code (their edits must invalidate the cache).
_KERNEL_MODULES = (
    "engine/jit.py",
    "model/vessel.py",
    "model/disturbances.py",
    "guidance/path.py",
    "guidance/formation.py",
    "control/saturation.py",
    "control/observers.py",
    "control/controllers.py",
    "engine/options.py",
    "engine/kernel.py",
    "engine/codegen.py",
    "engine/world.py",
    "engine/rng.py",
    "engine/network.py",
    "engine/lanes.py",
    "engine/lane_stage.py",
    "engine/lane_step.py",
    "guidance/avoidance.py",
    "environment/wind.py",
    "environment/waves.py",
)  # fmt: skip


def _source_hash() -> str:
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent  # the shoal package
    for name in _KERNEL_MODULES:
        path = root / name
        h.update(name.encode())
        h.update(path.read_bytes())
    h.update(numba.__version__.encode())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """The folder that holds shoal's compiled kernels."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    base = os.environ.get("SHOAL_CACHE_DIR") or Path.home() / ".cache" / "shoal" / "numba"
    return Path(base) / _source_hash()


if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = str(cache_dir())


def kernel(func=None, /, *args, **options):
    """``numba.njit`` with shoal's defaults: cached on disk, NumPy error model, and no
    reference counting (``_nrt=False``).

    Without reference counting a function cannot allocate arrays, but it also
    does not increment and decrement (atomically) the count of every array it
    touches, which halves the cost of the closed loop. The engine's functions
    that allocate scratch space pass ``_nrt=True``. Use this decorator for
    your own observers and controllers too: they only read their inputs and
    write their outputs.

    Use bare (``@kernel``) or with a signature and options
    (``@kernel(signature, parallel=True, _nrt=True)``).
    """
    options.setdefault("cache", True)
    options.setdefault("error_model", "numpy")
    options.setdefault("_nrt", False)
    if callable(func) and not args:
        return njit(**options)(func)
    if func is None:
        return njit(**options)
    return njit(func, *args, **options)

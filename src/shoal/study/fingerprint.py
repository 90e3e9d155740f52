"""The fingerprint of a sweep's design: a SHA-256 over the base scenario data, the parameters, the
schemes, metrics, samples, seed, sampling and every drawn value (streamed, never held whole).
The store adds the code version and the resolved scenario (shoal.study.store).
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import numpy as np

from shoal.study.design import Sweep
from shoal.study.sampling import _BLOCK
from shoal.study.spec import FORMAT

# ---------------------------------------------------------------------------
# The fingerprint
# ---------------------------------------------------------------------------


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def _fingerprint_design(sweep: Sweep) -> str:
    """The hash of the design: base data, parameters, drawn values, schemes, metrics, seed."""
    h = hashlib.sha256()
    h.update(FORMAT.encode())
    h.update(
        _canonical(
            {
                "base": sweep.base,
                "parameters": [p.describe() for p in sweep.parameters],
                "schemes": sweep.scheme_names,
                "metrics": sweep.metrics,
                "samples": sweep.samples,
                "seed": sweep.seed,
                "sampling": sweep.spec.sampling,
                "n_runs": sweep.n_runs,
            }
        ).encode()
    )
    # the draws' row-major bytes, a block of samples at a time (never all held)
    _scan_draws(sweep, sweep.samples, h)
    return h.hexdigest()


EXTREMES_SCANNED = 1 << 17
"""Samples scanned for each random parameter's extreme draws when a sweep is checked."""


def _scan_draws(sweep: Sweep, n: int, h=None) -> tuple[int, ...]:
    """The samples (of the first ``n``) with each random parameter's smallest and largest
    draw; the draws' row-major bytes also go into the hash ``h`` when given."""
    low = high = None
    for start in range(0, n, _BLOCK):
        block = sweep.sample_draws(np.arange(start, min(start + _BLOCK, n)))
        if h is not None:
            h.update(np.ascontiguousarray(block, dtype="<f8").tobytes())
        if block.shape[1]:
            i_lo, i_hi = np.argmin(block, axis=0), np.argmax(block, axis=0)
            cols = np.arange(block.shape[1])
            b_lo, b_hi = block[i_lo, cols], block[i_hi, cols]
            if low is None:
                low, high = (b_lo, i_lo + start), (b_hi, i_hi + start)
            else:  # strictly better only: the first sample wins ties, as np.argmin does
                lo, hi = b_lo < low[0], b_hi > high[0]
                low = (np.where(lo, b_lo, low[0]), np.where(lo, i_lo + start, low[1]))
                high = (np.where(hi, b_hi, high[0]), np.where(hi, i_hi + start, high[1]))
    if low is None:
        return ()
    return tuple(sorted({int(i) for i in (*low[1], *high[1])}))


def _fingerprint(sweep: Sweep) -> str:
    """The sweep's fingerprint: the design, the sweep file's content, the resolved base
    scenario, shoal's version and the engine's source hash (:mod:`shoal.study.store`)."""
    from shoal.study.store import combine_fingerprint, fingerprint_parts

    return combine_fingerprint(fingerprint_parts(sweep, _fingerprint_design(sweep)))

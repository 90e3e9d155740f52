"""A sweep as resolved: its parameters (grid, list or random, with the leaves each one sets), the
design of cases (grid points x Monte-Carlo samples), the runs (cases x schemes) and their
chunks, and each case's scenario data.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shoal.study.paths import Trail, _is_number, apply_value, resolve_data, seed_from_sample
from shoal.study.sampling import _ndtr, _ndtri, _pcg64_uniforms, sample_seed, sample_seeds
from shoal.study.spec import SweepFile

__all__ = [
    "Parameter",
    "Sweep",
]

# ---------------------------------------------------------------------------
# The sweep: parameters, design and cases
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Parameter:
    """One varied quantity of a sweep (an ``independent`` wildcard gives one per match).

    Attributes:
        name: its column in the results.
        path: the dotted path as written (may hold ``*``).
        leaves: the concrete paths its value goes to.
        kind: ``values`` (a list), ``grid`` or ``random``.
        operation: ``set``, ``add`` or ``scale``.
        values: the list or grid values (empty for random ones).
        distribution, low, high, mean, std: the random ones' distribution.
        field: where it is in the sweep file (``parameters.2``).
    """

    name: str
    path: str
    leaves: tuple[Trail, ...]
    kind: str
    operation: str
    values: tuple = ()
    distribution: str | None = None
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None
    field: str = ""

    def from_uniform(self, u: np.ndarray) -> np.ndarray:
        """Map uniforms in [0, 1) to this parameter's distribution (inverse CDF)."""
        u = np.clip(u, np.finfo(float).tiny, 1.0 - np.finfo(float).eps / 2)
        if self.distribution == "uniform":
            return self.low + (self.high - self.low) * u
        a = 0.0 if self.low is None else _ndtr((self.low - self.mean) / self.std)
        b = 1.0 if self.high is None else _ndtr((self.high - self.mean) / self.std)
        x = self.mean + self.std * _ndtri(a + (b - a) * u)
        lo = -np.inf if self.low is None else self.low
        hi = np.inf if self.high is None else self.high
        return np.clip(x, lo, hi)

    def describe(self) -> dict:
        d = {
            "name": self.name,
            "path": self.path,
            "leaves": [".".join(t) for t in self.leaves],
            "kind": self.kind,
            "operation": self.operation,
            "field": self.field,
        }
        if self.kind == "random":
            d["distribution"] = self.distribution
            for k in ("low", "high", "mean", "std"):
                if getattr(self, k) is not None:
                    d[k] = getattr(self, k)
        else:
            d["values"] = list(self.values)
        return d


def _column_type(values: Sequence[Any]) -> str:
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int64"
    if all(_is_number(v) for v in values):
        return "float64"
    if all(isinstance(v, str) for v in values):
        return "string"
    return "json"


@dataclass
class Sweep:
    """A validated, expanded sweep: its base scenario data, parameters and design.

    Build with :func:`load_sweep`. ``design_values(case)`` gives a case's value
    of every parameter; :meth:`chunk_task` the work of one chunk.
    """

    spec: SweepFile
    source: str
    scenario_source: str
    base: dict
    parameters: tuple[Parameter, ...]
    scheme_names: tuple[str, ...]
    metrics: tuple[str, ...]
    samples: int
    chunk_size: int
    grid_values: tuple[tuple, ...]  # per grid point, the values of the grid parameters
    design_draws: np.ndarray | None  # (samples, n_random) if held (Latin hypercube), else None
    vessels_per_point: np.ndarray  # (n_points,): a case's vessels depend on its grid point only
    column_types: dict[str, str] = field(default_factory=dict)
    fingerprint_value: str | None = field(default=None, repr=False)  # see .fingerprint
    draw_extremes: tuple[int, ...] = ()  # samples drawing each random parameter's min and max
    checked_cases: int = 0  # cases resolved by load_sweep (the others: as their chunk runs)

    @property
    def fingerprint(self) -> str:
        """The sweep's fingerprint (:func:`_fingerprint`), computed on first use: it hashes
        every draw, which ``--check`` never needs."""
        if self.fingerprint_value is None:
            from shoal.study.fingerprint import _fingerprint

            self.fingerprint_value = _fingerprint(self)
        return self.fingerprint_value

    @fingerprint.setter
    def fingerprint(self, value: str) -> None:
        self.fingerprint_value = value

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def seed(self) -> int:
        return self.spec.seed

    @property
    def grid_parameters(self) -> tuple[Parameter, ...]:
        return tuple(p for p in self.parameters if p.kind != "random")

    @property
    def random_parameters(self) -> tuple[Parameter, ...]:
        return tuple(p for p in self.parameters if p.kind == "random")

    @property
    def n_points(self) -> int:
        return len(self.grid_values)

    @property
    def n_cases(self) -> int:
        return self.n_points * self.samples

    @property
    def n_schemes(self) -> int:
        return len(self.scheme_names)

    @property
    def n_runs(self) -> int:
        return self.n_cases * self.n_schemes

    @property
    def n_chunks(self) -> int:
        return -(-self.n_runs // self.chunk_size)

    def chunk_runs(self, index: int) -> range:
        start = index * self.chunk_size
        return range(start, min(start + self.chunk_size, self.n_runs))

    def chunk_rows(self, index: int) -> int:
        """Rows of chunk ``index`` (one per run and vessel)."""
        runs = self.chunk_runs(index)
        cases = np.arange(runs.start, runs.stop) // self.n_schemes
        return int(self.vessels_per_point[cases // self.samples].sum())

    @property
    def vessels_per_case(self) -> np.ndarray:
        """(n_cases,) vessels of each case (an array as long as the sweep)."""
        return np.repeat(self.vessels_per_point, self.samples)

    @property
    def random_values(self) -> np.ndarray:
        """(samples, n_random): every sample's draws (held in memory once asked for)."""
        if self.design_draws is None:
            self.design_draws = self.sample_draws(np.arange(self.samples))
        return self.design_draws

    def sample_draws(self, samples: Sequence[int] | np.ndarray) -> np.ndarray:
        """(len(samples), n_random): the draws of these samples, made on demand.

        Independent sampling draws each sample from its own seed, so a million
        samples need not be held: ``default_rng(sample_seed(seed, s)).random(n_random)``
        (vectorised), mapped through each distribution's inverse CDF.
        """
        samples = np.asarray(samples, dtype=np.int64).reshape(-1)
        randoms = self.random_parameters
        if self.design_draws is not None:
            return self.design_draws[samples]
        out = np.empty((samples.size, len(randoms)), order="F")
        if randoms:
            u = _pcg64_uniforms(sample_seeds(self.seed, samples), len(randoms))
            for j, p in enumerate(randoms):
                out[:, j] = p.from_uniform(u[j])
        return out

    def design_values(self, case: int, draws: np.ndarray | None = None) -> dict[str, Any]:
        """The value of every parameter in case ``case`` (by column name).

        ``draws``: the case's sample's row of :meth:`sample_draws`, if already made.
        """
        point, sample = divmod(case, self.samples)
        grid = iter(self.grid_values[point])
        rand = iter(self.sample_draws([sample])[0] if draws is None else draws)
        out = {}
        for p in self.parameters:
            out[p.name] = next(grid) if p.kind != "random" else float(next(rand))
        return out

    def case_data(self, case: int) -> dict:
        """The scenario data of case ``case``: the base with the case's values applied."""
        sample = case % self.samples
        return _case_data(
            self.base,
            self._assignments(),
            self.design_values(case),
            sample_seed=sample_seed(self.seed, sample),
        )

    def scenario(self, case: int):
        """The :class:`shoal.Scenario` of case ``case``."""
        return resolve_data(self.case_data(case), self.scenario_source)

    def _assignments(self) -> tuple:
        return tuple((p.name, p.leaves, p.operation) for p in self.parameters)

    def chunk_task(self, index: int, threads: int | None = None):

        from shoal.study.execution import ChunkTask

        runs = self.chunk_runs(index)
        first, last = runs.start // self.n_schemes, (runs.stop - 1) // self.n_schemes
        cases = []
        draws = self.sample_draws(np.arange(first, last + 1) % self.samples)  # in one go
        for c in range(first, last + 1):
            point, sample = divmod(c, self.samples)
            values = self.design_values(c, draws[c - first])
            cases.append((c, point, sample, sample_seed(self.seed, sample), tuple(values.values())))
        return ChunkTask(
            index=index,
            start=runs.start,
            stop=runs.stop,
            base=self.base,
            source=self.scenario_source,
            assignments=self._assignments(),
            cases=tuple(cases),
            n_schemes=self.n_schemes,
            metrics=self.metrics,
            columns=tuple(self.column_types.items()),
            threads=threads,
            fingerprint=self.fingerprint,
        )

    def describe(self) -> dict:
        """The sweep as resolved (for ``_sweep.json``)."""
        return {
            "name": self.name,
            "description": self.spec.description,
            "source": self.source,
            "scenario": self.spec.scenario,
            "scenario_source": self.scenario_source,
            "schemes": list(self.scheme_names),
            "samples": self.samples,
            "sampling": self.spec.sampling,
            "seed": self.seed,
            "n_points": self.n_points,
            "n_cases": self.n_cases,
            "n_runs": self.n_runs,
            "chunk_size": self.chunk_size,
            "n_chunks": self.n_chunks,
            "parameters": [p.describe() for p in self.parameters],
            "grid": [p.name for p in self.grid_parameters],
            "random": [p.name for p in self.random_parameters],
            "metrics": list(self.metrics),
            "columns": dict(self.column_types),
            "base_scenario": self.base,
        }


def _case_data(
    base: dict, assignments: Sequence, values: Mapping[str, Any], *, sample_seed: int
) -> dict:
    """A case's scenario data: the base with its values applied; ``sample_seed``, the seed
    of the case's sample, gives its sea where the sweep sets ``environment.seed = "sample"``."""
    data = copy.deepcopy(base)
    for name, leaves, operation in assignments:
        apply_value(data, leaves, values[name], operation)
    seed_from_sample(data, sample_seed)
    data.setdefault("simulation", {})["record_interval"] = 0.0
    return data

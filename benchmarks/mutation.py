"""Mutation testing of shoal's core, on demand (not part of CI).

Each mutant is one small change to one module of the core (an operator swapped,
a comparison flipped, a number moved by one, a condition negated, a loop
skipped, ...), made by Cosmic Ray's mutation operators (``pip install -e
".[mutation]"``). The tests that cover that module then run against it; the
mutant is *killed* when they fail (or run past the timeout) and *survives* when
they pass. The score is killed / (mutants - those judged equivalent).

Why Cosmic Ray: it writes each mutant into the source file, so Numba compiles
the mutant itself, inside the kernels too (this script keeps one Numba cache,
``NUMBA_CACHE_DIR``, and drops from it the compiled code of the mutated module
and of the kernel modules that import from it, which Numba would load stale).
mutmut 3 instead routes calls through Python "trampolines" that pick the mutant
at run time; compiled kernels call each other directly, so it was not tried.

Safety: the mutants are written into a copy of the repository in a temporary
folder (``$TMPDIR/shoal-mutation-*/work``), never into the working tree, and that
copy's Numba cache is its own (kept beside it for the next run).

Usage (one process, niced; results are appended to --out, so a rerun resumes
and skips the mutants already done)::

    nice -n 19 python benchmarks/mutation.py                      # the whole scope
    nice -n 19 python benchmarks/mutation.py --modules control/observers.py
    nice -n 19 python benchmarks/mutation.py --sample 20 --seed 1  # 20 per module
    python benchmarks/mutation.py --report                         # score of --out
    python benchmarks/mutation.py --list                           # scope and test map

The scope is :data:`SCOPE` (module -> the test files that cover it).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# The core and, per module, the tests that cover it (only those run against its mutants:
# a full suite per mutant would take hours). -x stops at the first failure.
_AWAY = "tests/test_away_from_defaults.py"
_MUST = "tests/test_checks_must_fail.py"
_NOT_SLOW = ["-m", "not slow"]  # test_engine's solve_ivp comparison takes minutes
_ENGINE = [_AWAY, "tests/test_engine.py", "tests/test_observers.py", *_NOT_SLOW]
_OPTIONS = [*_ENGINE, f"{_MUST}::test_file_defaults_are_the_python_defaults"]
_OPTIONS += [f"{_MUST}::test_record_interval_tolerance_holds_where_the_quotient_overflows"]
_OPTIONS += [
    f"tests/test_validation.py::test_{t}"
    for t in (
        "rule_rejects_by_field",
        "step_count_message_gives_time_and_memory",
        "step_count_exact_beyond_floats",
    )
]
_SCENARIO = ["tests/test_checks_must_fail.py", "tests/test_validation.py"]
_SCENARIO += ["tests/test_scenario_files.py"]
_SCENARIO += ["tests/test_plugin_files.py::test_two_files_of_one_name_do_not_clash"]
_SWEEP = ["tests/test_sweeps.py::test_design_layout_and_seeds"]
_SWEEP += ["tests/test_sweeps.py::test_latin_hypercube_and_truncated_normal"]
# test_tables' CLI runs of whole scenarios take minutes: the claim checks' and the metric
# tables' own tests are enough (-k applies to every file of the command)
_CLAIMS = ["-k", "claim or formation or commanded or table3 or estimation or saturated"]
_FAST_TABLES = ["-k", "not (declares_its_own or fleet_of_our_own or six_vessels)"]
SCOPE: dict[str, list[str]] = {
    "control/observers.py": [_AWAY, "tests/test_observers.py"],
    "control/controllers.py": [_AWAY, "tests/test_engine.py", *_NOT_SLOW],
    "control/saturation.py": ["tests/test_saturation.py", _AWAY],
    "engine/kernel.py": _ENGINE,
    "model/vessel.py": [
        "tests/test_vessel.py",
        _AWAY,
        f"{_MUST}::test_nominal_symmetry_has_a_rounding_tolerance",
    ],
    "model/disturbances.py": [
        "tests/test_disturbances.py",
        _AWAY,
        f"{_MUST}::test_disturbance_arrays_of_another_shape_are_refused",
    ],
    "guidance/path.py": ["tests/test_path.py", _AWAY, f"{_MUST}::test_path_start_bounds_in_python"],
    "guidance/formation.py": ["tests/test_path.py", _AWAY],
    "engine/options.py": _OPTIONS,
    "engine/simulation.py": _ENGINE,
    "report/metrics.py": [
        "tests/test_tables.py",
        "tests/test_metadata.py",
        *_ENGINE,
        *_FAST_TABLES,
    ],
    "report/html.py": ["tests/test_tables.py", *_CLAIMS],
    "scenario/schema.py": _SCENARIO,
    "scenario/files.py": _SCENARIO,
    "study/sampling.py": ["tests/test_metadata.py", "tests/test_validation.py", *_SWEEP],
    "study/store.py": [
        "tests/test_metadata.py",
        "tests/test_sweep_overwrite_keeps_user_files.py",
        "tests/test_sweep_faults.py",
        "-k",
        "not dask",
    ],
}

# Functions of a module outside the core's behaviour (text of messages, progress bars, the
# report's HTML): their mutants are not generated. Only report/html.py is trimmed: its
# claim checks are the core, its page layout is not.
ONLY_FUNCTIONS: dict[str, set[str]] = {"report/html.py": {"claim_checks", "reference_info"}}

# Cosmic Ray operators used. Left out: bitwise operators (shoal computes no bit masks, so
# each would be a trivially killed type error or an equivalent), `is` comparisons, and the
# operators that rewrite whole statements (RemoveDecorator, VariableReplacer/Inserter,
# ExceptionReplacer), whose mutants are mostly crashes at import.
_ARITH = ("Add", "Sub", "Mul", "Div", "FloorDiv", "Mod", "Pow")
_CMP = ("Eq", "NotEq", "Lt", "LtE", "Gt", "GtE")
OPERATORS = (
    [f"core/ReplaceBinaryOperator_{a}_{b}" for a in _ARITH for b in _ARITH[:5] if a != b]
    + [f"core/ReplaceComparisonOperator_{a}_{b}" for a in _CMP for b in _CMP if a != b]
    + [
        "core/ReplaceUnaryOperator_USub_UAdd",
        "core/ReplaceUnaryOperator_Delete_USub",
        "core/ReplaceUnaryOperator_Delete_Not",
        "core/AddNot",
        "core/ReplaceTrueWithFalse",
        "core/ReplaceFalseWithTrue",
        "core/ReplaceAndWithOr",
        "core/ReplaceOrWithAnd",
        "core/ReplaceBreakWithContinue",
        "core/ReplaceContinueWithBreak",
        "core/NumberReplacer",
        "core/ZeroIterationForLoop",
    ]
)

# Survivors judged equivalent (no test can tell them apart from the original), by module
# and the mutated line as Cosmic Ray writes it (stripped): the reason is in the report.
EQUIVALENT: dict[tuple[str, str], str] = {}
_EQUIVALENT_FILE = Path(__file__).with_name("mutation_equivalent.json")
if _EQUIVALENT_FILE.exists():
    for _item in json.loads(_EQUIVALENT_FILE.read_text()):
        EQUIVALENT[_item["module"], _item["mutant_line"]] = _item["why"]

_COPY = ("src", "tests", "benchmarks", "scenarios", "sweeps", "examples", "docs", "README.md")


def _copy_repo(repo: Path, dest: Path) -> None:
    """The parts of the repository the tests read, copied to dest (mutants go there)."""
    for name in _COPY:
        src = repo / name
        if src.is_dir():
            shutil.copytree(
                src, dest / name, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc")
            )
        elif src.exists():
            shutil.copy2(src, dest / name)
    shutil.copy2(repo / "pyproject.toml", dest / "pyproject.toml")
    # A mutant that fails a property needs no minimal example: no shrinking (it took
    # minutes per killed mutant), the same examples otherwise (the suite's profile).
    with (dest / "tests" / "conftest.py").open("a", encoding="utf-8") as f:
        f.write(_NO_SHRINK)


_NO_SHRINK = """

# added by benchmarks/mutation.py in its copy only
from hypothesis import Phase as _Phase

settings.register_profile(
    "mutation",
    parent=settings.get_profile("shoal"),
    phases=[_Phase.explicit, _Phase.reuse, _Phase.generate],
)
settings.load_profile("mutation")
"""


def _definition_name(node) -> str | None:
    """Name of the innermost function around a parso node (None at module level)."""
    while node is not None:
        if node.type == "funcdef":
            return node.name.value
        node = node.parent
    return None


def _outer_function(node) -> str | None:
    """Name of the outermost function around a parso node (None at module level)."""
    name = None
    while node is not None:
        if node.type == "funcdef":
            name = node.name.value
        node = node.parent
    return name


def enumerate_mutants(module: str) -> list[dict]:
    """Every mutation of OPERATORS in src/shoal/<module>, in a fixed order."""
    import cosmic_ray.plugins
    from cosmic_ray.ast import ast_nodes, get_ast

    code = (REPO / "src" / "shoal" / module).read_text(encoding="utf-8")
    tree = get_ast(code)
    lines = code.splitlines()
    keep = ONLY_FUNCTIONS.get(module)
    out = []
    for name in OPERATORS:
        op = cosmic_ray.plugins.get_operator(name)()
        occurrence = 0
        for node in ast_nodes(tree):
            for start, _end in op.mutation_positions(node):
                line = lines[start[0] - 1]
                docstring = line.strip().startswith(('"""', "'''"))
                where = _outer_function(node)
                if not docstring and (keep is None or where in keep):
                    out.append(
                        {
                            "module": module,
                            "operator": name,
                            "occurrence": occurrence,
                            "line": start[0],
                            "function": _definition_name(node),
                        }
                    )
                occurrence += 1
    return out


def sampled_mutants(module: str, sample: int | None, seed: int) -> list[dict]:
    """A seeded sample of the module's mutants (all if sample is None).

    The sample of k is the first k of the sample of any larger size with the same seed
    (random.sample draws one index at a time), so a larger --sample extends a run.
    """
    mutants = enumerate_mutants(module)
    if sample is not None and sample < len(mutants):
        mutants = random.Random(f"{seed}:{module}").sample(mutants, sample)
    return sorted(mutants, key=lambda m: (m["operator"], m["occurrence"]))


def _mutate(code: str, operator: str, occurrence: int) -> str | None:
    import cosmic_ray.plugins
    from cosmic_ray.mutating import mutate_code

    return mutate_code(code, cosmic_ray.plugins.get_operator(operator)(), occurrence)


def _changed_line(original: str, mutated: str) -> tuple[str, str]:
    """(original line, mutated line) of the first line that differs, stripped."""
    for a, b in zip(original.splitlines(), mutated.splitlines(), strict=False):
        if a != b:
            return a.strip(), b.strip()
    return "", ""


def _run_tests(root: Path, tests: list[str], cache: Path, timeout: float) -> tuple[str, float]:
    """Outcome ('passed', 'failed', 'timeout') of the tests in the copy at root."""
    env = dict(os.environ)
    env.update(
        PYTHONPATH=str(root / "src"),
        PYTHONDONTWRITEBYTECODE="1",  # a mutant and its original may share an mtime
        NUMBA_CACHE_DIR=str(cache),
        HOME=str(root / "home"),
    )
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]
    start = time.perf_counter()
    proc = subprocess.Popen(
        cmd,
        cwd=root,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # a timeout kills the whole group
    )
    try:
        rc = proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        rc = None
    finally:
        if proc.poll() is None:  # a timeout, or this script stopped: no stray tests
            os.killpg(proc.pid, 9)
            proc.wait()
    if rc is None:
        return "timeout", time.perf_counter() - start
    return ("passed" if rc == 0 else "failed"), time.perf_counter() - start


# Numba caches a function against its own source file only: a kernel that inlines a
# function of a mutated module would load stale from the cache. So the compiled code of the
# mutated module and of every kernel module that imports it (transitively) is dropped before
# and after each mutant; the rest stays compiled (one shared cache, NUMBA_CACHE_DIR).
def _importers(root: Path) -> dict[str, set[str]]:
    """Module stem -> itself and the stems of the modules that import from it, transitively.

    Only imports of functions (lower case) and constants (upper case) count: classes
    (CamelCase) are not compiled into a kernel, and *_SIGNATURE names are Numba types,
    which no operator here can mutate.
    """
    import re

    pkg = root / "src" / "shoal"
    stems = {p.stem: p for p in pkg.glob("*/*.py")}
    direct: dict[str, set[str]] = {s: set() for s in stems}
    pattern = re.compile(r"^from shoal\.\w+\.(\w+) import (\([^)]*\)|[^\n]*)", re.M)
    for stem, path in stems.items():
        for dep, names in pattern.findall(path.read_text(encoding="utf-8")):
            names = {n.strip() for n in names.strip("()").replace("\n", ",").split(",")}
            names = {n.split("#")[0].strip() for n in names} - {""}
            names = {n for n in names if not n.endswith("_SIGNATURE")}
            compiled = {n for n in names if n.lower() == n or n.upper() == n}
            if dep in direct and compiled:
                direct[dep].add(stem)
    out = {}
    for stem in stems:
        seen, todo = {stem}, [stem]
        while todo:
            for s in direct[todo.pop()]:
                if s not in seen:
                    seen.add(s)
                    todo.append(s)
        out[stem] = seen
    return out


def _drop_compiled(cache: Path, stems: set[str]) -> None:
    if not cache.exists():
        return
    for p in cache.rglob("*.nb[ic]"):
        if p.name.split(".", 1)[0] in stems:
            p.unlink(missing_ok=True)


def _done(out: Path) -> dict[tuple, dict]:
    if not out.exists():
        return {}
    rows = [json.loads(x) for x in out.read_text().splitlines() if x.strip()]
    return {_key(r): r for r in rows}


def run(
    modules: list[str],
    sample: int | None,
    seed: int,
    out: Path,
    timeout: float,
    repo: Path = REPO,
    only: set[tuple] | None = None,
    check_baseline: bool = True,
) -> None:
    """Run the mutants of modules (a seeded sample of each, or all), appending to out.

    repo is the tree whose tests run (a checkout of another commit for a score "before");
    only, if given, restricts the run to these (module, operator, occurrence).
    check_baseline: first run the tests without a mutant (they must pass; it also sets
    the timeout to 3 x their time + 60 s); without it, the timeout is timeout.
    """
    done = _done(out)
    # A fixed place per tree, so that the next run finds the kernels compiled (Numba keys
    # its cache by the source's path and stamp; copy2 keeps the stamps). "dirty" marks a
    # cache that may hold a mutant's code (a run stopped mid-mutant): it is then cleared.
    tag = hashlib.sha256(str(repo).encode()).hexdigest()[:12]
    base = Path(tempfile.gettempdir()) / f"shoal-mutation-{tag}"
    work, cache, dirty = base / "work", base / "numba", base / "dirty"
    if dirty.exists():
        shutil.rmtree(cache, ignore_errors=True)
        dirty.unlink()
    shutil.rmtree(work, ignore_errors=True)
    try:
        _copy_repo(repo, work)
        (work / "home").mkdir()
        importers = _importers(work)
        baselines: dict[tuple, float] = {}  # tests -> their time without a mutant (s)
        for module in modules:
            # test files this tree has (a tree from before a test file was added lacks it)
            tests = [
                t
                for t in SCOPE[module]
                if not t.startswith("tests/") or (repo / t.split("::")[0]).exists()
            ]
            mutants = sampled_mutants(module, sample, seed)
            if only is not None:
                mutants = [m for m in mutants if _key(m) in only]
            todo = [m for m in mutants if _key(m) not in done]
            print(f"{module}: {len(mutants)} mutants ({len(todo)} to run), tests {tests}")
            if not todo:
                continue
            stems = importers[Path(module).stem]
            _drop_compiled(cache, stems)
            if not check_baseline:
                baselines[tuple(tests)] = 0.0
            if tuple(tests) not in baselines:  # once per set of tests
                base, base_s = _run_tests(work, tests, cache, timeout=1800)
                if base != "passed":
                    raise SystemExit(f"{module}: the tests fail without a mutant ({base})")
                baselines[tuple(tests)] = base_s
                print(f"  tests without a mutant: {base_s:.1f} s")
            limit = max(timeout, 3 * baselines[tuple(tests)] + 60)  # + 60 s: a compile
            path = work / "src" / "shoal" / module
            original = path.read_text(encoding="utf-8")
            try:
                for m in todo:
                    mutated = _mutate(original, m["operator"], m["occurrence"])
                    if mutated is None:
                        continue
                    _drop_compiled(cache, stems)
                    dirty.touch()
                    path.write_text(mutated, encoding="utf-8")
                    outcome, seconds = _run_tests(work, tests, cache, limit)
                    path.write_text(original, encoding="utf-8")
                    _drop_compiled(cache, stems)
                    dirty.unlink()
                    before, after = _changed_line(original, mutated)
                    row = dict(m, outcome=outcome, seconds=round(seconds, 1))
                    row.update(original_line=before, mutant_line=after)
                    with out.open("a") as f:
                        f.write(json.dumps(row) + "\n")
                    print(f"  {outcome:8s} {seconds:6.1f} s  {module}:{m['line']}  {after}")
            finally:
                path.write_text(original, encoding="utf-8")
                _drop_compiled(cache, stems)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _key(m: dict) -> tuple:
    return (m["module"], m["operator"], m["occurrence"])


def report(
    out: Path, modules: list[str], keys: set[tuple] | None = None, base: Path | None = None
) -> dict:
    """Killed / total per module and overall, equivalents excluded; prints the survivors.

    keys, if given, restricts the count to these mutants (a sample). base, if given, is the
    results file of an earlier run whose survivors out reran (--survivors-of): its mutants
    count with their result in out where out has one.
    """
    merged = dict(_done(base)) if base is not None else {}
    merged.update(_done(out))
    rows = [r for k, r in merged.items() if r["module"] in modules]
    rows = [r for r in rows if keys is None or _key(r) in keys]
    total = {"killed": 0, "survived": 0, "equivalent": 0, "seconds": 0.0}
    print(f"{'module':28s} {'killed':>7s} {'total':>6s} {'equiv':>6s} {'score':>7s}")
    survivors = []
    for module in modules:
        mine = [r for r in rows if r["module"] == module]
        if not mine:
            continue
        killed = sum(r["outcome"] != "passed" for r in mine)
        equivalent = [r for r in mine if r["outcome"] == "passed" and _equivalent(r)]
        alive = [r for r in mine if r["outcome"] == "passed" and not _equivalent(r)]
        survivors += alive
        n = len(mine) - len(equivalent)
        score = killed / n if n else 1.0
        print(f"{module:28s} {killed:7d} {n:6d} {len(equivalent):6d} {100 * score:6.1f}%")
        total["killed"] += killed
        total["survived"] += len(alive)
        total["equivalent"] += len(equivalent)
        total["seconds"] += sum(r["seconds"] for r in mine)
    n = total["killed"] + total["survived"]
    total["score"] = total["killed"] / n if n else 1.0
    print(
        f"{'all':28s} {total['killed']:7d} {n:6d} {total['equivalent']:6d} "
        f"{100 * total['score']:6.1f}%   ({total['seconds'] / 60:.1f} min of test runs)"
    )
    if survivors:
        print("\nsurvivors:")
        for r in survivors:
            print(f"  {r['module']}:{r['line']} ({r['function']}): {r['original_line']}")
            print(f"  {' ' * len(r['module'])}   -> {r['mutant_line']}")
    return total


def _equivalent(row: dict) -> bool:
    return (row["module"], row["mutant_line"]) in EQUIVALENT


def _terminate(signum, frame):
    raise SystemExit(128 + signum)  # runs the finally blocks: the temporary copy is removed


def main(argv: list[str] | None = None) -> int:
    import signal

    signal.signal(signal.SIGTERM, _terminate)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--modules", help="comma-separated modules of SCOPE (default: all)")
    ap.add_argument("--sample", type=int, help="a seeded sample of this many mutants per module")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=120.0, help="least timeout per mutant (s)")
    default_out = Path(tempfile.gettempdir()) / "shoal-mutation.jsonl"
    ap.add_argument("--out", type=Path, default=default_out, help="results (JSON lines)")
    ap.add_argument(
        "--repo", type=Path, default=REPO, help="tree whose tests run (default: this one)"
    )
    ap.add_argument(
        "--survivors-of",
        type=Path,
        help="run only the mutants that survived in this results file, and count its others "
        "with the results of --out (a score 'after' more tests)",
    )
    ap.add_argument(
        "--no-baseline",
        action="store_true",
        help="skip the run of each module's tests without a mutant (known to pass)",
    )
    ap.add_argument("--report", action="store_true", help="only print the score of --out")
    ap.add_argument("--list", action="store_true", help="print the scope and mutant counts")
    args = ap.parse_args(argv)
    modules = args.modules.split(",") if args.modules else list(SCOPE)
    unknown = [m for m in modules if m not in SCOPE]
    if unknown:
        ap.error(f"--modules: {unknown} not in the scope; expected some of {list(SCOPE)}")
    if args.list:
        for m in modules:
            print(f"{m:28s} {len(enumerate_mutants(m)):5d} mutants  tests: {' '.join(SCOPE[m])}")
        return 0
    if not args.report:
        start = time.perf_counter()
        only = None
        if args.survivors_of is not None:
            only = {k for k, r in _done(args.survivors_of).items() if r["outcome"] == "passed"}
        run(
            modules,
            args.sample,
            args.seed,
            args.out,
            args.timeout,
            args.repo.resolve(),
            only,
            not args.no_baseline,
        )
        print(f"wall time {(time.perf_counter() - start) / 60:.1f} min")
    keys = None
    if args.sample is not None:
        keys = {_key(m) for mod in modules for m in sampled_mutants(mod, args.sample, args.seed)}
    total = report(args.out, modules, keys, args.survivors_of)
    return 0 if total["score"] >= 0.9 else 1


if __name__ == "__main__":
    sys.exit(main())

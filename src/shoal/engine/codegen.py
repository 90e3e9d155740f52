"""One compiled kernel per scheme: the engine's template with the scheme's functions bound in.

:mod:`shoal.engine.kernel` is the source of the closed loop. For each combination of
observer and controller kernels, :func:`scheme_kernel` writes a copy of that source in
which the block between its ``BINDINGS`` markers binds the scheme's own functions as
module globals, imports it, and returns the module (its ``start_batch`` and
``advance_batch``). Numba then compiles the observer's and controller's calls as direct
calls, which LLVM can inline across, instead of calls through first-class function
values.

The copy lives in the compile cache (``<cache>/schemes/scheme_<key>.py``), named by a key
made from the template's text, the engine's source hash and the identity of every bound
function: its name, the text of its source file, the values of the constants it reads
from its globals (also those imported from elsewhere) and the same of every compiled
function it calls. So the compiled kernel is cached on disk like the rest of shoal, and an
edit of a plug-in's file gives a new key (a new kernel) rather than a stale one. A
function whose key cannot be known from files (a closure, or code without a source file)
gets a kernel compiled in memory, once per process.

Observer kernels may include a discrete-time ``update`` (see
:class:`shoal.control.observers.ObserverKernels`); controllers that read the fleet set
``coupled = True`` (see :class:`shoal.control.controllers.Controller`).
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
import threading
from pathlib import Path

import numba
import numpy as np
from numba.core.registry import CPUDispatcher

from shoal.engine import jit

__all__ = ["scheme_kernel", "scheme_key", "is_ready", "bound"]

_TEMPLATE = Path(__file__).with_name("kernel.py")
_BEGIN = "# BINDINGS:"
_END = "# END BINDINGS"
_BOUND: dict[str, tuple] = {}
_LOADED: dict[str, object] = {}
_LOCK = threading.Lock()


def bound(key: str) -> tuple:
    """The functions a generated kernel binds (called from the generated module)."""
    return _BOUND[key]


def inlined(fn: CPUDispatcher) -> CPUDispatcher:
    """``fn``'s Python function compiled with the same options, to be inlined into its
    callers at Numba's IR level (``inline="always"``); not cached on its own (the kernel
    that inlines it is)."""
    options = {k: v for k, v in fn.targetoptions.items() if k != "nopython"}
    options.update(inline="always", cache=False)
    return numba.njit(**options)(fn.py_func)


def _template() -> tuple[str, str, str]:
    text = _TEMPLATE.read_text()
    head, rest = text.split(_BEGIN, 1)
    _, tail = rest.split(_END, 1)
    return head, tail, text


def _global_names(py) -> list[str]:
    """The names ``py``'s code reads (globals and attributes), nested code objects
    (comprehensions) included, sorted."""
    code = py.__code__
    names = set(code.co_names)
    for const in code.co_consts:
        if inspect.iscode(const):
            names.update(const.co_names)
    return sorted(names)


def _called_dispatchers(fn: CPUDispatcher) -> list[CPUDispatcher]:
    """The compiled functions ``fn``'s code names as globals (one level)."""
    glb = fn.py_func.__globals__
    return [glb[n] for n in _global_names(fn.py_func) if isinstance(glb.get(n), CPUDispatcher)]


def _constant_text(value) -> str | None:
    """A global's value as Numba freezes it into compiled code, or None if not a constant."""
    if isinstance(value, bool | int | float | complex | str | bytes) or value is None:
        return repr(value)
    if isinstance(value, np.ndarray):
        return f"array{value.shape}{value.dtype}:{hashlib.sha256(value.tobytes()).hexdigest()}"
    if isinstance(value, tuple) and all(_constant_text(v) is not None for v in value):
        return repr(tuple(_constant_text(v) for v in value))
    return None


def _constants(py) -> str:
    """The values of the constants ``py`` reads from its globals (and as attributes of the
    modules it names): Numba compiles them in, and they may come from another file."""
    names = _global_names(py)
    glb = py.__globals__
    out = []
    for name in names:
        if name not in glb:
            continue
        value = glb[name]
        if inspect.ismodule(value):
            for attr in names:
                text = _constant_text(getattr(value, attr, _MISSING))
                if text is not None:
                    out.append(f"{name}.{attr}={text}")
            continue
        text = _constant_text(value)
        if text is not None:
            out.append(f"{name}={text}")
    return ";".join(out)


_MISSING = object()


def _identity(fn: CPUDispatcher, seen: dict[int, str | None]) -> str | None:
    """What fixes ``fn``'s compiled code, as text; None if files cannot tell (closures)."""
    if id(fn) in seen:
        return seen[id(fn)] or None
    seen[id(fn)] = ""  # recursion guard
    py = fn.py_func
    if py.__closure__ or getattr(py, "__defaults__", None):
        seen[id(fn)] = None
        return None
    try:
        source = Path(inspect.getsourcefile(py) or "").read_bytes()
    except (OSError, TypeError):
        seen[id(fn)] = None
        return None
    # not the module's name: the same file loaded from two places compiles the same code
    parts = [f"{py.__qualname__}:{hashlib.sha256(source).hexdigest()}"]
    parts.append(repr(sorted((k, repr(v)) for k, v in fn.targetoptions.items())))
    parts.append(_constants(py))
    for callee in _called_dispatchers(fn):
        if callee is fn:
            continue
        ident = _identity(callee, seen)
        if ident is None and seen.get(id(callee)) is None:
            seen[id(fn)] = None
            return None
        parts.append(ident or "")
    text = "|".join(parts)
    seen[id(fn)] = text
    return text


def _bindings(
    key: str,
    discrete: bool,
    coupled: bool,
    sampled: bool,
    cached: bool,
    world: bool = False,
    network: bool = False,
) -> str:
    """The generated BINDINGS block (see the template's own)."""
    lines = [
        _BEGIN + " generated by shoal.engine.codegen for one scheme",
        "from shoal.engine.codegen import bound as _bound",
        "from shoal.engine.codegen import inlined as _jit_inline",
        "",
    ]
    if not cached:
        lines += [
            "from shoal.engine.jit import kernel as _jit_kernel",
            "",
            "",
            "def kernel(func=None, /, *args, **options):",
            '    """This scheme cannot be cached on disk: compile in memory."""',
            '    options["cache"] = False',
            "    return _jit_kernel(func, *args, **options)",
            "",
            "",
        ]
    lines += [
        f'_FNS = _bound("{key}")',
        "obs_init = _FNS[0]",
        "# the hot ones compiled again here, inlined where they are called (numba IR level)",
        "obs_estimate = _jit_inline(_FNS[1])",
        "_user_control = _jit_inline(_FNS[4])",
    ]
    if discrete:
        lines += [
            "_user_update = _FNS[3]",
            "",
            "",
            "@kernel",
            "def obs_derivative(p, m, t, z, meas, tau, dz):",
            '    """A discrete-time observer: its state only changes at samples."""',
            "    for j in range(dz.shape[0]):",
            "        dz[j] = 0.0",
            "",
            "",
            "@kernel",
            "def obs_update(p, m, t, period, z, meas, tau):",
            "    _user_update(p, m, t, period, z, meas, tau)",
        ]
    else:
        lines += [
            "obs_derivative = _jit_inline(_FNS[2])",
            "",
            "",
            "@kernel",
            "def obs_update(p, m, t, period, z, meas, tau):",
            '    """A continuous-time observer has no discrete update."""',
        ]
    if coupled:
        lines += ["", "", "control = _user_control", "COUPLED = True"]
    else:
        lines += [
            "",
            "",
            '@kernel(inline="always")',
            "def control(p, m, t, meas, ref, theta_hat, fleet, i, out):",
            '    """An uncoupled controller: it does not read the fleet."""',
            "    _user_control(p, m, t, meas, ref, theta_hat, out)",
            "",
            "",
            "COUPLED = False",
        ]
    lines += [f"SAMPLED = {bool(sampled)}", f"WORLD = {bool(world)}",
              f"NETWORK = {bool(network)}", "", "", ""]  # fmt: skip
    return "\n".join(lines)


def scheme_key(
    fns: tuple,
    discrete: bool,
    coupled: bool,
    sampled: bool = False,
    world: bool = False,
    network: bool = False,
) -> tuple[str, bool]:
    """(key, cacheable) of a scheme's bound functions (init, estimate, derivative, update or
    None, control)."""
    _, _, template = _template()
    h = hashlib.sha256()
    h.update(template.encode())
    h.update(jit.cache_dir().name.encode())
    h.update(numba.__version__.encode())
    h.update(f"discrete={discrete} coupled={coupled} sampled={sampled}".encode())
    if world:  # (only then: the paper's keys stay as they were)
        h.update(b" world=True")
    if network:
        h.update(b" network=True")
    seen: dict[int, str | None] = {}
    cacheable = True
    for fn in fns:
        if fn is None:
            h.update(b"none")
            continue
        ident = _identity(fn, seen)
        if ident is None:
            cacheable = False
            ident = f"uncached:{id(fn)}:{os.getpid()}"
        h.update(ident.encode())
    return h.hexdigest()[:20], cacheable


def _source(
    key: str,
    discrete: bool,
    coupled: bool,
    sampled: bool,
    cached: bool,
    world: bool = False,
    network: bool = False,
) -> str:
    """The generated module's text: the template with this scheme's bindings."""
    head, tail, _ = _template()
    bindings = _bindings(key, discrete, coupled, sampled, cached, world, network)
    text = head + bindings + tail.lstrip("\n")
    return (
        f'"""Generated by shoal.engine.codegen from shoal/engine/kernel.py (key {key}): '
        'do not edit."""\n' + text.split('"""', 2)[2]
    )


def scheme_kernel(
    fns: tuple,
    discrete: bool = False,
    coupled: bool = False,
    sampled: bool = False,
    world: bool = False,
    network: bool = False,
):
    """The compiled kernel module of a scheme (``start_batch``, ``advance_batch``).

    Args:
        fns: (init, estimate, derivative, update or None, control), compiled functions.
        discrete: the observer steps once per sample with ``update`` (its derivative is
            not used).
        coupled: the controller's kernel takes the fleet's measurements
            ``control(p, model, t, meas, ref, theta_hat, fleet, i, out)``.
        sampled: sampled-data control (a control period); else continuous control. Each
            compiles only its own path.
        world: runs with conditions (sea, sensors, actuators: :mod:`shoal.engine.world`).
        network: cooperative runs (formation laws over a network, collision avoidance:
            :mod:`shoal.engine.network`); the whole fleet advances per step.
    """
    key, cacheable = scheme_key(fns, discrete, coupled, sampled, world, network)
    with _LOCK:
        module = _LOADED.get(key)
        if module is not None:
            return module
        _BOUND[key] = tuple(fns)
        text = _source(key, discrete, coupled, sampled, cacheable, world, network)
        name = f"shoal_scheme_{key}"
        folder = jit.cache_dir() / "schemes"
        temporary = None
        if cacheable:
            path = folder / f"scheme_{key}.py"
            try:
                _write_once(path, text)
            except OSError:  # a cache folder we cannot write: compile in memory instead
                cacheable = False
                text = _source(key, discrete, coupled, sampled, False, world, network)
        if not cacheable:
            temporary = tempfile.mkdtemp(prefix="shoal-scheme-")
            path = Path(temporary) / f"scheme_{key}.py"
            path.write_text(text)
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # Numba's cache finds the module by name when it loads
        try:
            spec.loader.exec_module(module)
        except BaseException:
            sys.modules.pop(name, None)
            raise
        finally:
            if temporary is not None:
                path.unlink(missing_ok=True)
                os.rmdir(temporary)
        _LOADED[key] = module
        return module


def is_ready(
    fns: tuple,
    discrete: bool = False,
    coupled: bool = False,
    sampled: bool = False,
    world: bool = False,
    network: bool = False,
) -> bool:
    """Whether :func:`scheme_kernel` would find this scheme's kernel loaded or on disk
    (False: it compiles, about 15 s)."""
    key, cacheable = scheme_key(fns, discrete, coupled, sampled, world, network)
    if key in _LOADED:
        return True
    if not cacheable:
        return False
    try:
        return any(jit.cache_dir().rglob(f"scheme_{key}.advance_batch-*.nbi"))
    except OSError:
        return False


def _write_once(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` unless it already holds it (its modification time is the
    stamp Numba's cache checks, so an unchanged file is never rewritten)."""
    try:
        if path.read_text() == text:
            return
    except OSError:
        pass
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".scheme-", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise

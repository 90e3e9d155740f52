"""The user's own observers and controllers: classes named in scenario files.

A scheme's ``observer`` or ``controller`` may name a class instead of a built-in:

- ``"package.module:Class"``: a class in an importable module;
- ``"./file.py:Class"`` (or any path ending in ``.py``): a class in a Python file,
  relative to the scenario file's folder (absolute paths too);
- ``"NAME"``: a plug-in registered by an installed distribution under the entry-point
  group ``shoal.observers`` or ``shoal.controllers`` (``NAME = "package.module:Class"``).

In a table, ``class`` names the class and every other key is a keyword argument of
its constructor: ``{ class = "./leso.py:LinearESO", w0 = 4.0 }``.

:func:`build` loads the class, checks that it is a :class:`shoal.Observer` or
:class:`shoal.Controller`, constructs it, and :func:`probe` compiles and runs its
kernels once on a small input. Every failure is a :class:`PluginError` whose message
names the class and its file (never a Numba traceback): a missing file, module or
class, a class of the wrong kind, a bad keyword argument, a kernel with the wrong
signature, a kernel that fails to compile, and a kernel that reads past its
parameter vector when the class declares ``n_parameters``.

A file is imported once per process under a module name made from its absolute path,
so two files both named ``leso.py`` do not replace each other.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import importlib.util
import inspect
import re
import sys
from pathlib import Path

import numpy as np

__all__ = [
    "PluginError",
    "ENTRY_POINT_GROUPS",
    "BUILTIN_OBSERVERS",
    "BUILTIN_CONTROLLERS",
    "is_file_ref",
    "absolute_ref",
    "registered",
    "load_class",
    "build",
    "probe",
]

ENTRY_POINT_GROUPS = {
    "observer": "shoal.observers",
    "controller": "shoal.controllers",
}
BUILTIN_OBSERVERS = ("eso", "hgo", "none")
BUILTIN_CONTROLLERS = ("backstepping",)
_BUILTINS = {"observer": BUILTIN_OBSERVERS, "controller": BUILTIN_CONTROLLERS}
_PAD = 8  # NaN values appended to a declared parameter vector by the probe


class PluginError(ValueError):
    """A plug-in class that cannot be loaded, constructed or run (the message says why)."""


def is_file_ref(ref: str) -> bool:
    """Whether ``ref`` ("where:Class") names a Python file rather than a module."""
    where = ref.rpartition(":")[0]
    return where.endswith(".py") or "/" in where or "\\" in where


def absolute_ref(ref: str, folder: Path) -> str:
    """``ref`` with a relative file made absolute against ``folder`` (other refs as given)."""
    if ":" not in ref or not is_file_ref(ref):
        return ref
    where, _, name = ref.rpartition(":")
    path = Path(where).expanduser()
    if not path.is_absolute():
        path = folder / path
    return f"{path.resolve()}:{name}"


def registered(kind: str) -> dict[str, str]:
    """The plug-ins installed under ``kind``'s entry-point group: name -> "module:Class"."""
    group = ENTRY_POINT_GROUPS[kind]
    return {ep.name: ep.value for ep in importlib.metadata.entry_points(group=group)}


def _base(kind: str) -> type:
    if kind == "observer":
        from shoal.control.observers import Observer

        return Observer
    from shoal.control.controllers import Controller

    return Controller


def _import_file(path: Path, shown: str):
    """The module of the file ``path`` (imported once per process)."""
    if not path.is_file():
        what = "is a folder" if path.is_dir() else "no such file"
        raise PluginError(f"{shown}: {what}: {path}")
    stem = re.sub(r"\W", "_", path.stem)
    digest = hashlib.sha256(str(path).encode()).hexdigest()[:12]
    module_name = f"shoal_plugin_{digest}_{stem}"
    module = sys.modules.get(module_name)
    if module is not None:
        return module
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise PluginError(f"{shown}: {path} cannot be imported as Python")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module  # dataclasses resolves annotations through sys.modules
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        sys.modules.pop(module_name, None)
        raise PluginError(
            f"{shown}: importing {path} failed: {_exception_line(exc, path)}"
        ) from None
    _no_disk_cache(module)
    return module


def _no_disk_cache(module) -> None:
    """Compile the file's kernels in memory only.

    Numba's disk cache is found by source file alone, but an entry records the name of
    the module that compiled it and imports that module when it is loaded. A file
    imported under another name elsewhere (``python file.py``, a test's own loader)
    would then load an entry whose module does not exist there, or is another one.
    """
    from numba.core.caching import NullCache
    from numba.core.registry import CPUDispatcher

    for value in vars(module).values():
        if isinstance(value, CPUDispatcher) and value.py_func.__module__ == module.__name__:
            value._cache = NullCache()


def _exception_line(exc: BaseException, path: Path | None = None) -> str:
    """``Type: message``, with the line of ``path`` where it was raised when there is one."""
    text = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}"
    if isinstance(exc, SyntaxError) and exc.lineno:
        return f"{text} (line {exc.lineno})"
    for frame in reversed(inspect.getinnerframes(exc.__traceback__) if exc.__traceback__ else []):
        if path is not None and Path(frame.filename) == path:
            return f"{text} (line {frame.lineno})"
    return text


def load_class(ref: str, kind: str, folder: Path | None = None) -> tuple[type, str]:
    """The class ``ref`` names and the file it is defined in.

    Args:
        ref: "package.module:Class", "./file.py:Class" or a registered plug-in name.
        kind: "observer" or "controller".
        folder: the folder relative files are found from (default: the current one).

    Raises:
        PluginError: the class cannot be found or is not an Observer/Controller subclass.
    """
    shown = repr(ref) if len(ref) <= 200 else f"{ref[:160]!r}... ({len(ref)} characters)"
    if ref in _BUILTINS[kind]:
        where = "its own gains (eso, hgo, gains, sc)" if kind == "observer" else "gains and sc"
        raise PluginError(
            f"{shown} is a built-in {kind} and takes no keyword arguments; set the scheme's "
            f"{where} instead"
        )
    if ":" not in ref:
        plugins = registered(kind)
        if ref not in plugins:
            known = list(_BUILTINS[kind]) + sorted(plugins)
            raise PluginError(
                f"unknown {kind} {shown}; expected one of: {', '.join(known)} (built-in or "
                f"installed under the entry-point group {ENTRY_POINT_GROUPS[kind]}), "
                "'package.module:Class' or './file.py:Class'"
            )
        shown = f"{shown} (entry point {ENTRY_POINT_GROUPS[kind]}: {plugins[ref]})"
        ref = plugins[ref]
    where, _, name = ref.rpartition(":")
    if not where or not name.isidentifier():
        raise PluginError(
            f"{shown}: expected 'package.module:Class' or './file.py:Class' (a class name "
            "after the colon)"
        )
    if is_file_ref(ref):
        path = Path(where).expanduser()
        if not path.is_absolute():
            path = (folder or Path.cwd()) / path
        path = path.resolve()
        module = _import_file(path, shown)
    else:
        try:
            module = importlib.import_module(where)
        except ModuleNotFoundError as exc:
            raise PluginError(f"{shown}: no module named {exc.name!r}") from None
        except Exception as exc:
            raise PluginError(
                f"{shown}: importing {where} failed: {_exception_line(exc)}"
            ) from None
        path = Path(getattr(module, "__file__", None) or where)
    cls = getattr(module, name, None)
    if cls is None:
        defined = sorted(
            n
            for n, v in vars(module).items()
            if isinstance(v, type) and not n.startswith("_") and v.__module__ == module.__name__
        )
        raise PluginError(
            f"{shown}: {path} has no class {name!r}"
            + (f"; it defines: {', '.join(defined)}" if defined else "")
        )
    base = _base(kind)
    if not (isinstance(cls, type) and issubclass(cls, base)):
        what = "a class" if isinstance(cls, type) else type(cls).__name__
        raise PluginError(
            f"{name} ({path}) is {what}, not a subclass of shoal.{base.__name__}; expected a "
            f"class that subclasses shoal.{base.__name__}"
        )
    if inspect.isabstract(cls):
        missing = ", ".join(sorted(cls.__abstractmethods__))
        raise PluginError(f"{name} ({path}) does not define {missing} (abstract methods)")
    return cls, str(path)


def build(ref, kind: str, folder: Path | None = None):
    """The instance a scheme's ``observer``/``controller`` value names.

    ``ref`` is a string or a table ``{class = ..., **kwargs}``; see the module docstring.

    Raises:
        PluginError: naming the class and its file.
    """
    kwargs = dict(ref) if isinstance(ref, dict) else {"class": ref}
    cls, path = load_class(kwargs.pop("class"), kind, folder)
    label = f"{cls.__name__} ({path})"
    try:
        signature = inspect.signature(cls)
    except (TypeError, ValueError):
        signature = None
    if signature is not None:
        params = signature.parameters
        takes_any = any(p.kind is p.VAR_KEYWORD for p in params.values())
        names = [
            n for n, p in params.items() if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)
        ]
        for key in kwargs:
            if key not in params and not takes_any:
                raise PluginError(
                    f"{label}: unknown argument {key!r}; expected one of: "
                    + (", ".join(names) or "(none)")
                )
        try:
            signature.bind(**kwargs)
        except TypeError as exc:
            raise PluginError(f"{label}: {exc}") from None
    try:
        instance = cls(**kwargs)
    except (TypeError, ValueError, ArithmeticError) as exc:
        raise PluginError(f"{label}: {type(exc).__name__}: {exc}") from None
    except Exception as exc:
        raise PluginError(f"{label}: constructing it failed: {_exception_line(exc)}") from None
    return instance


# ---------------------------------------------------------------------------
# The probe: compile the kernels with the engine's signatures and run them once
# ---------------------------------------------------------------------------


def _numba_message(exc: BaseException, path: str, fn=None) -> str:
    """The first relevant line of a Numba error, and the plug-in's line it points at."""
    lines = [re.sub(r"\x1b\[[0-9;]*m", "", ln).rstrip() for ln in str(exc).splitlines()]
    lines = [ln for ln in lines if ln.strip()]
    skip = ("Failed in ", "During: ", "Use of unsupported", "No implementation of function")
    first = next((ln.strip() for ln in lines if not ln.startswith(skip)), type(exc).__name__)
    if first.startswith("File "):
        first = type(exc).__name__
    where = ""
    name = Path(path).name
    for i, ln in enumerate(lines):
        m = re.match(r'\s*File "([^"]+)", line (\d+)', ln)
        if m and Path(m.group(1)).name == name:
            code = lines[i + 1].strip() if i + 1 < len(lines) else ""
            where = f" (line {m.group(2)}: {code})" if code else f" (line {m.group(2)})"
            break
    name_error = re.search(r"name '(\w+)' is not defined", first)
    if not where and name_error and fn is not None:  # Numba gives no line for these: find it
        try:
            lines, start = inspect.getsourcelines(fn.py_func)
        except (OSError, TypeError):
            lines, start = [], 0
        for k, code in enumerate(lines):
            if re.search(rf"\b{name_error.group(1)}\b", code):
                where = f" (line {start + k}: {code.strip()})"
                break
    return f"{first}{where}"


def _kernel_names(kind: str, discrete: bool = False, coupled: bool = False):
    from shoal.control.controllers import CONTROL_SIGNATURE, COUPLED_CONTROL_SIGNATURE
    from shoal.control.observers import (
        DERIVATIVE_SIGNATURE,
        ESTIMATE_SIGNATURE,
        INIT_SIGNATURE,
        UPDATE_SIGNATURE,
    )

    if kind == "observer":
        names = (
            ("init", "init(p, model, meas, z)", INIT_SIGNATURE),
            ("estimate", "estimate(p, model, z, meas, theta_hat)", ESTIMATE_SIGNATURE),
            ("derivative", "derivative(p, model, t, z, meas, tau, dz)", DERIVATIVE_SIGNATURE),
        )
        if discrete:
            names += (("update", "update(p, model, t, period, z, meas, tau)", UPDATE_SIGNATURE),)
        return names
    if coupled:
        return (
            (
                "control",
                "control(p, model, t, meas, ref, theta_hat, fleet, i, out) (coupled = True)",
                COUPLED_CONTROL_SIGNATURE,
            ),
        )
    return (("control", "control(p, model, t, meas, ref, theta_hat, out)", CONTROL_SIGNATURE),)


def _compiled(instance, kind: str, label: str, path: str) -> list:
    """The instance's kernels, each compiled with the engine's signature."""
    import numba

    try:
        if kind == "observer":
            fns = tuple(instance.kernels())
        else:
            fns = (instance.kernel(),)
    except Exception as exc:
        method = "kernels()" if kind == "observer" else "kernel()"
        raise PluginError(f"{label}: {method} failed: {_exception_line(exc)}") from None
    if kind == "observer" and len(fns) == 4 and fns[3] is None:
        fns = fns[:3]  # a continuous-time observer: no update kernel
    discrete = kind == "observer" and len(fns) == 4
    specs = _kernel_names(kind, discrete, bool(getattr(instance, "coupled", False)))
    if len(fns) != len(specs):
        raise PluginError(
            f"{label}: kernels() returned {len(fns)} functions; expected shoal.ObserverKernels"
            "(init, estimate, derivative) or, for a discrete-time observer, (init, estimate, "
            "derivative, update)"
        )
    out = []
    for fn, (name, wanted, sig) in zip(fns, specs, strict=True):
        if not isinstance(fn, numba.core.registry.CPUDispatcher):
            raise PluginError(
                f"{label}: the {name} kernel {type(fn).__name__} is not compiled; decorate it "
                "with @shoal.kernel"
            )
        try:
            got = inspect.signature(fn.py_func)
            n_args = len(got.parameters)
        except (TypeError, ValueError):
            got, n_args = "(...)", None
        if n_args is not None and n_args != len(sig.args):
            raise PluginError(
                f"{label}: the {name} kernel is {fn.py_func.__name__}{got}; expected "
                f"{wanted} ({len(sig.args)} arguments)"
            )
        try:
            fn.compile(sig.args)
        except Exception as exc:
            raise PluginError(
                f"{label}: the {name} kernel does not compile as {wanted}: "
                f"{_numba_message(exc, path, fn)}"
            ) from None
        out.append(fn)
    return out


def _run(fns, kind: str, p, model, n_states: int, coupled: bool = False) -> list:
    meas = np.array([1.0, 2.0, 0.1, 0.3, -0.1, 0.02, np.cos(0.1), np.sin(0.1)])
    tau = np.array([1.0, -0.5, 0.2])
    if kind == "observer":
        z = np.zeros(n_states)
        dz = np.zeros(n_states)
        theta_hat = np.zeros(3)
        fns[0](p, model, meas, z)
        fns[1](p, model, z, meas, theta_hat)
        fns[2](p, model, 0.5, z, meas, tau, dz)
        if len(fns) == 4:
            z_next = z.copy()
            fns[3](p, model, 0.5, 0.05, z_next, meas, tau)
            return [z, theta_hat, dz, z_next]
        return [z, theta_hat, dz]
    ref = np.array([1.2, 2.1, 0.05, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    out = np.zeros(6)
    theta_hat = np.array([0.1, 0.1, 0.01])
    if coupled:
        fleet = np.stack([meas, meas + 0.5])
        fns[0](p, model, 0.5, meas, ref, theta_hat, fleet, 0, out)
    else:
        fns[0](p, model, 0.5, meas, ref, theta_hat, out)
    return [out]


def probe(instance, kind: str, model: np.ndarray) -> None:
    """Compile ``instance``'s kernels with the engine's signatures and run them once.

    ``model`` is a nominal model vector (:func:`shoal.model.vessel.model_vector`). When the
    class declares ``n_parameters``, the kernels also run with the parameter vector
    followed by NaN: an output that turns non-finite only then was computed from
    values past the declared length.

    Raises:
        PluginError: naming the class, its file and what is wrong.
    """
    cls = type(instance)
    path = inspect.getsourcefile(cls) or getattr(sys.modules.get(cls.__module__), "__file__", "?")
    label = f"{cls.__name__} ({path})"
    try:
        p = np.ascontiguousarray(instance.parameters(), dtype=np.float64)
        n_states = int(instance.n_states) if kind == "observer" else 0
    except Exception as exc:
        raise PluginError(f"{label}: parameters() failed: {_exception_line(exc)}") from None
    if p.ndim != 1:
        raise PluginError(f"{label}: parameters() has shape {p.shape}; expected a 1-D vector")
    if kind == "observer" and not 0 <= n_states <= 10_000:
        raise PluginError(f"{label}: n_states = {n_states}; expected 0 to 10000")
    declared = cls.n_parameters
    if declared is not None and len(p) != declared:
        raise PluginError(
            f"{label}: parameters() has {len(p)} values but n_parameters = {declared}"
        )
    fns = _compiled(instance, kind, label, path)
    coupled = kind == "controller" and bool(getattr(instance, "coupled", False))
    model = np.ascontiguousarray(model, dtype=np.float64)
    try:
        if declared is None:
            _run(fns, kind, p, model, n_states, coupled)
            return
        # one finite padding and one NaN padding: only a read past the end tells them apart
        plain = _run(fns, kind, np.concatenate([p, np.ones(_PAD)]), model, n_states, coupled)
        nan = _run(fns, kind, np.concatenate([p, np.full(_PAD, np.nan)]), model, n_states, coupled)
    except Exception as exc:
        raise PluginError(
            f"{label}: a kernel failed on a test input: {_exception_line(exc)}"
        ) from None
    if all(np.isfinite(a).all() for a in plain) and not all(np.isfinite(a).all() for a in nan):
        # the outputs in call order (init's z feeds estimate): the first one spoilt is the reader
        first = next(i for i, a in enumerate(nan) if not np.isfinite(a).all())
        names = _kernel_names(kind, len(fns) == 4, coupled)
        name = names[min(first, len(names) - 1)][0]
        raise PluginError(
            f"{label}: its {name} kernel reads past the parameter vector: n_parameters = "
            f"{declared}, but the results depend on p[{declared}] or later; expected "
            "n_parameters to be the length the kernels read"
        )

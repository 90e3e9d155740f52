"""Output folders that shoal may write, replace or remove, and how it knows.

shoal replaces or removes a folder only when the folder carries a marker
file that shoal wrote, :data:`MARKER` (JSON: the shoal version, what wrote
it, the kind of folder and when). Every output target is checked before any
work starts (:func:`check_output_target`), so that a bad target costs one
line and exit code 2, not minutes of simulation and a traceback.

Kinds of folder:

* ``"results"``: a ``shoal run`` results folder;
* ``"sweep"``: a ``shoal sweep`` results folder;
* ``"figures"``: a folder of figures (``shoal plot``);
* ``"animation"``: a folder ``shoal animate --output`` created;
* ``"tune"``, ``"tune-outputs"``: a ``shoal tune`` results folder and its ``outputs/``.

A folder of one kind is never replaced by a command writing another.

Also here, for every command that writes:

* :func:`folder_lock`: an ``fcntl.flock`` lock beside a target, so that two
  processes never write the same folder at once (the loser gets
  :class:`FolderBusyError`, naming the pid of the winner);
* :func:`atomic_folder`: write a folder into a temporary sibling and swap it in
  whole, replacing only a folder shoal wrote;
* :func:`check_output_file`, :func:`atomic_file`: the same for single files;
* :class:`Interrupted`, :func:`install_signal_handlers`,
  :func:`deferred_signals`: SIGINT and SIGTERM become an exception that
  unwinds (and cleans up) like any other, never in the middle of a swap.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import json
import os
import secrets
import shutil
import signal
import time
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = [
    "MARKER",
    "KINDS",
    "OutputTargetError",
    "check_output_target",
    "write_marker",
    "read_marker",
    "is_shoal_folder",
    "file_sha256",
    "verify_files",
    "legacy_results",
    "FolderBusyError",
    "folder_lock",
    "lock_path",
    "atomic_folder",
    "check_output_file",
    "atomic_file",
    "Interrupted",
    "install_signal_handlers",
    "deferred_signals",
    "written_paths",
    "unaccounted",
]

MARKER = ".shoal-folder.json"
"""Name of the marker file shoal writes into every folder it creates."""

_MARKER_TMP = ".tmp-"  # MARKER + this + pid-random: a marker being written

KINDS = ("results", "sweep", "figures", "animation", "summary", "tune", "tune-outputs")
_KIND_TEXT = {
    "results": "`shoal run` results",
    "sweep": "`shoal sweep` results",
    "figures": "`shoal plot` figures",
    "animation": "`shoal animate` output",
    "summary": "`shoal summarize` output",
    "tune": "`shoal tune` results",
    "tune-outputs": "`shoal tune` outputs",
}

# Pseudo-filesystems: writing results there is never what the user meant.
_PSEUDO_ROOTS = ("/proc", "/sys", "/dev", "/run")


class OutputTargetError(ValueError):
    """An output folder shoal must not (or cannot) write; the message names it and the fix."""


def _show(path: Path | str, limit: int = 120) -> str:
    text = str(path)
    return text if len(text) <= limit else f"{text[: limit - 3]}... ({len(text)} characters)"


def read_marker(folder: str | os.PathLike) -> dict | None:
    """The marker of ``folder`` as a dict, or None if it has none (or an unreadable one)."""
    path = Path(folder) / MARKER
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("written_by") != "shoal":
        return None
    return data


def is_shoal_folder(folder: str | os.PathLike, kind: str | None = None) -> bool:
    """True if ``folder`` carries shoal's marker (of ``kind``, when given)."""
    marker = read_marker(folder)
    return marker is not None and (kind is None or marker.get("kind") == kind)


def legacy_results(folder: str | os.PathLike) -> bool:
    """True if ``folder`` looks like a ``shoal run`` results folder written before the marker.

    Such a folder holds ``provenance.json`` with ``"command": "shoal run"`` but no
    :data:`MARKER`; shoal never deletes it (the user decides).
    """
    folder = Path(folder)
    if (folder / MARKER).exists():
        return False
    try:
        prov = json.loads((folder / "provenance.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(prov, dict) and prov.get("command") == "shoal run"


def write_marker(
    folder: str | os.PathLike, kind: str, command: str, *, files: list[str] | None = None
) -> Path:
    """Write shoal's marker into ``folder`` (which must exist).

    ``files``: the paths (relative, ``/``-separated) of the files shoal put in
    the folder; recorded so that a later replace can tell them from files the
    user added (:func:`unaccounted`).
    """
    from shoal import __version__

    if kind not in KINDS:  # pragma: no cover (a programming error)
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    record = {
        "written_by": "shoal",
        "kind": kind,
        "command": command,
        "shoal_version": __version__,
        "pid": os.getpid(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    if files is not None:
        record["files"] = sorted(files)
        record["sha256"] = {f: file_sha256(Path(folder) / f) for f in record["files"]}
    return _write_record(Path(folder), record)


def file_sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of a file's bytes, as hex."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def verify_files(folder: str | os.PathLike, names: list[str]) -> str | None:
    """Why the files ``names`` of a shoal folder cannot be trusted, or None if each one is
    as shoal wrote it (its SHA-256 recorded in the folder's marker)."""
    folder = Path(folder)
    marker = read_marker(folder)
    sums = (marker or {}).get("sha256")
    if not isinstance(sums, dict):
        return (
            f"it carries no checksums of its files (no {MARKER} with sha256: written by an "
            "older shoal, or not by shoal)"
        )
    for name in names:
        if name not in sums:
            return f"{name} is not among the files shoal wrote there"
        try:
            digest = file_sha256(folder / name)
        except OSError as exc:
            return f"{name} cannot be read ({exc.strerror or exc})"
        if digest != sums[name]:
            return f"{name} changed after shoal wrote it (its SHA-256 does not match)"
    return None


def _write_record(folder: Path, record: dict) -> Path:
    path = folder / MARKER
    # Whole or not at all: a kill mid-write must not leave a folder with a torn
    # marker (which no later run would then touch); a stray temporary marker is
    # ignored by check_output_target.
    tmp = path.with_name(f"{MARKER}{_MARKER_TMP}{os.getpid()}-{secrets.token_hex(4)}")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(json.dumps(record, indent=1) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return path


def _inventory(folder: Path) -> list[str]:
    """Every file under ``folder`` (relative, ``/``-separated), its own marker excepted."""
    out = []
    for dirpath, _dirs, names in os.walk(folder):
        for name in names:
            rel = Path(dirpath, name).relative_to(folder).as_posix()
            if rel != MARKER:
                out.append(rel)
    return out


def _transient(name: str) -> bool:
    """A name shoal uses only while it writes: a lock, a partial or set-aside sibling."""
    return name.startswith(".") and (
        name.endswith(".lock") or ".partial-" in name or ".old-" in name or _MARKER_TMP in name
    )


def unaccounted(folder: str | os.PathLike, limit: int = 5) -> list[str]:
    """Entries of a shoal folder that shoal did not write (at most ``limit``, for messages).

    A folder's marker lists the files shoal put in it; a subfolder with its own
    marker (``figures/``) answers for itself. A marker without that list (an
    older shoal's, or a sweep folder's) vouches for everything, as before.
    """
    folder = Path(folder)
    marker = read_marker(folder)
    if marker is None or not isinstance(marker.get("files"), list):
        return []
    listed = set(map(str, marker["files"]))
    extra: list[str] = []

    def walk(d: Path, prefix: str) -> None:
        try:
            entries = sorted(os.scandir(d), key=lambda e: e.name)
        except OSError:
            extra.append(prefix or ".")
            return
        for e in entries:
            if len(extra) >= limit:
                return
            rel = prefix + e.name
            if rel == MARKER or _transient(e.name):
                continue
            if e.is_dir(follow_symlinks=False):
                sub = Path(e.path)
                # figures/ or an animation folder belongs to the folder it is in; a results
                # or sweep folder inside is another experiment, never removed with this one
                if (read_marker(sub) or {}).get("kind") in ("figures", "animation"):
                    extra.extend(f"{rel}/{x}" for x in unaccounted(sub, limit - len(extra)))
                elif any(f.startswith(rel + "/") for f in listed):
                    walk(sub, rel + "/")
                else:
                    extra.append(rel + "/")
            elif rel not in listed:
                extra.append(rel)

    walk(folder, "")
    return extra[:limit]


def _record_file(path: Path) -> None:
    """Add ``path`` to the file list of the marker of its folder (if it keeps one)."""
    marker = read_marker(path.parent)
    if marker is None or not isinstance(marker.get("files"), list):
        return
    marker["files"] = sorted({*marker["files"], path.name})
    if isinstance(marker.get("sha256"), dict):
        marker["sha256"][path.name] = file_sha256(path)
    _write_record(path.parent, marker)


def _user_files_error(shown: str, extra: list[str], fix: str) -> OutputTargetError:
    names = ", ".join(_show(x, 60) for x in extra)
    return OutputTargetError(
        f"output folder {shown}: holds what shoal did not write there ({names}: files you "
        f"added, or another results folder); shoal never replaces what it did not write: "
        f"move them out of it yourself, or {fix}"
    )


def _forbidden(target: Path) -> str | None:
    """Why ``target`` (absolute, resolved) may never be an output folder, or None."""
    if target == Path(target.anchor):
        return "it is the root of the filesystem"
    try:
        home = Path.home().resolve()
    except (OSError, RuntimeError):  # pragma: no cover (no home folder)
        home = None
    if home is not None and target == home:
        return "it is your home folder"
    cwd = Path.cwd().resolve()
    if target == cwd:
        return "it is the current folder"
    if target in cwd.parents:
        return "it holds the current folder"
    for root in _PSEUDO_ROOTS:
        if target == Path(root) or Path(root) in target.parents:
            return f"it is under {root}, a system pseudo-filesystem"
    return None


def check_output_target(folder: str | os.PathLike, kind: str, *, option: str = "--output") -> Path:
    """Check, before any work, that shoal may write ``folder`` as a folder of ``kind``.

    Refused: ``.``, ``..``, the home folder, ``/`` and every ancestor of the
    current folder; anything under a pseudo-filesystem; an existing file; a
    mount point; a name longer than the filesystem allows; a parent that is
    not a writable folder; an existing non-empty folder without shoal's
    marker, or with the marker of another kind.

    Returns:
        the folder as given (not resolved), for messages and writing.

    Raises:
        OutputTargetError: the message names the folder, the reason and the fix.
    """
    if kind not in KINDS:  # pragma: no cover (a programming error)
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    folder = Path(folder)
    shown = _show(folder)
    fix = f"choose another folder with {option}"
    if "\x00" in str(folder):
        raise OutputTargetError(f"output folder {shown!r}: not a usable name; {fix}")
    _check_path_length(folder, f"output folder {shown}", fix)
    try:
        target = folder.resolve()
    except (OSError, RuntimeError) as exc:
        raise OutputTargetError(
            f"output folder {shown}: cannot be resolved ({exc}); {fix}"
        ) from None
    why = _forbidden(target)
    if why is not None:
        raise OutputTargetError(
            f"output folder {shown}: refused, {why} (shoal writes a results folder by "
            f"replacing it whole); {fix}, e.g. {option} shoal-results/NAME"
        )
    if folder.name in ("", ".", ".."):  # ".", "..", "/", "x/..": never a folder to replace
        raise OutputTargetError(
            f"output folder {shown!r}: refused, it names a folder by '..' or '.' "
            f"(shoal writes a results folder by replacing it whole); {fix}, "
            f"e.g. {option} shoal-results/NAME"
        )
    if folder.is_symlink():
        raise OutputTargetError(
            f"output folder {shown}: is a symbolic link; give the folder itself, or {fix}"
        )
    if target.exists() or target.is_symlink():
        if not target.is_dir():
            raise OutputTargetError(f"output folder {shown}: exists and is not a folder; {fix}")
        if os.path.ismount(target):
            raise OutputTargetError(f"output folder {shown}: is a mount point; {fix}")
        marker = read_marker(target)
        if marker is None and legacy_results(target):
            raise OutputTargetError(
                f"output folder {shown}: holds results of an older shoal (provenance.json but "
                f"no {MARKER}), which shoal does not delete; remove it yourself "
                f"(rm -r {shown}) if it is no longer needed, or {fix}"
            )
        if marker is None:
            try:
                empty = not any(
                    not e.name.startswith(MARKER + _MARKER_TMP) for e in target.iterdir()
                )
            except OSError as exc:
                raise OutputTargetError(
                    f"output folder {shown}: cannot be read ({exc}); {fix}"
                ) from None
            if not empty:
                raise OutputTargetError(
                    f"output folder {shown}: exists and was not written by shoal (it has no "
                    f"{MARKER}); shoal never replaces what it did not write: {fix}, or move "
                    "that folder away yourself"
                )
        elif marker.get("kind") != kind:
            raise OutputTargetError(
                f"output folder {shown}: holds "
                f"{_KIND_TEXT.get(marker.get('kind'), 'other shoal output')}, not "
                f"{_KIND_TEXT[kind]}; {fix}"
            )
        else:
            extra = unaccounted(target)
            if extra:
                raise _user_files_error(shown, extra, fix)
        if not os.access(target, os.W_OK | os.X_OK):
            raise OutputTargetError(f"output folder {shown}: not writable; {fix}")
    parent = _existing_ancestor(target)
    if not parent.is_dir():
        raise OutputTargetError(f"output folder {shown}: {_show(parent)} is not a folder; {fix}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputTargetError(f"output folder {shown}: {_show(parent)} is not writable; {fix}")
    return folder


def _check_path_length(path: Path, what: str, fix: str) -> None:
    """Refuse a name longer than the filesystem allows, or a path too long for it."""
    try:
        max_name = os.pathconf(_existing_ancestor(path), "PC_NAME_MAX")
    except (OSError, ValueError):
        max_name = 255
    for part in path.parts:
        if len(os.fsencode(part)) > max_name:
            raise OutputTargetError(
                f"{what}: the name {_show(part, 40)!r} is {len(os.fsencode(part))} bytes "
                f"long, over this filesystem's {max_name}; {fix}"
            )
    # Room for the temporary sibling's suffix and the longest file name written inside.
    whole = len(os.fsencode(os.path.abspath(path))) + 64
    try:
        max_path = os.pathconf(_existing_ancestor(path), "PC_PATH_MAX")
    except (OSError, ValueError):
        max_path = 4096
    if whole > max_path:
        raise OutputTargetError(
            f"{what}: the path is too long ({whole - 64} bytes as an absolute path, and "
            f"{max_path} is this system's limit for it and what shoal writes inside); {fix}"
        )


def _existing_ancestor(path: Path) -> Path:
    """The nearest existing folder at or above ``path``'s parent."""
    p = Path(os.path.abspath(path)).parent
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


# ---------------------------------------------------------------------------
# Signals: SIGINT and SIGTERM become an exception that unwinds like any other
# ---------------------------------------------------------------------------


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived; ``signum`` says which. Not an Exception, so that
    ``except Exception`` blocks let it through (as KeyboardInterrupt would)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        """128 + the signal number: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name


_signals = {"defer": 0, "pending": None, "raised": 0}
# The last paths put in place whole (for the interrupt line); bounded for long-lived processes.
_written: collections.deque[Path] = collections.deque(maxlen=20)


def _on_signal(signum, frame):  # noqa: ARG001 (the signal module's signature)
    if _signals["raised"]:
        # The first signal is already unwinding (cleaning up, printing its line): a
        # second must not break that. A third means "now": exit without cleanup.
        _signals["raised"] += 1
        if _signals["raised"] > 2:
            os._exit(128 + signum)
        return
    if _signals["defer"]:
        _signals["pending"] = signum  # raised when the critical section ends
        return
    _signals["raised"] = 1
    _signals["signum"] = signum
    raise Interrupted(signum)


def lost_interrupt() -> int | None:
    """The signal whose :class:`Interrupted` was raised but never reached the command's
    end, or None. Python drops an exception raised inside a finalizer or a weakref
    callback (it prints "Exception ignored in ..." and goes on), so a signal that lands
    there is lost unless the entry point asks."""
    return _signals.get("signum") if _signals["raised"] else None


def install_signal_handlers() -> None:
    """Make SIGINT and SIGTERM raise :class:`Interrupted` in the main thread (and forget
    the paths written so far: :func:`written_paths` then covers this command only).

    A signal that was ignored when the process started (``nohup``, a background
    job of a script) stays ignored, as the caller asked.
    """
    _signals.update(defer=0, pending=None, raised=0, signum=None)
    _written.clear()
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, _on_signal)


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold back :class:`Interrupted` until the block ends (a swap of folders, a cleanup).

    Only effective once :func:`install_signal_handlers` ran; otherwise a no-op.
    """
    _signals["defer"] += 1
    try:
        yield
    finally:
        _signals["defer"] -= 1
        pending = _signals["pending"]
        if not _signals["defer"] and pending is not None:
            _signals["pending"] = None
            _signals["raised"] = 1
            raise Interrupted(pending)


def written_paths() -> list[Path]:
    """The folders and files this process has put in place whole (for messages)."""
    return list(_written)


# ---------------------------------------------------------------------------
# Locks
# ---------------------------------------------------------------------------


class FolderBusyError(OutputTargetError):
    """Another process holds the lock of the folder; ``pid`` is its process id (or None)."""

    def __init__(self, message: str, pid: int | None):
        super().__init__(message)
        self.pid = pid


def lock_path(target: str | os.PathLike) -> Path:
    """The lock file of ``target``: ``.NAME.lock`` beside it, in its parent folder."""
    target = Path(os.path.abspath(target))
    return target.parent / f".{target.name}.lock"


@contextlib.contextmanager
def folder_lock(
    target: str | os.PathLike, *, shared: bool = False, option: str = "--output"
) -> Iterator[Path]:
    """Hold an ``fcntl.flock`` lock on ``target`` (a folder or file) for the block.

    The lock file is ``.NAME.lock`` beside ``target`` (the parent is created if
    missing); it holds the pid of the holder and is removed when the last holder
    leaves, so a normal or interrupted run leaves no litter (a process killed
    by SIGKILL leaves it behind, harmless: the next run takes it over).
    ``shared=True`` takes a shared lock (readers that write beside the folder,
    e.g. ``shoal plot`` into ``RESULTS/figures``); writers take it exclusive.

    Raises:
        FolderBusyError: another process holds it; the message names the folder and its pid.
    """
    import fcntl

    path = lock_path(target)
    made = _missing_parents(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = fcntl.LOCK_SH if shared else fcntl.LOCK_EX
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        try:
            fcntl.flock(fd, mode | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise
            pid = _lock_holder(path)
            who = f"pid {pid}" if pid is not None else "another process"
            raise FolderBusyError(
                f"{_show(target)}: in use by another shoal process ({who}; lock "
                f"{_show(path)}); wait for it to finish, or choose another folder with {option}",
                pid,
            ) from None
        # The holder before us may have unlinked the file between our open and our
        # flock: then we hold a lock nobody else can see. Retry on the path's inode.
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        if not shared:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        yield path
    finally:
        with deferred_signals():
            try:
                # Remove the file only when no one else holds it (an exclusive lock now).
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                try:
                    if os.stat(path).st_ino == os.fstat(fd).st_ino:
                        os.unlink(path)
                except FileNotFoundError:
                    pass
            except OSError:
                pass  # another holder (shared) is still inside; it removes the file
            finally:
                os.close(fd)
            for p in made:  # parents made for the lock, if nothing was put in them
                with contextlib.suppress(OSError):
                    p.rmdir()


def _lock_holder(path: Path) -> int | None:
    try:
        return int(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


# ---------------------------------------------------------------------------
# Writing a folder or a file whole
# ---------------------------------------------------------------------------


def _sibling(target: Path, tag: str) -> Path:
    return target.parent / f".{target.name}.{tag}-{os.getpid()}-{secrets.token_hex(4)}"


def _remove_stale(target: Path, kind: str) -> None:
    """Clear the ``.NAME.partial-*`` and ``.NAME.old-*`` siblings that a killed shoal left.

    Called with the lock held, so no live process is writing them. Only folders
    that carry shoal's marker of ``kind`` are touched. An old folder set aside
    is put back if ``target`` is missing.
    """

    def ours(p: Path) -> bool:
        return p.is_dir() and not p.is_symlink() and is_shoal_folder(p, kind)

    olds = sorted(
        (p for p in target.parent.glob(f".{target.name}.old-*") if ours(p)),
        key=lambda p: p.stat().st_mtime,
    )
    if olds and not (target.exists() or target.is_symlink()):
        # Killed between "old aside" and "new in": the old folder is the one that is
        # whole; put it back (the swap to come replaces it properly).
        olds.pop().rename(target)
    for p in olds:
        shutil.rmtree(p, ignore_errors=True)
    for p in target.parent.glob(f".{target.name}.partial-*"):
        if ours(p):
            shutil.rmtree(p, ignore_errors=True)


@contextlib.contextmanager
def atomic_folder(
    folder: str | os.PathLike,
    kind: str,
    command: str,
    *,
    option: str = "--output",
    lock: bool = True,
) -> Iterator[Path]:
    """Yield a temporary sibling of ``folder``; when the block succeeds it becomes ``folder``.

    The target is checked first (:func:`check_output_target`), the lock taken
    (:func:`folder_lock`, unless the caller holds it: ``lock=False``), and the
    marker written into the temporary folder before anything else. At the end,
    an existing ``folder`` is checked again (it may have changed meanwhile): it
    is replaced only if it carries the marker of ``kind`` (or is empty). The
    old folder is renamed aside, the new one renamed in, and then the old one
    removed, so ``folder`` is at every moment either the old or the new one,
    whole. On any exception (or :class:`Interrupted`) the temporary folder is
    removed and ``folder`` is left as it was.

    Raises:
        OutputTargetError: a target shoal must not write (before any work) or
            one that changed under the run (at the end).
    """
    folder = Path(folder)
    check_output_target(folder, kind, option=option)
    made = _missing_parents(folder)
    try:
        with folder_lock(folder, option=option) if lock else contextlib.nullcontext():
            with deferred_signals():  # never a temporary folder without its marker
                _remove_stale(folder, kind)
                tmp = _sibling(folder, "partial")
                tmp.mkdir()
                try:
                    write_marker(tmp, kind, command)
                except BaseException:
                    shutil.rmtree(tmp, ignore_errors=True)
                    raise
            try:
                yield tmp
                with deferred_signals():
                    write_marker(tmp, kind, command, files=_inventory(tmp))
                    _swap_in(tmp, folder, kind, option)
            except BaseException:
                with deferred_signals():
                    shutil.rmtree(tmp, ignore_errors=True)
                raise
    except BaseException:
        with deferred_signals():
            for p in made:  # the parents this call created, if still empty
                with contextlib.suppress(OSError):
                    p.rmdir()
        raise
    _written.append(folder)


def _missing_parents(path: Path) -> list[Path]:
    """The parents of ``path`` that do not exist yet, deepest first."""
    out = []
    p = Path(os.path.abspath(path)).parent
    while not p.exists() and p != p.parent:
        out.append(p)
        p = p.parent
    return out


def _swap_in(tmp: Path, folder: Path, kind: str, option: str) -> None:
    fix = f"choose another folder with {option}"
    if not (folder.exists() or folder.is_symlink()):
        tmp.rename(folder)
        return
    if folder.is_symlink() or not folder.is_dir():
        raise OutputTargetError(
            f"output folder {_show(folder)}: was replaced during the run by something that "
            f"is not a folder; it was left as it is; {fix}"
        )
    if not is_shoal_folder(folder, kind):
        for stray in folder.glob(f"{MARKER}{_MARKER_TMP}*"):  # a marker a kill tore: ours
            with contextlib.suppress(OSError):
                stray.unlink()
        try:
            os.rmdir(folder)  # empty and unmarked: nothing of anyone's is lost
        except OSError:
            raise OutputTargetError(
                f"output folder {_show(folder)}: files that shoal did not write appeared in it "
                f"during the run; it was left as it is and nothing was written; {fix}"
            ) from None
        tmp.rename(folder)
        return
    extra = unaccounted(folder)
    if extra:  # added during the run: refused now, the folder left as it is
        raise _user_files_error(_show(folder), extra, fix)
    old = _sibling(folder, "old")
    folder.rename(old)
    try:
        tmp.rename(folder)
    except BaseException:
        old.rename(folder)  # put the old one back
        raise
    shutil.rmtree(old, ignore_errors=True)


def check_output_file(
    path: str | os.PathLike,
    *,
    option: str = "--output",
    is_ours: Callable[[Path], bool] | None = None,
) -> Path:
    """Check, before any work, that shoal may write the file ``path``.

    Allowed: a new file in a writable folder, or an existing regular file that
    shoal wrote: one inside a folder carrying shoal's marker (any kind), or one
    for which ``is_ours(path)`` says so (e.g. the report's generator tag).

    Raises:
        OutputTargetError: naming the file, the reason and the fix.
    """
    path = Path(path)
    shown = _show(path)
    fix = f"choose another file with {option}"
    if "\x00" in str(path) or path.name in ("", ".", ".."):
        raise OutputTargetError(f"output file {shown!r}: not a usable file name; {fix}")
    _check_path_length(path, f"output file {shown}", fix)
    target = Path(os.path.abspath(path))
    for root in _PSEUDO_ROOTS:
        if Path(root) in target.resolve().parents:
            raise OutputTargetError(
                f"output file {shown}: refused, it is under {root}, a system pseudo-filesystem; "
                f"{fix}"
            )
    if path.is_symlink():
        raise OutputTargetError(f"output file {shown}: is a symbolic link; {fix}")
    if path.exists():
        if not path.is_file():
            raise OutputTargetError(f"output file {shown}: exists and is not a file; {fix}")
        in_ours = is_shoal_folder(path.parent) and path.name not in unaccounted(
            path.parent, limit=1 << 30
        )
        if not (in_ours or (is_ours is not None and is_ours(path))):
            raise OutputTargetError(
                f"output file {shown}: exists and was not written by shoal; shoal never "
                f"overwrites what it did not write: {fix}, or move that file away yourself"
            )
    parent = _existing_ancestor(path)
    if not parent.is_dir():
        raise OutputTargetError(f"output file {shown}: {_show(parent)} is not a folder; {fix}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputTargetError(f"output file {shown}: {_show(parent)} is not writable; {fix}")
    return path


@contextlib.contextmanager
def atomic_file(
    path: str | os.PathLike,
    *,
    option: str = "--output",
    is_ours: Callable[[Path], bool] | None = None,
) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix); on success it replaces ``path``.

    ``path`` is checked before (:func:`check_output_file`) and again just before
    the rename (it may have appeared meanwhile). On any exception the
    temporary file is removed and ``path`` is left as it was. The parent
    folder is created if missing.
    """
    path = Path(path)
    check_output_file(path, option=option, is_ours=is_ours)
    path.parent.mkdir(parents=True, exist_ok=True)
    with deferred_signals():
        tmp = path.parent / f".{path.stem}.partial-{os.getpid()}-{secrets.token_hex(4)}"
        tmp = tmp.with_name(tmp.name + path.suffix)
    try:
        yield tmp
        with deferred_signals():
            check_output_file(path, option=option, is_ours=is_ours)
            os.replace(tmp, path)
            _record_file(path)
    except BaseException:
        with deferred_signals():
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        raise
    _written.append(path)

"""The sweep store: the checksummed, fingerprinted and leased index of a results folder.

A sweep's results folder holds:

* ``chunk-NNNNNN.parquet``: the rows of chunk N (Parquet, the data);
* ``_sweep.sqlite``: the index (SQLite in WAL mode; every change is one
  ``BEGIN IMMEDIATE`` transaction). It records the sweep's fingerprint, and per
  chunk its index, run range, row count, size and the SHA-256 of its file;
  the clients working on the folder (leases: pid, host, heartbeat, expiry)
  and the chunks each has claimed;
* ``_sweep.json``: a readable copy of the sweep's description (the index is
  the authority);
* ``.shoal-folder.json``: shoal's marker (:mod:`shoal.safety`);
* hidden files that never end in ``.parquet``: ``.chunk-N.<client>.tmp`` (a
  chunk being written by one client) and ``.chunk-N.rejected-<client>`` (a
  chunk file that failed verification, set aside rather than deleted).

A chunk is done only when its index row exists, its file exists, and the
file's SHA-256, chunk index, run range, row count and fingerprint match that
row. A chunk file is renamed into place first and recorded in the index
after, so a client killed in between leaves a chunk that is not done: the
next run recomputes it and says why. :func:`shoal.study.results.load_results` and
``shoal summarize`` serve only verified chunks and refuse (naming the chunk)
when a file does not verify; ``pandas.read_parquet(RESULTS)`` reads the files
without checking anything.

The fingerprint covers the sweep file's content, the design (base data,
parameters, drawn values, schemes, metrics, samples, seed), the base scenario
resolved to numbers (named parameter sets and disturbances included), shoal's
version and the hash of the engine's sources. A folder holding another
fingerprint is refused, naming what differs.

Leases: each client registers one (pid, host, start, heartbeat from a thread
every ``expiry / 6`` seconds). A lease is stale when its heartbeat is older
than its expiry, or when its pid is dead on this host; a stale lease is
removed and its claims freed. A second client on a running sweep joins: it
claims only chunks that no live client claimed, and waits for the rest.
``--overwrite`` is refused while another client holds a live lease.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import socket
import sqlite3
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shoal.study.spec import SweepResultsError

__all__ = [
    "INDEX",
    "MANIFEST",
    "STORE_FORMAT",
    "DEFAULT_LEASE_EXPIRY",
    "SweepBusyError",
    "SweepStore",
    "fingerprint_parts",
    "combine_fingerprint",
    "read_index",
    "verified_tables",
    "is_old_format",
]

INDEX = "_sweep.sqlite"
"""File name of a results folder's index."""
MANIFEST = "_sweep.json"
STORE_FORMAT = "shoal-sweep-store/1"
DEFAULT_LEASE_EXPIRY = 30.0
"""Seconds after its last heartbeat at which a client's lease is stale."""
BUSY_TIMEOUT_S = 60.0
"""Seconds a transaction waits for another client's transaction to end."""

_METADATA_KEY = b"shoal.sweep"
_CHUNK_RE = re.compile(r"^chunk-(\d{6,})\.parquet$")
_TMP_RE = re.compile(r"^\.chunk-(\d{6,})\.(?P<client>\d+-[0-9a-f]+)\.tmp$")
_MANIFEST_TMP_RE = re.compile(r"^\._sweep\.json\.(?P<client>\d+-[0-9a-f]+)\.tmp$")
_REJECTED_RE = re.compile(r"^\.chunk-(\d{6,})\.rejected-[0-9a-f-]+$")
_OLD_TMP_RE = re.compile(r"^\.(chunk-\d{6,}\.parquet|_sweep\.json)\.\d+\.[0-9a-f]+\.tmp$")
# What `shoal summarize` writes into RESULTS/_summary (all that --overwrite removes there).
_SUMMARY_RE = re.compile(r"^(summary\.csv|distributions\.png|heatmap-[\w.-]+\.png)$")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS chunks (
    idx INTEGER PRIMARY KEY, start INTEGER NOT NULL, stop INTEGER NOT NULL,
    rows INTEGER NOT NULL, bytes INTEGER NOT NULL, sha256 TEXT NOT NULL,
    client TEXT NOT NULL, written_utc TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS leases (
    client TEXT PRIMARY KEY, pid INTEGER NOT NULL, host TEXT NOT NULL,
    started REAL NOT NULL, heartbeat REAL NOT NULL, expiry REAL NOT NULL);
CREATE TABLE IF NOT EXISTS claims (idx INTEGER PRIMARY KEY, client TEXT NOT NULL);
"""

_FINGERPRINT_TEXT = {
    "format": "the results format",
    "sweep_file": "the sweep file's content",
    "design": "the design (parameters, drawn values, schemes, metrics, samples or seed)",
    "scenario": "the base scenario's resolved values",
    "shoal_version": "shoal's version",
    "engine": "the engine's source",
}


class SweepBusyError(SweepResultsError):
    """Another live client holds a lease on the results folder."""


# ---------------------------------------------------------------------------
# The fingerprint
# ---------------------------------------------------------------------------


def _sha(text: str | bytes) -> str:
    return hashlib.sha256(text.encode() if isinstance(text, str) else text).hexdigest()


def fingerprint_parts(sweep, design: str) -> dict[str, str]:
    """What a sweep's fingerprint is made of, part by part (see the module's text).

    ``design`` is the hash of the design (:func:`shoal.study.fingerprint._fingerprint`).
    Cheap: the base scenario is resolved once; no case is.
    """
    from shoal import __version__
    from shoal.engine.jit import _source_hash
    from shoal.scenario.definition import describe_scenario
    from shoal.study.fingerprint import _canonical
    from shoal.study.paths import resolve_data

    scenario = describe_scenario(resolve_data(sweep.base, sweep.scenario_source))
    return {
        "format": STORE_FORMAT,
        "sweep_file": _sha(_canonical(sweep.spec.model_dump(mode="json"))),
        "design": design,
        "scenario": _sha(_canonical(scenario)),
        "shoal_version": str(__version__),
        "engine": _source_hash(),
    }


def combine_fingerprint(parts: dict[str, str]) -> str:
    """The fingerprint (SHA-256 hex) of the parts."""
    return _sha(json.dumps(parts, sort_keys=True, separators=(",", ":")))


def _differences(old: dict, new: dict) -> list[str]:
    out = []
    for key, what in _FINGERPRINT_TEXT.items():
        a, b = old.get(key), new.get(key)
        if a != b:
            if key == "shoal_version":
                out.append(f"{what} ({a} there, {b} now)")
            elif key == "engine":
                out.append(f"{what} (hash {a} there, {b} now)")
            else:
                out.append(what)
    return out


# ---------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------


def _chunk_path(folder: Path, index: int) -> Path:
    return folder / f"chunk-{index:06d}.parquet"


def _now_utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:  # pragma: no cover (not every filesystem allows it)
        pass


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    except OSError:  # pragma: no cover
        return True
    return True


def is_old_format(folder: Path) -> bool:
    """True for a results folder of an older shoal: ``_sweep.json`` without an index."""
    return (folder / MANIFEST).exists() and not (folder / INDEX).exists()


def _old_format_error(folder: Path) -> SweepResultsError:
    return SweepResultsError(
        f"{folder}: a results folder of an older shoal ({MANIFEST} without the checksummed "
        f"index {INDEX}), whose chunks cannot be verified; run the sweep into a new folder "
        "with --output (or move this one away yourself)"
    )


def _connect(path: Path) -> sqlite3.Connection:
    con = sqlite3.connect(
        path, timeout=BUSY_TIMEOUT_S, isolation_level=None, check_same_thread=False
    )
    con.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
    con.execute("PRAGMA synchronous = FULL")
    return con


def _corrupt_error(path: Path, exc: Exception) -> SweepResultsError:
    return SweepResultsError(
        f"{path}: the sweep's index is damaged ({exc}); the chunk files cannot be verified "
        "without it: run the sweep again with --overwrite to recompute it (or --output for "
        "another folder)"
    )


@contextlib.contextmanager
def _transaction(con: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    con.execute("BEGIN IMMEDIATE")
    try:
        yield con
    except BaseException:
        con.execute("ROLLBACK")
        raise
    con.execute("COMMIT")


def _open_index(path: Path, create: bool) -> sqlite3.Connection:
    """Open (or create) an index and check it; damage raises SweepResultsError."""
    try:
        con = _connect(path)
    except sqlite3.Error as exc:
        raise _corrupt_error(path, exc) from None
    try:
        mode = con.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        check = con.execute("PRAGMA quick_check").fetchone()[0]
        if check != "ok":
            raise sqlite3.DatabaseError(f"quick_check: {check}")
        if create:
            con.executescript(_SCHEMA)
        else:
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master")}
            missing = {"meta", "chunks", "leases", "claims"} - tables
            if missing:
                raise sqlite3.DatabaseError(f"no table {', '.join(sorted(missing))}")
    except sqlite3.Error as exc:
        con.close()
        raise _corrupt_error(path, exc) from None
    if mode.lower() != "wal":  # pragma: no cover (a filesystem without shared memory)
        con.close()
        raise SweepResultsError(f"{path}: cannot use SQLite's WAL mode here (got {mode})")
    return con


def _meta(con: sqlite3.Connection) -> dict[str, Any]:
    return {k: json.loads(v) for k, v in con.execute("SELECT key, value FROM meta")}


@dataclass(frozen=True)
class ChunkRecord:
    """One chunk's index row."""

    index: int
    start: int
    stop: int
    rows: int
    bytes: int
    sha256: str


def _records(con: sqlite3.Connection) -> dict[int, ChunkRecord]:
    rows = con.execute("SELECT idx, start, stop, rows, bytes, sha256 FROM chunks")
    return {r[0]: ChunkRecord(*r) for r in rows}


def _parse_chunk(data: bytes):
    import pyarrow.parquet as pq

    # One thread: a chunk is small, and pyarrow's reader threads (26.0) can abort the
    # process at exit (std::terminate) when tables are alive as it ends, e.g. after
    # a refused chunk; seen 5 times in 20 runs of `shoal summarize` on such a folder.
    return pq.read_table(io.BytesIO(data), use_threads=False)


def check_chunk(
    folder: Path, rec: ChunkRecord | None, index: int, fingerprint: str, want=None
) -> tuple[Any, str | None]:
    """Verify chunk ``index`` against its index row.

    Returns ``(table, None)`` when it verifies (table: its rows, parsed from the
    very bytes whose checksum matched), else ``(None, reason)``. ``want``:
    the expected ``(start, stop, rows)`` from the sweep, when known.
    """
    path = _chunk_path(folder, index)
    if rec is None:
        if path.exists():
            return None, "its file is not in the index (written by a client stopped before " \
                "it recorded it, or copied in)"  # fmt: skip
        return None, "not run yet"
    if want is not None and (rec.start, rec.stop, rec.rows) != tuple(want):
        return None, (
            f"the index holds runs {rec.start}-{rec.stop - 1} and {rec.rows} rows for it, "
            f"not runs {want[0]}-{want[1] - 1} and {want[2]} rows"
        )
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None, "its file is missing"
    except OSError as exc:
        return None, f"its file cannot be read ({exc})"
    if len(data) != rec.bytes or _sha(data) != rec.sha256:
        return None, "its file does not match the index's SHA-256 (changed or damaged)"
    try:
        table = _parse_chunk(data)
        meta = json.loads(table.schema.metadata[_METADATA_KEY])
    except Exception as exc:  # noqa: BLE001 (checksum matched, content still unusable)
        return None, f"its file is not readable Parquet ({type(exc).__name__})"
    if (
        meta.get("fingerprint") != fingerprint
        or meta.get("chunk") != index
        or list(meta.get("runs", ())) != [rec.start, rec.stop]
        or table.num_rows != rec.rows
    ):
        return None, "its content is not this chunk of this sweep"
    return table, None


# ---------------------------------------------------------------------------
# Reading a folder (summarize, load_results)
# ---------------------------------------------------------------------------


def _open_existing(folder: Path) -> sqlite3.Connection:
    if not folder.is_dir():
        raise SweepResultsError(f"{folder}: no such folder")
    if is_old_format(folder):
        raise _old_format_error(folder)
    path = folder / INDEX
    if not path.exists():
        raise SweepResultsError(f"{folder}: not a sweep's results folder (no {INDEX})")
    con = _open_index(path, create=False)
    return con


def _require_manifest(folder: Path, meta: dict) -> None:
    if "manifest" not in meta:
        raise SweepResultsError(
            f"{folder}: the sweep's index is empty (its first client was stopped while "
            "creating it); run the same `shoal sweep` command again"
        )


def read_index(folder: str | Path) -> dict:
    """The sweep description (manifest) recorded in a results folder's index."""
    folder = Path(folder)
    con = _open_existing(folder)
    try:
        meta = _meta(con)
    except sqlite3.Error as exc:
        raise _corrupt_error(folder / INDEX, exc) from None
    finally:
        con.close()
    _require_manifest(folder, meta)
    return meta["manifest"]


def verified_tables(folder: str | Path) -> tuple[dict, list, int]:
    """Every done chunk of a results folder, verified.

    Returns ``(manifest, tables, n_chunks)``: the tables of the chunks the index
    lists, in chunk order, each checked against its checksum, range and
    fingerprint.

    Raises:
        SweepResultsError: naming the first chunk that does not verify, or a
            chunk file the index does not list (unless a live client is writing it).
    """
    folder = Path(folder)
    con = _open_existing(folder)
    try:
        meta = _meta(con)
        records = _records(con)
        now = time.time()
        host = socket.gethostname()
        live = {
            client
            for client, pid, lhost, beat, expiry in con.execute(
                "SELECT client, pid, host, heartbeat, expiry FROM leases"
            )
            if now - beat <= expiry and (lhost != host or _pid_alive(pid))
        }
        claimed = {i for i, c in con.execute("SELECT idx, client FROM claims") if c in live}
    except sqlite3.Error as exc:
        raise _corrupt_error(folder / INDEX, exc) from None
    finally:
        con.close()
    _require_manifest(folder, meta)
    manifest, fingerprint = meta["manifest"], meta["fingerprint"]
    fix = "run the same `shoal sweep` command again to recompute it"
    on_disk = {int(m.group(1)) for p in folder.iterdir() if (m := _CHUNK_RE.match(p.name))}
    for i in sorted(on_disk - set(records) - claimed):
        raise SweepResultsError(
            f"{folder}: chunk {i} ({_chunk_path(folder, i).name}) is not in the index "
            f"(written by a client stopped before it recorded it, or copied in); {fix}"
        )
    tables = []
    for i in sorted(records):
        table, why = check_chunk(folder, records[i], i, fingerprint)
        if why is not None:
            raise SweepResultsError(
                f"{folder}: chunk {i} ({_chunk_path(folder, i).name}): {why}; {fix}"
            )
        tables.append(table)
    return manifest, tables, int(manifest.get("n_chunks", len(records)))


# ---------------------------------------------------------------------------
# The store of one client
# ---------------------------------------------------------------------------


class SweepStore:
    """One client's handle on a results folder: its lease, claims and chunk writes.

    Open with :meth:`open` (checks the folder, registers the lease, starts the
    heartbeat); use as a context manager, which releases the lease (and the
    claims) at the end, also on KeyboardInterrupt or SystemExit.
    """

    def __init__(self, sweep, folder: Path, expiry: float, notify: Callable[[str], None]):
        self.sweep = sweep
        self.folder = folder
        self.expiry = float(expiry)
        self.notify = notify
        self.client = f"{os.getpid()}-{uuid.uuid4().hex[:12]}"
        self.host = socket.gethostname()
        self.con: sqlite3.Connection | None = None
        self.parts: dict[str, str] = {}
        self._stop = threading.Event()
        self._beat: threading.Thread | None = None
        self.recomputed: list[tuple[int, str]] = []
        self._waiting_told = False

    # --- opening ---------------------------------------------------------

    @classmethod
    def open(
        cls,
        sweep,
        folder: str | Path,
        *,
        overwrite: bool = False,
        expiry: float = DEFAULT_LEASE_EXPIRY,
        notify: Callable[[str], None] | None = None,
    ) -> SweepStore:
        """Check ``folder``, create or resume its index, register this client's lease.

        Raises:
            SweepResultsError: a folder shoal may not write, another sweep's folder
                (naming what differs), an old-format or damaged folder.
            SweepBusyError: ``overwrite`` while another client's lease is live.
        """
        from shoal.safety import OutputTargetError, check_output_target, read_marker, write_marker

        if not expiry > 0:
            raise ValueError(f"lease expiry must be > 0 s, got {expiry}")
        folder = Path(folder)
        if folder.is_dir() and is_old_format(folder):
            raise _old_format_error(folder)
        try:
            check_output_target(folder, "sweep")
        except OutputTargetError as exc:
            raise SweepResultsError(str(exc)) from None
        self = cls(sweep, folder, expiry, notify or (lambda text: None))
        folder.mkdir(parents=True, exist_ok=True)
        if read_marker(folder) is None:
            write_marker(folder, "sweep", "shoal sweep")
        try:
            self.con = _open_index(folder / INDEX, create=True)
        except SweepResultsError:
            if not overwrite:
                raise
            # --overwrite of a folder whose index is damaged: set the index aside (kept,
            # not deleted) and start a new one; the chunk files are cleared as usual
            aside = folder / f".{INDEX}.damaged-{self.client}"
            os.replace(folder / INDEX, aside)
            for suffix in ("-wal", "-shm"):
                with contextlib.suppress(FileNotFoundError):
                    os.replace(folder / (INDEX + suffix), folder / f"{aside.name}{suffix}")
            self.notify(f"the damaged index was set aside as {aside.name}")
            self.con = _open_index(folder / INDEX, create=True)
        try:
            self._register(overwrite)
            self._write_manifest()
            self._clean_temp_files()
        except BaseException:
            self.close()
            raise
        self._beat = threading.Thread(target=self._heartbeat, name="shoal-lease", daemon=True)
        self._beat.start()
        return self

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    def _manifest(self) -> dict:
        import shoal

        return {
            "format": STORE_FORMAT,
            "fingerprint": self.sweep.fingerprint,
            "fingerprint_parts": self.parts,
            "shoal_version": shoal.__version__,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            **self.sweep.describe(),
        }

    def _expire_stale(self, con: sqlite3.Connection) -> list[str]:
        """Remove stale leases and their claims (inside a transaction); their descriptions."""
        now = time.time()
        gone = []
        for client, pid, host, beat, expiry in con.execute(
            "SELECT client, pid, host, heartbeat, expiry FROM leases WHERE client != ?",
            (self.client,),
        ).fetchall():
            if host == self.host and not _pid_alive(pid):
                why = f"pid {pid} is not running"
            elif now - beat > expiry:
                why = f"no heartbeat for {now - beat:.0f} s"
            else:
                continue
            con.execute("DELETE FROM leases WHERE client = ?", (client,))
            con.execute("DELETE FROM claims WHERE client = ?", (client,))
            gone.append(f"client pid {pid} on {host} ({why})")
        return gone

    def _live_others(self, con: sqlite3.Connection) -> list[tuple]:
        return con.execute(
            "SELECT pid, host, heartbeat FROM leases WHERE client != ?", (self.client,)
        ).fetchall()

    def _insert_lease(self, con: sqlite3.Connection) -> None:
        now = time.time()
        con.execute(
            "INSERT OR REPLACE INTO leases VALUES (?, ?, ?, ?, ?, ?)",
            (self.client, os.getpid(), self.host, now, now, self.expiry),
        )

    def _register(self, overwrite: bool) -> None:
        from shoal.study.fingerprint import _fingerprint_design

        sweep = self.sweep
        self.parts = fingerprint_parts(sweep, _fingerprint_design(sweep))
        if combine_fingerprint(self.parts) != sweep.fingerprint:
            # shoal's version or engine changed after load_sweep: take the current one
            sweep.fingerprint = combine_fingerprint(self.parts)
        con = self.con
        try:
            with _transaction(con):
                for text in self._expire_stale(con):
                    self.notify(f"took over from a stale {text}")
                others = self._live_others(con)
                meta = _meta(con)
                if overwrite and others:
                    pid, host, beat = others[0]
                    raise SweepBusyError(
                        f"{self.folder}: refusing --overwrite: another `shoal sweep` (pid "
                        f"{pid} on {host}, heartbeat {time.time() - beat:.0f} s ago) is "
                        "writing this folder; wait for it to finish or stop it, or use "
                        "--output for another folder"
                    )
                if overwrite:
                    self._clear(con)
                    meta = {}
                if "fingerprint" in meta:
                    self._check_same_sweep(meta)
                else:
                    manifest = self._manifest()
                    for key, value in (
                        ("format", STORE_FORMAT),
                        ("fingerprint", sweep.fingerprint),
                        ("fingerprint_parts", self.parts),
                        ("chunk_size", sweep.chunk_size),
                        ("n_chunks", sweep.n_chunks),
                        ("manifest", manifest),
                    ):
                        con.execute(
                            "INSERT OR REPLACE INTO meta VALUES (?, ?)",
                            (key, json.dumps(value, default=str)),
                        )
                self._insert_lease(con)
        except sqlite3.Error as exc:
            raise _corrupt_error(self.folder / INDEX, exc) from None

    def _check_same_sweep(self, meta: dict) -> None:
        sweep = self.sweep
        if meta["fingerprint"] != sweep.fingerprint:
            old = meta.get("fingerprint_parts") or {}
            what = _differences(old, self.parts) or ["the sweep"]
            name = (meta.get("manifest") or {}).get("name")
            raise SweepResultsError(
                f"{self.folder}: holds another sweep ({name!r}, fingerprint "
                f"{str(meta['fingerprint'])[:12]}, not {sweep.fingerprint[:12]}): "
                f"{'; '.join(what)} changed, and results of two different models are never "
                "mixed; use --overwrite to start again or --output for another folder"
            )
        if meta.get("chunk_size") != sweep.chunk_size:
            size = meta.get("chunk_size")
            raise SweepResultsError(
                f"{self.folder}: was started with chunk_size {size}, not {sweep.chunk_size}; "
                f"resume with --chunk-size {size} (the numbers do not depend on it) or use "
                "--overwrite"
            )

    def _clear(self, con: sqlite3.Connection) -> None:
        """Remove what shoal wrote here (inside the registering transaction)."""
        listed = {r[0] for r in con.execute("SELECT idx FROM chunks")}
        for item in self.folder.iterdir():
            name = item.name
            m = _CHUNK_RE.match(name)
            ours = (
                (m is not None and (int(m.group(1)) in listed or _has_shoal_metadata(item)))
                or name == MANIFEST
                or _TMP_RE.match(name)
                or _MANIFEST_TMP_RE.match(name)
                or _OLD_TMP_RE.match(name)
                or _REJECTED_RE.match(name)
            )
            if item.is_dir() and not item.is_symlink() and name == "_summary":
                # the summary's own files only: a file of the user's there is kept
                # (a summary folder with shoal's marker: the files its marker lists)
                from shoal.safety import MARKER, read_marker

                listed = set((read_marker(item) or {}).get("files") or ())
                for f in item.iterdir():
                    theirs = not (_SUMMARY_RE.match(f.name) or f.name in listed)
                    if theirs or not f.is_file() or f.is_symlink():
                        continue
                    f.unlink()
                if not any(f.name != MARKER for f in item.iterdir()):
                    (item / MARKER).unlink(missing_ok=True)
                with contextlib.suppress(OSError):
                    item.rmdir()
            elif ours and item.is_file():
                item.unlink()
        for table in ("meta", "chunks", "claims"):
            con.execute(f"DELETE FROM {table}")  # noqa: S608 (fixed names)

    def _write_manifest(self) -> None:
        meta = _meta(self.con)
        text = json.dumps(meta["manifest"], indent=1, default=str)
        path = self.folder / MANIFEST
        tmp = self.folder / f"._sweep.json.{self.client}.tmp"
        try:
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

    def _clean_temp_files(self) -> None:
        """Remove temporary files of this client or of clients that hold no live lease."""
        live = {r[0] for r in self.con.execute("SELECT client FROM leases")}
        for item in self.folder.iterdir():
            m = _TMP_RE.match(item.name) or _MANIFEST_TMP_RE.match(item.name)
            if m is not None:
                owner = m.group("client")
                if owner == self.client or owner not in live:
                    item.unlink(missing_ok=True)
            elif _OLD_TMP_RE.match(item.name):
                # an older shoal's temp names carry only a pid: remove when it is not running
                pid = int(item.name.split(".")[-3])
                if not _pid_alive(pid):
                    item.unlink(missing_ok=True)

    # --- the heartbeat ---------------------------------------------------

    def _heartbeat(self) -> None:
        interval = max(self.expiry / 6, 0.05)
        try:
            con = _connect(self.folder / INDEX)
        except sqlite3.Error:  # pragma: no cover
            return
        try:
            while not self._stop.wait(interval):
                try:
                    with _transaction(con):
                        cur = con.execute(
                            "UPDATE leases SET heartbeat = ? WHERE client = ?",
                            (time.time(), self.client),
                        )
                        if cur.rowcount == 0:  # taken over as stale (paused too long)
                            self._insert_lease(con)
                except sqlite3.Error:  # a busy or vanished index: try again next beat
                    continue
        finally:
            con.close()

    # --- which chunks to run ---------------------------------------------

    def done_chunks(self) -> set[int]:
        """The chunks that verify; every other chunk with a file or a row is set aside.

        Each chunk that had a file or an index row but does not verify is
        announced as ``recomputing chunk N: <reason>``.
        """
        sweep = self.sweep
        records = _records(self.con)
        on_disk = {int(m.group(1)) for p in self.folder.iterdir() if (m := _CHUNK_RE.match(p.name))}
        done = set()
        bad = {}
        for i in sorted(set(records) | on_disk):
            if i >= sweep.n_chunks:
                bad[i] = "it is beyond this sweep's last chunk"
                continue
            runs = sweep.chunk_runs(i)
            want = (runs.start, runs.stop, sweep.chunk_rows(i))
            table, why = check_chunk(self.folder, records.get(i), i, sweep.fingerprint, want)
            if why is None:
                done.add(i)
            else:
                bad[i] = why
        if bad:
            with _transaction(self.con):
                others = {
                    i
                    for (i,) in self.con.execute(
                        "SELECT idx FROM claims WHERE client != ?", (self.client,)
                    )
                }
                now = _records(self.con)
                for i, why in bad.items():
                    if i in others or now.get(i) != records.get(i):
                        continue  # another live client is on it
                    self.con.execute("DELETE FROM chunks WHERE idx = ?", (i,))
                    path = _chunk_path(self.folder, i)
                    aside = self.folder / f".chunk-{i:06d}.rejected-{self.client}"
                    kept = ""
                    if path.exists():
                        os.replace(path, aside)
                        kept = f" (its file is kept as {aside.name})"
                    self.recomputed.append((i, why))
                    self.notify(f"recomputing chunk {i}: {why}{kept}")
        return done

    def claim(self, todo: set[int], limit: int | None) -> tuple[list[int], int]:
        """Claim up to ``limit`` chunks of ``todo`` that are not done and no live client holds.

        Returns ``(claimed, held)``: the chunks now this client's, and how many
        of ``todo`` other live clients hold (to wait for).
        """
        with _transaction(self.con):
            for text in self._expire_stale(self.con):
                self.notify(f"took over from a stale {text}")
            done = {r[0] for r in self.con.execute("SELECT idx FROM chunks")}
            held = {i: c for i, c in self.con.execute("SELECT idx, client FROM claims")}
            free = sorted(i for i in todo if i not in done and held.get(i) in (None, self.client))
            got = free if limit is None else free[:limit]
            for i in got:
                self.con.execute("INSERT OR REPLACE INTO claims VALUES (?, ?)", (i, self.client))
            waiting = sum(
                1 for i in todo if i not in done and held.get(i) not in (None, self.client)
            )
            if not self.con.execute(
                "SELECT 1 FROM leases WHERE client = ?", (self.client,)
            ).fetchone():
                self._insert_lease(self.con)
        if waiting and not got and not self._waiting_told:
            self._waiting_told = True
            self.notify(f"waiting for {waiting} chunks that another client is running")
        return got, waiting

    def is_done(self, index: int) -> bool:
        return bool(self.con.execute("SELECT 1 FROM chunks WHERE idx = ?", (index,)).fetchone())

    def n_done(self) -> int:
        return int(self.con.execute("SELECT count(*) FROM chunks").fetchone()[0])

    # --- writing a chunk -------------------------------------------------

    def write_chunk(self, index: int, table) -> Path:
        """Write a chunk file (temp, fsync, rename), then record it in the index.

        The order makes a kill at any moment safe: before the rename nothing
        changed; between rename and commit the chunk is not done (recomputed).
        """
        import pyarrow.parquet as pq

        path = _chunk_path(self.folder, index)
        tmp = self.folder / f".chunk-{index:06d}.{self.client}.tmp"
        try:
            pq.write_table(table, tmp, compression="zstd")
            with open(tmp, "rb") as fh:
                data = fh.read()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        _fsync_dir(self.folder)
        runs = self.sweep.chunk_runs(index)
        with _transaction(self.con):
            self.con.execute(
                "INSERT OR REPLACE INTO chunks VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (index, runs.start, runs.stop, table.num_rows, len(data), _sha(data),
                 self.client, _now_utc()),
            )  # fmt: skip
            self.con.execute("DELETE FROM claims WHERE idx = ?", (index,))
        return path

    def release(self, indices) -> None:
        """Give back claims of chunks this client will not run."""
        with _transaction(self.con):
            for i in indices:
                self.con.execute(
                    "DELETE FROM claims WHERE idx = ? AND client = ?", (i, self.client)
                )

    # --- closing ---------------------------------------------------------

    def close(self) -> None:
        """Stop the heartbeat; remove this client's lease and claims."""
        self._stop.set()
        if self._beat is not None:
            self._beat.join(timeout=10)
            self._beat = None
        if self.con is None:
            return
        try:
            with _transaction(self.con):
                self.con.execute("DELETE FROM claims WHERE client = ?", (self.client,))
                self.con.execute("DELETE FROM leases WHERE client = ?", (self.client,))
        except sqlite3.Error:  # pragma: no cover (the lease then expires by itself)
            pass
        finally:
            self.con.close()
            self.con = None


def _has_shoal_metadata(path: Path) -> bool:
    import pyarrow.parquet as pq

    try:
        md = pq.read_metadata(path)
        return md.metadata is not None and _METADATA_KEY in md.metadata
    except Exception:  # noqa: BLE001 (unreadable: not known to be ours)
        return False


def count_done(folder: str | Path) -> int:
    """How many chunks the index of ``folder`` records as written (0 without an index)."""
    path = Path(folder) / INDEX
    if not path.exists():
        return 0
    try:
        con = _connect(path)
        try:
            return int(con.execute("SELECT count(*) FROM chunks").fetchone()[0])
        finally:
            con.close()
    except sqlite3.Error:
        return 0

"""Running a tune: an Optuna study in an SQLite database inside the results folder (Optuna's
RDB storage), trials asked and told here, each trial's draws one engine batch, run here or
spread over a Dask cluster (the options of ``shoal sweep``).

Reproducible and resumable:

* the sampler is made afresh for every trial, seeded from the tune's seed and the number
  of trials complete or running when it is asked (:func:`_sampler_seed`), so a tune run
  one trial at a time proposes the same trials whether or not it was killed on the way;
* every trial is scored on the same draws (common random numbers, ``Tune.draws('train')``);
* a trial left RUNNING by a process that is gone (SIGKILL, a lost machine) is put back
  in the queue with the same values and then marked failed, on the next start
  (:func:`recover_trials`); one cut short by SIGINT or SIGTERM the same way at once.
  So no trial is lost, and none is counted twice: the budget counts complete trials.

Several ``shoal tune`` processes may share one folder: each asks its own trials.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
import uuid
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shoal.tune.objective import Score, evaluate, score, trial_task

__all__ = [
    "TuneResultsError",
    "TuneOutcome",
    "DATABASE",
    "MANIFEST",
    "open_study",
    "recover_trials",
    "run_tune",
    "trials_frame",
]

DATABASE = "study.sqlite3"
"""The Optuna database of a tune's results folder."""
MANIFEST = "tune.json"
"""A readable copy of the tune's description and fingerprint (the database holds the truth)."""
_CLIENT = "shoal.client"
_REQUEUE = "shoal.requeue_of"
_FAILED = "shoal.failed"
_SCORE = "shoal.score"
_LOCK = ".tune.lock"  # a transient name (shoal.safety): never taken for the user's file
_CONSTRAINTS = "constraints"
_FOREIGN_STALE_S = 24 * 3600.0  # a RUNNING trial of another host counts as lost after this


class TuneResultsError(RuntimeError):
    """A results folder that does not hold this tune (or may not be written); says the fix."""


@dataclass
class TuneOutcome:
    """What :func:`run_tune` did.

    Attributes:
        folder: the results folder.
        trials: the budget (complete trials).
        complete_before: complete trials when it started.
        run: trials this call completed.
        recovered: ``(trial number, why)`` of trials found interrupted and put back.
        complete: complete trials at the end.
        wall_time: seconds spent running trials.
        executor: ``local``, ``local-cluster (N workers)`` or the scheduler address.
    """

    folder: Path
    trials: int
    complete_before: int
    run: int
    recovered: list = field(default_factory=list)
    complete: int = 0
    wall_time: float = 0.0
    executor: str = "local"

    @property
    def done(self) -> bool:
        return self.complete >= self.trials


def _quiet_optuna() -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)


def _storage(folder: Path):
    import optuna

    url = f"sqlite:///{(folder / DATABASE).resolve()}"
    # several processes write one file: wait for a lock rather than fail at once
    return optuna.storages.RDBStorage(url, engine_kwargs={"connect_args": {"timeout": 60}})


def _constraints(frozen) -> list[float]:
    return list(frozen.user_attrs.get(_CONSTRAINTS, ()))


def make_sampler(tune, seed: int):
    """The Optuna sampler of the tune file, seeded with ``seed``."""
    import optuna

    spec = tune.spec
    # Optuna 5 reads constraints set on the trial (Trial.set_constraint, see _tell); older
    # versions through the sampler's constraints_func
    cons = _constraints if spec.constraints and not _TRIAL_CONSTRAINTS() else None
    if spec.sampler == "tpe":
        kw = {} if spec.startup_trials is None else {"n_startup_trials": spec.startup_trials}
        return optuna.samplers.TPESampler(seed=seed, constraints_func=cons, **kw)
    if spec.sampler == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    if spec.sampler == "nsga2":
        kw = {} if spec.population is None else {"population_size": spec.population}
        return optuna.samplers.NSGAIISampler(seed=seed, constraints_func=cons, **kw)
    if spec.sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    space = {p.label: p.grid_values() for p in spec.parameters}
    return _GridSampler(space, seed=tune.seed % 2**32)


def _grid_class():
    import optuna

    class GridSampler(optuna.samplers.GridSampler):
        """Optuna's grid sampler without its study.stop() after the last point (which only
        works inside study.optimize; here the budget, cut to the grid's size, ends the tune)."""

        def after_trial(self, study, trial, state, values) -> None:
            return None

    return GridSampler


def _GridSampler(space, seed):  # noqa: N802 (a class made on first use: optuna loads late)
    global _GRID
    if _GRID is None:
        _GRID = _grid_class()
    return _GRID(space, seed=seed)


_GRID = None


def _TRIAL_CONSTRAINTS() -> bool:  # noqa: N802
    import optuna

    return hasattr(optuna.trial.Trial, "set_constraint")


def _sampler_seed(seed: int, index: int) -> int:
    """The seed of the sampler that proposes trial ``index`` (32 bits)."""
    return int(np.random.SeedSequence([int(seed), 0x54554E45, int(index)]).generate_state(1)[0])


def _distributions(tune) -> dict:
    return {p.label: p.distribution() for p in tune.spec.parameters}


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def open_study(tune, folder: str | Path, *, create: bool = True):
    """Open (or create) the study of ``tune`` in ``folder``, checking its fingerprint.

    Raises:
        TuneResultsError: the folder may not be written, or holds another tune (naming what
            differs), or is not a tune's folder.
    """

    from shoal.safety import OutputTargetError, check_output_target, read_marker, write_marker

    _quiet_optuna()
    folder = Path(folder)
    try:
        check_output_target(folder, "tune")
    except OutputTargetError as exc:
        raise TuneResultsError(str(exc)) from None
    if not create and not (folder / DATABASE).is_file():
        raise TuneResultsError(f"{folder}: no {DATABASE}; not a shoal tune folder yet")
    folder.mkdir(parents=True, exist_ok=True)
    if read_marker(folder) is None:  # before the lock file: never a folder without a marker
        write_marker(folder, "tune", "shoal tune")
    with _study_lock(folder):  # two processes starting at once: one creates, one loads
        return _open_locked(tune, folder)


def _open_locked(tune, folder: Path):
    import optuna

    from shoal.tune.spec import FINGERPRINT_TEXT

    try:
        storage = _storage(folder)
        names = [s.study_name for s in storage.get_all_studies()]
    except Exception as exc:  # noqa: BLE001 (sqlalchemy's errors: a damaged database)
        raise TuneResultsError(
            f"{folder / DATABASE}: cannot be read as an Optuna database ({type(exc).__name__}); "
            "it was left as it is: move it away, or choose another folder with --output"
        ) from None
    if names and names != [tune.name] and tune.name not in names:
        raise TuneResultsError(
            f"{folder}: holds the tune {names[0]!r}, not {tune.name!r}; choose another folder "
            "with --output (shoal never mixes two tunes' trials)"
        )
    study = optuna.create_study(
        storage=storage,
        study_name=tune.name,
        directions=tune.directions,
        load_if_exists=True,
        sampler=make_sampler(tune, _sampler_seed(tune.seed, 0)),
    )
    old = study.user_attrs.get("shoal.fingerprint_parts")
    if old is None:
        if study.get_trials(deepcopy=False):
            raise TuneResultsError(
                f"{folder}: its study has trials but no shoal fingerprint; not written by "
                "shoal tune: choose another folder with --output"
            )
        study.set_user_attr("shoal.fingerprint_parts", tune.fingerprint_parts)
        study.set_user_attr("shoal.fingerprint", tune.fingerprint)
        study.set_user_attr("shoal.source", tune.source)
    elif old != tune.fingerprint_parts:
        what = [FINGERPRINT_TEXT.get(k, k) for k in tune.fingerprint_parts
                if old.get(k) != tune.fingerprint_parts.get(k)]  # fmt: skip
        raise TuneResultsError(
            f"{folder}: holds the trials of another tune (differs in {', '.join(what)}); "
            "shoal never mixes two tunes' trials: choose another folder with --output, or "
            "give the same tune file (its budget, description and held-out draws may change)"
        )
    if [d.name.lower() for d in study.directions] != tune.directions:  # pragma: no cover
        raise TuneResultsError(f"{folder}: the study's directions differ from the tune file's")
    _write_manifest(tune, folder)
    return study


def _write_manifest(tune, folder: Path) -> None:
    from shoal.safety import atomic_file

    text = json.dumps(
        {
            "format": "shoal-tune/1",
            "name": tune.name,
            "source": tune.source,
            "scheme": tune.scheme_name,
            "fingerprint": tune.fingerprint,
            "fingerprint_parts": tune.fingerprint_parts,
            "tune_file": tune.spec.model_dump(mode="json", by_alias=True),
            "database": DATABASE,
        },
        indent=1,
        default=str,
    )
    target = folder / MANIFEST
    with contextlib.suppress(OSError):
        if target.read_text(encoding="utf-8") == text + "\n":
            return
    with atomic_file(target) as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")


@contextlib.contextmanager
def _study_lock(folder: Path | None):
    """An exclusive lock (waited for) around the steps that must not interleave between two
    processes on one folder: recovering stale trials, and asking a trial with its owner."""
    if folder is None:
        yield
        return
    import fcntl

    fd = os.open(folder / _LOCK, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _client_record() -> dict:
    return {"host": socket.gethostname(), "pid": os.getpid(), "token": uuid.uuid4().hex[:12]}


def _is_stale(frozen, me: dict) -> str | None:
    """Why a RUNNING trial is no longer being run (its process is gone), or None."""
    who = frozen.user_attrs.get(_CLIENT)
    if not isinstance(who, dict):
        return "it was interrupted before its process was recorded"
    if who.get("token") == me["token"]:
        return None
    if who.get("host") == me["host"]:
        pid = int(who.get("pid", -1))
        if pid == me["pid"] or not _pid_alive(pid):
            return f"its process (pid {pid}) is gone"
        return None
    start = frozen.datetime_start
    if start is not None and time.time() - start.timestamp() > _FOREIGN_STALE_S:
        return f"it has run on {who.get('host')} for over {_FOREIGN_STALE_S / 3600:g} h"
    return None


def recover_trials(
    study, tune, me: dict | None = None, folder: Path | None = None
) -> list[tuple[int, str]]:
    """Put back every RUNNING trial whose process is gone: a WAITING copy with the same
    values first, then the trial itself marked FAIL with the reason. Returns
    ``(trial number, reason)``. A kill between the two steps is safe: a trial whose copy
    is already queued is only marked failed."""

    me = me or _client_record()
    with _study_lock(folder):
        return _recover(study, tune, me)


def _recover(study, tune, me: dict) -> list[tuple[int, str]]:
    from optuna.trial import TrialState

    out = []
    trials = study.get_trials(deepcopy=False)
    queued = {t.user_attrs.get(_REQUEUE) for t in trials if t.state == TrialState.WAITING}
    queued |= {t.user_attrs.get(_REQUEUE) for t in trials if t.state != TrialState.WAITING
               and t.user_attrs.get(_REQUEUE) is not None}  # fmt: skip
    labels = set(tune.labels)
    for t in sorted(trials, key=lambda t: t.number):
        if t.state != TrialState.RUNNING:
            continue
        why = _is_stale(t, me)
        if why is None:
            continue
        _requeue(study, t, why, queued, labels)
        out.append((t.number, why))
    return out


def _requeue(study, frozen, why: str, queued: set, labels: set) -> None:
    from optuna.trial import TrialState

    storage = study._storage
    if frozen.number not in queued and set(frozen.params) == labels:
        study.enqueue_trial(
            dict(frozen.params), user_attrs={_REQUEUE: frozen.number}, skip_if_exists=False
        )
    # with values not all drawn, no copy: the next trial is drawn with the same seed instead
    storage.set_trial_user_attr(frozen._trial_id, _FAILED, f"interrupted: {why}; put back")
    storage.set_trial_state_values(frozen._trial_id, TrialState.FAIL)


def _counts(study) -> tuple[int, int, int]:
    """(complete, running, waiting) trials."""
    from optuna.trial import TrialState

    c = r = w = 0
    for t in study.get_trials(deepcopy=False):
        c += t.state == TrialState.COMPLETE
        r += t.state == TrialState.RUNNING
        w += t.state == TrialState.WAITING
    return c, r, w


def _ask(study, tune, me: dict, folder: Path | None = None, budget: int | None = None):
    """A new trial, from a sampler seeded by the trials complete or running now; None when
    those reach ``budget`` (checked under the lock: two processes never overshoot it).

    Asked whole (values and owner) or not at all: signals wait, and so do other processes.
    """
    from shoal.safety import deferred_signals

    trial = None
    try:
        with deferred_signals(), _study_lock(folder):
            c, r, _ = _counts(study)
            if budget is not None and c + r >= budget:
                return None
            study.sampler = make_sampler(tune, _sampler_seed(tune.seed, c + r))
            trial = study.ask(fixed_distributions=_distributions(tune))
            trial.set_user_attr(_CLIENT, me)
    except BaseException as exc:
        # a signal held back while asking is raised as the block ends: the trial just
        # asked is this process's to put back (the caller never got it)
        if trial is not None:
            _interrupted(study, tune, [trial], f"{type(exc).__name__} in this process")
        raise
    return trial


def _tell(study, tune, trial, sc: Score) -> None:
    import optuna

    trial.set_user_attr(_SCORE, sc.as_dict())
    trial.set_user_attr(_CONSTRAINTS, list(sc.violations))
    trial.set_user_attr("feasible", sc.feasible)
    if tune.spec.constraints and _TRIAL_CONSTRAINTS():
        for j, v in enumerate(sc.violations):
            trial.set_constraint(f"c{j + 1}", v)
    study.tell(trial, list(sc.values), state=optuna.trial.TrialState.COMPLETE)


def _interrupted(study, tune, trials: list, why: str) -> list[int]:
    """Put the trials this process was running back in the queue (a signal, an error)."""
    from shoal.safety import deferred_signals

    labels = set(tune.labels)
    out = []
    with deferred_signals():
        queued = {t.user_attrs.get(_REQUEUE) for t in study.get_trials(deepcopy=False)}
        for trial in trials:
            frozen = study._storage.get_trial(trial._trial_id)
            if frozen.state.is_finished():
                continue
            _requeue(study, frozen, why, queued, labels)
            out.append(frozen.number)
    return out


def run_tune(
    tune,
    folder: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    engine_threads: int | None = None,
    worker_timeout: float = 60.0,
    on_trial: Callable[[int, dict, Score, int, int], None] | None = None,
    notify: Callable[[str], None] | None = None,
) -> TuneOutcome:
    """Run trials of ``tune`` into ``folder`` until its budget of complete trials is reached.

    Args:
        tune: from :func:`shoal.tune.spec.load_tune`.
        folder: the results folder (created; resumed if it holds this tune).
        scheduler: a Dask scheduler's address; trials run on its workers.
        workers: start a local Dask cluster of this many processes (1 thread each).
        engine_threads: engine threads per trial (default: all cores here, 1 on workers).
        worker_timeout: seconds to wait for a scheduler and a live worker.
        on_trial: called as ``on_trial(number, params, score, complete, budget)``.
        notify: called with each line worth telling the user.

    Raises:
        TuneResultsError: the folder may not be written or holds another tune.
        shoal.study.execution.SweepClusterError: no scheduler or no live worker.
    """
    folder = Path(folder)
    tell_user = notify or (lambda text: None)
    if scheduler is not None and workers is not None:
        raise ValueError("give one of scheduler or workers")
    study = open_study(tune, folder)
    me = _client_record()
    recovered = recover_trials(study, tune, me, folder)
    for number, why in recovered:
        tell_user(f"trial {number} was interrupted ({why}): put back in the queue")
    before = _counts(study)[0]
    outcome = TuneOutcome(folder=folder, trials=tune.spec.trials, complete_before=before,
                          run=0, recovered=recovered)  # fmt: skip
    if tune.spec.sampler == "grid" and tune.spec.trials > tune.spec.grid_size():
        tell_user(
            f"the grid has {tune.spec.grid_size()} points: the budget of {tune.spec.trials} "
            f"trials is cut to {tune.spec.grid_size()}"
        )
        outcome.trials = tune.spec.grid_size()
    t0 = time.perf_counter()

    def finished(trial, sc: Score) -> None:
        from shoal.safety import deferred_signals

        with deferred_signals():  # a trial is told whole: Ctrl-C waits for the database
            _tell(study, tune, trial, sc)
        outcome.run += 1
        if on_trial is not None:
            on_trial(trial.number, dict(trial.params), sc, _counts(study)[0], outcome.trials)

    if scheduler is None and workers is None:
        outcome.executor = "local"
        _run_local(study, tune, me, outcome, finished, engine_threads)
    else:
        _run_dask(study, tune, me, outcome, finished, scheduler=scheduler, workers=workers,
                  engine_threads=engine_threads, worker_timeout=worker_timeout)  # fmt: skip
    outcome.wall_time = time.perf_counter() - t0
    outcome.complete = _counts(study)[0]
    return outcome


def _need(study, budget: int) -> tuple[int, int]:
    """(trials to ask now, trials running elsewhere) to reach ``budget`` complete trials."""
    c, r, _ = _counts(study)
    return budget - c - r, r


def _run_local(study, tune, me, outcome, finished, engine_threads) -> None:
    from shoal.tune.objective import TrialTask  # noqa: F401 (the task's type, for readers)

    while True:
        todo, running = _need(study, outcome.trials)
        if todo <= 0:
            if running == 0 or _counts(study)[0] >= outcome.trials:
                return
            time.sleep(0.5)  # another process runs the last trials: wait for them
            recover_trials(study, tune, me, outcome.folder)
            continue
        trial = None
        try:
            trial = _ask(study, tune, me, outcome.folder, outcome.trials)
            if trial is None:
                continue
            df = evaluate(trial_task(tune, trial.params, "train", engine_threads))
            finished(trial, score(tune, df, trial.params))
        except BaseException as exc:
            if trial is not None:
                _interrupted(study, tune, [trial], f"{type(exc).__name__} in this process")
            raise


def _run_dask(study, tune, me, outcome, finished, *, scheduler, workers, engine_threads,
              worker_timeout) -> None:  # fmt: skip
    import concurrent.futures

    from distributed import Client
    from distributed import wait as dask_wait

    from shoal.study.execution import (
        SweepClusterError,
        _check_workers,
        _quiet_logger,
        _wait_for_a_worker,
        _warm,
        local_cluster,
    )

    cluster = client = None
    quiet = contextlib.ExitStack()
    quiet.enter_context(_quiet_logger("distributed"))
    pending: dict = {}
    asked: dict = {}  # trials this process asked and has not told yet, by number
    try:
        if workers is not None:
            cluster, client, where = local_cluster(workers)
            outcome.executor = where
        else:
            outcome.executor = where = scheduler
            try:
                client = Client(scheduler, timeout=f"{worker_timeout}s")
            except OSError as exc:
                raise SweepClusterError(
                    f"cannot reach the Dask scheduler at {scheduler} within {worker_timeout:g} "
                    f"s ({exc}); check the address and that the scheduler runs, or wait "
                    "longer with --worker-timeout SECONDS"
                ) from None
        _wait_for_a_worker(client, where, worker_timeout)
        _warm(client)
        threads = engine_threads or 1
        token = uuid.uuid4().hex[:8]
        no_worker_since = None
        try:
            while True:
                slots = max(1, sum(client.nthreads().values()) if client.nthreads() else 1)
                todo, running = _need(study, outcome.trials)
                while todo > 0 and len(pending) < slots:
                    trial = _ask(study, tune, me, outcome.folder, outcome.trials)
                    if trial is None:
                        break
                    asked[trial.number] = trial  # put back on any error until it is told
                    task = trial_task(tune, trial.params, "train", threads)
                    key = f"shoal-tune-{tune.fingerprint[:12]}-{token}-trial-{trial.number}"
                    fut = client.submit(evaluate, task, key=key, pure=False, retries=2)
                    pending[fut] = trial
                    todo -= 1
                if not pending:
                    if running == 0 or _counts(study)[0] >= outcome.trials:
                        return
                    time.sleep(0.5)
                    recover_trials(study, tune, me, outcome.folder)
                    continue
                try:
                    ready, _ = dask_wait(list(pending), timeout=1.0, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    ready = ()
                if not ready:
                    no_worker_since = _check_workers(client, where, worker_timeout,
                                                     no_worker_since)  # fmt: skip
                    continue
                no_worker_since = None
                for fut in ready:
                    trial = pending.pop(fut)
                    df = fut.result()  # a trial's own error is raised here
                    fut.release()
                    finished(trial, score(tune, df, trial.params))
                    asked.pop(trial.number, None)
        except (OSError, concurrent.futures.CancelledError) as exc:
            raise SweepClusterError(
                f"lost the connection to the Dask scheduler at {where} ({type(exc).__name__}: "
                f"{exc}): restart it and run the same command again (complete trials are kept)"
            ) from None
    except BaseException as exc:
        if pending:
            with contextlib.suppress(Exception):
                client.cancel(list(pending))
        if asked:
            _interrupted(study, tune, list(asked.values()), f"{type(exc).__name__} here")
        raise
    finally:
        if client is not None:
            with contextlib.suppress(Exception):
                client.close(timeout=10)
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close(timeout=10)
        quiet.close()


def trials_frame(study, tune):
    """Every trial as a pandas DataFrame: number, state, the tuned values, the objectives
    (``value_1`` ..), the constraints' statistics, feasible, lost_rate, requeue_of, failed."""
    import pandas as pd

    rows = []
    for t in sorted(study.get_trials(deepcopy=False), key=lambda t: t.number):
        sc = t.user_attrs.get(_SCORE) or {}
        row: dict[str, Any] = {"number": t.number, "state": t.state.name}
        for label in tune.labels:
            row[label] = t.params.get(label)
        vals = t.values or [None] * len(tune.directions)
        for j, v in enumerate(vals):
            row[f"value_{j + 1}"] = v
        for j, v in enumerate(sc.get("constraints", [None] * len(tune.spec.constraints))):
            row[f"constraint_{j + 1}"] = v
        row["feasible"] = sc.get("feasible")
        row["lost_rate"] = sc.get("lost_rate")
        row["diverged_draws"] = sc.get("diverged")
        row["requeue_of"] = t.user_attrs.get(_REQUEUE)
        row["failed"] = t.user_attrs.get(_FAILED)
        row["start"] = t.datetime_start.isoformat() if t.datetime_start else None
        row["complete"] = t.datetime_complete.isoformat() if t.datetime_complete else None
        rows.append(row)
    return pd.DataFrame(rows)

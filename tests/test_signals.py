"""Issue 7.1: SIGINT/SIGTERM at any moment, and two `shoal run` processes into one folder.

Each case runs ``python -m shoal`` (the console script's code path) in a
subprocess with HOME and the working folder in tmp_path, and checks: exit
130 (SIGINT) or 143 (SIGTERM), one line and no traceback on stderr, no
temporary folder or lock file left, and the previous results folder (if any)
unchanged byte for byte, never half replaced.
"""

from __future__ import annotations

import hashlib
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shoal.engine.jit import cache_dir

SRC = Path(__file__).resolve().parents[1] / "src"
FAST = ["--t-end", "1", "--no-all-readings"]
EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}

# A shoal run whose writing of provenance.json (the last file) blocks until a
# signal comes: it first writes the file named by argv[1], so the test knows
# the run is inside write_results, with the lock held.
SLOW_WRITER = """
import sys, time, pathlib
from shoal import safety
safety.install_signal_handlers()
import shoal._main as entry
import shoal.report.results as output
real = output.provenance
def slow(*args, **kwargs):
    pathlib.Path(sys.argv[1]).write_text("writing")
    time.sleep(120)
    return real(*args, **kwargs)
output.provenance = slow
entry.main(sys.argv[2:])
"""


def env_for(tmp_path: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        PYTHONPATH=f"{SRC}{os.pathsep}{env.get('PYTHONPATH', '')}".rstrip(os.pathsep),
        HOME=str(tmp_path / "home"),
        PYTHONUNBUFFERED="1",
        COLUMNS="200",
    )
    # the compiled kernels this test process uses (compiling again would cost ~20 s)
    env.setdefault("SHOAL_CACHE_DIR", str(cache_dir().parent))
    return env


@pytest.fixture
def work(tmp_path):
    (tmp_path / "home").mkdir()
    (tmp_path / "work").mkdir()
    return tmp_path / "work"


def start(work: Path, args: list[str], script: str | None = None) -> subprocess.Popen:
    cmd = [sys.executable, "-c", script, *args] if script else [sys.executable, "-m", "shoal"]
    if not script:
        cmd += args
    return subprocess.Popen(
        cmd,
        cwd=work,
        env=env_for(work.parent),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def handlers_installed(pid: int) -> bool:
    """True once the process catches SIGTERM (Python alone never does)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    line = next(line for line in status.splitlines() if line.startswith("SigCgt:"))
    caught = int(line.split()[1], 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def wait_for(predicate, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError("timed out waiting")
        time.sleep(0.005)


def snapshot(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def assert_clean_exit(proc: subprocess.Popen, sig: int, timeout: float = 60.0) -> str:
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == EXIT[sig], (proc.returncode, out[-2000:], err[-2000:])
    assert "Traceback" not in err and "Traceback" not in out, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "interrupted by " + signal.Signals(sig).name in lines[0], err
    return out, err


def assert_no_litter(folder: Path) -> None:
    names = [p.name for p in folder.iterdir()]
    assert [n for n in names if ".partial-" in n or ".old-" in n or n.endswith(".lock")] == []


def previous_results(work: Path) -> Path:
    """A complete results folder written by `shoal run`, to be left intact."""
    proc = start(work, ["run", "--output", "res", *FAST])
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    return work / "res"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_imports(work, sig):
    # The handlers are installed before numpy, numba or the CLI are imported:
    # a signal the moment they are in place lands in the imports.
    proc = start(work, ["run", "--output", "res", *FAST])
    wait_for(lambda: handlers_installed(proc.pid) or proc.poll() is not None)
    proc.send_signal(sig)
    out, err = assert_clean_exit(proc, sig)
    assert "nothing was written" in err
    assert "scenario" not in out  # stopped before the scenario was even loaded
    assert not (work / "res").exists()
    assert_no_litter(work)


def test_signal_while_simulating_is_prompt(work):
    # 30000 s of simulated time at dt 0.01 s per scheme (minutes of engine time); the
    # signal comes as soon as the engine starts, and is handled when the current chunk of
    # steps returns (about 0.1 s of engine time).
    proc = start(
        work,
        [
            "run",
            "--output",
            "res",
            "--t-end",
            "30000",
            "--record-interval",
            "0",
            "--no-all-readings",
        ],  # fmt: skip
    )
    wait_for(lambda: Path(f"/proc/{proc.pid}").exists() and handlers_installed(proc.pid))
    # the "scenario ..." line is printed just before the engine starts
    line = proc.stdout.readline()
    while line and not line.startswith("scenario"):
        line = proc.stdout.readline()
    sent = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    out, _ = assert_clean_exit(proc, signal.SIGTERM)
    assert time.monotonic() - sent < 5
    assert "results written" not in out
    assert not (work / "res").exists()
    assert_no_litter(work)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_while_writing_keeps_the_previous_folder_and_the_lock_refuses(work, sig):
    res = previous_results(work)
    before = snapshot(res)
    ready = work.parent / "ready"
    writer = start(work, [str(ready), "run", "--output", "res", *FAST], script=SLOW_WRITER)
    wait_for(lambda: ready.exists() or writer.poll() is not None, timeout=120)
    assert writer.poll() is None, writer.communicate()
    # inside write_results, lock held: a second run is refused at once, naming the pid
    second = start(work, ["run", "--output", "res", *FAST])
    out, err = second.communicate(timeout=120)
    assert second.returncode == 2, (out, err)
    assert f"pid {writer.pid}" in out and "res" in out and "simulated" not in out
    writer.send_signal(sig)
    assert_clean_exit(writer, sig)
    assert snapshot(res) == before  # the old folder, whole
    assert_no_litter(work)


def test_signal_while_writing_a_new_folder_leaves_nothing(work):
    ready = work.parent / "ready"
    writer = start(work, [str(ready), "run", "--output", "new", *FAST], script=SLOW_WRITER)
    wait_for(lambda: ready.exists() or writer.poll() is not None, timeout=120)
    writer.send_signal(signal.SIGINT)
    writer.send_signal(signal.SIGINT)  # an impatient second Ctrl-C changes nothing
    assert_clean_exit(writer, signal.SIGINT)
    assert sorted(p.name for p in work.iterdir()) == []


def test_signals_at_random_moments(work):
    # An adversary's timing: whatever the moment, either the run finished (exit 0,
    # a complete new folder) or it was interrupted (exit 130/143, the old folder
    # byte for byte); never a traceback, a half folder or litter.
    res = previous_results(work)
    before = snapshot(res)
    rng = random.Random(7)
    for _ in range(3):
        sig = rng.choice([signal.SIGINT, signal.SIGTERM])
        proc = start(work, ["run", "--output", "res", *FAST])
        wait_for(lambda p=proc: handlers_installed(p.pid) or p.poll() is not None)
        time.sleep(rng.uniform(0.0, 3.0))
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
        assert "Traceback" not in err, err
        if proc.returncode == 0:
            after = snapshot(res)
            assert set(after) == set(before)  # a whole new folder
            before = after
        else:
            assert proc.returncode == EXIT[sig], (proc.returncode, err)
            assert snapshot(res) == before
        assert_no_litter(work)


@pytest.mark.parametrize(
    ("argv", "sig", "says"),
    [
        (["run"], signal.SIGINT, "nothing was written"),
        (["sweep", "x.toml"], signal.SIGTERM, "the chunks finished so far are kept"),
        (["validate", "paper"], signal.SIGINT, "stopped"),
    ],
)
def test_the_line_says_what_is_left(argv, sig, says, monkeypatch, capsys):
    import shoal.cli.main
    from shoal import _main, safety

    def interrupted(*args, **kwargs):
        raise safety.Interrupted(sig)

    monkeypatch.setattr(shoal.cli.main, "app", interrupted)
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with pytest.raises(SystemExit) as info:
            _main.main(argv)
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
    assert info.value.code == EXIT[sig]
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err and signal.Signals(sig).name in err


def test_a_signal_dropped_by_a_finalizer_still_ends_the_command(monkeypatch, capsys):
    """Python drops an exception raised in a finalizer ("Exception ignored in ..."): a
    signal that lands there must still end the command with its exit code and line."""
    import gc

    import shoal._main as entry
    import shoal.cli.main as cli

    class Finalized:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGINT)  # the handler raises here, and is dropped
            time.sleep(0.05)

    def command(args=None, prog_name=None):
        Finalized()
        gc.collect()
        raise SystemExit(0)  # the command itself ends normally

    monkeypatch.setattr(cli, "app", command)
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with pytest.raises(SystemExit) as end:
            entry.main(["run"])
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    assert end.value.code == 130
    assert "interrupted by SIGINT" in capsys.readouterr().err


def test_the_console_script_exits_at_once_after_an_interrupt(monkeypatch):
    """After the interrupt's line the console script skips the interpreter's teardown
    (os._exit with 130/143), which could crash in native threads (exit -6); an ordinary
    end is an ordinary SystemExit."""
    import shoal._main as entry

    codes = []
    monkeypatch.setattr(os, "_exit", lambda code: codes.append(code))

    def interrupted(argv=None):
        raise entry.InterruptedExit(143)

    monkeypatch.setattr(entry, "main", interrupted)
    entry.console()
    assert codes == [143]

    def done(argv=None):
        raise SystemExit(0)

    monkeypatch.setattr(entry, "main", done)
    with pytest.raises(SystemExit) as end:
        entry.console()
    assert end.value.code == 0 and codes == [143]

    def caught(argv=None):  # shoal tune catches the interrupt itself and exits with 130
        raise SystemExit(130)

    monkeypatch.setattr(entry, "main", caught)
    entry.console()
    assert codes == [143, 130]

    def failed(argv=None):
        raise SystemExit(2)

    monkeypatch.setattr(entry, "main", failed)
    with pytest.raises(SystemExit) as end:
        entry.console()
    assert end.value.code == 2 and codes == [143, 130]

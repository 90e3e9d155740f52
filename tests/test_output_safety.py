"""Issue 7.1: shoal never deletes or overwrites what it did not write (in-process checks).

Every test points HOME and the current folder into tmp_path. The signals and
two-process cases are in test_signals.py.
"""

from __future__ import annotations

import hashlib
import json
import os
import string
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import shoal
from shoal import safety
from shoal.cli.main import app
from shoal.report.results import load_results, write_results
from shoal.safety import (
    MARKER,
    FolderBusyError,
    OutputTargetError,
    atomic_file,
    atomic_folder,
    check_output_file,
    check_output_target,
    folder_lock,
    is_shoal_folder,
    lock_path,
    read_marker,
    write_marker,
)
from shoal.scenario.bundled import bundled_scenarios, find_scenario
from shoal.scenario.files import load_scenario

runner = CliRunner()
FAST = ("--t-end", "1", "--no-all-readings")


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def snapshot(folder: Path) -> dict[str, str]:
    """Relative path -> SHA-256 of every file under ``folder``."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def user_folder(work):
    folder = work / "mydata"
    (folder / "sub").mkdir(parents=True)
    (folder / "notes.txt").write_text("my own notes\n")
    (folder / "sub" / "data.bin").write_bytes(os.urandom(256))
    return folder


@pytest.fixture(scope="module")
def small_result():
    scenario = load_scenario("paper", overrides={"simulation.t_end": 2})
    return shoal.run_scenario(scenario), scenario


def no_litter(parent: Path) -> None:
    """No temporary sibling and no lock file left in ``parent``."""
    left = [p.name for p in parent.iterdir() if ".partial-" in p.name or ".old-" in p.name]
    left += [p.name for p in parent.iterdir() if p.name.endswith(".lock")]
    assert left == []


# ---------------------------------------------------------------------------
# shoal run --output
# ---------------------------------------------------------------------------


def test_run_refuses_a_user_folder_and_leaves_it_byte_for_byte(user_folder):
    before = snapshot(user_folder)
    res = invoke("run", "--output", "mydata", *FAST)
    assert res.exit_code == 2
    assert "mydata" in res.output and "not written by shoal" in res.output
    assert "--output" in res.output  # the fix
    assert "simulated" not in res.output and "scenario paper" not in res.output
    assert snapshot(user_folder) == before
    no_litter(user_folder.parent)


@pytest.mark.parametrize("which", [".", "..", "home", "/", "ancestor", "x/.."])
def test_run_refuses_folders_that_hold_the_user_s_world(work, which):
    target = {
        "home": os.environ["HOME"],
        "ancestor": str(work.parent.parent),
    }.get(which, which)
    (work / "x").mkdir()
    (work / "keep.txt").write_text("keep")
    before = snapshot(work.parent)
    res = invoke("run", "--output", target, *FAST)
    assert res.exit_code == 2, res.output
    assert "refused" in res.output and "--output" in res.output
    assert "simulated" not in res.output
    assert "Traceback" not in res.output
    assert snapshot(work.parent) == before


def test_run_refuses_bad_targets_before_simulating(work):
    (work / "afile").write_text("a file")
    cases = {
        "afile": "exists and is not a folder",
        "afile/sub": "is not a folder",
        "a" * 300: "over this filesystem's",
        "/proc/shoal-test": "pseudo-filesystem",
        "/sys/shoal-test": "pseudo-filesystem",
        "/".join(["d" * 200] * 25): "the path is too long",
    }
    for target, why in cases.items():
        res = invoke("run", "--output", target, *FAST)
        assert res.exit_code == 2, (target, res.output)
        assert why in res.output, (target, res.output)
        assert "simulated" not in res.output
        assert len(res.output.strip().splitlines()) <= 3  # one line (wrapped at most)
    assert (work / "afile").read_text() == "a file"


def test_unwritable_parent(work, monkeypatch):
    parent = work / "ro"
    parent.mkdir()
    parent.chmod(0o500)
    try:
        if os.geteuid() != 0:  # root writes anywhere: then only the patched check below counts
            with pytest.raises(OutputTargetError, match="not writable"):
                check_output_target(parent / "out", "results")
        real = os.access
        monkeypatch.setattr(
            safety.os, "access", lambda p, m: False if Path(p) == parent else real(p, m)
        )
        with pytest.raises(OutputTargetError, match="ro is not writable"):
            check_output_target(parent / "out", "results")
        res = invoke("run", "--output", parent / "out", *FAST)
        assert res.exit_code == 2 and "not writable" in res.output
        assert "simulated" not in res.output
    finally:
        parent.chmod(0o700)


def test_run_refuses_an_old_results_folder_without_marker(work):
    old = work / "old-results"
    old.mkdir()
    (old / "provenance.json").write_text(json.dumps({"command": "shoal run"}))
    (old / "metrics.csv").write_text("scheme\n")
    before = snapshot(old)
    res = invoke("run", "--output", old, *FAST)
    assert res.exit_code == 2
    assert "older shoal" in res.output and "remove it yourself" in res.output
    assert snapshot(old) == before


def test_run_refuses_a_folder_of_another_kind(work):
    sweep = work / "sweep"
    sweep.mkdir()
    write_marker(sweep, "sweep", "shoal sweep")
    (sweep / "part-0.parquet").write_bytes(b"x")
    res = invoke("run", "--output", sweep, *FAST)
    assert res.exit_code == 2 and "`shoal sweep` results" in res.output
    assert (sweep / "part-0.parquet").read_bytes() == b"x"


def test_run_writes_marker_and_replaces_only_its_own_folder(work):
    res = invoke("run", "--output", "res", *FAST)
    assert res.exit_code == 0, res.output
    marker = read_marker(work / "res")
    assert marker["kind"] == "results" and marker["command"] == "shoal run"
    assert marker["shoal_version"] == shoal.__version__
    first = snapshot(work / "res")
    res = invoke("run", "--output", "res", *FAST)  # shoal's own folder: replaced whole
    assert res.exit_code == 0, res.output
    assert set(snapshot(work / "res")) == set(first)
    assert sorted(p.name for p in work.iterdir()) == ["res"]  # no siblings, no lock
    # an empty folder is not anyone's data: it may be used
    (work / "empty").mkdir()
    assert invoke("run", "--output", "empty", *FAST).exit_code == 0
    assert is_shoal_folder(work / "empty", "results")


def test_default_output_parent_not_left_behind_when_refused(work):
    # shoal-results/ is created for the lock; a refused run must not leave it
    (work / "shoal-results").mkdir()
    (work / "shoal-results" / "paper").mkdir()
    (work / "shoal-results" / "paper" / "mine.txt").write_text("mine")
    res = invoke("run", *FAST)
    assert res.exit_code == 2
    assert sorted(p.name for p in (work / "shoal-results").iterdir()) == ["paper"]
    res = invoke("run", *FAST, "--output", work / "new" / "deep" / "res", "--tau-max", "x")
    assert res.exit_code == 2 and not (work / "new").exists()


def test_a_write_error_after_simulating_is_one_line_and_leaves_nothing(work, monkeypatch):
    import shoal.report.results as output

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(output, "provenance", full)
    res = invoke("run", "--output", "res", *FAST)
    assert res.exit_code == 1 and "could not write res" in res.output
    assert "No space left" in res.output and "Traceback" not in res.output
    assert list(work.iterdir()) == []


def test_lock_held_by_another_holder_refuses_the_run(work):
    with folder_lock(work / "res"):
        res = invoke("run", "--output", "res", *FAST)
    assert res.exit_code == 2
    assert f"pid {os.getpid()}" in res.output and "res" in res.output
    assert "simulated" not in res.output
    assert not (work / "res").exists() and not lock_path(work / "res").exists()


# ---------------------------------------------------------------------------
# The folder may change while shoal works: checked again before the swap
# ---------------------------------------------------------------------------


def test_user_files_appearing_during_the_run_are_kept(work, small_result, monkeypatch):
    import shoal.report.results as output

    result, scenario = small_result
    target = work / "res"
    target.mkdir()  # empty: allowed at the start
    real = output.provenance

    def meanwhile(*args, **kwargs):
        (target / "user.txt").write_text("arrived during the run")
        return real(*args, **kwargs)

    monkeypatch.setattr(output, "provenance", meanwhile)
    with pytest.raises(OutputTargetError, match="appeared in it during the run"):
        write_results(result, target, scenario)
    assert sorted(p.name for p in target.iterdir()) == ["user.txt"]
    no_litter(work)


def test_shoal_folder_replaced_by_a_user_folder_during_the_run(work, small_result, monkeypatch):
    import shoal.report.results as output

    result, scenario = small_result
    target = write_results(result, work / "res", scenario)
    real = output.provenance

    def meanwhile(*args, **kwargs):
        for p in target.iterdir():
            p.unlink()
        (target / "user.txt").write_text("mine now")
        return real(*args, **kwargs)

    monkeypatch.setattr(output, "provenance", meanwhile)
    with pytest.raises(OutputTargetError):
        write_results(result, target, scenario)
    assert snapshot(target) == {"user.txt": hashlib.sha256(b"mine now").hexdigest()}
    no_litter(work)


def test_a_failed_swap_puts_the_old_folder_back(work, small_result, monkeypatch):
    result, scenario = small_result
    target = write_results(result, work / "res", scenario)
    before = snapshot(target)
    real_rename = Path.rename

    def rename(self, dest):
        if ".partial-" in self.name:
            raise OSError(28, "No space left on device")
        return real_rename(self, dest)

    monkeypatch.setattr(Path, "rename", rename)
    with pytest.raises(OSError, match="No space"):
        write_results(result, target, scenario)
    assert snapshot(target) == before
    no_litter(work)


def test_stale_siblings_of_a_killed_run_are_removed_only_if_shoal_s(work, small_result):
    result, scenario = small_result
    stale = work / ".res.partial-1-dead"
    stale.mkdir()
    write_marker(stale, "results", "shoal run")
    foreign = work / ".res.partial-2-user"
    foreign.mkdir()
    (foreign / "x").write_text("not shoal's")
    write_results(result, work / "res", scenario)
    assert not stale.exists()
    assert (foreign / "x").read_text() == "not shoal's"


def test_a_run_killed_mid_swap_gets_its_old_folder_back(work, small_result, monkeypatch):
    # SIGKILL between "old aside" and "new in": only .res.old-* is left, whole.
    import shoal.report.results as output

    result, scenario = small_result
    aside = write_results(result, work / "res", scenario).rename(work / ".res.old-1-dead")
    before = snapshot(aside)

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(output, "provenance", boom)
    with pytest.raises(RuntimeError):
        write_results(result, work / "res", scenario)
    assert snapshot(work / "res") == before  # put back, and left as it was
    assert sorted(p.name for p in work.iterdir()) == ["res"]


# ---------------------------------------------------------------------------
# The functions, adversarially
# ---------------------------------------------------------------------------

_names = st.one_of(
    st.sampled_from(["user", "user/", "user/.", "shoal", "afile", "afile/x", "user/..", "shoal/..",
                     ".", "..", "/", "~", "/proc", "/tmp", "//", "./user"]),
    st.text(alphabet=string.ascii_letters + string.digits + "._- ~/", min_size=1, max_size=40),
    st.text(min_size=1, max_size=300),
)  # fmt: skip


@settings(max_examples=60)
@given(name=_names)
def test_check_output_target_never_crashes_and_never_accepts_a_user_folder(name):
    # Runs in a fixed tmp layout made below; hypothesis draws relative names.
    base = Path(os.environ["SHOAL_TEST_BASE"])
    try:
        folder = check_output_target(base / name, "results")
    except OutputTargetError as exc:
        assert "\n" not in str(exc)
        return
    target = folder.resolve()
    assert target not in Path.cwd().resolve().parents and target != Path.cwd().resolve()
    if target.is_dir():
        entries = list(target.iterdir())
        assert not entries or is_shoal_folder(target, "results")


@pytest.fixture(autouse=True)
def _hypothesis_base(tmp_path_factory, monkeypatch):
    base = tmp_path_factory.getbasetemp() / "hyp-base"
    if not base.exists():
        (base / "user").mkdir(parents=True)
        (base / "user" / "f.txt").write_text("x")
        (base / "shoal").mkdir()
        write_marker(base / "shoal", "results", "test")
        (base / "afile").write_text("x")
    monkeypatch.setenv("SHOAL_TEST_BASE", str(base))


def test_check_output_file(work):
    mine = work / "mine.html"
    mine.write_text("<html>mine</html>")
    with pytest.raises(OutputTargetError, match="not written by shoal"):
        check_output_file(mine)
    assert check_output_file(mine, is_ours=lambda p: True) == mine
    write_marker(work, "results", "test")  # a file inside a folder shoal wrote is shoal's
    assert check_output_file(mine) == mine
    (work / MARKER).unlink()
    (work / "d").mkdir()
    with pytest.raises(OutputTargetError, match="not a file"):
        check_output_file(work / "d")
    with pytest.raises(OutputTargetError, match="pseudo-filesystem"):
        check_output_file("/proc/self/x.html")
    os.symlink(mine, work / "link.html")
    with pytest.raises(OutputTargetError, match="symbolic link"):
        check_output_file(work / "link.html")


def test_atomic_file_leaves_nothing_on_failure(work):
    target = work / "out.html"
    with pytest.raises(RuntimeError):
        with atomic_file(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert list(work.iterdir()) == []
    with atomic_file(target) as tmp:
        assert tmp.parent == work and tmp.suffix == ".html"
        tmp.write_text("whole")
    assert target.read_text() == "whole"


def test_atomic_folder_refuses_before_the_block_runs(user_folder):
    ran = []
    with pytest.raises(OutputTargetError):
        with atomic_folder(user_folder, "results", "test"):
            ran.append(1)
    assert ran == []


def test_folder_lock(work):
    target = work / "res"
    with folder_lock(target) as path:
        assert path == lock_path(target) and path.read_text().strip() == str(os.getpid())
        with pytest.raises(FolderBusyError) as info:
            with folder_lock(target):
                pass
        assert info.value.pid == os.getpid() and "res" in str(info.value)
        with pytest.raises(FolderBusyError):
            with folder_lock(target, shared=True):
                pass
    assert not path.exists()
    with folder_lock(target, shared=True), folder_lock(target, shared=True):
        with pytest.raises(FolderBusyError):
            with folder_lock(target):
                pass
    assert not path.exists()
    # a stale lock file (a process killed by SIGKILL) is taken over
    path.write_text("999999\n")
    with folder_lock(target):
        pass
    assert not path.exists()


def test_lock_survives_the_unlink_race(work, monkeypatch):
    # Between our open and our flock, the previous holder unlinks the file and a
    # third process creates a new one: we must not believe we hold that path.
    import fcntl

    target = work / "res"
    path = lock_path(target)
    real_flock = fcntl.flock
    state = {"raced": False}

    def flock(fd, op):
        if not state["raced"] and op & fcntl.LOCK_EX and op & fcntl.LOCK_NB:
            state["raced"] = True
            os.unlink(path)
            path.write_text("")  # a new inode at the same path
        return real_flock(fd, op)

    monkeypatch.setattr(fcntl, "flock", flock)
    with folder_lock(target):
        assert os.stat(path).st_ino is not None
        assert path.read_text().strip() == str(os.getpid())
    assert not path.exists()


# ---------------------------------------------------------------------------
# plot, report, animate
# ---------------------------------------------------------------------------


@pytest.fixture
def results(work, small_result):
    result, scenario = small_result
    return write_results(result, work / "res", scenario)


def test_report_never_overwrites_a_user_file(work, results, monkeypatch):
    mine = work / "mine.html"
    mine.write_text("<html>my own page</html>")
    res = invoke("report", results, "--output", mine)
    assert res.exit_code == 2 and "not written by shoal" in res.output
    assert mine.read_text() == "<html>my own page</html>"
    # a report shoal wrote (generator tag) may be replaced, outside a results folder too
    assert invoke("report", results, "--output", "rep.html").exit_code == 0
    text = (work / "rep.html").read_text()
    assert "<meta name='generator' content='shoal " in text
    import shoal.report.html

    monkeypatch.setattr(shoal.report.html, "build_report", lambda *a, **k: text)  # the same, faster
    assert invoke("report", results, "--output", "rep.html").exit_code == 0
    assert invoke("report", results).exit_code == 0  # inside the results folder
    assert sorted(p.name for p in work.iterdir()) == ["mine.html", "rep.html", "res"]


def test_plot_never_replaces_a_user_folder(work, results, monkeypatch):
    figs = work / "figs"
    figs.mkdir()
    (figs / "holiday.png").write_bytes(b"\x89PNG mine")
    res = invoke("plot", results, "--output", figs)
    assert res.exit_code == 2 and "figs" in res.output
    assert snapshot(figs) == {"holiday.png": hashlib.sha256(b"\x89PNG mine").hexdigest()}
    # an old figures folder without marker is the user's to remove
    (results / "figures").mkdir()
    (results / "figures" / "fig04_formation.png").write_bytes(b"old")
    res = invoke("plot", results)
    assert res.exit_code == 2 and "not written by shoal" in res.output
    (results / "figures" / "fig04_formation.png").unlink()
    assert invoke("plot", results).exit_code == 0
    assert read_marker(results / "figures")["kind"] == "figures"
    import shoal.report.figures

    monkeypatch.setattr(
        shoal.report.figures, "make_figures", lambda *a, **k: []
    )  # no drawing again
    assert invoke("plot", results).exit_code == 0  # its own: replaced
    assert sorted(p.name for p in (results / "figures").iterdir()) == [MARKER]
    load_results(results)  # still a valid results folder


def test_animate_never_overwrites_a_user_file(work, results):
    anim = work / "anim"
    anim.mkdir()
    (anim / "animation.gif").write_bytes(b"GIF89a mine")
    args = ("--format", "gif", "--frames", "2", "--dpi", "20")
    res = invoke("animate", results, "--output", anim, *args)
    assert res.exit_code == 2 and "not written by shoal" in res.output
    assert (anim / "animation.gif").read_bytes() == b"GIF89a mine"
    assert invoke("animate", results, "--output", work / "new", *args).exit_code == 0
    assert read_marker(work / "new")["kind"] == "animation"
    assert invoke("animate", results, "--output", work / "new", *args).exit_code == 0
    assert invoke("animate", results, *args).exit_code == 0  # into the results folder
    assert [p.name for p in (work / "new").iterdir() if "partial" in p.name] == []


# ---------------------------------------------------------------------------
# Bundled scenario names are never shadowed by folders
# ---------------------------------------------------------------------------


def test_a_folder_named_like_a_bundled_scenario_does_not_shadow_it(work):
    (work / "paper").mkdir()
    (work / "paper" / "x.txt").write_text("results of mine")
    assert find_scenario("paper") == bundled_scenarios()["paper"]
    res = invoke("validate", "paper")
    assert res.exit_code == 0 and "valid" in res.output
    assert "bundled scenario 'paper'" in res.stderr
    res = invoke("run", "--output", "out", *FAST)  # no argument: the paper
    assert res.exit_code == 0, res.output
    res = invoke("run", "paper", "--output", "out2", *FAST)
    assert res.exit_code == 0, res.output
    # a folder that is no scenario's name says that a scenario is a file
    (work / "mystuff").mkdir()
    res = invoke("validate", "mystuff")
    assert res.exit_code == 2 and "a scenario is a file" in res.output


def test_a_file_named_like_a_bundled_scenario(work):
    text = bundled_scenarios()["circle"].read_text()
    (work / "paper").write_text(text)  # a file literally named "paper": a path
    res = invoke("validate", "paper")
    assert res.exit_code == 0 and "'circle'" in res.output
    assert "using the file ./paper" in res.stderr and "bundled:paper" in res.stderr
    res = invoke("validate", "bundled:paper")
    assert res.exit_code == 0 and "'paper'" in res.output
    (work / "paper").unlink()
    (work / "paper.toml").write_text(text)  # paper.toml here: `paper` is still the bundled one
    res = invoke("validate", "paper")
    assert res.exit_code == 0 and "'paper'" in res.output
    assert "give ./paper.toml" in res.stderr
    for explicit in ("./paper.toml", "paper.toml", str(work / "paper.toml")):
        res = invoke("validate", explicit)
        assert res.exit_code == 0 and "'circle'" in res.output, explicit
    res = invoke("show", "paper")  # the note never lands in the TOML on stdout
    assert "note:" not in res.stdout


def test_results_commands_and_run_exclude_each_other(work, results):
    # a `shoal run` replacing RESULTS holds its lock: plot/report/animate are refused
    with folder_lock(results):
        for command in ("plot", "report", "animate"):
            res = invoke(command, results)
            assert res.exit_code == 2 and f"pid {os.getpid()}" in res.output, command
    # and while one of them works in RESULTS (a shared lock), a run into it is refused
    with folder_lock(results, shared=True):
        res = invoke("run", "--output", results, *FAST)
        assert res.exit_code == 2 and "in use by another shoal process" in res.output
    assert sorted(p.name for p in work.iterdir()) == ["res"]


def test_a_torn_marker_write_leaves_a_folder_shoal_still_takes(tmp_path, monkeypatch):
    # A kill between writing the marker's temporary file and renaming it leaves only
    # that temporary file: the folder must still count as empty, not as a user's.
    from shoal import safety

    monkeypatch.chdir(tmp_path)
    folder = tmp_path / "res"
    folder.mkdir()
    (folder / f"{safety.MARKER}{safety._MARKER_TMP}123-abcd").write_text('{"writ')
    assert safety.check_output_target(folder, "results") == folder
    safety.write_marker(folder, "results", "test")
    assert safety.is_shoal_folder(folder, "results")
    assert [p.name for p in folder.iterdir() if p.name != safety.MARKER] == [
        f"{safety.MARKER}{safety._MARKER_TMP}123-abcd"
    ]
    (folder / "user.txt").write_text("mine")
    (folder / safety.MARKER).unlink()
    with pytest.raises(safety.OutputTargetError, match="not written by shoal"):
        safety.check_output_target(folder, "results")

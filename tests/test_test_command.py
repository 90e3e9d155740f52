"""The README's test command runs the browser test or fails saying how, never skips it.

scripts/test.sh --check-browser is run with a PATH of stand-ins: no browser and no
apt-get; an apt-get that fails; one that installs; a browser already there. The report's
browser check fails under CI=true or SHOAL_REQUIRE_BROWSER=1 without a browser, and
skips elsewhere.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "test.sh"
BASH = shutil.which("bash")

pytestmark = pytest.mark.skipif(BASH is None, reason="bash is not installed")


def make_bin(tmp_path: Path, uid: int, apt_get: str | None = None, chromium: bool = False):
    """A folder for PATH with the few tools the script needs, a fake id and stand-ins."""
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    for tool in ("bash", "dirname", "cat", "true"):
        found = shutil.which(tool)
        if found:
            (bin_ / tool).symlink_to(found)
    scripts = {"id": f"#!{BASH}\necho {uid}\n"}
    if apt_get is not None:
        scripts["apt-get"] = f"#!{BASH}\n{apt_get}\n"
    if chromium:
        scripts["chromium"] = f"#!{BASH}\nexit 0\n"
    for name, body in scripts.items():
        (bin_ / name).write_text(body)
        (bin_ / name).chmod(0o755)
    return bin_


def check_browser(tmp_path: Path, bin_: Path):
    env = {"PATH": str(bin_), "HOME": str(tmp_path), "LC_ALL": "C"}
    return subprocess.run(
        [BASH, str(SCRIPT), "--check-browser"],
        env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )  # fmt: skip


def test_no_browser_and_no_apt_get_fails_saying_how(tmp_path):
    r = check_browser(tmp_path, make_bin(tmp_path, uid=0))
    assert r.returncode == 3, r
    assert "needs a Chromium browser" in r.stderr
    assert "apt-get install chromium" in r.stderr


def test_a_failing_apt_get_fails_saying_how(tmp_path):
    log = tmp_path / "apt.log"
    apt_get = f'echo "$@" >> {log}; [ "$1" = install ] && exit 100; exit 0'
    r = check_browser(tmp_path, make_bin(tmp_path, uid=0, apt_get=apt_get))
    assert r.returncode == 3, r
    assert "apt-get install chromium" in r.stderr
    assert "install -y -qq chromium" in log.read_text()  # it tried


def test_a_user_without_sudo_is_told_to_install_as_root(tmp_path):
    log = tmp_path / "apt.log"
    bin_ = make_bin(tmp_path, uid=1000, apt_get=f'echo "$@" >> {log}; exit 0')
    r = check_browser(tmp_path, bin_)  # no sudo on PATH: apt-get is never called
    assert r.returncode == 3, r
    assert "as root" in r.stderr
    assert not log.exists()


def test_a_missing_browser_is_installed_with_apt_get(tmp_path):
    bin_ = tmp_path / "bin"
    fake = f"printf '#!{BASH}\\nexit 0\\n' > {bin_}/chromium; chmod 755 {bin_}/chromium"
    install = f'if [ "$1" = install ]; then {fake}; fi; exit 0'
    r = check_browser(tmp_path, make_bin(tmp_path, uid=0, apt_get=install))
    assert r.returncode == 0, r
    assert "installing chromium" in r.stderr
    assert r.stdout.strip() == f"chromium: {bin_ / 'chromium'}"


def test_a_browser_on_path_is_used_as_it_is(tmp_path):
    log = tmp_path / "apt.log"
    bin_ = make_bin(tmp_path, uid=0, apt_get=f'echo "$@" >> {log}; exit 1', chromium=True)
    r = check_browser(tmp_path, bin_)
    assert r.returncode == 0, r
    assert not log.exists()


def load_test_report():
    """tests/test_report.py as a module, to call its browser check directly."""
    path = REPO / "tests" / "test_report.py"
    spec = importlib.util.spec_from_file_location("shoal_test_report", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("env", "outcome"),
    [
        ({"CI": "true"}, pytest.fail.Exception),
        ({"CI": "1"}, pytest.fail.Exception),
        ({"SHOAL_REQUIRE_BROWSER": "1"}, pytest.fail.Exception),
        ({}, pytest.skip.Exception),
        ({"CI": "false", "SHOAL_REQUIRE_BROWSER": "0"}, pytest.skip.Exception),
    ],
)
def test_the_browser_check_fails_where_required_and_skips_elsewhere(monkeypatch, env, outcome):
    module = load_test_report()
    monkeypatch.delenv("CI", raising=False)
    monkeypatch.delenv("SHOAL_REQUIRE_BROWSER", raising=False)
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    monkeypatch.setattr(module, "CHROMIUM", None)
    with pytest.raises(outcome, match="chromium is not on PATH.*scripts/test.sh"):
        module.browser_api()


def test_the_browser_test_fails_under_ci_without_a_browser(tmp_path):
    """End to end: pytest with CI=true and no chromium on PATH reports a failure, not a skip.

    It stops before the paper run; the compiled kernels come from the usual cache.
    """
    empty = tmp_path / "empty-bin"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "SHOAL_REQUIRE_BROWSER")}
    if not env.get("NUMBA_CACHE_DIR"):
        cache = env.get("SHOAL_CACHE_DIR") or str(Path.home() / ".cache" / "shoal" / "numba")
        env["SHOAL_CACHE_DIR"] = cache
    env.update(PATH=str(empty), HOME=str(tmp_path), CI="true")
    test = f"{REPO / 'tests' / 'test_report.py'}::test_report_renders_in_chromium"
    r = subprocess.run(
        [sys.executable, "-m", "pytest", test, "-q", "-p", "no:cacheprovider"],
        env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 1, r.stdout + r.stderr
    summary = r.stdout.strip().splitlines()[-1]
    assert summary.startswith("1 failed in"), summary  # not skipped
    assert "chromium is not on PATH" in r.stdout and "scripts/test.sh" in r.stdout

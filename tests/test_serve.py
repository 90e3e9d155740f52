"""shoal serve: the setting -> scenario mapping, its validation, the export, and the page itself
in a real headless Chromium (Playwright) against the real server in a subprocess.

The browser test needs Debian's chromium and playwright (see tests/test_report.py): skipped
without them, failed without them under CI or SHOAL_REQUIRE_BROWSER=1.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("panel", reason="shoal serve needs Panel: pip install -e '.[test]'")

from shoal.control.observers import bandwidth_gains  # noqa: E402
from shoal.engine.simulation import simulate  # noqa: E402
from shoal.report.metrics import comparison_table, metrics_table  # noqa: E402
from shoal.scenario.definition import describe_scenario  # noqa: E402
from shoal.scenario.files import load_scenario, read_spec, resolve  # noqa: E402
from shoal.scenario.schema import ScenarioFileError  # noqa: E402
from shoal.serve.controls import CONTROLS, MAX_DISTURBANCE_SCALE, SettingError, Tuning  # noqa: E402
from shoal.serve.export import export_text  # noqa: E402
from shoal.serve.views import POINTS_PER_LINE  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper.toml"
ZIGZAG = REPO / "scenarios" / "zigzag.toml"


@pytest.fixture(scope="module")
def paper() -> Tuning:
    return Tuning(PAPER)


def _same_scenario(a, b) -> bool:
    da, db = describe_scenario(a), describe_scenario(b)
    da.pop("name"), db.pop("name")
    return da == db


def _numbers(scenario, result=None) -> dict:
    """{(error, method, scheme): value} of a direct run, as the page's table shows them."""
    result = result or simulate(scenario.runs(), scenario.options)
    ct = comparison_table(metrics_table(result))
    names = [s.name for s in scenario.schemes]
    return {(r["error"], r["method"], n): float(r[n]) for r in ct.to_dict("records") for n in names}


# ---------------------------------------------------------------------------
# The setting -> scenario mapping
# ---------------------------------------------------------------------------


def test_the_first_setting_is_the_file_unchanged(paper):
    import shoal

    applied = paper.apply({})
    assert applied.overrides == {}
    assert _same_scenario(applied.scenario, load_scenario(PAPER))
    # the paper's numbers do not move: the page starts on exactly shoal.paper_scenario()
    assert describe_scenario(applied.scenario) == describe_scenario(shoal.paper_scenario())


_gain = st.floats(0.05, 50.0, allow_nan=False)
_triple = st.tuples(_gain, _gain, _gain)


@settings(max_examples=30)
@given(kp=_triple, kq=_triple, k=_triple, w0=_gain, hgo=_gain, tau=_triple)
def test_every_control_reaches_the_scenario(paper, kp, kq, k, w0, hgo, tau):
    applied = paper.apply({"kp": kp, "kq": kq, "k": k, "eso_bandwidth": w0, "hgo_gain": hgo,
                           "tau_max": tau})  # fmt: skip
    sc = applied.scenario
    by = {s.name: s for s in sc.schemes}
    for s in sc.schemes:  # the paper's four schemes all take the file's gains
        assert s.controller.kp == kp and s.controller.kq == kq and s.controller.k == k
    assert by["HGO"].observer.gain == hgo
    assert np.allclose(by["SC-ESO"].observer.gains, bandwidth_gains(w0, 0.5, 0.1), rtol=1e-12)
    for v in sc.vessels:
        assert tuple(v.tau_max) == tau
    # the same overrides given to the file loader give the same scenario
    assert _same_scenario(sc, load_scenario(PAPER, applied.overrides))


@settings(max_examples=25)
@given(w=st.floats(0.05, 1.0), gap=st.floats(1e-3, 1.0), scale=st.floats(0.0, 5.0))
def test_sc_band_and_disturbance_scale(paper, w, gap, scale):
    applied = paper.apply({"sc_w": (w, w, w), "sc_p": (w + gap,) * 3, "disturbance_scale": scale})
    base = paper.base_scenario.vessels
    for s in applied.scenario.schemes:
        assert s.controller.w == (w,) * 3 and s.controller.p == (w + gap,) * 3
    for v, b in zip(applied.scenario.vessels, base, strict=True):
        d, bd = v.disturbance, b.disturbance
        assert np.array_equal(d.g, bd.g)  # tau_g, the model error, is kept
        assert np.allclose(d.d, bd.d * scale, rtol=1e-15, atol=0)
        assert np.allclose(d.sine_amplitude, bd.sine_amplitude * scale, rtol=1e-15, atol=0)
        assert np.array_equal(d.sine_omega, bd.sine_omega)
        assert np.array_equal(d.sine_phase, bd.sine_phase)


def test_a_disturbance_scale_of_one_written_out_is_the_paper_disturbance(paper):
    from shoal.serve.controls import _scaled

    overrides = {
        f"vessels.{i + 1}.disturbance": _scaled(t, 1.0) for i, t in enumerate(paper._disturbances)
    }
    sc = load_scenario(PAPER, overrides)
    assert _same_scenario(sc, paper.base_scenario)


_bad_positive = st.one_of(
    st.floats(max_value=0.0, allow_nan=False, allow_infinity=False),
    st.sampled_from([math.inf, -math.inf, math.nan, 2e15, 1e300]),
)


@settings(max_examples=60)
@given(
    control=st.sampled_from([c for c in CONTROLS if c.key != "disturbance_scale"]),
    axis=st.integers(0, 2),
    bad=_bad_positive,
)
def test_out_of_range_values_get_the_files_own_message(paper, control, axis, bad):
    value = paper.initial[control.key]
    if control.axes == 3:
        value = tuple(bad if j == axis else v for j, v in enumerate(value))
        field = f"{control.path}.{axis + 1}"
    else:
        value, field = bad, control.path
    with pytest.raises(SettingError) as err:
        paper.apply({control.key: value})
    problems = err.value.problems
    # the file loader, given the same value at the same field, says the same thing
    with pytest.raises(ScenarioFileError) as file_err:
        resolve(read_spec(PAPER, overrides={control.path: list(value) if control.axes == 3
                                            else value}), str(PAPER))  # fmt: skip
    assert [(f, m) for _, f, m in problems] == file_err.value.problems
    assert problems[0][1] == field
    assert problems[0][0].startswith(control.label)


def test_band_not_below_bound_names_both_controls_fields(paper):
    with pytest.raises(SettingError) as err:
        paper.apply({"sc_w": (0.7, 0.59, 0.59)})
    ((control, field, message),) = err.value.problems
    assert (control, field) == ("SC band w", "sc.w")
    assert "must be below sc.p" in message


@settings(max_examples=30)
@given(bad=st.one_of(st.floats(max_value=-1e-300), st.floats(min_value=100.0001),
                     st.sampled_from([math.nan, math.inf, None, "2"])))  # fmt: skip
def test_disturbance_scale_out_of_range(paper, bad):
    with pytest.raises(SettingError) as err:
        paper.apply({"disturbance_scale": bad})
    assert err.value.problems[0][0] in ("disturbance scale", "disturbance scale (surge)")
    text = str(err.value)
    assert "disturbance scale" in text
    if isinstance(bad, float) and not math.isnan(bad) and bad not in (math.inf,):
        assert f"0 to {MAX_DISTURBANCE_SCALE:g}" in text


def test_non_numbers_and_schemes(paper):
    with pytest.raises(SettingError) as err:
        paper.apply({"kq": (None, 10.0, 10.0), "k": "fast", "schemes": ()})
    fields = [f for _, f, _ in err.value.problems]
    assert fields == ["controller.kq.1", "controller.k", "schemes"]
    with pytest.raises(SettingError, match="no scheme 'SC-LQR'"):
        paper.apply({"schemes": ("SC-ESO", "SC-LQR")})
    sub = paper.apply({"schemes": ("HGO", "SC-ESO")})
    assert [s.name for s in sub.scenario.schemes] == ["SC-ESO", "HGO"]  # the file's order


def test_schemes_with_their_own_values_are_named(tmp_path):
    text = ZIGZAG.read_text().replace(
        '{ name = "SC-HGO", observer = "hgo", saturation = "sc" }',
        '{ name = "SC-HGO", observer = "hgo", saturation = "sc", hgo = { gain = 5.0 } }',
    )
    path = tmp_path / "zz.toml"
    path.write_text(text)
    tuning = Tuning(path)
    assert any("SC-HGO" in n and "hgo" in n for n in tuning.notes)
    applied = tuning.apply({"hgo_gain": 4.0})
    assert {s.name: s.observer for s in applied.scenario.schemes}["SC-HGO"].gain == 5.0


# ---------------------------------------------------------------------------
# The export
# ---------------------------------------------------------------------------


def test_export_is_a_file_shoal_runs_with_the_pages_scenario(paper, tmp_path):
    setting = {"kp": (12.0, 10.0, 10.0), "tau_max": (8.0, 8.0, 4.0), "disturbance_scale": 1.5,
               "schemes": ("SC-ESO", "ESO")}  # fmt: skip
    applied = paper.apply(setting)
    name, text = export_text(applied, paper.source)
    assert re.fullmatch(r"paper-tuned-[0-9a-f]{8}\.toml", name)
    path = tmp_path / name
    path.write_text(text)
    loaded = load_scenario(path)
    assert loaded.name == name.removesuffix(".toml")  # never the untuned scenario's folder
    assert _same_scenario(loaded, applied.scenario)
    # another setting, another name; the same setting, the same name
    assert export_text(paper.apply({**setting, "kp": (13.0, 10.0, 10.0)}), "x")[0] != name
    assert export_text(paper.apply(setting), "elsewhere")[0] == name


def test_shoal_serve_refuses_bad_files_and_ports(tmp_path, work):
    from typer.testing import CliRunner

    from shoal.cli.main import app as cli

    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER.read_text().replace("\nkp = 10.0\n", "\nkp = [10.0, -1, 10.0]\n"))
    assert "\nkp = [10.0, -1, 10.0]\n" in bad.read_text()
    for args, expected in (
        ([str(PAPER), "--port", "70000"], "--port must be from 0 to 65535"),
        ([str(PAPER), "--host", "::1"], "an IPv6 address is not supported"),
        ([str(tmp_path / "missing.toml")], "no such file"),
    ):
        out = CliRunner().invoke(cli, ["serve", *args])
        assert out.exit_code == 2, out.output
        assert expected in " ".join(out.output.split())
    # through the real entry point: one line per problem, exit 2, no traceback
    env = {**os.environ, "HOME": str(tmp_path), "PYTHONPATH": str(REPO / "src")}
    proc = subprocess.run(
        [sys.executable, "-m", "shoal", "serve", str(bad)], cwd=tmp_path, env=env,
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "controller.kp.2: expected a number > 0" in proc.stdout
    assert "Traceback" not in proc.stdout + proc.stderr


# ---------------------------------------------------------------------------
# The page in Chromium
# ---------------------------------------------------------------------------


@pytest.fixture
def server(tmp_path):
    """`shoal serve scenarios/paper.toml --port 0` in a subprocess (HOME and cwd in tmp_path);
    yields (process, url); stopped with SIGTERM at the end, killed if it does not stop."""
    env = {**os.environ, "HOME": str(tmp_path), "PYTHONPATH": str(REPO / "src")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "shoal", "serve", str(PAPER), "--port", "0"], cwd=tmp_path,
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    lines = []
    try:
        deadline = time.monotonic() + 180
        url = None
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            m = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
            url = m.group(1) if m else None
        assert url, "the server did not start:\n" + "".join(lines)
        yield proc, url
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=30)


def _table(page) -> dict:
    cells = page.eval_on_selector_all(
        "#comparison td[data-scheme]",
        "tds => tds.map(td => [td.dataset.error, td.dataset.method, td.dataset.scheme,"
        " td.dataset.value, td.querySelector('.now').textContent])",
    )
    return {(e, m, s): (float(v), text) for e, m, s, v, text in cells}


def _bokeh_line(page, name: str, column: str) -> np.ndarray:
    """The browser's copy of one column of a drawn line's source (see shoal.serve.views)."""
    values = page.evaluate(
        """([name, column]) => { for (const doc of Bokeh.documents) {
             const m = doc.get_model_by_name(name); if (m) return Array.from(m.data[column]); }
             return null; }""",
        [name, column],
    )
    assert values is not None, name
    return np.asarray(values)


def _rerun(page, number: int, timeout: float = 60_000):
    page.locator(f'#comparison[data-rerun="{number}"]').wait_for(timeout=timeout)


def _expect_table(table: dict, direct: dict) -> None:
    assert set(table) == set(direct)
    for key, (value, text) in table.items():
        want = direct[key]
        assert value == pytest.approx(want, rel=1e-12, abs=1e-12), key
        assert text.split(" (")[0] == (f"{want:.4g}" if math.isfinite(want) else "-"), key


def test_the_page_in_chromium(server, tmp_path):
    from test_report import CHROMIUM, browser_api

    playwright = browser_api()
    proc, url = server
    outside = []
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"],
        )  # fmt: skip
        try:
            page = browser.new_page(viewport={"width": 1500, "height": 1300}, accept_downloads=True)

            def route(r):  # the page fetches nothing from anywhere but its server
                if r.request.url.startswith(url):
                    r.continue_()
                else:
                    outside.append(r.request.url)
                    r.abort()

            page.route("**/*", route)
            page.goto(url, wait_until="load")
            _rerun(page, 1, timeout=120_000)
            tuning = Tuning(PAPER)
            base = simulate(tuning.base_scenario.runs(), tuning.base_scenario.options)
            first = _numbers(tuning.base_scenario, base)
            _expect_table(_table(page), first)
            page.screenshot(path=str(tmp_path / "page1.png"))

            # move a control: Kp (surge) 10 -> 12, then Enter
            t0 = time.perf_counter()
            box = page.locator(".ctl-kp-1 input")
            box.fill("12")
            box.press("Enter")
            _rerun(page, 2)
            elapsed = time.perf_counter() - t0
            setting = {"kp": (12.0, 10.0, 10.0)}
            scenario = load_scenario(PAPER, tuning.overrides(setting))
            direct = simulate(scenario.runs(), scenario.options)
            second = _numbers(scenario, direct)
            assert second != first
            _expect_table(_table(page), second)
            # the figures changed to the new run, the previous one faded behind
            k = max(1, math.ceil(len(direct.time) / POINTS_PER_LINE))
            for run in (direct, base):  # drawn as float32: the very numbers, rounded so
                assert len(run.time[::k]) <= POINTS_PER_LINE
            y_now = _bokeh_line(page, "now|SC-ESO|1", "y_e")  # y_e of SC-ESO, vessel 1
            assert np.array_equal(y_now, direct.channel("eta_e")[0, ::k, 0, 1].astype(np.float32))
            y_before = _bokeh_line(page, "before|SC-ESO|1", "y_e")
            assert np.array_equal(y_before, base.channel("eta_e")[0, ::k, 0, 1].astype(np.float32))
            tau = _bokeh_line(page, "now|HGO|3", "tau_r")
            assert np.array_equal(tau, direct.channel("tau")[2, ::k, 2, 2].astype(np.float32))
            timing = page.locator("#timing")
            server_total = float(timing.get_attribute("data-total"))
            print(f"\nrerun of the paper scenario: {elapsed:.3f} s from Enter to the new table "
                  f"in the browser; {server_total:.3f} s on the server "
                  f"({timing.text_content()})")  # fmt: skip
            assert elapsed < 30  # a loose bound for a shared machine; the figure is reported

            # export: the download is a scenario file that gives the page's numbers
            with page.expect_download() as info:
                page.locator(".export button, .export a").first.click()
            target = tmp_path / info.value.suggested_filename
            info.value.save_as(target)
            assert re.fullmatch(r"paper-tuned-[0-9a-f]{8}\.toml", target.name)
            exported = load_scenario(target)  # valid, and the page's scenario (so its numbers)
            assert _same_scenario(exported, scenario)

            # bad input: shown with the file's message; nothing rerun; the server stays up
            box = page.locator(".ctl-kp-2 input")
            box.fill("-1")
            box.press("Enter")
            problems = page.locator(".problems")
            problems.wait_for(timeout=30_000)
            text = problems.text_content()
            assert "Kp (sway)" in text and "controller.kp.2" in text
            assert "expected a number > 0; got -1.0" in text
            assert page.locator('#comparison[data-rerun="2"]').count() == 1
            page.screenshot(path=str(tmp_path / "bad.png"))
            assert proc.poll() is None
            box.fill("10")  # corrected; then a band above the bound (a check across fields)
            box.press("Enter")
            _rerun(page, 3)
            w = page.locator(".ctl-sc_w-1 input")
            w.fill("0.7")
            w.press("Enter")
            page.get_by_text("must be below sc.p").wait_for(timeout=30_000)
            assert "SC band w" in page.locator(".problems").text_content()
            w.fill("0.59")  # corrected, the page reruns again
            w.press("Enter")
            _rerun(page, 4)
            _expect_table(_table(page), second)
            assert page.locator(".problems").count() == 0
        finally:
            browser.close()
    assert outside == []
    assert proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 143, out
    assert "Traceback" not in out


def test_user_text_on_the_page_is_text(tmp_path):
    """A scheme named with HTML and a description with markup reach the page as text."""
    from shoal.serve.views import Outcome, tables_html

    name = '<img src=x onerror="alert(1)">&amp;'
    text = ZIGZAG.read_text().replace('{ name = "SC-HGO"', "{ name = '" + name + "'")
    path = tmp_path / "zz.toml"
    path.write_text(text)
    tuning = Tuning(path)
    assert name in tuning.scheme_names
    applied = tuning.apply({})
    short = load_scenario(path, {"simulation.t_end": 2.0})
    result = simulate(short.runs(), short.options)
    mt = metrics_table(result)
    out = Outcome(applied, result, mt, comparison_table(mt), 0.0, 1)
    comparison, vessels = tables_html(out, out)
    assert name not in comparison and name not in vessels
    assert "&lt;img src=x onerror=&quot;alert(1)&quot;&gt;&amp;amp;" in comparison


def test_page_refuses_then_resets_in_process(paper, monkeypatch):
    """The page object without a browser: a refused value keeps the last run and disables the
    export; an engine error is shown, not raised; reset gives the file's setting back."""
    from shoal.serve.app import TuningPage

    page = TuningPage(paper)
    assert page.count == 1 and not page.download.disabled
    page.inputs["hgo_gain"][0].value = -3.0
    assert page.count == 1 and page.download.disabled
    assert "hgo.gain" in page.messages.object and "expected a number &gt; 0" in page.messages.object
    import shoal.serve.app as app

    def broken(applied, number):
        raise RuntimeError("a kernel failure")

    with monkeypatch.context() as m:
        m.setattr(app, "outcome_of", broken)
        page.inputs["hgo_gain"][0].value = 4.0
    assert page.count == 1 and "RuntimeError: a kernel failure" in page.messages.object
    page._reset()
    assert page.count == 2 and not page.download.disabled
    assert page.setting() == paper.initial
    exported = page._export().getvalue().decode()
    assert 'name = "paper-tuned-' in exported and "# no value changed on the page" in exported


def test_serve_binds_loopback_by_default_and_warns_elsewhere(work, monkeypatch):
    """`shoal serve` with a stand-in for the server: the address it is given and the lines it
    prints (the real server is started by the browser test)."""
    from typer.testing import CliRunner

    import shoal.serve.app as app
    from shoal.cli.main import app as cli

    made = []

    class Stub:
        port = 5999

        def __init__(self, tuning, host, port):
            made.append((host, port, app._origins(host, port)))
            self.io_loop = self

        def start(self):
            pass

        def stop(self):
            pass

    monkeypatch.setattr(app, "make_server", Stub)
    runner = CliRunner()
    out = runner.invoke(cli, ["serve", str(PAPER)])
    assert out.exit_code == 0, out.output
    assert made[0][:2] == ("127.0.0.1", 5006)
    assert set(made[0][2]) == {"127.0.0.1:5006", "localhost:5006"}
    assert "http://127.0.0.1:5999/" in out.output and "warning" not in out.output
    out = runner.invoke(cli, ["serve", str(PAPER), "--host", "0.0.0.0", "--port", "0"])
    assert out.exit_code == 0, out.output
    assert made[1][0] == "0.0.0.0" and made[1][1] > 0  # port 0: a free one, chosen here
    assert "warning: listening on 0.0.0.0, not 127.0.0.1" in " ".join(out.output.split())

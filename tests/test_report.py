"""The HTML report: claim checks, Table 3, figures embedded; rendered in headless Chromium."""

from __future__ import annotations

import os
import re
import shutil

import pytest

import shoal
from shoal.report.html import build_report, claim_checks, write_report
from shoal.report.results import load_results, write_results
from shoal.scenario.files import load_scenario

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    """The full paper run (every default), recorded every 0.1 s."""
    scenario = load_scenario("paper", {"simulation.record_interval": 0.1})
    result = shoal.run_scenario(scenario)
    folder = write_results(result, tmp_path_factory.mktemp("report") / "paper", scenario)
    return load_results(folder)


@pytest.fixture(scope="module")
def report_file(paper):
    return write_report(paper)


def test_claim_checks_of_the_paper_run(paper):
    checks = {c.claim.split(" (")[0]: c for c in claim_checks(paper)}
    # the last vessel forms at 89 s, outside 75 +- 10 s; SC-ESO commands 13 N of sway
    # against a 10 N limit (issue 8): both checks fail, as measured
    formed = checks["Formation is reached in about 75 s"]
    assert formed.passed is False and "89.41 s" in formed.measured
    force = checks["The SC function keeps the commanded forces within the actuator limits"]
    assert force.passed is False and "vessel 2 v: 12.99 > 10" in force.measured
    assert checks["SC-ESO has the lowest IAE/RMSE in nearly every row of Table 3"].passed is True
    assert checks["Every run stays bounded"].passed is True
    # measured, not assumed: the estimation error is above 0.02 (README)
    est = next(c for c in checks.values() if c.claim.startswith("The estimation error"))
    assert est.passed is False and "%" in est.measured


def test_report_is_self_contained(report_file, paper):
    text = report_file.read_text()
    assert text.startswith("<!DOCTYPE html>")
    assert not re.search(r"""(src|href)=["'](http|//|file:)""", text)
    assert text.count("data:image/png;base64,") == 13
    assert 'id="table3"' in text and "PASS" in text and "FAIL" in text
    for key in paper.provenance["scenario"]["choices"]:
        assert key in text
    assert paper.provenance["scenario_sha256"] in text


def test_report_of_a_diverged_run_says_so(tmp_path):
    scenario = load_scenario("paper", {"simulation.t_end": 80.0, "eso.gains": "printed",
                                       "simulation.record_interval": 0.2})  # fmt: skip
    res = load_results(write_results(shoal.run_scenario(scenario), tmp_path / "r", scenario))
    html = build_report(res)
    assert 'id="diverged"' in html and "diverged at t =" in html


def browser_required() -> bool:
    """True where the browser test must run: CI=true (or 1) or SHOAL_REQUIRE_BROWSER=1."""
    ci = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")
    return ci or os.environ.get("SHOAL_REQUIRE_BROWSER", "").strip() == "1"


def browser_api():
    """playwright.sync_api, with Debian's chromium on PATH.

    Without either, the browser test is skipped where no browser is required, and fails,
    saying how to install them, where one is (CI, ./scripts/test.sh).
    """
    missing = []
    if CHROMIUM is None:
        missing.append("Debian's chromium is not on PATH (apt-get install chromium)")
    try:
        import playwright.sync_api as api
    except ImportError:
        missing.append("playwright is not installed (pip install -e '.[test]')")
    if missing:
        why = "; ".join(missing) + "; ./scripts/test.sh installs both"
        if browser_required():
            pytest.fail(f"the browser test is required (CI or SHOAL_REQUIRE_BROWSER=1): {why}")
        pytest.skip(why)
    return api


def test_report_renders_in_chromium(request, tmp_path):
    playwright = browser_api()
    # the paper run only once the browser is known to be there
    report_file = request.getfixturevalue("report_file")
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"],
        )  # fmt: skip
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.goto(report_file.resolve().as_uri(), wait_until="load")
            rows = page.locator("#table3 tbody tr").count()
            assert rows == 18
            cells = page.locator("#table3 tbody tr").first.locator("td").count()
            assert cells == 2 + 8 + 3
            assert page.locator("#checks tbody tr").count() >= 5
            widths = page.eval_on_selector_all(
                "img.figure", "imgs => imgs.map(i => [i.complete, i.naturalWidth, i.naturalHeight])"
            )
            assert len(widths) == 13
            assert all(ok and w > 0 and h > 0 for ok, w, h in widths), widths
            shot = tmp_path / "report.png"
            page.screenshot(path=str(shot), full_page=True)
            assert shot.stat().st_size > 10_000
        finally:
            browser.close()

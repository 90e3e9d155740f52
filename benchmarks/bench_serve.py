"""Benchmark of ``shoal serve``'s rerun (run on demand: ``python benchmarks/bench_serve.py``).

Starts the real server on the paper scenario (``shoal serve --port 0``, HOME and cwd in a
temporary folder), opens the page in Debian's headless Chromium (Playwright) and changes Kp
(surge) ``--changes`` times. For each change it reports:

* in the browser: the time from Enter in the control to the new metrics table on the page
  (the figures' data comes in the same message);
* on the server: validation, simulation and metrics, and figures + table + sending, as the
  page's timing line gives them;

and, in this process, the engine alone on the same scenario (``simulate`` of the four
schemes), best of the same number of calls. Medians and minima are printed at the end.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--changes", type=int, default=7, help="control changes (default 7)")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    from shoal.engine.simulation import simulate
    from shoal.scenario.files import load_scenario

    paper = REPO / "scenarios" / "paper.toml"
    scenario = load_scenario(paper)
    simulate(scenario.runs(), scenario.options)  # compiled or loaded from the cache
    engine = []
    for _ in range(args.changes):
        t0 = time.perf_counter()
        simulate(scenario.runs(), scenario.options)
        engine.append(time.perf_counter() - t0)

    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "HOME": tmp, "PYTHONPATH": str(REPO / "src")}
        proc = subprocess.Popen(
            [sys.executable, "-m", "shoal", "serve", str(paper), "--port", "0"], cwd=tmp,
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        try:
            url = None
            while url is None:
                line = proc.stdout.readline()
                if not line:
                    raise SystemExit("the server did not start")
                m = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
                url = m.group(1) if m else None
            rows = []
            with sync_playwright() as p:
                browser = p.chromium.launch(
                    executable_path=CHROMIUM,
                    args=["--headless", "--no-sandbox", "--disable-gpu"],
                )
                page = browser.new_page(viewport={"width": 1500, "height": 1300})
                t0 = time.perf_counter()
                page.goto(url)
                page.locator('#comparison[data-rerun="1"]').wait_for(timeout=180_000)
                print(f"page loaded and drawn in {time.perf_counter() - t0:.2f} s")
                box = page.locator(".ctl-kp-1 input")
                for i in range(args.changes):
                    box.fill(f"{11 + i % 2}")
                    t0 = time.perf_counter()
                    box.press("Enter")
                    page.locator(f'#comparison[data-rerun="{i + 2}"]').wait_for(timeout=60_000)
                    browser_s = time.perf_counter() - t0
                    page.locator("#timing", has_text=f"rerun {i + 2} ").wait_for(timeout=60_000)
                    text = page.locator("#timing").text_content()
                    nums = [float(x) for x in re.findall(r"([0-9.]+) s", text)]
                    # validation, simulation+metrics, engine, figures+table+sending, total
                    rows.append((browser_s, *nums))
                    print(f"change {i + 1}: {browser_s:.3f} s in the browser; server: {text}")
                browser.close()
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=30)

    def stat(values):
        return f"median {statistics.median(values):.3f} s, min {min(values):.3f} s"

    print("\nEnter -> new table in the browser:", stat([r[0] for r in rows]))
    print("server total (validation + simulation + figures, table, sending):",
          stat([r[5] for r in rows]))  # fmt: skip
    print("server simulation and metrics:", stat([r[2] for r in rows]))
    print("server figures, table and sending:", stat([r[4] for r in rows]))
    print("engine alone in this process (simulate, 4 schemes):", stat(engine))


if __name__ == "__main__":
    main()

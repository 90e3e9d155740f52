"""``shoal sweep --overwrite`` removes only what shoal wrote (issue 7 review).

Before: the whole ``RESULTS/_summary`` folder was removed, with any file of the
user's in it; now only the files ``shoal summarize`` writes there are.
"""

from __future__ import annotations

from shoal.study.execution import run_sweep
from shoal.study.results import load_results
from shoal.study.sweep import load_sweep

SWEEP = """
name = "tiny"
scenario = "paper"
schemes = ["SC-ESO"]
metrics = ["iae_x"]

[set]
"simulation.t_end" = 1

[[parameters]]
path = "controller.kp"
values = [8.0, 12.0]
"""


def test_overwrite_keeps_the_user_s_files_in_the_summary_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.toml").write_text(SWEEP, encoding="utf-8")
    out = tmp_path / "res"
    run_sweep(load_sweep(tmp_path / "tiny.toml"), out)
    summary = out / "_summary"
    summary.mkdir()
    for name in ("summary.csv", "distributions.png", "heatmap-iae_x.png"):
        (summary / name).write_text("written by summarize")
    (summary / "my-analysis.txt").write_text("mine")
    (out / "notes.txt").write_text("mine too")
    run_sweep(load_sweep(tmp_path / "tiny.toml"), out, overwrite=True)
    assert sorted(p.name for p in summary.iterdir()) == ["my-analysis.txt"]
    assert (summary / "my-analysis.txt").read_text() == "mine"
    assert (out / "notes.txt").read_text() == "mine too"
    assert len(load_results(out)) == 2 * 3
    # with only shoal's files in it, the summary folder goes entirely
    (summary / "my-analysis.txt").unlink()
    (summary / "summary.csv").write_text("written by summarize")
    run_sweep(load_sweep(tmp_path / "tiny.toml"), out, overwrite=True)
    assert not summary.exists()

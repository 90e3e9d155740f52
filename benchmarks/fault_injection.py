"""Exhaustive fault injection into the sweep store (run on demand).

``python benchmarks/fault_injection.py [--stride N] [--kills N] [--json FILE]``

A 200-run sweep (the paper's scenario, four schemes, 50 Monte-Carlo draws of
+/-5% plant error, t_end 30 s) is run here once in one chunk (the local
truth) and once into a folder in chunks of 4 (50 chunk files). Then, counting
the outcome of each fault:

1. every single-bit flip of one chunk file (every ``--stride``-th bit; 1: all
   of them): what pyarrow alone would have returned (the same values, other
   values, or an error), whether :func:`shoal.study.results.load_results` refused the
   folder naming the chunk, and whether resume's verification
   (:func:`shoal.study.store.check_chunk`) took the chunk for not done; every
   ``--recompute-every``-th flip is also resumed for real and the folder
   compared with the truth bit for bit;
2. every truncation length of that file (every ``--stride``-th byte);
3. ``--swaps`` random ordered pairs of chunk files (0: every pair) copied one
   over the other;
4. ``--kills`` rounds of ``shoal sweep`` killed (SIGKILL) at a random moment
   after its first chunk, each into a new folder and followed by a rerun that
   is compared with the truth.

Served-wrong counts must be 0: a fault is either refused, or recomputed.

Measured (2 shared cores, ``--stride 1 --kills 10 --swaps 300``, about 9 min):
chunk 0 is 5,302 bytes. Of its 42,416 single-bit flips, pyarrow alone read
16,451 with the same values, 4,304 with changed values and failed on 21,661;
the store refused all 42,416 in ``load_results`` (naming the chunk) and took
all 42,416 for not done at resume (85 resumed for real: all equal to the truth
bit for bit). All 5,302 truncations and 300 swaps: refused and recomputed.
10 of 10 client kills mid-sweep (2 to 28 of 50 chunks done): each rerun
exited 0 with 0 rows lost, 0 duplicated, equal to the truth.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(REPO / "src"))

import pandas as pd  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from shoal.study import store as sweep_store  # noqa: E402
from shoal.study.execution import run_sweep  # noqa: E402
from shoal.study.results import load_results  # noqa: E402
from shoal.study.spec import SweepResultsError  # noqa: E402
from shoal.study.sweep import load_sweep  # noqa: E402

SWEEP = """
name = "fault-bench"
scenario = "paper"
samples = 50
seed = 7
metrics = ["iae_x", "iae_y", "iae_ve", "time_to_formation"]

[set]
"simulation.t_end" = 30

[[parameters]]
path = "vessels.*.plant_scale"
independent = true
distribution = "uniform"
low = 0.95
high = 1.05
"""
CHUNK = 4


def same(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    try:
        pd.testing.assert_frame_equal(a, b, check_exact=True)
    except AssertionError:
        return False
    return True


def pyarrow_alone(path: Path, original: pd.DataFrame) -> str:
    """What reading the file without the store gives: same, changed or unreadable."""
    try:
        df = pq.read_table(path).to_pandas()
    except Exception:  # noqa: BLE001
        return "unreadable"
    # DataFrame.equals: NaN equals NaN (diverged_at is NaN for a run that did not diverge)
    try:
        return "same values" if df.equals(original) else "changed values"
    except Exception:  # noqa: BLE001
        return "changed values"


def classify(folder: Path, sweep, index: int, truth, original) -> dict:
    path = folder / f"chunk-{index:06d}.parquet"
    out = {"pyarrow": pyarrow_alone(path, original)}
    try:
        df = load_results(folder)
        out["load"] = "served same" if same(df, truth) else "SERVED WRONG"
    except SweepResultsError as exc:
        out["load"] = "refused" if f"chunk {index} " in str(exc) else "refused (other chunk)"
    con = sweep_store._open_index(folder / sweep_store.INDEX, create=False)
    try:
        rec = sweep_store._records(con).get(index)
    finally:
        con.close()
    runs = sweep.chunk_runs(index)
    want = (runs.start, runs.stop, sweep.chunk_rows(index))
    table, why = sweep_store.check_chunk(folder, rec, index, sweep.fingerprint, want)
    out["resume"] = "recomputed" if why is not None else "kept"
    return out


def count(results: list[dict]) -> dict:
    counts: dict[str, dict[str, int]] = {}
    for r in results:
        for key, value in r.items():
            counts.setdefault(key, {}).setdefault(value, 0)
            counts[key][value] += 1
    return counts


def resume_and_compare(folder: Path, sweep, truth) -> bool:
    run_sweep(sweep, folder)
    return same(load_results(folder), truth)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stride", type=int, default=1, help="every N-th bit / byte (1: all)")
    ap.add_argument("--chunk", type=int, default=0, help="the chunk file to damage")
    ap.add_argument("--swaps", type=int, default=300, help="random ordered pairs (0: all)")
    ap.add_argument("--recompute-every", type=int, default=500)
    ap.add_argument("--kills", type=int, default=10)
    ap.add_argument("--json", type=Path, help="also write the counts here")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="shoal-faults-"))
    report: dict = {}
    try:
        sweep_file = tmp / "bench.toml"
        sweep_file.write_text(SWEEP, encoding="utf-8")
        t0 = time.perf_counter()
        whole = load_sweep(sweep_file, chunk_size=10_000)
        run_sweep(whole, tmp / "truth")
        truth = load_results(tmp / "truth")
        sweep = load_sweep(sweep_file, chunk_size=CHUNK)
        base = tmp / "base"
        run_sweep(sweep, base)
        assert same(load_results(base), truth), "chunked run differs from the truth"
        print(f"{sweep.n_runs} runs, {sweep.n_chunks} chunks: {time.perf_counter() - t0:.1f} s")

        k = args.chunk
        folder = tmp / "work"
        shutil.copytree(base, folder)
        path = folder / f"chunk-{k:06d}.parquet"
        good = path.read_bytes()
        original = pq.read_table(path).to_pandas()

        # 1. single-bit flips
        results = []
        recomputed_ok = recomputed_n = 0
        n_bits = len(good) * 8
        t0 = time.perf_counter()
        for j, bit in enumerate(range(0, n_bits, args.stride)):
            data = bytearray(good)
            data[bit // 8] ^= 1 << (bit % 8)
            path.write_bytes(bytes(data))
            results.append(classify(folder, sweep, k, truth, original))
            if j % args.recompute_every == 0:
                recomputed_n += 1
                recomputed_ok += resume_and_compare(folder, sweep, truth)
            path.write_bytes(good)
            if j % 2000 == 0:
                print(f"  flip {j} of {n_bits // args.stride} ({time.perf_counter() - t0:.0f} s)")
        report["bit_flips"] = {
            "file_bytes": len(good),
            "flips": len(results),
            **count(results),
            "resumed_for_real": recomputed_n,
            "resumed_equal_to_truth": recomputed_ok,
        }
        # 2. truncations
        results = []
        for n in range(0, len(good), args.stride):
            path.write_bytes(good[:n])
            results.append(classify(folder, sweep, k, truth, original))
        path.write_bytes(good)
        report["truncations"] = {"cases": len(results), **count(results)}
        # 3. swapped chunk files (one copied over another)
        results = []
        files = {i: (folder / f"chunk-{i:06d}.parquet").read_bytes() for i in range(sweep.n_chunks)}
        pairs = [(i, j) for i in range(sweep.n_chunks) for j in range(sweep.n_chunks) if i != j]
        if args.swaps:
            pairs = random.Random(2).sample(pairs, min(args.swaps, len(pairs)))
        for i, j in pairs:
            (folder / f"chunk-{j:06d}.parquet").write_bytes(files[i])
            original_j = pq.read_table(io_bytes(files[j])).to_pandas()
            results.append(classify(folder, sweep, j, truth, original_j))
            (folder / f"chunk-{j:06d}.parquet").write_bytes(files[j])
        report["swaps"] = {"cases": len(results), **count(results)}
        # 4. the client killed at random moments
        report["client_kills"] = kill_runs(sweep_file, tmp / "killed", args.kills, truth)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps(report, indent=1))
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")


def io_bytes(data: bytes):
    import io

    return io.BytesIO(data)


def kill_runs(sweep_file: Path, folder: Path, kills: int, truth) -> dict:
    """``kills`` rounds: a sweep into a new folder killed at a random moment after its
    first chunk, then run again; the folder compared with the truth."""
    rng = random.Random(1)
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"))
    outcomes = {"rounds": kills, "killed mid-sweep": 0, "finished before the kill": 0,
                "rerun_exit_0": 0, "rows_lost": 0, "rows_duplicated": 0,
                "rounds_equal_to_truth": 0, "chunks_done_at_kill": []}  # fmt: skip
    for k in range(kills):
        out = folder / f"round-{k}"
        cmd = [sys.executable, "-m", "shoal", "sweep", str(sweep_file), "--output",
               str(out), "--chunk-size", str(CHUNK), "--no-progress"]  # fmt: skip
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 120
        while sweep_store.count_done(out) < 1 and proc.poll() is None:
            assert time.monotonic() < deadline
            time.sleep(0.005)
        time.sleep(rng.uniform(0.0, 2.0))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            outcomes["killed mid-sweep"] += 1
        else:
            outcomes["finished before the kill"] += 1
        proc.wait(timeout=300)
        outcomes["chunks_done_at_kill"].append(sweep_store.count_done(out))
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
        outcomes["rerun_exit_0"] += r.returncode == 0
        df = load_results(out)
        outcomes["rows_lost"] += len(truth) - len(df.drop_duplicates(["run", "vessel"]))
        outcomes["rows_duplicated"] += int(df.duplicated(["run", "vessel"]).sum())
        outcomes["rounds_equal_to_truth"] += same(df, truth)
    return outcomes


if __name__ == "__main__":
    main()

"""Throughput and overhead of ``cosim.sweep`` on Dask against plain single-process loops.

Part 1, throughput: ``--runs`` runs of the paper's scenario (GSMC, constant reference, 70 km/h to
standstill, 1 ms, Jacobi), one noise seed each, done

* by a plain loop calling :func:`cosim.run.simulate` per run (fresh FMU instances every run),
* by a plain loop over the sweep's own worker function with instances reused (fmi2Reset), no Dask,
  nothing stored (:func:`cosim.sweep.plain_loop`),
* by ``run_sweep`` on a LocalCluster of 1 and of 2 worker processes (Parquet written).

Rates are runs/s of the run loop (cluster start-up excluded; it is printed). "Busy" is the share of
the workers' time spent inside runs: on a loaded machine a run itself gets slower with 2 workers
(they compete with other jobs for the 2 cores), which the speed-up shows and the busy share does
not. The sweep machinery's
per-run overhead (scheduling, transfer, storage) is the 1-worker loop time per run minus the mean
time a run took inside its worker, as a fraction of that run time; storage alone is timed by
writing as many rows through the store.

Part 2, memory: ``--memory-runs`` short runs (0.05 s simulated, so that many fit) on 2 workers; the
resident memory of every worker is sampled 10 times over the sweep.

    python benchmarks/sweep.py [--runs 40] [--memory-runs 10000]

The machine's load (``os.getloadavg``) is printed first and last: on a shared machine the numbers
move with it.
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from cosim import sweep
from cosim.paths import FMU_DIR, SSP_SOURCES

THROUGHPUT = """
name = "bench"
stop_time = 10.0
systems = ["gsmc-constant"]
[seeds]
parameter = "plant.seed"
count = {n}
"""
MEMORY = """
name = "bench-memory"
stop_time = 0.05
metrics = ["stopping_distance", "slip_rms_error"]
systems = ["pid-constant", "gsmc-constant"]
[seeds]
parameter = "plant.seed"
count = {n}
"""


def load() -> str:
    return "load average %.2f %.2f %.2f (2 cores)" % os.getloadavg()


def simulate_loop(spec) -> float:
    from cosim.run import simulate
    from cosim.ssp import read_system

    plan = sweep.make_plan(spec)
    t0 = time.perf_counter()
    with read_system(SSP_SOURCES / "gsmc-constant", fmu_dir=FMU_DIR) as system:
        for run in plan.runs:
            simulate(system, spec.algorithm, run.params, stop_time=spec.stop_time)
    return time.perf_counter() - t0


def dask_sweep(spec, workers: int, folder: Path, sample_every: int = 0):
    memory: list[dict] = []
    state = {}

    def started(client):
        state["client"] = client

    def progress(done, total, label):
        if sample_every and (done % sample_every == 0 or done == total):
            import psutil

            rss = state["client"].run(lambda: psutil.Process().memory_info().rss)
            memory.append({"done": done, "rss_mb": [round(v / 2**20, 1) for v in rss.values()]})

    t0 = time.perf_counter()
    summary = sweep.run_sweep(spec, folder, workers=workers, progress=progress if sample_every else False,
                              on_start=started, dashboard=False)
    total = time.perf_counter() - t0
    walls = [r["wall_time"] for r in sweep.read(folder).to_pylist()]
    return summary, total, walls, memory


def storage_cost(spec, n: int, folder: Path) -> float:
    """Seconds per row of the store alone (rows buffered and written in parts as in a sweep)."""
    from cosim.sweep.store import Store, schema

    plan = sweep.make_plan(spec)
    rows = [{"run_id": f"{i:024x}", "case": r.case, "system": r.system, **r.columns, "status": "ok", "error": None,
             "stopped_by": "plant.stopped", "steps": 1300, "end_time": 1.3,
             **dict.fromkeys(spec.metrics, 1.0), "fingerprint": "{}", "worker": "w:1", "wall_time": 0.1}
            for i, r in enumerate(plan.runs[:n])]
    store = Store(folder, schema(plan.runs, spec.metrics))
    t0 = time.perf_counter()
    for row in rows:
        store.add(row)
    store.flush()
    return (time.perf_counter() - t0) / len(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=40, help="runs of the throughput part (default 40)")
    ap.add_argument("--memory-runs", type=int, default=10000, help="short runs of the memory part (default 10000)")
    args = ap.parse_args()
    print(load())
    spec = sweep.parse(THROUGHPUT.format(n=args.runs), "throughput")
    plan = sweep.make_plan(spec)            # builds the FMUs if needed
    n = len(plan.runs)
    t_sim = simulate_loop(spec)
    t0 = time.perf_counter()
    sweep.plain_loop(spec)
    t_plain = time.perf_counter() - t0
    print(f"{n} runs of gsmc-constant, 70 km/h to standstill")
    print(f"  plain loop, cosim.run.simulate per run (fresh instances): {n / t_sim:6.2f} runs/s  "
          f"({1e3 * t_sim / n:.1f} ms/run)")
    print(f"  plain loop, sweep worker, instances reset (no Dask):      {n / t_plain:6.2f} runs/s  "
          f"({1e3 * t_plain / n:.1f} ms/run)")
    rates = {}
    with tempfile.TemporaryDirectory(prefix="abs-cosim-bench-") as tmp:
        for workers in (1, 2):
            summary, total, walls, _ = dask_sweep(spec, workers, Path(tmp) / f"w{workers}")
            rates[workers] = n / summary.loop_seconds
            run = statistics.mean(walls)
            print(f"  Dask, {workers} worker(s):                                      {rates[workers]:6.2f} runs/s  "
                  f"(loop {summary.loop_seconds:.2f} s; start-up and plan {total - summary.loop_seconds:.2f} s; "
                  f"mean run inside a worker {1e3 * run:.1f} ms)")
            busy = n * run / (workers * summary.loop_seconds)
            print(f"    workers busy inside runs {100 * busy:.1f} % of the loop (the rest: scheduling, transfer, "
                  f"waiting for results to be stored)")
            if workers == 1:
                per_run = summary.loop_seconds / n
                overhead = per_run - run
                print(f"    sweep overhead per run (1 worker): {1e3 * overhead:.2f} ms = {100 * overhead / run:.1f} % "
                      f"of a run (goal <= 5 %)")
        print(f"  speed-up 1 -> 2 workers: {rates[2] / rates[1]:.2f}x (goal >= 1.8x); "
              f"2 workers vs the plain reset loop: {rates[2] * t_plain / n:.2f}x")
        store = storage_cost(spec, n, Path(tmp) / "store")
        print(f"  storage alone: {1e3 * store:.3f} ms per row = {100 * store / (t_plain / n):.2f} % of a run")
        if args.memory_runs:
            mspec = sweep.parse(MEMORY.format(n=max(1, args.memory_runs // 2)), "memory")
            m = len(sweep.make_plan(mspec).runs)
            summary, total, walls, memory = dask_sweep(mspec, 2, Path(tmp) / "mem", sample_every=max(1, m // 10))
            print(f"memory: {m} runs of 0.05 s (PID and GSMC) on 2 workers in {summary.loop_seconds:.1f} s "
                  f"({m / summary.loop_seconds:.1f} runs/s), {summary.failed} failed")
            for sample in memory:
                print(f"  after {sample['done']:6d} runs: worker RSS {sample['rss_mb']} MB")
    print(load())


if __name__ == "__main__":
    main()

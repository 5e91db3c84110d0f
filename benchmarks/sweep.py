"""The sweep at scale and against what a user would write instead.

Part 1, scale (nothing is run): a spec of 10^4, 10^5 and 10^6 runs (GSMC, 100 speeds x seeds) is
planned into an empty folder, and resumed from a folder that holds every one of its rows (written as
the sweep leaves them: parts of up to 100,000 rows). Each in a fresh process, whose peak resident
memory (``VmHWM``) is the client's memory; the memory of a process that only imported the sweep is
printed for comparison.

Part 2, throughput: N runs of the paper's scenario (GSMC, constant reference, 70 km/h to standstill,
1 ms, one noise seed each) done

* by ``run_sweep`` on a LocalCluster of 1 and of 2 worker processes (Parquet written), and
* by what a user would write instead: a ``multiprocessing.Pool(2)`` mapping ``fmpy.simulate_fmu`` over
  the seeds, on the closed loop exported as one FMU (``abs-cosim export gsmc-constant``), to the time
  the car takes to stop (the sweep's runs end there, ``stop_when = "plant.stopped"``).

"wall" is the whole call (cluster start-up and shut-down, planning, pool start); "loop" the sweep's
run loop. Every configuration runs once per round, rounds interleaved; the minimum over the rounds
counts. Part 3 (``--memory-runs``): the resident memory of 2 workers over many short runs.

    python benchmarks/sweep.py [--sizes 40 200] [--rounds 3] [--scale 10000 100000 1000000]
                               [--memory-runs 0] [--write-docs]

The machine's load (``os.getloadavg``) is printed first and last: on a shared machine the numbers
move with it; the ratios of one run are what counts.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "SWEEPS.md"
MARK = "<!-- sweep benchmark: benchmarks/sweep.py --write-docs -->"
END = "<!-- end of the sweep benchmark -->"
THROUGHPUT = """
name = "bench"
stop_time = 10.0
systems = ["gsmc-constant"]
[seeds]
parameter = "plant.seed"
count = {n}
"""
SCALE = """
name = "scale"
systems = ["gsmc-constant"]
[vary."plant.v0"]
start = 20.0
stop = 120.0
num = 100
unit = "km/h"
[seeds]
parameter = "plant.seed"
count = {seeds}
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
    return "load average %.2f %.2f %.2f" % os.getloadavg()


# -- part 1: scale ------------------------------------------------------------------------------
def _rss_mb() -> float:
    """This process's peak resident memory (VmHWM; ru_maxrss would carry the parent's over exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def fill(folder: Path, n: int) -> None:
    """A folder holding every row of the n-run spec, ok, as the sweep leaves it (parts of 100,000)."""
    import numpy as np
    import pyarrow as pa

    from cosim import sweep
    from cosim.sweep.index import PART_ROWS
    from cosim.sweep.store import Folder, rows_table, schema, table_bytes

    spec = sweep.parse(SCALE.format(seeds=n // 100), "scale")
    plan = sweep.make_plan(spec)
    out = Folder(folder)
    out.make()
    template = schema(spec, plan.columns)
    rng = np.random.default_rng(0)
    for start in range(0, n, PART_ROWS):
        count = min(PART_ROWS, n - start)
        base = rows_table([], template)
        columns = {f.name: pa.nulls(count, f.type) for f in template}
        columns.update(run_id=pa.array(list(plan.runs.keys(start, start + count))), case=pa.array(["gsmc-constant"] * count),
                       status=pa.array(["ok"] * count), steps=pa.array(np.full(count, 2329)),
                       stopping_distance=pa.array(rng.random(count) * 20))
        table = pa.table({f.name: columns[f.name].cast(f.type) for f in template}, schema=base.schema)
        out.write(f"runs/part-{start // PART_ROWS:05d}.parquet", table_bytes(table))


def scale_child(n: int, folder: str, mode: str) -> dict:
    """In a fresh process: plan (empty folder) or resume (full folder); seconds and peak memory."""
    t0 = time.perf_counter()
    from cosim import sweep
    from cosim.sweep.index import Index
    from cosim.sweep.orchestrator import Backlog
    from cosim.sweep.store import Folder

    imported, rss0 = time.perf_counter(), _rss_mb()
    spec = sweep.parse(SCALE.format(seeds=n // 100), "scale")
    plan = sweep.make_plan(spec)
    planned = time.perf_counter()
    index = Index.load(Folder(folder))
    loaded = time.perf_counter()
    backlog = Backlog(plan, index, retry_failed=False)
    done = time.perf_counter()
    return {"n": n, "mode": mode, "import_s": imported - t0, "plan_s": planned - imported, "index_s": loaded - planned,
            "pass_s": done - loaded, "total_s": done - imported, "todo": backlog.total, "rss_import_mb": rss0,
            "rss_mb": _rss_mb(), "stored": len(index)}


def scale(sizes: list[int]) -> list[dict]:
    results = []
    with tempfile.TemporaryDirectory(prefix="abs-cosim-bench-scale-") as tmp:
        for n in sizes:
            empty, full = Path(tmp) / f"empty{n}", Path(tmp) / f"full{n}"
            empty.mkdir()
            fill(full, n)
            for mode, folder in (("plan", empty), ("resume", full)):
                out = subprocess.run([sys.executable, __file__, "--scale-child", str(n), str(folder), mode],
                                     capture_output=True, text=True, check=True)
                r = json.loads(out.stdout.strip().splitlines()[-1])
                results.append(r)
                print(f"  {mode:6s} {n:>9,} runs: {r['total_s']:6.2f} s (plan {r['plan_s']:.2f}, index {r['index_s']:.2f}, "
                      f"pass {r['pass_s']:.2f}), {r['todo']:,} to do, client peak {r['rss_mb']:.0f} MB "
                      f"({r['rss_import_mb']:.0f} MB after the imports)", flush=True)
    return results


# -- part 2: throughput -------------------------------------------------------------------------
def pool_run(job: tuple[str, int, float]) -> float:
    from fmpy import simulate_fmu

    fmu, seed, stop_time = job
    result = simulate_fmu(fmu, stop_time=stop_time, output_interval=1e-3, start_values={"plant.seed": seed})
    return float(result["distance"][-1])


def pool(fmu: Path, n: int, stop_time: float, processes: int = 2) -> float:
    t0 = time.perf_counter()
    with multiprocessing.get_context("fork").Pool(processes) as p:
        p.map(pool_run, [(str(fmu), seed, stop_time) for seed in range(n)], chunksize=1)
    return time.perf_counter() - t0


def dask_sweep(n: int, workers: int, folder: Path) -> tuple[float, float, float]:
    """(wall, loop, mean end time) of a sweep of n runs on a LocalCluster of ``workers`` processes."""
    from cosim import sweep

    t0 = time.perf_counter()
    summary = sweep.run_sweep(sweep.parse(THROUGHPUT.format(n=n), "throughput"), folder, workers=workers,
                              progress=False, dashboard=False)
    wall = time.perf_counter() - t0
    ends = sweep.read(folder).column("end_time").to_pylist()
    assert summary.done == n and summary.failed == 0, summary
    return wall, summary.loop_seconds, max(ends)


def throughput(sizes: list[int], rounds: int, tmp: Path) -> list[dict]:
    from cosim import sweep
    from cosim.export import export_system
    from cosim.paths import SSP_SOURCES

    sweep.make_plan(sweep.parse(THROUGHPUT.format(n=1), "build"))           # builds the FMUs if needed
    fmu = export_system(SSP_SOURCES / "gsmc-constant", tmp / "closed_loop.fmu")
    _, _, stop = dask_sweep(2, 1, tmp / "probe")                          # when the car stops
    stop = round(stop + 0.0005, 3)
    results = []
    for n in sizes:
        best: dict[str, list[float]] = {}
        for r in range(rounds):
            for workers in (1, 2):
                wall, loop, _ = dask_sweep(n, workers, tmp / f"s{n}-{workers}-{r}")
                best.setdefault(f"sweep{workers} wall", []).append(wall)
                best.setdefault(f"sweep{workers} loop", []).append(loop)
            best.setdefault("pool2 wall", []).append(pool(fmu, n, stop))
            print(f"  N = {n} round {r + 1}: " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in best.items()) + f"  ({load()})",
                  flush=True)
        m = {k: min(v) for k, v in best.items()}
        row = {"n": n, "stop_time": stop, **{k.replace(" ", "_"): n / v for k, v in m.items()}}
        row["vs_pool_wall"] = m["pool2 wall"] / m["sweep2 wall"]
        row["speedup_wall"], row["speedup_loop"] = m["sweep1 wall"] / m["sweep2 wall"], m["sweep1 loop"] / m["sweep2 loop"]
        results.append(row)
        print(f"  N = {n}: sweep on 2 workers {row['sweep2_wall']:.2f} runs/s wall ({row['sweep2_loop']:.2f} in its loop), "
              f"Pool(2) + simulate_fmu {row['pool2_wall']:.2f} runs/s: sweep / pool {row['vs_pool_wall']:.2f}x; "
              f"1 -> 2 workers {row['speedup_wall']:.2f}x wall, {row['speedup_loop']:.2f}x loop", flush=True)
    return results


# -- part 3: worker memory ----------------------------------------------------------------------
def worker_memory(n: int, tmp: Path) -> list[dict]:
    from cosim import sweep

    memory: list[dict] = []
    state: dict = {}
    every = max(1, n // 10)

    def progress(done, total, label):
        if done % every == 0 or done == total:
            import psutil

            rss = state["client"].run(lambda: psutil.Process().memory_info().rss)
            memory.append({"done": done, "rss_mb": [round(v / 2**20, 1) for v in rss.values()]})

    spec = sweep.parse(MEMORY.format(n=max(1, n // 2)), "memory")
    summary = sweep.run_sweep(spec, tmp / "mem", workers=2, progress=progress, on_start=lambda c: state.update(client=c),
                              dashboard=False)
    print(f"  {summary.done} runs of 0.05 s on 2 workers in {summary.loop_seconds:.1f} s")
    for sample in memory:
        print(f"  after {sample['done']:6d} runs: worker RSS {sample['rss_mb']} MB")
    return memory


# -- the table in docs/SWEEPS.md ----------------------------------------------------------------
def markdown(scaled: list[dict], speeds: list[dict], rounds: int, start: str, end: str) -> str:
    lines = [MARK, f"Machine: {platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}; "
                   f"{start} at the start, {end} at the end (1, 5, 15 min). `python benchmarks/sweep.py --write-docs`.", ""]
    if scaled:
        lines += ["| planned runs | | seconds | client peak memory [MB] | runs to do |", "|---|---|---|---|---|"]
        lines += [f"| {r['n']:,} | {'plan (empty folder)' if r['mode'] == 'plan' else 'resume (every row stored)'} | "
                  f"{r['total_s']:.2f} | {r['rss_mb']:.0f} | {r['todo']:,} |" for r in scaled]
        lines += ["", f"A process that only imported the sweep holds {scaled[0]['rss_import_mb']:.0f} MB.", ""]
    if speeds:
        lines += [f"Runs/s, minimum time of {rounds} interleaved rounds; the Pool runs to {speeds[0]['stop_time']} s, "
                  f"when the car has stopped.", "",
                  "| N | sweep, 1 worker (wall / loop) | sweep, 2 workers (wall / loop) | Pool(2) + simulate_fmu | "
                  "sweep / Pool (wall) | 1 → 2 workers (wall / loop) |", "|---|---|---|---|---|---|"]
        lines += [f"| {r['n']} | {r['sweep1_wall']:.2f} / {r['sweep1_loop']:.2f} | {r['sweep2_wall']:.2f} / "
                  f"{r['sweep2_loop']:.2f} | {r['pool2_wall']:.2f} | {r['vs_pool_wall']:.2f}× | "
                  f"{r['speedup_wall']:.2f}× / {r['speedup_loop']:.2f}× |" for r in speeds]
    return "\n".join(lines + [END])


def write_docs(text: str) -> None:
    doc = DOC.read_text()
    if MARK in doc and END in doc:
        doc = re.sub(re.escape(MARK) + ".*?" + re.escape(END), lambda _: text, doc, flags=re.S)
    else:
        doc = doc.rstrip() + "\n\n" + text + "\n"
    DOC.write_text(doc)
    print(f"wrote {DOC}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="*", default=[40, 200], help="runs of the throughput part")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of the throughput part (default 3)")
    ap.add_argument("--scale", type=int, nargs="*", default=[10_000, 100_000, 1_000_000],
                    help="planned runs of the scale part (multiples of 100)")
    ap.add_argument("--memory-runs", type=int, default=0, help="short runs of the worker-memory part (default: skip)")
    ap.add_argument("--write-docs", action="store_true", help="write the tables into docs/SWEEPS.md")
    ap.add_argument("--scale-child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.scale_child:
        n, folder, mode = args.scale_child
        print(json.dumps(scale_child(int(n), folder, mode)))
        return
    start = load()
    print(start, f"({os.cpu_count()} cores)")
    scaled = scale(args.scale) if args.scale else []
    with tempfile.TemporaryDirectory(prefix="abs-cosim-bench-") as tmp:
        speeds = throughput(args.sizes, args.rounds, Path(tmp)) if args.sizes else []
        if args.memory_runs:
            worker_memory(args.memory_runs, Path(tmp))
    end = load()
    print(end)
    if args.write_docs:
        write_docs(markdown(scaled, speeds, args.rounds, start.split("average ")[1], end.split("average ")[1]))


if __name__ == "__main__":
    main()

"""Speed of every engine on the same FMUs, side by side in one run, with the results checked equal.

For each controller (the paper's scenario, constant reference, 70 km/h to standstill, h = 1 ms):

* **core loop** - ``cosim.engines.core_loop`` (the same plant and controller classes, no FMI);
* **master J / GS** - ``cosim.run.simulate`` on the packed ``.ssp`` (Jacobi, Gauss-Seidel);
* **ecos** - ecospy 0.7.2 on the same ``.ssp`` (``init(parameter_set="scenario")``, in a child
  process: ``cosim.engines.ecos``), twice: reading every output through ecospy after every step (the
  run compared with the master; its time includes ``init``), and ecos's floor: as many steps as the
  master took in one ``step(n)`` call with nothing recorded (the fair "faster than ecos" line: the
  master records every output at every step);
* **libcosim** - libcosimpy on the same ``.ssp`` (``cosim.engines.libcosim``, child process);
* **container** - the system exported as one FMU (``cosim.export``): through ``fmpy.simulate_fmu``
  (``output_interval=1e-3``, the whole call) and through a plain ``doStep`` + ``getReal`` loop.

Repetitions are interleaved (every engine once, then again, ``--repeat`` times), so a change of the
machine's load hits all of them alike; min and median of the stepping time per step are reported,
and the ratios to the core loop of the same algorithm. Set-up per run (load, instantiate, parameters,
initialization) is measured for the master with fresh instances and with instances reused through
``FmuSlave.reset``. Results are compared: master = core loop bit for bit, ecos = master Jacobi
(plant signals exact; the torque one row early), libcosim = master Jacobi, container = master
Gauss-Seidel (the exported signals).

    python benchmarks/engines.py [--repeat 5] [--controllers gsmc,pid] [--skip ecos,libcosim]
                                 [--write-docs] [--memory N] [--profile]
"""
from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from cosim import registry, scenario  # noqa: E402
from cosim.engines.core_loop import run as core_run  # noqa: E402
from cosim.paths import SSP_DIR  # noqa: E402

ENGINES = ("core J", "core GS", "master J", "master GS", "ecos", "ecos step(n)", "libcosim", "container sim", "container loop")
TABLE_BEGIN = "<!-- speed table: benchmarks/engines.py --write-docs -->"
TABLE_END = "<!-- end of speed table -->"
#: the page whose speed table ``--write-docs`` replaces
PERFORMANCE_PAGE = ROOT / "docs" / "PERFORMANCE.md"


def machine() -> str:
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    return (f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"load average {load} (1, 5, 15 min)")


# -- one run of each engine: (stepping seconds, steps, data, set-up seconds) -----------------------
def run_core(controller: str, algorithm: str):
    scen = scenario.scenario(controller, "constant")
    t0 = time.perf_counter()
    data = core_run(controller, "constant", plant_params=scen["plant"], controller_params=scen["controller"],
                    reference_params=scen["reference"], algorithm=algorithm, step=scenario.STEP,
                    stop_time=scenario.STOP_TIME)
    return time.perf_counter() - t0, len(data) - 1, data, 0.0


def run_master(ssp: Path, algorithm: str):
    from cosim.run import simulate
    from cosim.ssp import read_system

    with read_system(ssp) as system:
        t0 = time.perf_counter()
        result = simulate(system, algorithm)
        total = time.perf_counter() - t0
    if result.error:
        raise SystemExit(f"{ssp.name} {algorithm}: {result.error}")
    return result.wall_time, result.steps, result.data, total - result.wall_time


class Reused:
    """The master on instances created once and reset before every further run."""

    def __init__(self, ssp: Path):
        from cosim.slave import FmuSlave
        from cosim.ssp import read_system

        self.system = read_system(ssp)
        self.slaves = {n: FmuSlave(p, n) for n, p in self.system.components.items()}
        self.used = False

    def run(self, algorithm: str):
        from cosim.run import run_slaves

        t0 = time.perf_counter()
        if self.used:
            for slave in self.slaves.values():
                slave.reset()
        self.used = True
        result = run_slaves(self.slaves, self.system, algorithm)
        total = time.perf_counter() - t0
        if result.error:
            raise SystemExit(f"reused {algorithm}: {result.error}")
        return result.wall_time, result.steps, result.data, total - result.wall_time

    def close(self):
        for slave in self.slaves.values():
            slave.close()
        self.system.cleanup()


def run_ecos(ssp: Path):
    from cosim.engines import ecos

    result = ecos.simulate(ssp)
    if result.error:
        raise SystemExit(f"ecos: {result.error}")
    return result.wall_time, len(result.data) - 1, result.data, 0.0


def run_ecos_stepping(ssp: Path, steps: int):
    from cosim.engines import ecos

    return ecos.stepping_time(ssp, steps), steps, None, 0.0


def run_libcosim(ssp: Path):
    from cosim.engines import libcosim

    result = libcosim.simulate(ssp)
    if result.error:
        raise SystemExit(f"libcosim: {result.error}")
    return result.wall_time, result.steps, result.data, result.init_time


def export(ssp: Path, out: Path) -> Path:
    from cosim.export import export_system

    return export_system(ssp, out)


def run_container_sim(fmu: Path, steps: int):
    from fmpy import simulate_fmu

    t0 = time.perf_counter()
    data = simulate_fmu(str(fmu), stop_time=steps * scenario.STEP, output_interval=scenario.STEP)
    return time.perf_counter() - t0, len(data) - 1, data, 0.0


def run_container_loop(fmu: Path, steps: int):
    """The container FMU through fmpy's FMU2Slave: one doStep and one getReal of every output a step."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    reals = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    vrs = [v.valueReference for v in reals]
    t0 = time.perf_counter()
    folder = extract(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="container")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    rows = [(0.0, *slave.getReal(vrs))]
    h = scenario.STEP
    t1 = time.perf_counter()
    for k in range(steps):
        slave.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        rows.append(((k + 1) * h, *slave.getReal(vrs)))
    wall = time.perf_counter() - t1
    slave.terminate()
    slave.freeInstance()
    shutil.rmtree(folder, ignore_errors=True)
    data = np.array(rows, dtype=[("time", np.float64)] + [(v.name, np.float64) for v in reals])
    return wall, steps, data, t1 - t0


# -- result checks ----------------------------------------------------------------------------------
def worst(a: np.ndarray, b: np.ndarray, names, shift: int = 0) -> float:
    """Largest |a[k] - b[k + shift]| over the common rows and ``names`` (NaN counts as inf)."""
    out = 0.0
    for name in names:
        x, y = a[name].astype(np.float64), b[name].astype(np.float64)[shift:]
        n = min(len(x), len(y))
        d = np.abs(x[:n] - y[:n])
        out = max(out, float(np.where(np.isnan(d), np.inf, d).max()) if n else 0.0)
    return out


def checks(data: dict) -> list[str]:
    """One line per comparison: which results must agree, and how far apart they are."""
    from cosim.export import SIGNALS

    lines = []

    def common(a, b):
        return [n for n in a.dtype.names if n in b.dtype.names and n != "time"]

    for alg, core, master in (("Jacobi", "core J", "master J"), ("Gauss-Seidel", "core GS", "master GS")):
        if core in data and master in data:
            a, b = data[master], data[core]
            rows = "same rows" if len(a) == len(b) else f"{len(a)} vs {len(b)} rows"
            lines.append(f"master {alg} = core loop: {worst(a, b, common(a, b)):.3g} ({rows})")
    for alg in ("J", "GS"):
        if f"master {alg}" in data and f"reused {alg}" in data:
            a, b = data[f"master {alg}"], data[f"reused {alg}"]
            lines.append(f"master {alg} reused instances = fresh: {worst(a, b, a.dtype.names):.3g}")
    if "ecos" in data and "master J" in data:
        a, b = data["ecos"], data["master J"]
        plant = [n for n in common(a, b) if n.startswith("plant.")]
        through = [n for n in common(a, b) if not n.startswith("plant.")]
        lines.append(f"ecos = master Jacobi: plant signals {worst(a, b, plant):.3g}; reference and controller "
                     f"one row early {worst(a, b, through, shift=1):.3g} ({len(a)} vs {len(b)} rows)")
    if "libcosim" in data and "master J" in data:
        a, b = data["libcosim"], data["master J"]
        lines.append(f"libcosim = master Jacobi: {worst(a, b, common(a, b)):.3g} ({len(a)} vs {len(b)} rows)")
    for kind in ("container sim", "container loop"):
        if kind in data and "master GS" in data:
            a, b = data[kind], data["master GS"]
            pairs = [(out, src) for out, src in SIGNALS.items() if out in a.dtype.names and a[out].dtype.kind == "f"]
            d = 0.0
            for out, src in pairs:
                n = min(len(a), len(b))
                x, y = a[out][:n].astype(np.float64), b[src][:n].astype(np.float64)
                # t_0 of outputs that follow the torque the plant was initialized with differ (cosim.export)
                d = max(d, float(np.abs(x[1:] - y[1:]).max()))
            lines.append(f"{kind} = master Gauss-Seidel ({len(pairs)} signals, rows 1..): {d:.3g}")
    return lines


# -- the benchmark ----------------------------------------------------------------------------------
def bench(controller: str, repeat: int, skip: set[str], tmp: Path) -> dict:
    from cosim.ssp import pack

    ssp, _ = pack(f"{controller}-constant", SSP_DIR)
    container = export(ssp, tmp / f"{controller}.fmu") if "container" not in skip else None
    reused = Reused(ssp)
    times: dict[str, list[float]] = {}
    setups: dict[str, list[float]] = {}
    data: dict[str, np.ndarray] = {}
    steps: dict[str, int] = {}
    try:
        for _ in range(repeat):
            runs = [("core J", lambda: run_core(controller, "jacobi")),
                    ("core GS", lambda: run_core(controller, "gauss-seidel")),
                    ("master J", lambda: run_master(ssp, "jacobi")),
                    ("master GS", lambda: run_master(ssp, "gauss-seidel")),
                    ("reused J", lambda: reused.run("jacobi")),
                    ("reused GS", lambda: reused.run("gauss-seidel"))]
            if "ecos" not in skip:
                runs.append(("ecos", lambda: run_ecos(ssp)))
                # ecos's floor: as many steps as the master took, in one step(n) call, nothing recorded
                runs.append(("ecos step(n)", lambda: run_ecos_stepping(ssp, steps["master J"])))
            if "libcosim" not in skip:
                runs.append(("libcosim", lambda: run_libcosim(ssp)))
            if container is not None:
                # as many steps as the master took to standstill (the container has no stop condition)
                runs.append(("container sim", lambda: run_container_sim(container, steps["master GS"])))
                runs.append(("container loop", lambda: run_container_loop(container, steps["master GS"])))
            for key, fn in runs:
                wall, k, result, setup = fn()
                times.setdefault(key, []).append(wall / k)
                setups.setdefault(key, []).append(setup)
                if result is not None:
                    data[key] = result
                steps[key] = k
    finally:
        reused.close()
    return {"times": times, "setups": setups, "data": data, "steps": steps}


def table(results: dict[str, dict]) -> str:
    lines = ["| controller | engine | steps | µs/step min | µs/step median | × real time | / core loop | "
             "set-up + close per run [ms] |", "|---|---|---|---|---|---|---|---|"]
    for controller, res in results.items():
        times, setups, steps = res["times"], res["setups"], res["steps"]
        for key in (*ENGINES[:4], "reused J", "reused GS", *ENGINES[4:]):
            if key not in times:
                continue
            t = times[key]
            core = min(times["core GS" if key.endswith("GS") or key.startswith("container") else "core J"])
            setup = statistics.median(setups[key])
            label = {"reused J": "master J, reused instances", "reused GS": "master GS, reused instances",
                     "ecos": "ecos, every output read after each step (incl. init)",
                     "ecos step(n)": "ecos, one step(n) call, nothing recorded", "container sim": "container, simulate_fmu (whole call)",
                     "container loop": "container, doStep loop"}.get(key, key)
            lines.append(f"| {controller.upper()} | {label} | {steps[key]} | {min(t) * 1e6:.1f} | "
                         f"{statistics.median(t) * 1e6:.1f} | {scenario.STEP / min(t):.1f} | "
                         f"{min(t) / core:.2f} | {setup * 1e3:.0f} |" if setup else
                         f"| {controller.upper()} | {label} | {steps[key]} | {min(t) * 1e6:.1f} | "
                         f"{statistics.median(t) * 1e6:.1f} | {scenario.STEP / min(t):.1f} | "
                         f"{min(t) / core:.2f} | – |")
    return "\n".join(lines)


def write_table(text: str, path: Path = PERFORMANCE_PAGE) -> None:
    """Replace the speed table between the markers of ``path`` (docs/PERFORMANCE.md)."""
    page = path.read_text()
    if TABLE_BEGIN not in page or TABLE_END not in page:
        raise SystemExit(f"{path} has no {TABLE_BEGIN!r} ... {TABLE_END!r} block")
    head, rest = page.split(TABLE_BEGIN, 1)
    _, tail = rest.split(TABLE_END, 1)
    path.write_text(head + TABLE_BEGIN + "\n" + text + "\n" + TABLE_END + tail)


def memory(runs: int, controller: str = "gsmc") -> str:
    """Peak RSS after one run and after ``runs`` runs of the master on reused instances."""
    import resource

    from cosim.ssp import pack

    def rss_mb():
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    def current_mb():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

    ssp, _ = pack(f"{controller}-constant", SSP_DIR)
    start = rss_mb()
    reused = Reused(ssp)
    marks = []
    try:
        for i in range(runs):
            reused.run("jacobi")
            if i + 1 in (1, 10, 100) or i + 1 == runs or (i + 1) % 250 == 0:
                marks.append((i + 1, current_mb(), rss_mb()))
    finally:
        reused.close()
    lines = [f"memory, {controller.upper()} master Jacobi on reused instances (RSS before loading: {start:.1f} MB)",
             "| runs | RSS now [MB] | peak RSS [MB] |", "|---|---|---|"]
    lines += [f"| {n} | {now:.1f} | {peak:.1f} |" for n, now, peak in marks]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5, help="interleaved repetitions (default 5)")
    ap.add_argument("--controllers", default=",".join(registry.CONTROLLERS),
                    help=f"comma-separated, from {', '.join(registry.CONTROLLERS)}")
    ap.add_argument("--skip", default="", help="engines to leave out: ecos, libcosim, container")
    ap.add_argument("--write-docs", action="store_true", help="replace the speed table of docs/PERFORMANCE.md")
    ap.add_argument("--memory", type=int, metavar="N", help="only: peak RSS of 1 and of N reused runs")
    ap.add_argument("--profile", action="store_true", help="only: cProfile of one GSMC master run")
    args = ap.parse_args(argv)
    from cosim.build import build_all

    build_all()
    if args.memory:
        print(machine())
        print(memory(args.memory))
        return 0
    if args.profile:
        import cProfile
        import pstats

        from cosim.ssp import pack
        ssp, _ = pack("gsmc-constant", SSP_DIR)
        profile = cProfile.Profile()
        profile.runcall(run_master, ssp, "gauss-seidel")
        pstats.Stats(profile).sort_stats("tottime").print_stats(25)
        return 0
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    for c in controllers:
        if c not in registry.CONTROLLERS:
            raise SystemExit(f"--controllers: {c!r} is not one of {', '.join(registry.CONTROLLERS)}")
    if args.repeat < 1:
        raise SystemExit(f"--repeat {args.repeat} is not allowed: must be >= 1")
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    before = machine()
    results = {}
    with tempfile.TemporaryDirectory(prefix="abs-cosim-bench-") as tmp:
        for c in controllers:
            results[c] = bench(c, args.repeat, skip, Path(tmp))
    after = machine()
    text = [f"Machine: {before} at the start; {after.split(', load average ')[1]} at the end. "
            f"{args.repeat} interleaved repetitions.", "", table(results), ""]
    for c, res in results.items():
        text += [f"* {c.upper()}: " + "; ".join(checks(res["data"]))]
    out = "\n".join(text)
    print(out)
    if args.write_docs:
        write_table(out)
    return 0


if __name__ == "__main__":
    from cosim.slave import exit_process

    exit_process(main())

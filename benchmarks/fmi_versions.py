"""The FMI 3.0 path against the FMI 2.0 path: the master on the same system, per step, side by side in one run.

For each system (default: the GSMC and PID systems, constant reference, to standstill, h = 1 ms), the
master (``cosim.run.run_slaves``) runs on the FMI 2.0 FMUs (build/fmus) and on the FMI 3.0 FMUs
(build/fmi3/fmus), instances created once and reset between runs (``FmuSlave.reset``), both algorithms.
Repetitions are interleaved (2.0, 3.0, 2.0, 3.0, ...; ``--repeat`` times each), so a change of the
machine's load hits both alike, and timed in this process's CPU time (``time.process_time``: on a
shared machine the waits for a core are left out); min and median of the stepping time per step are
reported with the ratio FMI 3.0 / FMI 2.0 of the minima (the least disturbed runs) and of the medians. Every FMI 3.0 run
is checked equal to the FMI 2.0 run bit for bit.

Both variants run the same Python model; per step the FMI 3.0 path differs in the FMI boundary only:
the loader's checks (value count, the DoStep flags), pythonfmu3's C++ instead of pythonfmu's, and
ctypes' C ``bool`` for Booleans.

Then single FMI calls through the master's own getters, setters and steppers (``FmuSlave``), the two
versions interleaved, minimum over repeats of 2,000 calls (CPU time): the boundary alone, without the model's work
(a get of the plant's 13 Real outputs, of its Boolean ``stopped``, a set of its torque, a step of the
reference, whose model does almost nothing).

    python benchmarks/fmi_versions.py [--repeat 7] [--systems gsmc-constant,pid-constant]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


class Reused:
    """The master on instances created once and reset before every further run."""

    def __init__(self, name: str, fmi: int):
        from cosim.build import build_all, fmu_folder
        from cosim.paths import BUILD, SSP_SOURCES
        from cosim.slave import FmuSlave
        from cosim.ssp import read_system

        fmus = fmu_folder(BUILD, fmi)
        build_all(fmus, fmi=fmi)
        self.system = read_system(SSP_SOURCES / name, fmu_dir=fmus)
        self.slaves = {n: FmuSlave(p, n) for n, p in self.system.components.items()}
        self.used = False

    def run(self, algorithm: str) -> tuple[float, np.ndarray]:
        """(µs per step, the results)."""
        from cosim.run import run_slaves

        if self.used:
            for slave in self.slaves.values():
                slave.reset()
        self.used = True
        cpu = time.process_time()
        result = run_slaves(self.slaves, self.system, algorithm)
        cpu = time.process_time() - cpu      # this process's CPU time: a busy machine's waits left out
        if result.error:
            raise SystemExit(f"{self.system.name}: {result.error}")
        return 1e6 * cpu / result.steps, result.data

    def close(self) -> None:
        for slave in self.slaves.values():
            slave.close()
        self.system.cleanup()


def measure(name: str, algorithm: str, repeat: int) -> dict[int, list[float]]:
    masters = {fmi: Reused(name, fmi) for fmi in (2, 3)}
    times: dict[int, list[float]] = {2: [], 3: []}
    try:
        for _ in range(repeat):
            data = {}
            for fmi, master in masters.items():
                per_step, data[fmi] = master.run(algorithm)
                times[fmi].append(per_step)
            a, b = data[2], data[3]
            if a.dtype != b.dtype or not all(np.array_equal(a[n], b[n]) for n in a.dtype.names):
                raise SystemExit(f"{name} {algorithm}: the FMI 3.0 results differ from the FMI 2.0 results")
    finally:
        for master in masters.values():
            master.close()
    return times


def calls(repeat: int) -> dict[str, dict[int, float]]:
    """µs per FMI call (minimum over ``repeat`` interleaved repeats of 2,000 calls), per FMI version."""
    import timeit

    masters = {fmi: Reused("gsmc-constant", fmi) for fmi in (2, 3)}
    timed: dict[str, dict[int, float]] = {}
    try:
        made = {}
        for fmi, master in masters.items():
            master.run("jacobi")
            plant, reference = master.slaves["plant"], master.slaves["reference"]
            for slave in master.slaves.values():
                slave.reset()
                slave.initialize()
            reals = [n for n in plant.names("output") if plant.variable(n).type == "Real"]
            step, clock = reference.stepper(), [0]

            def reference_step(step=step, clock=clock):
                step(clock[0] * 1e-3, 1e-3)
                clock[0] += 1
            made[fmi] = {"get Real (13)": plant.getter("Real", reals), "get Boolean (1)": plant.getter("Boolean", ["stopped"]),
                         "set Real (1)": lambda s=plant.setter("Real", ["brake_torque"]): s([0.0]),
                         "step (reference)": reference_step}
        for _ in range(repeat):
            for fmi in (2, 3):
                for name, fn in made[fmi].items():
                    us = min(timeit.repeat(fn, number=2000, repeat=3, timer=time.process_time)) / 2000 * 1e6
                    timed.setdefault(name, {})[fmi] = min(us, timed.get(name, {}).get(fmi, us))
    finally:
        for master in masters.values():
            master.close()
    return timed


def main(argv: list[str] | None = None) -> None:
    from cosim.slave import exit_process

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=7, help="runs of each variant (interleaved; default 7)")
    ap.add_argument("--systems", default="gsmc-constant,pid-constant", help="comma-separated system names")
    args = ap.parse_args(argv)
    print("| system | algorithm | FMI 2.0 CPU µs/step (min / median) | FMI 3.0 CPU µs/step (min / median) "
          "| 3.0 / 2.0 (min) | 3.0 / 2.0 (median) |")
    print("|---|---|---|---|---|---|")
    for name in args.systems.split(","):
        for algorithm in ("jacobi", "gauss-seidel"):
            t = measure(name, algorithm, args.repeat)
            lo = {fmi: min(v) for fmi, v in t.items()}
            mid = {fmi: statistics.median(v) for fmi, v in t.items()}
            print(f"| {name} | {algorithm} | {lo[2]:.1f} / {mid[2]:.1f} | {lo[3]:.1f} / {mid[3]:.1f} "
                  f"| {lo[3] / lo[2]:.3f} | {mid[3] / mid[2]:.3f} |", flush=True)
    print(f"\n{args.repeat} interleaved runs of each variant, results equal bit for bit.\n")
    print("| FMI call (through FmuSlave) | FMI 2.0 CPU µs | FMI 3.0 CPU µs | 3.0 / 2.0 |")
    print("|---|---|---|---|")
    for name, t in calls(args.repeat).items():
        print(f"| {name} | {t[2]:.2f} | {t[3]:.2f} | {t[3] / t[2]:.3f} |")
    exit_process(0)


if __name__ == "__main__":
    main()

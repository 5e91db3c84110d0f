"""Speed of the co-simulation: the core loop (no FMI) and the fmpy master with FMUs, side by side.

For each controller, the paper's scenario with the constant reference (70 km/h to standstill, 1 ms),
Jacobi: wall time per simulated second and microseconds per communication step of the stepping loop
(initialization excluded, best of ``--repeat`` runs), and the ratio master / core loop, all measured
in this one run. ``--profile`` adds a cProfile of the GSMC system through FMUs (what dominates).

    python benchmarks/cosim_speed.py [--repeat 3] [--profile]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from cosim.engines.core_loop import run as core_run
from cosim import registry
from cosim import scenario
from cosim.build import build_all
from cosim.run import simulate
from cosim.ssp import pack, read_system


def core_loop(controller: str, repeat: int) -> tuple[float, int]:
    scen = scenario.scenario(controller, "constant")
    best, steps = float("inf"), 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        data = core_run(controller, "constant", plant_params=scen["plant"], controller_params=scen["controller"],
                        reference_params=scen["reference"], algorithm="jacobi")
        best = min(best, time.perf_counter() - t0)
        steps = len(data) - 1
    return best, steps


def fmu_master(controller: str, repeat: int) -> tuple[float, float, int]:
    path, _ = pack(f"{controller}-constant", Path("build") / "ssp")
    best, total_best, steps = float("inf"), float("inf"), 0
    for _ in range(repeat):
        system = read_system(path)
        t0 = time.perf_counter()
        result = simulate(system, "jacobi")
        total = time.perf_counter() - t0
        system.cleanup()
        if result.error:
            raise SystemExit(f"{controller}: {result.error}")
        best, total_best, steps = min(best, result.wall_time), min(total_best, total), result.steps
    return best, total_best, steps


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3, help="runs per measurement, best kept (default 3)")
    ap.add_argument("--profile", action="store_true", help="profile the GSMC system through FMUs")
    args = ap.parse_args(argv)
    build_all()
    print(f"{'controller':>10} {'steps':>6} | {'core loop':>22} | {'FMU master (stepping)':>30} | "
          f"{'ratio':>6} | {'incl. init':>10}")
    print(f"{'':>10} {'':>6} | {'us/step':>10} {'s/sim s':>11} | {'us/step':>10} {'s/sim s':>9} {'x RT':>9} | "
          f"{'':>6} | {'s':>10}")
    for controller in registry.CONTROLLERS:
        core, steps = core_loop(controller, args.repeat)
        fmu, total, fsteps = fmu_master(controller, args.repeat)
        sim = fsteps * scenario.STEP
        print(f"{controller:>10} {fsteps:>6} | {core / steps * 1e6:10.1f} {core / (steps * scenario.STEP):11.4f} | "
              f"{fmu / fsteps * 1e6:10.1f} {fmu / sim:9.4f} {sim / fmu:9.1f} | {fmu / fsteps / (core / steps):6.2f} | "
              f"{total:10.3f}")
    if args.profile:
        import cProfile
        import pstats

        system = read_system(pack("gsmc-constant", Path("build") / "ssp")[0])
        profile = cProfile.Profile()
        profile.enable()
        simulate(system, "jacobi")
        profile.disable()
        pstats.Stats(profile).sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()

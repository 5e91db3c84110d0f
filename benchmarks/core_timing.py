"""Cost of the controllers: microseconds per evaluate + commit, and wall time of the core loop.

    python -m benchmarks.core_timing [--steps 20000] [--repeat 5]

Each controller runs ``steps`` samples on slowly varying inputs near the operating point
(slip 0.2 +- 0.01, 15 m/s); the best of ``repeat`` runs is reported (the minimum is the least
disturbed by other load on the machine). The loop timing is one run of the paper's experiment
(70 km/h to standstill, 1 ms) per controller and algorithm, reported per simulated second.
"""
from __future__ import annotations

import argparse
import math
import time

from cosim.engines.core_loop import ALGORITHMS, CONTROLLERS, make_controller, run

__all__ = ["step_time", "loop_time"]


def step_time(name: str, steps: int = 20000, repeat: int = 5) -> float:
    """Best-of-``repeat`` microseconds per evaluate + commit of controller ``name``."""
    inputs = [(0.2 + 0.01 * math.sin(0.01 * k), 0.2, 15.0 * 0.8 / 0.0995, 15.0 / 0.099, 15.0)
              for k in range(steps)]
    best = math.inf
    for _ in range(repeat):
        ctrl = make_controller(name)
        evaluate, commit = ctrl.evaluate, ctrl.commit
        t0 = time.perf_counter()
        for x in inputs:
            evaluate(*x)
            commit()
        best = min(best, (time.perf_counter() - t0) / steps * 1e6)
    return best


def loop_time(name: str, algorithm: str) -> tuple[float, float, int]:
    """(wall seconds, simulated seconds, steps) of one closed-loop run of the paper's experiment."""
    t0 = time.perf_counter()
    record = run(name, algorithm=algorithm)
    return time.perf_counter() - t0, float(record["time"][-1]), len(record)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)
    for name in CONTROLLERS:
        print(f"{name:5s} {step_time(name, args.steps, args.repeat):6.2f} us per evaluate + commit")
    for name in CONTROLLERS:
        for algorithm in ALGORITHMS:
            wall, simulated, steps = loop_time(name, algorithm)
            print(f"loop {name:5s} {algorithm:12s} {wall / simulated:.3f} s wall per simulated s "
                  f"({wall / steps * 1e6:.0f} us per 1 ms step, {simulated:.3f} s simulated)")


if __name__ == "__main__":
    main()

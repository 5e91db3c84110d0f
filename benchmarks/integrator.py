"""Accuracy and cost of the rig's integrator against a tight reference (the evidence for its choice).

Open loop, 1 ms communication step: the brake-torque profile of ``cosim.engines.integration.open_loop_profile``
(ramp to 2.5 N.m over 1 s with the wheel rolling, then 9.03 N.m that locks the wheel, to standstill).
For several values of ``rate_step`` (rate x substep allowed), prints the largest relative error in
w1, w2 and distance while the wheel rolls, the largest absolute error over the whole run, the mean
substeps per step and the cost per 1 ms step, each measured in this one run.

    python benchmarks/integrator.py [--stop 2.6] [--rate-steps 0.05 0.1 0.2 0.5 1 2]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from cosim.engines.integration import integrate, open_loop_profile
from plant.rig import Rig


def run(rate_step: float, torques, step: float):
    rig = Rig(rate_step=rate_step)
    out = [rig.state[:3]]
    subs = 0
    t0 = time.perf_counter()
    for tb in torques:
        rig.advance(tb, step)
        subs += rig.last_substeps
        out.append(rig.state[:3])
    cost = (time.perf_counter() - t0) / len(torques)
    return np.array(out), subs / len(torques), cost


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stop", type=float, default=2.6, help="simulated time [s] (default 2.6)")
    ap.add_argument("--step", type=float, default=1e-3, help="communication step [s] (default 1e-3)")
    ap.add_argument("--rate-steps", type=float, nargs="+", default=[0.05, 0.1, 0.2, 0.5, 1.0, 2.0])
    args = ap.parse_args(argv)
    n = round(args.stop / args.step)
    torques = [open_loop_profile(k * args.step) for k in range(n)]
    t0 = time.perf_counter()
    ref = integrate(Rig(), torques, args.step)[:, :3]
    print(f"reference: solve_ivp DOP853 rtol 1e-11, {n} steps, {time.perf_counter() - t0:.1f} s")
    rolling = np.arange(n + 1) * args.step <= 1.0
    scale = np.abs(ref[rolling]).max(axis=0)
    print(f"{'rate_step':>9} {'rel err rolling (w1, w2, s)':>34} {'abs err all (w1 rad/s, s m)':>28} "
          f"{'substeps':>8} {'us/step':>8}")
    for rs in args.rate_steps:
        got, subs, cost = run(rs, torques, args.step)
        err = np.abs(got - ref)
        rel = (err[rolling] / np.maximum(np.abs(ref[rolling]), 1e-300)).max(axis=0)
        print(f"{rs:9.3g} {rel[0]:11.2e} {rel[1]:11.2e} {rel[2]:11.2e} "
              f"{err[:, 0].max():13.2e} {err[:, 2].max():13.2e} {subs:8.2f} {cost * 1e6:8.1f}")
    print(f"(rolling: t <= 1 s; scales w1 {scale[0]:.1f} rad/s, w2 {scale[1]:.1f} rad/s, s {scale[2]:.2f} m)")


if __name__ == "__main__":
    main()

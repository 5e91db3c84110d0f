"""Where one communication step of the master goes: the model, the FMU adapter, the FMI boundary.

The GSMC system, Gauss-Seidel, instances reused. Three timings, interleaved ``--repeat`` times:

* the core loop (``cosim.engines.core_loop``: the plant and controller classes, no FMI);
* the master through the FMUs (``cosim.run.run_slaves``);
* the same FMU code without the FMI boundary: pythonfmu FMUs run in this interpreter, so their Python
  objects (``Fmi2Slave`` instances) are found with ``gc`` and called directly - ``get_real``,
  ``set_real``, ``get_boolean``, ``do_step`` in the master's Gauss-Seidel order, one run to standstill.

master - direct = the FMI boundary (ctypes, pythonfmu's C++, the master's own Python); direct - core
loop = the FMU adapter (``fmus/abs_cosim_fmi.py``). Then single calls of the adapter and single FMI calls,
timed alone.

    python benchmarks/step_parts.py [--repeat 5]
"""
from __future__ import annotations

import argparse
import gc
import os
import sys
import time
import timeit
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
for p in (ROOT, ROOT / "benchmarks"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import engines  # noqa: E402
from cosim.paths import SSP_DIR  # noqa: E402


def instances() -> dict:
    """The FMUs' Python objects of the run just started (communication point still near t_0)."""
    from pythonfmu import Fmi2Slave

    out = {}
    for o in gc.get_objects():
        if isinstance(o, Fmi2Slave) and getattr(o, "_next_point", None) is not None and o._next_point < 0.01:
            out[type(o).__name__] = o
    return out


def vrs(o, kind, causality, names=None) -> list[int]:
    allowed = {v.name for v in type(o).VARIABLES if v.causality == causality}
    table = {v.name: vr for vr, v in o.vars.items() if v.name in allowed and isinstance(v, kind)}
    return [table[n] for n in names] if names else list(table.values())


class Direct:
    """The GSMC system's FMU objects, called in the master's Gauss-Seidel order."""

    def __init__(self, reused: engines.Reused):
        from pythonfmu import Boolean, Real

        from cosim.run import run_slaves

        for slave in reused.slaves.values():
            slave.reset()
        run_slaves(reused.slaves, reused.system, "gauss-seidel", stop_time=0.001)
        found = instances()
        self.P, self.R, self.C = found["AbsRig"], found["SlipReference"], found["GraySmcController"]
        P, R, C = self.P, self.R, self.C
        real_out = [v.name for v in type(P).VARIABLES if v.causality == "output" and isinstance(v.start, float)]
        self.ip = [real_out.index(x) for x in ("vehicle_speed", "slip_measured", "omega1_measured", "omega2_measured")]
        self.pr, self.pb, self.pin = vrs(P, Real, "output"), vrs(P, Boolean, "output"), vrs(P, Real, "input")
        self.rr, self.rin = vrs(R, Real, "output"), vrs(R, Real, "input")
        self.cr, self.cb = vrs(C, Real, "output"), vrs(C, Boolean, "output")
        self.cin = vrs(C, Real, "input", list(C.INPUT_NAMES))

    def run(self) -> float:
        """µs per step of a run to standstill."""
        P, R, C, ip = self.P, self.R, self.C, self.ip
        pr, pb, pin, rr, rin, cr, cb, cin = self.pr, self.pb, self.pin, self.rr, self.rin, self.cr, self.cb, self.cin
        t, h, n = P._next_point, 1e-3, 0
        rows = []
        t0 = time.perf_counter()
        while n < 10000:
            a = P.get_real(pr)
            b = P.get_boolean(pb)
            R.set_real(rin, [a[ip[0]]])
            c = R.get_real(rr)
            C.set_real(cin, [a[ip[1]], c[0], a[ip[2]], a[ip[3]], a[ip[0]]])
            d = C.get_real(cr)
            e = C.get_boolean(cb)
            P.set_real(pin, [d[0]])
            rows.append([t, *a, *b, *c, *d, *e])
            if b[0]:
                break
            P.do_step(t, h)
            R.do_step(t, h)
            C.do_step(t, h)
            t += h
            n += 1
        return (time.perf_counter() - t0) / n * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5, help="interleaved repetitions (default 5)")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        raise SystemExit(f"--repeat {args.repeat} is not allowed: must be >= 1")
    from cosim.build import build_all
    from cosim.ssp import pack

    build_all()
    reused = engines.Reused(pack("gsmc-constant", SSP_DIR)[0])
    res: dict[str, list[float]] = {}
    for _ in range(args.repeat):
        for key, fn in (("core loop", lambda: engines.run_core("gsmc", "gauss-seidel")),
                        ("master", lambda: reused.run("gauss-seidel"))):
            wall, k, _, _ = fn()
            res.setdefault(key, []).append(wall / k * 1e6)
        res.setdefault("FMU code called directly", []).append(Direct(reused).run())
    print(engines.machine())
    for key, values in res.items():
        print(f"{key}: min {min(values):.1f} µs/step, median {sorted(values)[len(values) // 2]:.1f}")
    d = Direct(reused)
    P, R, C = d.P, d.R, d.C

    def best(f, n=5000):
        return min(timeit.repeat(f, number=n, repeat=5)) / n * 1e6

    x = [C.slip, C.slip_ref, C.omega1, C.omega2, C.vehicle_speed]

    def controller_set():
        C.set_real(d.cin, x)
        C._dirty = False     # timed alone: no refresh afterwards

    print(f"adapter calls alone [µs]: plant get_real (13) {best(lambda: P.get_real(d.pr)):.2f}, get_boolean "
          f"{best(lambda: P.get_boolean(d.pb)):.2f}, set_real {best(lambda: P.set_real(d.pin, [0.0])):.2f}; "
          f"reference get_real {best(lambda: R.get_real(d.rr)):.2f}; controller get_real "
          f"{best(lambda: C.get_real(d.cr)):.2f}, get_boolean {best(lambda: C.get_boolean(d.cb)):.2f}, "
          f"set_real (5) {best(controller_set):.2f}; controller compute {best(C.compute):.2f} against its "
          f"core's evaluate {best(lambda: C.core.evaluate(*x)):.2f}; reference compute {best(R.compute):.2f} "
          f"against {best(lambda: R.core.evaluate(x[4])):.2f}")
    contract = {}
    for label, o in (("plant", P), ("reference", R), ("controller", C)):
        t0, h = o._next_point, 1e-3

        def check(o=o, t0=t0, h=h):
            o.check_step(t0, h)
            o.stepped(t0 - h, h)       # the same next point again (to the step's rounding)
        contract[label] = best(check)
    print("step contract alone [µs] (check_step + stepped, what do_step adds around the model's step): "
          + ", ".join(f"{k} {v:.2f}" for k, v in contract.items()) + f"; a step of the three {sum(contract.values()):.2f}")
    plant = reused.slaves["plant"]
    reals = [n for n in plant.names("output") if plant.variable(n).type == "Real"]
    print(f"FMI calls alone through the master's getters [µs]: plant fmi2GetReal (13) "
          f"{best(plant.getter('Real', reals)):.2f}, of none {best(plant.getter('Real', [])):.2f}, "
          f"fmi2GetBoolean (1) {best(plant.getter('Boolean', ['stopped'])):.2f}")
    reused.close()
    return 0


if __name__ == "__main__":
    from cosim.slave import exit_process

    exit_process(main())

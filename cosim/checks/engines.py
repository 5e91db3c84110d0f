"""Two engines on one system: libcosim (:mod:`cosim.engines.libcosim`) against our Jacobi master, signal
by signal (:mod:`cosim.checks.compare`), explained by our FMUs in libcosim's order of FMI calls
(:mod:`cosim.engines.libcosim_order`). ``abs-cosim validate --engine libcosim`` runs it.

Agreement required: :data:`TOLERANCE`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from .. import scenario
from ..ssp import read_system
from .compare import differences, only_in_one, worst as worst_signal

#: Agreement required between libcosim and our Jacobi master: max |difference| per signal over every
#: time point. From the arithmetic: both engines run the same FMU code on the same doubles in the same
#: order (each FMU computes on one thread at a time), so the numbers must be identical; measured 0.0 on
#: all eight systems run to standstill once differences 2 and 3 of cosim.engines.libcosim_order's
#: docstring are fixed. Not a round-off tolerance such as 1e-12: that would let the clock difference (3)
#: pass unnoticed on short runs (measured 5e-14 to 3.4e-13 at 0.3 s on six of the eight systems,
#: growing to 4.6e-9 by standstill).
TOLERANCE = 0.0


def _run_engines(system, path: Path, stop_time: float | None, explain: bool):
    """(libcosim, master, libcosim order or None) results of one system; libcosim runs in its child
    process while this process runs the other two."""
    from ..engines.libcosim import Isolated
    from ..engines.libcosim_order import simulate_libcosim_order
    from ..run import simulate as simulate_master

    stop = stop_time if stop_time is not None else system.stop_time
    child = Isolated(path, stop, scenario.STOP_WHEN, None)      # libcosim runs meanwhile
    try:
        ours = simulate_master(system, "jacobi", stop_time=stop)
        emulated = simulate_libcosim_order(system, stop_time=stop) if explain else None
    finally:
        lc = child.result()
    return lc, ours, emulated


def parameter_problems(result, expected: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Where the parameters libcosim applied (read back from the FMUs) differ from ``expected``
    (component -> {variable: value}, e.g. ``read_system(path).parameters``, the SSV values)."""
    problems = []
    for comp, values in expected.items():
        got = result.parameters.get(comp)
        if got is None:
            problems.append(f"{comp}: no parameters read back from libcosim")
            continue
        for name, value in values.items():
            if name not in got:
                problems.append(f"{comp}.{name}: not a parameter libcosim reports")
            elif isinstance(value, float) or isinstance(got[name], float):
                if not (float(got[name]) == float(value)):
                    problems.append(f"{comp}.{name} = {got[name]!r} in libcosim, {value!r} in the SSV")
            elif got[name] != value:
                problems.append(f"{comp}.{name} = {got[name]!r} in libcosim, {value!r} in the SSV")
    return problems


def compare_engines(ssp_path: str | Path, stop_time: float | None = None,
                    tolerance: float = TOLERANCE, explain: bool = True) -> dict[str, Any]:
    """Run ``ssp_path`` in libcosim (:mod:`cosim.engines.libcosim`) and in our Jacobi master and compare
    every recorded signal.

    Rows are aligned on the step number k (both engines stamp t_k = t_0 + k h; libcosim's integer
    nanoseconds are checked to be k h). With ``explain``, the system is also run by
    :func:`cosim.engines.libcosim_order.simulate_libcosim_order` (our FMUs in libcosim's order of FMI
    calls), which must reproduce libcosim exactly; where libcosim and our master differ, that says the
    difference is the order of the calls (initialization) or libcosim's clock, not the arithmetic.
    libcosim runs in a child process
    (:func:`cosim.engines.libcosim.simulate`'s ``isolate``) while this process runs the other two.

    Returns a report (a dict; :func:`format_comparison` prints it): ``system``, ``rows`` (compared),
    ``rows_libcosim``, ``rows_master``, ``stopped_by`` {engine: reason}, ``signals`` {name: {"max_abs",
    "first_index", "first_time" (first row/time where they differ, None if never), "max_abs_t0"}},
    ``max_abs`` and ``worst`` (over all signals), ``initial_differences`` (signals differing at t_0),
    ``parameter_problems`` (SSV values libcosim did not apply), ``missing`` (columns of one engine only),
    ``errors`` {engine: message}, ``wall_time`` {engine: s}, ``tolerance``, ``ok`` (same rows, same stop,
    no missing column, parameters applied, no error, every signal within ``tolerance``) and, with
    ``explain``, ``order_max_abs`` (max |libcosim - libcosim order emulated on fmpy| over all signals)
    and ``explained`` (that is 0 and the emulation stopped at the same row).
    """
    path = Path(ssp_path)
    with read_system(path) as system:
        lc, ours, emulated = _run_engines(system, path, stop_time, explain)
    a, b = lc.data, ours.data
    missing = only_in_one(a, b)
    signals = differences(a, b)
    worst = worst_signal(signals)
    errors = {e: r.error for e, r in (("libcosim", lc), ("master", ours), ("libcosim order", emulated))
              if r is not None and r.error}
    param = parameter_problems(lc, system.parameters)
    max_abs = signals[worst]["max_abs"] if worst else 0.0
    report = {
        "system": system.name, "path": str(path), "rows": min(len(a), len(b)),
        "rows_libcosim": len(a), "rows_master": len(b),
        "stopped_by": {"libcosim": lc.stopped_by, "master": ours.stopped_by},
        "signals": signals, "max_abs": max_abs, "worst": worst,
        "initial_differences": sorted(s for s, v in signals.items() if v["max_abs_t0"] > 0),
        "parameter_problems": param, "tolerance": tolerance, "missing": missing, "errors": errors,
        "wall_time": {"libcosim": lc.wall_time + lc.init_time, "master": ours.wall_time + ours.init_time},
        "parameters_libcosim": lc.parameters,
    }
    report["ok"] = bool(len(a) == len(b) and lc.stopped_by == ours.stopped_by and not missing and not param
                        and not errors and max_abs <= tolerance)
    if emulated is not None:
        order = differences(a, emulated.data)
        report["order_max_abs"] = max((v["max_abs"] for v in order.values()), default=0.0)
        report["order_signals"] = order
        report["explained"] = bool(len(emulated.data) == len(a) and report["order_max_abs"] == 0.0
                                   and set(emulated.data.dtype.names) == set(a.dtype.names))
    return report


def format_comparison(report: Mapping[str, Any], all_signals: bool = False) -> str:
    """A readable summary of :func:`compare_engines`'s report: verdict, rows, stop, the worst signals."""
    lines = [f"{report['system']}: libcosim vs our Jacobi master: "
             f"{'AGREE' if report['ok'] else 'DIFFER'} (tolerance {report['tolerance']:g}; "
             f"max |difference| {report['max_abs']:.3g}{' in ' + report['worst'] if report['worst'] else ''})",
             f"  rows: {report['rows_libcosim']} libcosim, {report['rows_master']} master; stopped by "
             f"{report['stopped_by']['libcosim']} / {report['stopped_by']['master']}; "
             f"wall {report['wall_time']['libcosim']:.2f} s / {report['wall_time']['master']:.2f} s"]
    for engine, message in report["errors"].items():
        lines.append(f"  {engine} failed: {message}")
    for p in report["parameter_problems"]:
        lines.append(f"  parameter not applied by libcosim: {p}")
    if report["missing"]:
        lines.append(f"  signals recorded by one engine only: {', '.join(report['missing'])}")
    if report["initial_differences"]:
        lines.append(f"  differ at t_0: {', '.join(report['initial_differences'])}")
    if "explained" in report:
        lines.append(f"  our FMUs in libcosim's order of FMI calls (fmpy) vs libcosim: max |difference| "
                     f"{report['order_max_abs']:.3g}" + (": libcosim computes exactly what our FMUs do; any "
                     "difference above comes from the order of the calls (initialization, clock)" if report["explained"]
                     else ": NOT explained by the order of the calls"))
    ranked = sorted(report["signals"].items(), key=lambda kv: -kv[1]["max_abs"])
    shown = ranked if all_signals else [kv for kv in ranked if kv[1]["max_abs"] > 0][:8]
    for name, s in shown:
        where = f" (first at t = {s['first_time']:.4g} s)" if s["first_time"] is not None else ""
        lines.append(f"  {name:36s} {s['max_abs']:.3g}{where}")
    if not all_signals and not shown:
        lines.append(f"  all {len(ranked)} signals identical at every point")
    return "\n".join(lines)

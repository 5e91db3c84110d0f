"""The ``abs-cosim`` command line: one ``main()`` with sub-commands, imports done per command.

Exit codes: 0 success; 1 a simulation that failed (results up to the failure go to
``<output>.failed<suffix>``, the output itself is untouched);
2 a usage or input error (one line on stderr, no traceback unless ``--debug``); ``validate`` exits
with the number of problems it found; 130 after Ctrl-C and 143 after SIGTERM (a run stops between
two steps, its rows so far go to ``<output>.interrupted<suffix>``, the output itself is untouched).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

EXAMPLES = {
    "build": """examples:
  abs-cosim build                      # FMUs into build/fmus/, systems into build/ssp/
  abs-cosim build -o dist/abs          # FMUs into dist/abs/fmus/, systems into dist/abs/ssp/
  abs-cosim build --force AbsRig       # rebuild one FMU even if it is up to date""",
    "run": """examples:
  abs-cosim run                                   # the paper's GSMC run, constant reference slip
  abs-cosim run pid-velocity --plot slip.png      # PID, velocity-dependent reference, a picture
  abs-cosim run --controller smc --v0 50 -o smc.csv
  abs-cosim run gsmc-constant --param plant.noise_power=0 --param controller.H=5
  abs-cosim run build/ssp/gpid-constant.ssp --algorithm gauss-seidel
  abs-cosim run gsmc-dry-snow-70kmh-known --road dry:0,ice:12 --plot jump.png   # a mu-jump, onto ice at 12 m
systems: pid|gpid|smc|gsmc - constant|velocity (e.g. gsmc-constant), the mu-jump systems
pid|gpid|smc|gsmc - dry-snow|snow-dry - 70kmh|40kmh - known|initial (docs/SYSTEMS.md), or a .ssp/.ssd path""",
    "export": """examples:
  abs-cosim export gsmc-constant -o closed_loop.fmu     # the whole closed loop as one co-simulation FMU
  abs-cosim export build/ssp/pid-velocity.ssp -o pid.fmu
  fmpy simulate closed_loop.fmu --output-interval 1e-3 --stop-time 2.6
the container steps its FMUs in the order plant, reference, controller: it reproduces the
Gauss-Seidel master; its parameters are named component.variable (e.g. plant.v0)""",
    "validate": """examples:
  abs-cosim validate                              # every built FMU and every system in ssp/
  abs-cosim validate build/fmus/AbsRig.fmu ssp/gsmc-constant/SystemStructure.ssd
  abs-cosim validate --engine libcosim gsmc-constant        # libcosim vs our Jacobi master, every signal
  abs-cosim validate --engine libcosim build/ssp/pid-velocity.ssp --stop-time 0.5
with --engine libcosim the tolerance is 0: both engines run the same FMU code on the same numbers""",
    "report": """examples:
  abs-cosim report -o docs/report                 # everything: 20 noise seeds, the robustness readings, the full H x n grid (~5 min idle)
  abs-cosim report -o /tmp/report --quick --seeds 3
writes the figures and tables into the folder and the Markdown report next to it (../REPORT.md)""",
    "sweep": """examples:
  abs-cosim sweep examples/road_speed.toml -o results/road_speed      # every controller over road x speed
  abs-cosim sweep examples/monte_carlo.toml -o results/mc --workers 2
  abs-cosim sweep examples/gain_sensitivity.toml -o results/gains --scheduler tcp://10.0.0.5:8786
  abs-cosim sweep examples/road_speed.toml -o results/road_speed --summary   # draw the maps (PNG)
re-running a spec into the same folder does only the runs not stored yet; Ctrl-C keeps what is done;
the cluster is $DASK_SCHEDULER_ADDRESS when set, else a local one (one process per worker)""",
    "plot-friction": """examples:
  abs-cosim plot-friction -o friction.png
  abs-cosim plot-friction --road wet -o wet.png""",
}


class UsageError(Exception):
    """A user error: printed as one line, exit code 2."""


# -- helpers ------------------------------------------------------------------------------------
def _writable(path: str | None, what: str) -> Path | None:
    """Check before any work that ``path`` can be written (so that nothing is lost at the end)."""
    if path is None:
        return None
    from cosim.files import is_special, target

    out = Path(path)
    real = target(out)               # a symbolic link is written through: check where it leads
    folder = real.parent
    if real.is_dir():
        raise UsageError(f"cannot write {what} {out}: it is a folder")
    if is_special(real):             # a device or FIFO is written in place, never replaced
        if not os.access(real, os.W_OK):
            raise UsageError(f"cannot write {what} {out}: permission denied")
        return out
    if not folder.is_dir():
        raise UsageError(f"cannot write {what} {out}: folder {out.parent} does not exist")
    if not os.access(folder, os.W_OK) or (real.exists() and not os.access(real, os.W_OK)):
        raise UsageError(f"cannot write {what} {out}: permission denied")
    return out


def _writable_folder(path: str | Path, what: str) -> Path:
    """Check before any work that the folder ``path`` exists and is writable or can be created."""
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"cannot write {what} into {folder}: it is not a folder")
    existing = folder
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"cannot write {what} into {folder}: {existing} is not writable")
    return folder


def _distinct(*outputs: tuple[str, Path | None]) -> None:
    """Two outputs of one command must not be the same file (the second would overwrite the first)."""
    from cosim.files import target

    seen: dict[Path, str] = {}
    for option, out in outputs:
        if out is None:
            continue
        real = target(out)
        if real in seen:
            raise UsageError(f"{seen[real]} and {option} name the same file {out}: give each its own path")
        seen[real] = option


#: The formats ``--plot``/``plot-friction -o`` can write (matplotlib's, by the file's suffix).
PLOT_FORMATS = ("png", "pdf", "svg", "jpg", "jpeg", "eps", "ps", "tif", "tiff", "webp")


def _plot_path(path: str | None, what: str) -> Path | None:
    out = _writable(path, what)
    if out is not None and out.suffix.lower().lstrip(".") not in PLOT_FORMATS:
        raise UsageError(f"cannot write {what} {out}: its suffix {out.suffix or '(none)'} names no picture "
                         f"format; use one of {', '.join('.' + f for f in PLOT_FORMATS)}")
    return out


def _one_line(text: str) -> str:
    """``text`` on one line: an FMU's log message may span several (pythonfmu puts the exception that
    names the bad parameter on the second line), so the lines are joined, not cut."""
    return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())


def _atomic_write(out: Path, write) -> None:
    """``write(tmp_path)`` then rename onto ``out``'s target (:func:`cosim.files.atomic_write`: a
    failure never leaves a half-written file; symlinks followed, permissions kept, devices written)."""
    from cosim.files import atomic_write

    try:
        atomic_write(out, write)
    except OSError as error:            # e.g. a full disk, or -o /dev/full
        raise UsageError(f"cannot write {out}: {error.strerror or error}") from None


def _parse_params(items: list[str], components: list[str]) -> dict[str, dict[str, str]]:
    out: dict[str, dict[str, str]] = {}
    for item in items:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise UsageError(f"--param {item!r}: expected component.variable=value, e.g. plant.v0=15")
        name, value = item.split("=", 1)
        comp, var = name.split(".", 1)
        if comp not in components:
            raise UsageError(f"--param {item!r}: no component {comp!r}; components: {', '.join(components)}")
        out.setdefault(comp, {})[var] = value.strip()
    return out


def _with_road(text: str, system, params: dict) -> dict:
    """``params`` with the road profile of ``--road`` (an explicit ``--param`` still wins)."""
    from fmpy import read_model_description

    from cosim.scenario import road_values

    models = {c: read_model_description(str(p)).coSimulation.modelIdentifier for c, p in system.components.items()}
    try:
        road = road_values(text, models)
    except ValueError as error:
        raise UsageError(str(error)) from None
    return {c: {**road.get(c, {}), **params.get(c, {})} for c in {*road, *params}}


class _Progress:
    """A one-line progress bar on stderr (only when stderr is a terminal)."""

    def __init__(self, label: str):
        self.label = label
        self.tty = sys.stderr.isatty()

    def __call__(self, fraction: float) -> None:
        if self.tty:
            n = int(30 * min(fraction, 1.0))
            sys.stderr.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {100 * fraction:3.0f}% (upper bound)")
            sys.stderr.flush()

    def done(self) -> None:
        if self.tty:
            sys.stderr.write("\r" + " " * (len(self.label) + 60) + "\r")


def _is_path(system: str) -> bool:
    return system.endswith((".ssp", ".ssd")) or os.sep in system or Path(system).is_dir()


def _system_name(system: str | None, controller: str | None, reference: str | None) -> str:
    """The named system that ``system`` (default gsmc-constant), ``--controller`` and ``--reference`` pick."""
    from cosim import registry

    try:
        return registry.resolve(system or registry.DEFAULT_SYSTEM, controller, reference)
    except ValueError as error:
        raise UsageError(str(error)) from None


def _prepare(system: str | None, controller: str | None, reference: str | None, quiet: bool = True):
    """The SystemDescription to run: a named system (its template with the FMUs, built into
    build/fmus/ of the current directory if needed) or the path of an .ssp, .ssd or SSP folder."""
    from cosim.build import build_all
    from cosim.paths import FMU_DIR, SSP_SOURCES
    from cosim.ssp import SspError, read_system

    if system and _is_path(system):
        if controller or reference:
            raise UsageError("--controller and --reference select a named system; they cannot change "
                             f"the system file {system}")
        try:
            return read_system(system)
        except SspError as error:
            raise UsageError(str(error)) from None
    name = _system_name(system, controller, reference)
    build_all(FMU_DIR, progress=None if quiet else print)
    return read_system(SSP_SOURCES / name, fmu_dir=FMU_DIR)


# -- commands -----------------------------------------------------------------------------------
def cmd_build(args) -> int:
    from cosim import registry
    from cosim.build import build_all
    from cosim.ssp import pack

    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise UsageError(f"-o {out}: not a folder")
    build_all(out / "fmus", args.names or None, force=args.force, progress=print)
    if not args.names:
        for name in registry.SHIPPED:
            path, built = pack(name, out / "ssp", fmu_dir=out / "fmus")
            print(f"{'packed' if built else 'up to date'}: {path}")
    return 0


def cmd_run(args) -> int:
    from cosim import metrics
    from cosim.master import ConfigurationError
    from cosim.interrupts import Interrupted
    from cosim.run import simulate

    csv_out = _writable(args.output, "results")
    png_out = _plot_path(args.plot, "plot")
    _distinct(("-o", csv_out), ("--plot", png_out))
    if args.step is not None and not (math.isfinite(args.step) and args.step > 0):
        raise UsageError(f"--step {args.step!r} is not allowed: the communication step must be > 0 s")
    if args.v0 is not None and not (math.isfinite(args.v0) and 0 <= args.v0 <= 360):
        raise UsageError(f"--v0 {args.v0!r} is not allowed: the initial speed must be in [0, 360] km/h")
    with _prepare(args.system, args.controller, args.reference) as system:
        params = _parse_params(args.param, list(system.components))
        if args.road:
            params = _with_road(args.road, system, params)
        if args.v0 is not None:
            params.setdefault("plant", {})["v0"] = args.v0 / 3.6
        if args.seed is not None:
            params.setdefault("plant", {})["seed"] = args.seed
        progress = _Progress(system.name)
        try:
            result = simulate(system, args.algorithm, params, stop_time=args.stop_time, step=args.step,
                              progress=progress)
        except (ConfigurationError, KeyError, ValueError) as error:
            raise UsageError(str(error).strip("'\"")) from None
        except Interrupted as stop:
            progress.done()
            return _interrupted_run(stop, csv_out)
        finally:
            progress.done()
    if result.error:   # the rows up to the failure go beside the outputs, never over them
        csv_out, png_out = (beside(csv_out, "failed") if csv_out else None), (beside(png_out, "failed") if png_out else None)
    if len(result.data) and csv_out:
        _atomic_write(csv_out, result.write_csv)
        print(f"wrote {csv_out} ({len(result.data)} rows, {len(result.data.dtype.names)} columns)")
    if len(result.data) > 1 and png_out:
        from cosim.figures import plot_run

        _atomic_write(png_out, lambda tmp: plot_run(result.data, tmp, title=f"{system.name} ({args.algorithm})"))
        print(f"wrote {png_out}")
    if result.error:
        print(f"abs-cosim: simulation failed: {_one_line(result.error)}", file=sys.stderr)
        if len(result.data) == 0:   # failed before t_0: a parameter or value the FMUs refused
            return 2
        return 1
    steps = result.steps
    print(f"{system.name}: {args.algorithm}, step {system.step * 1e3:g} ms, {steps} steps, "
          f"stopped by {result.stopped_by}; {result.wall_time:.2f} s wall "
          f"({steps * system.step / max(result.wall_time, 1e-9):.1f}x real time)")
    try:
        print(metrics.table({system.name: metrics.compute(result.data)}))
    except (KeyError, ValueError):
        pass  # a system without the plant/controller signals the metrics need
    return 0


def beside(out: Path, tag: str) -> Path:
    """Where the rows of a run that failed (``tag`` "failed") or was interrupted ("interrupted") go:
    beside ``out``, never over it (``results.csv`` -> ``results.failed.csv``)."""
    return out.with_name(f"{out.stem}.{tag}{out.suffix}")


def _interrupted_run(stop, csv_out: Path | None) -> int:
    """A run stopped by SIGINT/SIGTERM between two steps: the FMUs are already freed; the rows so far
    go :func:`beside` it (``.interrupted``), the output itself is left as it was."""
    import signal

    result = stop.result
    where = ""
    if result is not None and len(result.data) and csv_out:
        partial = beside(csv_out, "interrupted")
        try:
            _atomic_write(partial, result.write_csv)
            where = f"; the {len(result.data)} rows so far are in {partial} ({csv_out} is unchanged)"
        except OSError as error:
            where = f"; the rows so far could not be written: {error}"
    at = f" at t = {result.data['time'][-1]:.6g} s" if result is not None and len(result.data) else ""
    print(f"abs-cosim: interrupted by {signal.Signals(stop.signum).name}{at}{where}", file=sys.stderr)
    return stop.exit_code


def cmd_export(args) -> int:
    from cosim.export import export_system

    out = _writable(args.output, "FMU")
    if not (math.isfinite(args.stop_time) and args.stop_time > 0):
        raise UsageError(f"--stop-time {args.stop_time!r} is not allowed: the stop time of the FMU's default "
                         "experiment must be > 0 s")
    with _prepare(args.system, None, None) as system:
        path = export_system(system, out, stop_time=args.stop_time)
    print(f"wrote {path}")
    return 0


def cmd_report(args) -> int:
    from cosim.report import main_report

    # every output place is checked before minutes of simulation
    folder = _writable_folder(args.output, "the report's figures and tables")
    markdown = Path(args.markdown) if args.markdown else folder.parent / "REPORT.md"
    if markdown.is_dir():
        raise UsageError(f"cannot write the Markdown report {markdown}: it is a folder")
    _writable_folder(markdown.parent, "the Markdown report")
    if markdown.exists() and not os.access(markdown, os.W_OK):
        raise UsageError(f"cannot write the Markdown report {markdown}: permission denied")
    path = main_report(args.output, seeds=args.seeds, quick=args.quick, jobs=args.jobs, markdown=args.markdown)
    print(f"wrote {path}")
    return 0


def _validate_engine(args) -> int:
    """Run each system in libcosim and in our Jacobi master (cosim.checks.engines); print the comparison."""
    from importlib.util import find_spec

    from cosim.checks.engines import compare_engines, format_comparison
    from cosim.checks.validate import engine_problems

    if find_spec("libcosimpy") is None:
        raise UsageError("--engine libcosim needs libcosimpy (pip install 'abs-cosim[test]')")
    if not args.paths:
        raise UsageError("--engine libcosim needs a system: a name such as gsmc-constant or an .ssp path")
    problems = 0
    for item in args.paths:
        with _prepare(item, None, None) as system:
            report = compare_engines(system.folder or item, stop_time=args.stop_time)
        print(format_comparison(report))
        problems += engine_problems(report)
    print(f"{problems} problem(s) in {len(args.paths)} system(s)")
    return min(problems, 255)


def cmd_validate(args) -> int:
    from cosim.checks.validate import default_paths, validate_path

    if args.engine == "libcosim":
        return _validate_engine(args)
    paths = [Path(p) for p in args.paths] or default_paths()
    if not paths:
        raise UsageError("nothing to validate: run 'abs-cosim build' first or name the files")
    problems = []
    for path in paths:
        found = validate_path(path)
        problems += found
        print(f"{'ok' if not found else f'{len(found)} problem(s)'}: {path}")
    for p in problems:
        print(f"  {p}")
    print(f"{len(problems)} problem(s) in {len(paths)} file(s)")
    return min(len(problems), 255)


def cmd_plot_friction(args) -> int:
    from cosim.figures import format_peak_table, plot_friction
    from plant.friction import ROAD_CONDITIONS

    if args.road not in ROAD_CONDITIONS:
        raise UsageError(f"--road {args.road!r} is not known; choose one of {', '.join(ROAD_CONDITIONS)}")
    out = _plot_path(args.output, "plot")
    rows = []
    _atomic_write(out, lambda tmp: rows.extend(plot_friction(tmp, road=args.road)))
    print(format_peak_table(rows))
    print(f"wrote {out}")
    return 0


# -- sweep (cosim.sweep): a sub-parser (in parser()) and this handler --------------------------------
def cmd_sweep(args) -> int:
    from cosim.sweep import SpecError, run_sweep
    from cosim.sweep.engine import ClusterError

    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise UsageError(f"-o {out}: not a folder")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers} is not allowed: the number of worker processes must be >= 1")
    if args.summary:
        from cosim.sweep.summary import write_summary

        try:
            paths = write_summary(out)
        except (FileNotFoundError, ValueError) as error:
            raise UsageError(str(error)) from None
        for path in paths:
            print(f"wrote {path}")
        return 0
    if not args.spec:
        raise UsageError("sweep needs a spec: abs-cosim sweep SPEC.toml -o FOLDER (see examples/)")
    try:
        summary = run_sweep(args.spec, out, workers=args.workers, scheduler=args.scheduler,
                            progress=not args.quiet)
    except (SpecError, ClusterError) as error:
        raise UsageError(str(error)) from None
    except KeyboardInterrupt as stop:
        s = getattr(stop, "summary", None)
        if s is None:
            raise
        print(f"abs-cosim: interrupted: {s.skipped + s.done} of {s.planned} runs stored in {s.out} "
              f"(run the same command again to resume)", file=sys.stderr)
        return 130
    print(f"{summary.out}: {summary.planned} runs, {summary.skipped} already stored, {summary.done} done now "
          f"({summary.failed} failed) in {summary.seconds:.1f} s")
    return 1 if summary.failed else 0


def _version() -> str:
    from plant.version import __version__

    return __version__


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="abs-cosim",
        description="FMI co-simulation of ABS wheel-slip control on the Inteco two-wheel rig "
                    "(Oniz, Kayacan, Kaynak 2009).")
    ap.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    ap.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    def add(name, func, help_text):
        p = sub.add_parser(name, help=help_text, description=help_text, epilog=EXAMPLES.get(name),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        # SUPPRESS: without it the sub-command's default (False) overwrites "abs-cosim --debug run ..."
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks on errors")
        p.set_defaults(func=func)
        return p

    p = add("build", cmd_build, "build the FMUs and pack the SSP systems (skips what is up to date)")
    p.add_argument("names", nargs="*", help="FMU names (default: all, and pack every system)")
    p.add_argument("-o", "--output", default="build", metavar="DIR",
                   help="output folder: FMUs into DIR/fmus, packed systems into DIR/ssp (default: build)")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")

    p = add("run", cmd_run, "co-simulate a system through its FMUs at 1 ms and print its metrics")
    p.add_argument("system", nargs="?", help="system name (default gsmc-constant) or a .ssp/.ssd path")
    p.add_argument("--controller", help="pid, gpid, smc or gsmc (with --reference, picks the named system)")
    p.add_argument("--reference", help="constant or velocity")
    p.add_argument("--v0", type=float, help="initial speed [km/h] (default 70)")
    p.add_argument("--algorithm", default="jacobi", choices=("jacobi", "gauss-seidel"),
                   help="master algorithm (default jacobi)")
    p.add_argument("--param", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="set a parameter, e.g. plant.noise_power=0 (repeatable)")
    p.add_argument("--seed", type=int, help="seed of the measurement noise")
    p.add_argument("--road", metavar="PROFILE", help="the road of a mu-jump system: SURFACE[*SCALE]:START[+RAMP],... "
                   "with surfaces dry, wet, snow, ice, positions in m (or s), e.g. dry:0,ice:12 or snow:0,dry:8+2; "
                   "an SMC controller's nominal road becomes the first surface")
    p.add_argument("--stop-time", type=float, help="[s] upper bound of the run (default: the SSD's, 10 s); "
                   "the run ends when the car stops")
    p.add_argument("--step", type=float, help="[s] communication step (default: the SSD's, 1 ms)")
    p.add_argument("-o", "--output", help="results CSV (time first, columns component.variable); a failed or interrupted run writes its rows to OUTPUT.failed.csv / OUTPUT.interrupted.csv instead")
    p.add_argument("--plot", help="PNG of slip, reference, speeds and torque over time")

    p = add("export", cmd_export, "export a system as one co-simulation FMU (fmpy container FMU)")
    p.add_argument("system", nargs="?", help="system name (default gsmc-constant) or a .ssp/.ssd path")
    p.add_argument("-o", "--output", default="closed_loop.fmu", help="FMU file (default closed_loop.fmu)")
    p.add_argument("--stop-time", type=float, default=2.6,
                   help="[s] stop time of the FMU's default experiment (default 2.6: every system stops before)")

    p = add("validate", cmd_validate, "validate FMUs (fmpy) and SSP systems (SSP 1.0 schema and wiring); "
            "exit code = number of problems")
    p.add_argument("paths", nargs="*", help=".fmu, .ssp, .ssd or SSP folder (default: build/fmus/*.fmu and "
                   "ssp/*); with --engine: system names or .ssp paths")
    p.add_argument("--engine", choices=("libcosim",), help="also run the systems in a second engine and compare "
                   "every recorded signal with our Jacobi master")
    p.add_argument("--stop-time", type=float, help="[s] with --engine: stop time (default: run to standstill)")

    p = add("report", cmd_report, "regenerate the paper's figures, the metrics over noise seeds, the claims "
            "measured and docs/REPORT.md, from the FMUs through the master")
    p.add_argument("-o", "--output", default="docs/report", help="folder of the figures and tables (default docs/report)")
    p.add_argument("--seeds", type=int, default=20, help="noise seeds per controller and reference (>= 2; default 20)")
    p.add_argument("--quick", action="store_true", help="reduced H x n grid, fewer spread seeds, no wet/ice probes")
    p.add_argument("--jobs", type=int, help="worker processes (default: the number of CPUs)")
    p.add_argument("--markdown", help="path of the Markdown report (default: <output>/../REPORT.md)")

    p = add("sweep", cmd_sweep, "run a scenario sweep or Monte Carlo (TOML spec) on Dask into a Parquet "
            "dataset; resumes what is stored")
    p.add_argument("spec", nargs="?", help="the sweep spec (TOML), see examples/")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="results folder (Parquet parts in DIR/runs)")
    p.add_argument("--workers", type=int, help="local worker processes (default: the number of CPUs)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default: $DASK_SCHEDULER_ADDRESS, else a local cluster)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--summary", action="store_true",
                   help="do not run: draw the maps and distributions of the results in DIR (PNG)")

    p = add("plot-friction", cmd_plot_friction,
            "draw the Inteco friction curve and the LuGre family of the paper's Fig. 3; print the peaks")
    p.add_argument("-o", "--output", default="friction.png", help="PNG file (default: friction.png)")
    p.add_argument("--road", default="dry", help="road condition of the LuGre family: dry, wet, snow, ice")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = None
    try:
        from cosim.interrupts import install_command_line_handlers

        install_command_line_handlers()     # SIGINT/SIGTERM: clean-up blocks run, exit code 130/143
        ap = parser()
        args = ap.parse_args(argv)
        if not getattr(args, "func", None):
            ap.print_help()
            return 2
        code = args.func(args)
        from cosim.interrupts import swallowed

        if swallowed() is not None:     # a signal Python ignored where it landed: still an interrupt
            print("abs-cosim: interrupted", file=sys.stderr)
            return 128 + swallowed()
        return code
    except BrokenPipeError:              # "abs-cosim run | head -1": the reader has gone, nothing to say
        _silence_stdout()
        return 0
    except KeyboardInterrupt as stop:    # Ctrl-C, or SIGTERM (cosim.interrupts.Interrupted)
        print("abs-cosim: interrupted", file=sys.stderr)
        return getattr(stop, "exit_code", 130)
    except Exception as error:  # one line for the user; the traceback with --debug
        from cosim.interrupts import received

        if received() is not None:       # an interrupt that C code (an import) turned into another error
            print("abs-cosim: interrupted", file=sys.stderr)
            return 128 + received()
        if getattr(args, "debug", False):
            raise
        from cosim.build import BuildError
        from cosim.master import ConfigurationError
        from cosim.ssp import SspError

        known = (UsageError, BuildError, ConfigurationError, SspError, ValueError, FileNotFoundError,
                 PermissionError, KeyError)
        prefix = "error" if isinstance(error, known) else f"error ({type(error).__name__})"
        text = str(error).strip("'\"") if isinstance(error, KeyError) else str(error)
        print(f"abs-cosim: {prefix}: {_one_line(text) or type(error).__name__}", file=sys.stderr)
        return 2


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that flushing it at exit does not raise BrokenPipeError again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def entry() -> None:
    """The console script: :func:`main`, then leave without pythonfmu's exit-time abort."""
    from cosim.slave import exit_process

    exit_process(main())


if __name__ == "__main__":
    entry()

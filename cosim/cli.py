"""The ``abs-cosim`` command line: one ``main()`` with sub-commands, imports done per command.

Exit codes: 0 success; 1 a simulation that failed (results up to the failure go to
``<output>.failed<suffix>``, the output itself is untouched);
2 a usage or input error (one line on stderr; ``--debug`` adds the traceback, the code stays 2);
``validate`` exits
with the number of problems it found; 130 after Ctrl-C and 143 after SIGTERM (a run stops between
two steps, its rows so far go to ``<output>.interrupted<suffix>``, the output itself is untouched).
"""
from __future__ import annotations

import sys

if __name__ == "__main__" or sys.argv[0].endswith("abs-cosim"):   # first: a signal from here on is handled
    from cosim.interrupts import record_early

    record_early()

import argparse
import math
import os
from pathlib import Path

from cosim import selection
from cosim.arguments import (Progress, UsageError, close_matches, distinct, in_range, one_line, param_items,
                             parse_params, positive, select_signals, signal_patterns, writable,
                             writable_folder, write_atomically)

EXAMPLES = {
    "build": """examples:
  abs-cosim build                      # FMUs into build/fmus/, systems into build/ssp/
  abs-cosim build -o dist/abs          # FMUs into dist/abs/fmus/, systems into dist/abs/ssp/
  abs-cosim build --force AbsRig       # rebuild one FMU even if it is up to date
  abs-cosim build --fmi both           # also the FMI 3.0 FMUs (build/fmi3/fmus/) and systems (build/fmi3/ssp/)""",
    "run": """examples:
  abs-cosim run                                   # the paper's GSMC run, constant reference slip
  abs-cosim run pid-velocity --plot slip.png      # PID, velocity-dependent reference, a picture
  abs-cosim run --controller smc --v0 50 -o smc.csv
  abs-cosim run gsmc-constant --param plant.noise_power=0 --param controller.H=5
  abs-cosim run build/ssp/gpid-constant.ssp --algorithm gauss-seidel
  abs-cosim run -o run.mat --signals 'plant.*,controller.brake_torque' --output-interval 0.01   # MATLAB
  abs-cosim run --fmus dist/abs -o run.parquet                # FMUs of 'abs-cosim build -o dist/abs'
  abs-cosim run my_system.ssp --fmus my_fmus/ --stop-time 5 --plot my.png   # your own system and FMUs
  abs-cosim run gsmc-constant --fmi 3             # the same run through the FMI 3.0 FMUs
  abs-cosim run gsmc-dry-snow-70kmh-known --road dry:0,ice:12 --plot jump.png   # a mu-jump, onto ice at 12 m
systems: pid|gpid|smc|gsmc - constant|velocity (e.g. gsmc-constant), the mu-jump systems
pid|gpid|smc|gsmc - dry-snow|snow-dry - 70kmh|40kmh - known|initial (docs/SYSTEMS.md), or a .ssp/.ssd path""",
    "info": """examples:
  abs-cosim info                                  # the default system, gsmc-constant
  abs-cosim info build/ssp/pid-velocity.ssp       # a packed system: where every parameter is set
  abs-cosim info gsmc-constant --param plant.v0=15 --json""",
    "check": """examples:
  abs-cosim check tests/data/crosscheck                          # the built FMUs against the project's references
  abs-cosim check refs/ --fmus dist/fmus --junit report.xml      # in CI: JUnit XML, pictures of what differs
  abs-cosim check refs/ --update                                 # write new references on purpose, then review
tolerances: RelTol of each case's _ref.opt, per signal in its crosscheck.json ("tolerances"); docs/CROSSCHECK.md""",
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
writes the figures, the tables and REPORT.md into the folder (for the default docs/report: docs/REPORT.md)""",
    "sweep": """examples:
  abs-cosim sweep examples/road_speed.toml -o results/road_speed      # every controller over road x speed
  abs-cosim sweep examples/monte_carlo.toml -o results/mc --workers 2
  abs-cosim sweep examples/gain_sensitivity.toml -o results/gains --scheduler tcp://10.0.0.5:8786
  abs-cosim sweep examples/road_speed.toml -o results/road_speed --summary   # draw the maps (PNG)
  abs-cosim sweep examples/monte_carlo.toml -o results/mc --retry-failed     # also redo the failed runs
  abs-cosim sweep SPEC.toml -o s3://bucket/mc --scheduler tcp://HOST:8786 --workers-write
re-running a spec into a folder resumes it; Ctrl-C keeps what is done; the cluster is
$DASK_SCHEDULER_ADDRESS when set, else a local one (one process per worker)
exit codes: 0 all ok; 1 runs failed (the model's); 2 a bad spec or option; 3 the cluster or the storage
failed, runs were lost to the infrastructure, or another sweep holds the folder; 130/143 interrupted""",
    "plot-friction": """examples:
  abs-cosim plot-friction -o friction.png
  abs-cosim plot-friction --road wet -o wet.png""",
}


#: The report's own folder in the repository (its REPORT.md is docs/REPORT.md).
REPORT_FOLDER = "docs/report"


# -- helpers ------------------------------------------------------------------------------------


def _plot_path(path: str | None, what: str) -> Path | None:
    """``--plot``/``plot-friction -o``: a writable path whose suffix names a picture format (checked
    before any work; the picture is then written in that format)."""
    from cosim.figures import PICTURE_FORMATS

    out = writable(path, what)
    if out is not None and out.suffix.lower().lstrip(".") not in PICTURE_FORMATS:
        raise UsageError(f"cannot write {what} {out}: its suffix {out.suffix or '(none)'} names no picture "
                         f"format; use one of {', '.join('.' + f for f in PICTURE_FORMATS)}")
    return out


def _with_road(text: str, descriptions: dict, params: dict) -> dict:
    """``params`` with the road profile of ``--road`` (an explicit ``--param`` still wins); ``descriptions``:
    the components' model descriptions (:func:`cosim.info.model_descriptions`)."""
    from cosim.scenario import road_values

    models = {c: md.coSimulation.modelIdentifier for c, md in descriptions.items()}
    try:
        road = road_values(text, models)
    except ValueError as error:
        raise UsageError(str(error)) from None
    return {c: {**road.get(c, {}), **params.get(c, {})} for c in {*road, *params}}


# -- commands -----------------------------------------------------------------------------------
def cmd_build(args) -> int:
    from cosim import registry
    from cosim.build import FMI_CHOICES, build_all, fmu_folder
    from cosim.paths import BUILD
    from cosim.ssp import pack

    out = Path(args.output or BUILD)
    if out.exists() and not out.is_dir():
        raise UsageError(f"-o {out}: not a folder")
    for fmi in FMI_CHOICES[args.fmi]:
        fmus = fmu_folder(out, fmi)
        build_all(fmus, args.names or None, force=args.force, progress=print, fmi=fmi)
        if not args.names:
            for name in registry.SHIPPED:   # DIR/ssp, DIR/fmi3/ssp: beside the FMUs they carry
                path, built = pack(name, fmus.parent / "ssp", fmu_dir=fmus)
                print(f"{'packed' if built else 'up to date'}: {path}")
    if out != BUILD:
        print(f"to use these FMUs: abs-cosim run --fmus {out} (or set ABS_COSIM_BUILD={out} for every command)")
    return 0


def _run_options(args) -> dict:
    """Every option of ``run`` that needs no system, checked before any work."""
    from cosim.results import format_problem

    out = writable(args.output, "results")
    plot = _plot_path(args.plot, "plot")
    distinct(("-o", out), ("--plot", plot))
    if out is not None and format_problem(out):
        raise UsageError(f"cannot write results {out}: {format_problem(out)}")
    positive("--step", args.step, "s", "the communication step")
    positive("--stop-time", args.stop_time, "s", "the stop time")
    positive("--output-interval", args.output_interval, "s", "the output interval")
    in_range("--v0", args.v0, 0, 360, "km/h", "the initial speed")
    param_items(args.param)
    if args.road:
        from plant.road import parse

        try:
            parse(args.road)             # the profile's own syntax; whether the system has a road: later
        except ValueError as error:
            raise UsageError(str(error)) from None
    return {"out": out, "plot": plot, "signals": signal_patterns(args.signals) if args.signals else None}


def cmd_run(args) -> int:
    from cosim import results
    from cosim import info as system_info
    from cosim.interrupts import Interrupted
    from cosim.master import ConfigurationError
    from cosim.results import rows_per_output
    from cosim.run import simulate

    opts = _run_options(args)
    name = selection.selected(args)
    selection.check_times(args, name)
    with selection.prepare(args, name) as system:
        params = parse_params(args.param, list(system.components))
        descriptions = system_info.model_descriptions(system)
        if args.road:
            params = _with_road(args.road, descriptions, params)
        if args.v0 is not None:
            params.setdefault("plant", {})["v0"] = args.v0 / 3.6
        if args.seed is not None:
            params.setdefault("plant", {})["seed"] = args.seed
        units, recorded = system_info.units(descriptions), system_info.outputs(descriptions)
        signals = select_signals(opts["signals"], recorded) if opts["signals"] else None
        k = rows_per_output(args.output_interval, args.step or system.step) if args.output_interval else 1
        keep = {"signals": signals, "every": k, "units": units}
        progress = Progress(system.name)
        try:
            result = simulate(system, args.algorithm, params, stop_time=args.stop_time, step=args.step,
                              progress=progress)
        except (ConfigurationError, KeyError, ValueError) as error:
            raise UsageError(str(error).strip("'\"")) from None
        except Interrupted as stop:
            progress.done()
            return _interrupted_run(stop, opts["out"], keep)
        finally:
            progress.done()
    out, plot = opts["out"], opts["plot"]
    if result.error:   # the rows up to the failure go beside the outputs, never over them
        out, plot = (results.beside(out, "failed") if out else None), (results.beside(plot, "failed") if plot else None)
    if len(result.data) and out:
        results.write_results(result.data, out, keep)
    if len(result.data) > 1 and plot:
        results.plot_results(result.data, plot, system, args.algorithm, recorded, units)
    if result.error:
        print(f"abs-cosim: simulation failed: {one_line(result.error)}", file=sys.stderr)
        return 2 if len(result.data) == 0 else 1     # none: a parameter or value the FMUs refused
    results.summary(system, result, args.algorithm, units, signals)
    return 0


def _interrupted_run(stop, out: Path | None, keep: dict) -> int:
    """A run stopped by SIGINT/SIGTERM between two steps: the FMUs are already freed; the rows so far
    go :func:`beside` it (``.interrupted``), the output itself is left as it was."""
    import signal

    from cosim import results

    result = stop.result
    where = ""
    if result is not None and len(result.data) and out:
        partial = results.beside(out, "interrupted")
        try:
            results.write_results(result.data, partial, keep)
            where = f"; the {len(result.data)} rows so far are in {partial} ({out} is unchanged)"
        except (OSError, UsageError) as error:
            where = f"; the rows so far could not be written: {error}"
    at = f" at t = {result.data['time'][-1]:.6g} s" if result is not None and len(result.data) else ""
    print(f"abs-cosim: interrupted by {signal.Signals(stop.signum).name}{at}{where}", file=sys.stderr)
    return stop.exit_code


def cmd_info(args) -> int:
    from cosim import info

    name = selection.selected(args)
    param_items(args.param)
    with selection.prepare(args, name) as system:
        overrides = parse_params(args.param, list(system.components))
        try:
            described = info.describe(system, overrides)
        except ValueError as error:
            raise UsageError(str(error)) from None
    print(info.format_json(described) if args.json else info.format_text(described))
    return 0


def cmd_check(args) -> int:
    from cosim.checks.crosscheck_command import run_check

    return run_check(args, selection.prepare_fmus)


def cmd_export(args) -> int:
    from cosim.export import export_system

    out = writable(args.output, "FMU")
    if not (math.isfinite(args.stop_time) and args.stop_time > 0):
        raise UsageError(f"--stop-time {args.stop_time!r} is not allowed: the stop time of the FMU's default "
                         "experiment must be > 0 s")
    with selection.prepare(args, selection.selected(args)) as system:
        path = export_system(system, out, stop_time=args.stop_time)
    print(f"wrote {path}")
    return 0


def cmd_report(args) -> int:
    from cosim.report import main_report

    # every output place is checked before minutes of simulation
    folder = writable_folder(args.output, "the report's figures and tables")
    # REPORT.md goes inside the folder, except for the project's own docs/report -> docs/REPORT.md
    if not args.markdown and folder.resolve() != Path(REPORT_FOLDER).resolve():
        args.markdown = str(folder / "REPORT.md")
    markdown = Path(args.markdown) if args.markdown else folder.parent / "REPORT.md"
    if markdown.is_dir():
        raise UsageError(f"cannot write the Markdown report {markdown}: it is a folder")
    writable_folder(markdown.parent, "the Markdown report")
    if markdown.exists() and not os.access(markdown, os.W_OK):
        raise UsageError(f"cannot write the Markdown report {markdown}: permission denied")
    path = main_report(args.output, seeds=args.seeds, quick=args.quick, jobs=args.jobs, markdown=args.markdown)
    print(f"wrote {path}")
    return 0


def cmd_validate(args) -> int:
    from cosim.checks.validate import run_validate

    return run_validate(args)


def cmd_plot_friction(args) -> int:
    from cosim.figures import format_peak_table, plot_friction
    from plant.friction import ROAD_CONDITIONS

    if args.road not in ROAD_CONDITIONS:
        raise UsageError(f"--road {args.road!r} is not known; choose one of {', '.join(ROAD_CONDITIONS)}")
    out = _plot_path(args.output, "plot")
    assert out is not None               # -o has a default
    rows: list = []
    write_atomically(out, lambda tmp: rows.extend(plot_friction(tmp, road=args.road)))
    print(format_peak_table(rows))
    print(f"wrote {out}")
    return 0


# -- sweep (cosim.sweep): a sub-parser (in parser()) and this handler --------------------------------
def cmd_sweep(args) -> int:
    from cosim.sweep.command import main as sweep

    return sweep(args)          # exit codes: cosim/sweep/command.py


def _version() -> str:
    """plant/version.py's version, read without importing ``plant`` (which imports numpy: ~0.5 s that
    every command, ``--help`` included, would wait for)."""
    import ast
    from importlib.util import find_spec

    spec = find_spec("plant")
    source = Path(spec.origin).with_name("version.py") if spec and spec.origin else None
    if source is None or not source.is_file():
        return "unknown"
    for node in ast.parse(source.read_text()).body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", None) == "__version__":
            return str(ast.literal_eval(node.value))
    return "unknown"


class _Parser(argparse.ArgumentParser):
    """The top-level parser: an option a sub-command does not know is refused by that sub-command
    (its usage, not the top level's), and a mistyped option or command gets the close matches."""

    commands: dict[str, argparse.ArgumentParser] = {}

    def parse_args(self, args=None, namespace=None):
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            sub = self.commands.get(getattr(parsed, "command", None) or "", self)
            hints = [close_matches(x.split("=", 1)[0], sub._option_string_actions) for x in extras if x.startswith("-")]
            sub.error(f"unrecognized arguments: {' '.join(extras)}{next((h for h in hints if h), '')}")
        return parsed

    def error(self, message: str):
        if "invalid choice: " in message and self.commands:
            word = message.split("invalid choice: ", 1)[1].split("'")[1]
            message += close_matches(word, self.commands)
        super().error(message)


def parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="abs-cosim",
        description="FMI co-simulation of ABS wheel-slip control on the Inteco two-wheel rig "
                    "(Oniz, Kayacan, Kaynak 2009).")
    ap.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    ap.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    ap.commands = {}

    def add(name, func, help_text):
        p = sub.add_parser(name, help=help_text, description=help_text, epilog=EXAMPLES.get(name),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        ap.commands[name] = p
        # SUPPRESS: without it the sub-command's default (False) overwrites "abs-cosim --debug run ..."
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks on errors")
        p.set_defaults(func=func)
        return p

    p = add("build", cmd_build, "build the FMUs and pack the SSP systems (skips what is up to date)")
    p.add_argument("names", nargs="*", help="FMU names (default: all, and pack every system)")
    p.add_argument("-o", "--output", metavar="DIR",
                   help="output folder: FMUs into DIR/fmus, packed systems into DIR/ssp (default: $ABS_COSIM_BUILD, "
                        "else build); other commands use it with --fmus DIR or ABS_COSIM_BUILD=DIR")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.add_argument("--fmi", choices=("2", "3", "both"), default="2",
                   help="FMI version of the FMUs: 2 (default; DIR/fmus, DIR/ssp), 3 (DIR/fmi3/fmus, DIR/fmi3/ssp) "
                        "or both")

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
    p.add_argument("--fmus", metavar="DIR", help="take the FMUs from DIR (a folder of .fmu files, or the folder of "
                   "'build -o DIR') instead of building them into build/fmus; for an .ssp, the components it lacks")
    p.add_argument("-o", "--output", help="results file, format by suffix: .csv (FMI cross-check CSV, time first, "
                   "columns component.variable), .mat (MATLAB: a struct per component), .parquet; a failed or "
                   "interrupted run writes its rows to OUTPUT.failed.csv / OUTPUT.interrupted.csv instead")
    p.add_argument("--output-interval", type=float, metavar="SECONDS",
                   help="[s] write every row at this interval (a whole number of steps; the last row always)")
    p.add_argument("--signals", action="append", metavar="NAMES",
                   help="write only these signals, comma-separated names or patterns (plant.slip,controller.*); "
                        "'abs-cosim info SYSTEM' lists them")
    p.add_argument("--plot", help="picture of slip, reference, speeds and torque over time, in the format "
                                  "its suffix names (.png, .pdf, .svg, ...)")
    p.add_argument("--fmi", type=int, choices=(2, 3),
                   help="FMI version of a named system's FMUs (default 2; 3 runs the FMI 3.0 variants)")

    p = add("info", cmd_info, "describe a system: components, connections, every parameter with its value, unit, "
            "range and where it is set, and the signals a run records")
    p.add_argument("system", nargs="?", help="system name (default gsmc-constant) or a .ssp/.ssd path")
    p.add_argument("--fmus", metavar="DIR", help="take the FMUs from DIR, as run does")
    p.add_argument("--param", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="show the values as run --param would set them (repeatable)")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")

    p = add("export", cmd_export, "export a system as one co-simulation FMU (fmpy container FMU)")
    p.add_argument("system", nargs="?", help="system name (default gsmc-constant) or a .ssp/.ssd path")
    p.add_argument("-o", "--output", default="closed_loop.fmu", help="FMU file (default closed_loop.fmu)")
    p.add_argument("--stop-time", type=float, default=2.6,
                   help="[s] stop time of the FMU's default experiment (default 2.6: every system stops before)")
    p.add_argument("--fmus", metavar="DIR", help="take the FMUs from DIR, as run does")

    p = add("validate", cmd_validate, "validate FMUs (fmpy) and SSP systems (SSP 1.0 schema and wiring); "
            "exit code = number of problems")
    p.add_argument("paths", nargs="*", help=".fmu, .ssp, .ssd or SSP folder (default: build/fmus/*.fmu and "
                   "ssp/*); with --engine: system names or .ssp paths")
    p.add_argument("--engine", choices=("libcosim",), help="also run the systems in a second engine and compare "
                   "every recorded signal with our Jacobi master (needs libcosimpy: pip install 'abs-cosim[test]')")
    p.add_argument("--stop-time", type=float, help="[s] with --engine: stop time (default: run to standstill)")

    p = add("check", cmd_check, "compare FMU and system outputs with stored references (fmi-cross-check "
            "layout); exit 0 all match, 1 a mismatch, 2 a usage error")
    p.add_argument("references", help="reference folder (e.g. tests/data/crosscheck; see docs/CROSSCHECK.md)")
    p.add_argument("--fmus", metavar="DIR", help="the FMUs to check (default: $ABS_COSIM_BUILD/fmus, else "
                   "build/fmus; built there first if needed)")
    p.add_argument("--ssp", metavar="DIR", help="read the systems from DIR/<system>.ssp (default: the "
                   "repository's systems with the FMUs of --fmus)")
    p.add_argument("--case", action="append", metavar="NAME", help="check only this case (repeatable)")
    p.add_argument("--junit", metavar="FILE", help="also write the results as JUnit XML (what CI servers show)")
    p.add_argument("--plots", metavar="DIR", help="folder for a picture of each failing signal: reference, "
                   "result, tolerance band (default: beside --junit, else check-failures/)")
    p.add_argument("--update", action="store_true", help="write new references from these FMUs instead of "
                   "checking (review the diff before committing it)")

    p = add("report", cmd_report, "regenerate the paper's figures, the metrics over noise seeds, the claims "
            "measured and docs/REPORT.md, from the FMUs through the master")
    p.add_argument("-o", "--output", default=REPORT_FOLDER, help="folder of the figures and tables (default docs/report)")
    p.add_argument("--seeds", type=int, default=20, help="noise seeds per controller and reference (>= 2; default 20)")
    p.add_argument("--quick", action="store_true", help="reduced H x n grid, fewer spread seeds, no wet/ice probes")
    p.add_argument("--jobs", type=int, help="worker processes (default: the number of CPUs)")
    p.add_argument("--markdown", help="path of the Markdown report (default: OUTPUT/REPORT.md; docs/REPORT.md for docs/report)")

    p = add("sweep", cmd_sweep, "run a scenario sweep or Monte Carlo (TOML spec) on Dask into a Parquet "
            "dataset; resumes what is stored")
    p.add_argument("spec", nargs="?", help="the sweep spec (TOML), see examples/")
    p.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="results folder, a path or an fsspec URL (Parquet parts in DIR/runs)")
    p.add_argument("--workers", type=int, help="local worker processes (default: the number of CPUs)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default: $DASK_SCHEDULER_ADDRESS, else a local cluster)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--retry-failed", action="store_true",
                   help="also redo the runs stored as failed by the model (those lost to the infrastructure are "
                        "always redone)")
    p.add_argument("--workers-write", action="store_true",
                   help="each worker stores its own rows and series in DIR (a path or URL every worker reaches: a "
                        "shared file system, s3://...); the client only merges small parts")
    p.add_argument("--summary", action="store_true",
                   help="do not run: draw the maps and distributions of the results in DIR (PNG)")

    p = add("plot-friction", cmd_plot_friction,
            "draw the Inteco friction curve and the LuGre family of the paper's Fig. 3; print the peaks")
    p.add_argument("-o", "--output", default="friction.png",
                   help="picture file, in the format its suffix names (default: friction.png)")
    p.add_argument("--road", default="dry", help="road condition of the LuGre family: dry, wet, snow, ice")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = None
    try:
        from cosim.interrupts import install_command_line_handlers, received

        install_command_line_handlers()     # SIGINT/SIGTERM: clean-up blocks run, exit code 130/143
        if received() is not None:          # one came while the interpreter was starting: stop here
            raise KeyboardInterrupt
        ap = parser()
        args = ap.parse_args(argv)
        if not getattr(args, "func", None):
            ap.print_help()
            return 2
        return _run_command(args)
    except BrokenPipeError:              # "abs-cosim run | head -1": the reader has gone, nothing to say
        _silence_stdout()
        return 0
    except KeyboardInterrupt as stop:    # Ctrl-C, or SIGTERM (cosim.interrupts.Interrupted)
        from cosim.interrupts import received

        print("abs-cosim: interrupted", file=sys.stderr)
        return getattr(stop, "exit_code", None) or 128 + (received() or 2)
    except Exception as error:  # one line for the user; the traceback as well with --debug
        from cosim.interrupts import received

        signum = received()
        if signum is not None:           # an interrupt that C code (an import) turned into another error
            print("abs-cosim: interrupted", file=sys.stderr)
            return 128 + signum
        if getattr(args, "debug", False):
            import traceback

            traceback.print_exc()        # and the same exit code as without --debug
        print(f"abs-cosim: {_error_prefix(error)}: {_error_text(error)}", file=sys.stderr)
        return 2


def _run_command(args) -> int:
    """The command, with every temporary file it (or a library, or a worker process) makes inside one
    folder that is removed when it ends, however it ends (cosim.files)."""
    from cosim.files import temporary_files_in, temporary_folder
    from cosim.interrupts import swallowed

    with temporary_folder("command") as scratch, temporary_files_in(scratch):
        code = args.func(args)
    signum = swallowed()
    if signum is not None:          # a signal Python ignored where it landed: still an interrupt
        print("abs-cosim: interrupted", file=sys.stderr)
        return 128 + signum
    return code


def _error_prefix(error: Exception) -> str:
    from cosim.archives import ArchiveError
    from cosim.build import BuildError
    from cosim.master import ConfigurationError
    from cosim.ssp import SspError

    known = (UsageError, BuildError, ConfigurationError, SspError, ArchiveError, ValueError, FileNotFoundError,
             PermissionError, KeyError)
    return "error" if isinstance(error, known) else f"error ({type(error).__name__})"


def _error_text(error: Exception) -> str:
    text = str(error).strip("'\"") if isinstance(error, KeyError) else str(error)
    return one_line(text) or type(error).__name__


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that flushing it at exit does not raise BrokenPipeError again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def entry() -> None:
    """The console script: :func:`main`, then leave without pythonfmu's exit-time abort once an FMU may
    have been loaded (fmpy imported: by the master or by fmpy's own simulate_fmu); a command that never
    imported fmpy, such as ``--help``, just exits."""
    code = main()
    if "fmpy" in sys.modules:
        from cosim.slave import exit_process

        exit_process(code, hard=True)
    sys.exit(code)


if __name__ == "__main__":
    entry()

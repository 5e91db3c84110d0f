"""Run an FMU the way an external fixed-step host does, and compare two result CSVs column by column.

Three commands, for checking the FMUs in other FMI hosts (hosts/fmusim, hosts/omsimulator):

``simulate FMU --input IN.csv --stop-time T --step H -o OUT.csv``
    Co-simulates one FMU through :class:`cosim.slave.FmuSlave` (fmpy) with the calling sequence of
    fmusim (the Modelica Reference-FMUs' host) for an FMI 2.0 co-simulation FMU with
    ``--output-interval H``: fmi2SetupExperiment (no stop time), fmi2EnterInitializationMode, the
    inputs at the start time, fmi2ExitInitializationMode, a row at the start time; then, while the
    time is below the stop time (within fmusim's closeness of 1e-5), the inputs at the step's start,
    fmi2DoStep, a row. The communication points are ``start + k * H`` (not summed), the last step
    is shortened to end at the stop time. Continuous inputs are interpolated linearly between the
    rows of the input CSV at each step's start (held after its last row), as fmusim does. Every
    output is written with ``repr`` (round-trip exact).

``columns IN.csv NEW=OLD ... -o OUT.csv``
    Picks and renames columns (``time`` first, always kept), e.g. to turn a closed-loop result into
    the input file of one controller.

``compare A B [--digits N] [--tolerance X] [--strip-prefix P] [--common-times] [COLUMN ...]``
    A and B are CSV files (first column ``time``) or MAT v4 result files (``.mat``, the Modelica
    trajectory layout OMSimulator writes, full double precision; its CSV has 12 digits). Rows are
    matched on time (to 1e-9 s; of several rows at one time the last counts: OMSimulator writes
    each communication point twice). Prints the largest absolute difference of every common column
    (or of the named ones); exits 1 when one exceeds ``--tolerance`` (without it: report only).
    ``--digits N`` rounds both sides to N significant digits first (fmusim prints doubles with 16
    digits, which does not round-trip); ``--strip-prefix`` removes e.g. OMSimulator's
    ``model.system.`` from the names; ``--common-times`` compares only the times present in both
    (a run that ends when the car stops against one that runs to the stop time); without it the
    times must be the same.

Values are read as floats; Booleans are 0/1 (``True``/``False`` are accepted).
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path
from typing import Sequence

#: fmusim's FMIIsClose: |a - b| <= 1e-5 or relatively within 1e-5.
CLOSE = 1e-5
#: rows of two files are the same instant when their times differ by at most this [s].
TIME_MATCH = 1e-9


class CsvError(ValueError):
    """A CSV file that cannot be used (the message names the file and the problem)."""


def read_csv(path: str | Path) -> tuple[list[str], list[list[float]]]:
    """Header and rows of a CSV file whose first column is ``time``; every cell as a float."""
    path = Path(path)
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as error:
        raise CsvError(f"{path}: cannot be read ({error.strerror})") from None
    if not rows or not rows[0]:
        raise CsvError(f"{path}: empty file (a header line starting with 'time' is needed)")
    header = [name.strip() for name in rows[0]]
    if header[0] != "time":
        raise CsvError(f"{path}: the first column is {header[0]!r}, expected 'time'")
    if len(set(header)) != len(header):
        raise CsvError(f"{path}: duplicate column names in the header")
    data = []
    for number, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise CsvError(f"{path}, line {number}: {len(row)} values, the header has {len(header)}")
        try:
            data.append([_number(cell) for cell in row])
        except ValueError:
            raise CsvError(f"{path}, line {number}: a value is not a number: {row}") from None
    if not data:
        raise CsvError(f"{path}: no data rows")
    times = [r[0] for r in data]
    if any(not math.isfinite(t) for t in times) or any(b < a for a, b in zip(times, times[1:])):
        raise CsvError(f"{path}: the times must be finite and non-decreasing")
    return header, data


def _number(cell: str) -> float:
    text = cell.strip()
    if text in ("True", "true"):
        return 1.0
    if text in ("False", "false"):
        return 0.0
    return float(text)


def write_csv(path: str | Path, header: Sequence[str], rows: Sequence[Sequence[float]]) -> None:
    """Write ``rows`` under ``header`` with every value as ``repr`` (round-trip exact)."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(header)
        for row in rows:
            writer.writerow([repr(float(v)) if not isinstance(v, bool) else int(v) for v in row])


def is_close(a: float, b: float) -> bool:
    """fmusim's test for "the same time"."""
    if not (math.isfinite(a) and math.isfinite(b)):
        return False
    return abs(a - b) <= CLOSE or abs(a - b) <= CLOSE * max(abs(a), abs(b))


def interpolate(times: Sequence[float], values: Sequence[float], time: float) -> float:
    """The value of a continuous input at ``time``, as fmusim computes it (linear between rows,
    extrapolated before the first interval, held after the last row)."""
    row = 0
    while row < len(times) - 1 and not times[row + 1] > time:
        row += 1
    if row >= len(times) - 1:
        return values[row]
    t0, t1, x0, x1 = times[row], times[row + 1], values[row], values[row + 1]
    return x0 + (time - t0) * (x1 - x0) / (t1 - t0)


def simulate(fmu: str | Path, input_csv: str | Path | None, stop_time: float, step: float,
             start_time: float = 0.0, start_values: dict[str, str] | None = None
             ) -> tuple[list[str], list[list[float]]]:
    """Header and rows (time, then every output in model-description order) of one run;
    ``start_values`` (name -> value, converted to the variable's type) are set before
    fmi2SetupExperiment, as fmusim's ``--start-value``."""
    from cosim.slave import FmuSlave

    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"step = {step!r}: must be a finite number > 0")
    if not (math.isfinite(stop_time) and stop_time > start_time):
        raise ValueError(f"stop time = {stop_time!r}: must be a finite number > the start time {start_time!r}")
    with FmuSlave(fmu, "instance1") as slave:
        inputs: dict[str, list[float]] = {}
        times: list[float] = []
        if input_csv is not None:
            header, data = read_csv(input_csv)
            times = [r[0] for r in data]
            for j, name in enumerate(header[1:], start=1):
                var = slave.variables.get(name)
                if var is None:                  # fmusim: "Variable ... not found."
                    raise ValueError(f"{input_csv}: column {name!r} is no variable of {Path(fmu).name}; "
                                     f"inputs: {', '.join(slave.names('input'))}")
                if var.causality != "input" or var.type != "Real" or var.variability != "continuous":
                    raise ValueError(f"{input_csv}: column {name!r} is a {var.variability} {var.type} "
                                     f"{var.causality}; only continuous Real inputs are supported")
                inputs[name] = [r[j] for r in data]
        outputs = slave.names("output")

        def apply(time: float) -> None:
            if inputs:
                slave.set_values({n: interpolate(times, v, time) for n, v in inputs.items()})

        def sample(time: float) -> list[float]:
            values = slave.get_values(outputs)
            return [time] + [float(values[n]) for n in outputs]

        slave.set_values(start_values or {})
        slave.setup(start_time, None)
        slave.enter_initialization()
        apply(start_time)
        slave.exit_initialization()
        rows = [sample(start_time)]
        time, n = start_time, 0
        while not (time > stop_time or is_close(time, stop_time)):
            regular = start_time + (n + 1) * step
            target = stop_time if regular > stop_time and not is_close(regular, stop_time) else regular
            apply(time)
            slave.do_step(time, target - time)
            time = target
            if is_close(time, regular):
                n += 1
            rows.append(sample(time))
    return ["time"] + outputs, rows


def pick_columns(header: Sequence[str], rows: Sequence[Sequence[float]],
                 mapping: Sequence[tuple[str, str]]) -> tuple[list[str], list[list[float]]]:
    """``time`` and the columns ``old`` renamed to ``new`` for each (new, old) of ``mapping``."""
    index = {name: j for j, name in enumerate(header)}
    missing = [old for _, old in mapping if old not in index]
    if missing:
        raise CsvError(f"no column {', '.join(map(repr, missing))}; columns: {', '.join(header)}")
    picked = [index[old] for _, old in mapping]
    return ["time"] + [new for new, _ in mapping], [[r[0]] + [r[j] for j in picked] for r in rows]


def significant(value: float, digits: int) -> float:
    """``value`` rounded to ``digits`` significant decimal digits (as printf's %.{digits}g)."""
    return float(f"{value:.{digits}g}")


def read_mat(path: str | Path) -> tuple[list[str], list[list[float]]]:
    """Header and rows of a MAT v4 result file in the Modelica trajectory layout ("Atrajectory",
    as written by OMSimulator and Dymola): names, dataInfo, data_1 (constants), data_2 (over time)."""
    import numpy as np
    from scipy.io import loadmat

    path = Path(path)
    try:
        mat = loadmat(str(path), chars_as_strings=False)
    except (OSError, ValueError) as error:
        raise CsvError(f"{path}: not a readable MAT v4 file ({error})") from None
    if not {"name", "dataInfo", "data_2"} <= set(mat):
        raise CsvError(f"{path}: not a Modelica trajectory result (needs name, dataInfo, data_2)")
    aclass = ["".join(row).strip() for row in mat.get("Aclass", [])]
    transposed = len(aclass) > 3 and aclass[3] == "binTrans"
    chars = np.asarray(mat["name"])
    names = ["".join(row).rstrip("\x00 ") for row in (chars.T if transposed else chars)]
    info = mat["dataInfo"] if transposed else mat["dataInfo"].T
    data_1 = mat["data_1"] if transposed else mat["data_1"].T
    data_2 = mat["data_2"] if transposed else mat["data_2"].T
    ntimes = data_2.shape[1]
    columns: dict[str, np.ndarray] = {}
    for j, name in enumerate(names):
        table, column = int(info[0, j]), int(info[1, j])
        if table == 0 or name == "time":
            continue
        source = data_2 if table == 2 else data_1
        values = source[abs(column) - 1]
        if table == 1:
            values = np.full(ntimes, values[0])
        columns[name] = -values if column < 0 else values
    times = data_2[0]
    header = ["time"] + list(columns)
    rows = [[float(times[k])] + [float(v[k]) for v in columns.values()] for k in range(ntimes)]
    return header, rows


def read_result(path: str | Path) -> tuple[list[str], list[list[float]]]:
    """A result file: ``.mat`` as :func:`read_mat`, anything else as CSV."""
    return read_mat(path) if str(path).lower().endswith(".mat") else read_csv(path)


def strip_prefix(table: tuple[list[str], list[list[float]]], prefix: str) -> tuple[list[str], list[list[float]]]:
    """The table with ``prefix`` removed from the start of every column name that has it."""
    header, rows = table
    return [n[len(prefix):] if prefix and n.startswith(prefix) else n for n in header], rows


def _by_time(rows: Sequence[Sequence[float]]) -> dict[int, Sequence[float]]:
    """Rows keyed by time in units of TIME_MATCH; of several rows at one time the last is kept
    (OMSimulator writes each communication point twice: before and after it updates the inputs)."""
    return {round(r[0] / TIME_MATCH): r for r in rows}


def compare(a: tuple[list[str], list[list[float]]], b: tuple[list[str], list[list[float]]],
            columns: Sequence[str] | None = None, digits: int | None = None,
            common_times: bool = False) -> tuple[dict[str, float], int]:
    """Largest |a - b| of each column common to both (or of ``columns``) and the number of rows
    compared. Rows are matched on time (to 1e-9 s, the last of equal times); the files must have
    the same times unless ``common_times``, then only the times present in both are compared."""
    (ha, ra), (hb, rb) = a, b
    ta, tb = _by_time(ra), _by_time(rb)
    if common_times:
        keys = sorted(set(ta) & set(tb))
        if not keys:
            raise CsvError("the files have no time in common")
    else:
        if set(ta) != set(tb):
            only = sorted(set(ta) ^ set(tb))
            raise CsvError(f"the files have different times ({len(only)} differ, first at "
                           f"{only[0] * TIME_MATCH:.9g} s); use --common-times to compare the shared ones")
        keys = sorted(ta)
    ia = {n: j for j, n in enumerate(ha)}
    ib = {n: j for j, n in enumerate(hb)}
    names = list(columns) if columns else [n for n in ha[1:] if n in ib]
    missing = [n for n in names if n not in ia or n not in ib]
    if missing:
        raise CsvError(f"column(s) {', '.join(map(repr, missing))} not in both files")
    if not names:
        raise CsvError("the files have no column in common besides time")
    result = {}
    for name in names:
        ja, jb = ia[name], ib[name]
        worst = 0.0
        for key in keys:
            u, v = ta[key][ja], tb[key][jb]
            if digits is not None:
                u, v = significant(u, digits), significant(v, digits)
            if math.isnan(u) or math.isnan(v):
                if not (math.isnan(u) and math.isnan(v)):
                    worst = math.inf
                continue
            worst = max(worst, abs(u - v))
        result[name] = worst
    return result, len(keys)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="compare_csv.py", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    s = sub.add_parser("simulate", help="run one FMU with an input CSV, fmusim's calling sequence")
    s.add_argument("fmu")
    s.add_argument("--input", help="input CSV (time, then input names)")
    s.add_argument("--stop-time", type=float, required=True)
    s.add_argument("--step", type=float, default=1e-3)
    s.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a start value, set before fmi2SetupExperiment as fmusim's --start-value (repeatable)")
    s.add_argument("-o", "--output", required=True)
    c = sub.add_parser("columns", help="pick and rename columns: NEW=OLD ...")
    c.add_argument("csv")
    c.add_argument("mapping", nargs="+")
    c.add_argument("-o", "--output", required=True)
    m = sub.add_parser("compare", help="largest difference per column")
    m.add_argument("a")
    m.add_argument("b")
    m.add_argument("columns", nargs="*")
    m.add_argument("--digits", type=int, help="round both sides to this many significant digits (1..17)")
    m.add_argument("--tolerance", type=float, default=None, help="exit 1 if a difference exceeds this")
    m.add_argument("--strip-prefix", default="", help="remove this prefix from the column names of both files")
    m.add_argument("--common-times", action="store_true", help="compare only the times present in both files")
    args = parser.parse_args(argv)
    try:
        if args.command == "simulate":
            starts = {}
            for item in args.set:
                name, sep, value = item.partition("=")
                if not sep or not name:
                    raise CsvError(f"--set {item!r}: expected NAME=VALUE")
                starts[name] = value
            header, rows = simulate(args.fmu, args.input, args.stop_time, args.step, start_values=starts)
            write_csv(args.output, header, rows)
            print(f"{args.output}: {len(rows)} rows, {len(header) - 1} outputs")
        elif args.command == "columns":
            pairs = []
            for item in args.mapping:
                new, sep, old = item.partition("=")
                if not sep or not new or not old:
                    raise CsvError(f"mapping {item!r}: expected NEW=OLD")
                pairs.append((new, old))
            header, rows = pick_columns(*read_csv(args.csv), pairs)
            write_csv(args.output, header, rows)
        else:
            if args.digits is not None and not 1 <= args.digits <= 17:
                raise ValueError(f"--digits {args.digits}: must be 1..17")
            if args.tolerance is not None and not args.tolerance >= 0:
                raise ValueError(f"--tolerance {args.tolerance}: must be >= 0")
            a = strip_prefix(read_result(args.a), args.strip_prefix)
            b = strip_prefix(read_result(args.b), args.strip_prefix)
            diffs, n = compare(a, b, args.columns, args.digits, args.common_times)
            print(f"{n} rows compared")
            for name, value in diffs.items():
                print(f"{name:28s} {value:.3g}")
            worst = max(diffs.values())
            print(f"{'max':28s} {worst:.3g}")
            if args.tolerance is not None and worst > args.tolerance:
                print(f"difference {worst:.3g} exceeds the tolerance {args.tolerance:.3g}", file=sys.stderr)
                return 1
    except (CsvError, ValueError, FileNotFoundError, KeyError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    code = main()
    if "cosim.slave" in sys.modules:
        from cosim.slave import exit_process

        exit_process(code)
    sys.exit(code)

"""The ``abs-cosim`` command line end to end, each call in its own interpreter.

Every call is ``python -m cosim.cli ...`` with the repository root as the working directory (the CLI
builds into build/ relative to it) and on PYTHONPATH. Expected behaviour: the issue's CLI section and
cosim/cli.py's docstring - exit 0 on success, 2 on a usage or input error (one line on stderr, no
traceback unless --debug), 1 for a simulation that failed after it started (its rows written);
``validate`` exits with the number of problems. Numbers: the result CSV has one row per communication
point (steps + 1); a higher initial speed brakes over a longer distance.
"""
import csv
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from cosim import metrics
from cosim import registry

ROOT = Path(__file__).resolve().parents[2]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module", autouse=True)
def built(fmus):
    """The FMUs are up to date before any CLI call (so no call spends its time building)."""
    return fmus


def stopping_distance(stdout: str) -> float:
    line = next(line for line in stdout.splitlines() if line.startswith("stopping distance [m]"))
    return float(line.split()[-1])


def steps(stdout: str) -> int:
    return int(re.search(r"(\d+) steps, stopped by plant\.stopped", stdout).group(1))


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def assert_ok(p):
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr


@pytest.fixture(scope="module")
def default_run(cli):
    p = cli("run")
    assert_ok(p)
    return p


# -- run ----------------------------------------------------------------------------------------
def test_run_default_is_gsmc_constant_and_prints_the_metrics_table(default_run):
    out = default_run.stdout
    assert out.startswith(f"{registry.DEFAULT_SYSTEM}: jacobi, step 1 ms")
    for label, unit, _ in metrics.COLUMNS.values():
        assert f"{label} [{unit}]" in out
    assert 10.0 < stopping_distance(out) < 40.0
    assert default_run.stderr == ""


def test_run_writes_the_results_csv(cli, tmp_path, default_run):
    out = tmp_path / "out.csv"
    p = cli("run", "-o", out)
    assert_ok(p)
    header, values = read_csv(out)
    assert header[0] == "time"
    assert out.read_text().startswith('"time",')
    assert {"plant.slip", "plant.vehicle_speed", "reference.slip_ref", "controller.brake_torque",
            "plant.stopped"} <= set(header)
    n = steps(p.stdout)
    assert len(values) == n + 1
    assert np.allclose(values[:, 0], np.arange(n + 1) * 1e-3, rtol=0, atol=1e-15)
    assert values[-1, header.index("plant.stopped")] == 1.0
    # the same run as without -o: the table's stopping distance is the CSV's last distance
    assert stopping_distance(p.stdout) == stopping_distance(default_run.stdout)
    assert f"{values[-1, header.index('plant.distance')]:.3f}" == f"{stopping_distance(p.stdout):.3f}"
    assert sorted(os.listdir(tmp_path)) == ["out.csv"], "no temporary file left behind"


def test_run_plot_writes_a_png(cli, tmp_path):
    png = tmp_path / "slip.png"
    p = cli("run", "--plot", png)
    assert_ok(p)
    data = png.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and len(data) > 10_000
    assert sorted(os.listdir(tmp_path)) == ["slip.png"]


def test_run_param_changes_the_result(cli, tmp_path, default_run):
    out = tmp_path / "quiet.csv"
    p = cli("run", "--param", "plant.noise_power=0", "--param", "controller.H=5", "-o", out)
    assert_ok(p)
    assert p.stdout.split("\n", 1)[1] != default_run.stdout.split("\n", 1)[1], "same metrics as the default"
    header, values = read_csv(out)
    # noise_power = 0 reached the plant: the measured slip is the true slip
    assert np.array_equal(values[:, header.index("plant.slip_measured")], values[:, header.index("plant.slip")])


def test_run_controller_and_reference_pick_the_named_system(cli):
    p = cli("run", "--controller", "pid", "--reference", "velocity")
    assert_ok(p)
    assert p.stdout.startswith("pid-velocity: jacobi")
    assert 10.0 < stopping_distance(p.stdout) < 40.0


def test_run_v0_50_stops_shorter_than_from_70(cli, default_run):
    p = cli("run", "--v0", 50)
    assert_ok(p)
    assert 0 < stopping_distance(p.stdout) < stopping_distance(default_run.stdout)


def test_run_from_an_ssp_path_with_gauss_seidel(cli):
    assert_ok(cli("build"))      # the packed .ssp is a build product: make it, do not assume it
    p = cli("run", "build/ssp/smc-velocity.ssp", "--algorithm", "gauss-seidel")
    assert_ok(p)
    assert p.stdout.startswith("smc-velocity: gauss-seidel")


def test_failure_after_the_start_writes_the_rows_beside_the_output_and_exits_1(cli, tmp_path):
    """Ts = 2 ms: the controller FMU holds over the first 1 ms step (shorter than a sample, as a last
    step would be: fmus/abs_cosim_fmi.py) and refuses the second; the rows of t = 0 and 1 ms go to
    out.failed.csv, and the previous out.csv is left as it was."""
    out = tmp_path / "out.csv"
    out.write_text("previous results\n")
    p = cli("run", "--param", "controller.Ts=0.002", "-o", out)
    assert p.returncode == 1
    assert "Traceback" not in p.stderr
    line, = p.stderr.strip().splitlines()
    assert "controller" in line and "fmi2Discard" in line and "t = 0.001 s" in line and "Ts = 0.002 s" in line
    assert out.read_text() == "previous results\n"
    assert f"wrote {tmp_path / 'out.failed.csv'} (2 rows" in p.stdout
    header, values = read_csv(tmp_path / "out.failed.csv")
    assert header[0] == "time" and values.shape[0] == 2


# -- validate -----------------------------------------------------------------------------------
def test_validate_an_fmu_and_an_ssd(cli, fmus):
    p = cli("validate", str(fmus["AbsRig"]), "ssp/gsmc-constant/SystemStructure.ssd")
    assert_ok(p)
    assert "0 problem(s) in 2 file(s)" in p.stdout


def broken_system(tmp_path: Path, name: str, *edits: tuple[str, str]) -> Path:
    """A copy of ssp/gsmc-constant in tmp_path with textual edits of its SSD; returns the SSD."""
    folder = tmp_path / name
    shutil.copytree(ROOT / "ssp" / registry.DEFAULT_SYSTEM, folder)
    ssd = folder / "SystemStructure.ssd"
    text = ssd.read_text()
    for old, new in edits:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    ssd.write_text(text)
    return ssd


FIRST = 'startConnector="slip_measured" endElement="controller" endConnector="slip"'
#: name -> SSD edits; each makes one connection wrong
WIRING = {
    "no-variable": [(FIRST, 'startConnector="slip_measured" endElement="controller" endConnector="nonexistent"')],
    "causality": [(FIRST, 'startConnector="brake_torque" endElement="controller" endConnector="slip"')],
    "type": [(FIRST, 'startConnector="stopped" endElement="controller" endConnector="slip"')],
    "missing-fmu": [('source="resources/GraySmcController.fmu"', 'source="resources/Missing.fmu"')],
}


def test_validate_counts_the_problems_of_a_broken_ssd(cli, tmp_path):
    """Two wrong connections (a variable that does not exist, a Boolean into a Real) -> exit 2."""
    ssd = broken_system(tmp_path, "two", WIRING["no-variable"][0],
                        ('startConnector="omega1_measured"', 'startConnector="stopped"'))
    p = cli("validate", ssd)
    assert p.returncode == 2, p.stdout
    assert "2 problem(s) in 1 file(s)" in p.stdout
    assert "controller has no variable 'nonexistent'" in p.stdout
    assert "type mismatch, Boolean output to Real input" in p.stdout
    assert "Traceback" not in p.stderr


def test_validate_reports_a_schema_problem(cli, tmp_path):
    ssd = broken_system(tmp_path, "schema", ("<ssd:Elements>", "<ssd:Elements><ssd:Bogus />"))
    good = ROOT / "build" / "fmus" / "AbsRig.fmu"
    p = cli("validate", ssd, good)
    listed = [line for line in p.stdout.splitlines() if line.startswith("  ")]
    assert p.returncode == len(listed) > 0
    assert "Bogus" in listed[0]
    assert f"ok: {good}" in p.stdout


# -- bad input ----------------------------------------------------------------------------------
#: name -> (arguments, or an SSD edit name from WIRING; texts the one-line error must contain)
BAD = {
    "unknown system": (["run", "nosuch"], ["unknown system 'nosuch'"]),
    "unknown controller": (["run", "--controller", "foo"], ["unknown controller 'foo'"]),
    "unknown reference": (["run", "--reference", "bar"], ["unknown reference 'bar'"]),
    "missing system file": (["run", "nowhere/x.ssp"], ["nowhere/x.ssp"]),
    "missing FMU": ("missing-fmu", ["'controller'", "Missing.fmu", "not found"]),
    "variable that does not exist": ("no-variable", ["controller.nonexistent", "no variable 'nonexistent'"]),
    "causality mismatch": ("causality", ["plant.brake_torque", "not an output"]),
    "type mismatch": ("type", ["plant.stopped -> controller.slip", "type mismatch", "Boolean", "Real"]),
    "step 0": (["run", "--step", "0"], ["--step", "> 0"]),
    "step -1": (["run", "--step", "-1"], ["--step", "> 0"]),
    "stop <= start": (["run", "--stop-time", "0"], ["--stop-time 0.0", "> 0 s"]),
    "unknown parameter": (["run", "--param", "plant.nonexistent=1"], ["plant has no variable 'nonexistent'"]),
    # fmi2Integer is 32-bit: these used to wrap modulo 2**32 (seed 0's results, H = 10) and exit 0
    "seed beyond 32 bits": (["run", "--seed", "4294967296"],
                            ["plant.seed = 4294967296", "out of range", "[-2147483648, 2147483647]"]),
    "integer parameter beyond 32 bits": (["run", "--param", "controller.H=4294967306"],
                                         ["controller.H = '4294967306'", "out of range", "32-bit"]),
    "unknown component": (["run", "--param", "brakes.H=1"], ["no component 'brakes'"]),
    "unparsable value": (["run", "--param", "plant.v0=fast"], ["plant.v0", "'fast'", "Real"]),
    "value out of range": (["run", "--param", "plant.v0=200"], ["v0 = 200.0 is out of range"]),
    "v0 out of range": (["run", "--v0", "-5"], ["--v0"]),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_one_line_no_traceback_nothing_written(cli, tmp_path, case):
    args, expected = BAD[case]
    if isinstance(args, str):
        args = ["run", broken_system(tmp_path, "system", *WIRING[args])]
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    out, png = tmp_path / "out.csv", tmp_path / "out.png"
    p = cli(*args, "-o", out, "--plot", png)
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("abs-cosim: ")
    for text in expected:
        assert text in lines[0], (text, lines[0])
    assert not out.exists() and not png.exists()
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before, "files left behind"


def test_unwritable_output_path_is_refused_before_running(cli):
    p = cli("run", "-o", "/nonexistent_dir/x.csv")
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    line, = p.stderr.strip().splitlines()
    assert "/nonexistent_dir/x.csv" in line and "does not exist" in line
    assert p.stdout == "", "refused before any simulation"
    assert not Path("/nonexistent_dir").exists()


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_shows_the_traceback(cli, where):
    args = ["--debug", "run", "nosuch"] if where == "before" else ["run", "nosuch", "--debug"]
    p = cli(*args)
    assert p.returncode != 0
    assert "Traceback (most recent call last)" in p.stderr
    assert "UsageError: unknown system 'nosuch'" in p.stderr


# -- help ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["build", "run", "validate", "export", "report", "plot-friction"])
def test_every_command_help_has_examples(cli, command):
    p = cli(command, "--help")
    assert_ok(p)
    assert "examples:" in p.stdout
    assert f"abs-cosim {command}" in p.stdout.split("examples:", 1)[1]


def test_top_level_help_lists_the_commands(cli):
    p = cli("--help")
    assert_ok(p)
    for command in ("build", "run", "validate", "export", "report", "plot-friction"):
        assert command in p.stdout


def test_plot_friction_writes_the_png_and_prints_the_peak_table(cli, tmp_path):
    """The friction picture: the Inteco peak (docs/MODEL.md, "Friction": 0.1875, 0.3954) and the LuGre rows of Fig. 3."""
    out = tmp_path / "friction.png"
    p = cli("plot-friction", "-o", out)
    assert_ok(p)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    assert "0.1875" in p.stdout and "0.3954" in p.stdout
    assert sum(line.startswith("lugre-dry") for line in p.stdout.splitlines()) == 9   # 6, 9, ..., 30 m/s
    assert sorted(q.name for q in tmp_path.iterdir()) == ["friction.png"], "no temporary file left"
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask, "the file follows the umask, not mkstemp's 0600"


# -- first contact (issue: a fresh folder, the README's commands) ---------------------------------------
@pytest.mark.parametrize("args, words", [
    (["run", "--param", "plant.noise_power"], ["--param 'plant.noise_power'", "component.variable=value"]),
    (["run", "--param", "=3"], ["--param '=3'"]),
    (["run", "-o", "{tmp}/out.xlsx"], ["out.xlsx", ".xlsx names no result format", ".mat"]),
    (["run", "--plot", "{tmp}/x.bmpx"], ["x.bmpx"]),
    (["run", "--output-interval", "0"], ["--output-interval 0.0", "> 0 s"]),
    (["run", "--signals", ","], ["--signals"]),
    (["run", "--stop-time", "-1"], ["--stop-time -1.0"]),
    (["run", "--stop-time", "1e-9"], ["--stop-time", "less than one communication step of 0.001 s"]),
    (["run", "--step", "0.0007"], ["--step", "not a whole number of communication steps of 0.0007 s"]),
    (["run", "--output-interval", "0.0015"], ["--output-interval 0.0015 s is not a whole number"]),
    (["run", "--fmus", "{tmp}/nowhere"], ["--fmus", "nowhere", "no such folder"]),
    (["run", "--controller", "pid", "gsmc-constant"], ["--controller pid contradicts the system gsmc-constant"]),
    (["run", "--reference", "velocity", "pid-constant"], ["--reference velocity contradicts", "pid-velocity"]),
    (["run", "gsmc-constnt"], ["unknown system 'gsmc-constnt'", "did you mean gsmc-constant"]),
    (["info", "nosuch"], ["unknown system 'nosuch'"]),
    (["check", "{tmp}/no-refs"], ["reference folder", "no-refs", "--update"]),
])
def test_every_argument_is_checked_before_any_work(cli, tmp_path, args, words):
    """In a fresh folder (no build/): the argument error comes at once, and nothing is built."""
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    p = cli(*args, cwd=tmp_path)
    assert p.returncode == 2, (p.stdout, p.stderr)
    line, = p.stderr.strip().splitlines()
    for word in words:
        assert word in line, (word, line)
    assert not (tmp_path / "build").exists(), "the FMUs were built before the argument was refused"
    assert p.stdout == ""


def test_the_first_run_in_a_fresh_folder_says_that_it_builds_the_fmus(cli, tmp_path):
    p = cli("run", "--stop-time", "0.01", cwd=tmp_path, env={"ABS_COSIM_BUILD": str(tmp_path / "b")})
    assert p.returncode == 0, p.stderr
    first = p.stderr.splitlines()[0]
    assert first.startswith(f"abs-cosim: building {len(registry.FMU_NAMES)} FMU(s) into {tmp_path / 'b' / 'fmus'}") and "10-20 s" in first
    assert all(f"built: {tmp_path / 'b' / 'fmus'}" in p.stderr for _ in range(1))
    assert p.stdout.startswith("gsmc-constant: jacobi"), "the results stay on stdout"
    again = cli("run", "--stop-time", "0.01", cwd=tmp_path, env={"ABS_COSIM_BUILD": str(tmp_path / "b")})
    assert again.returncode == 0 and again.stderr == "", "nothing to build: nothing said"


def test_build_into_a_folder_then_run_and_check_use_it(cli, tmp_path):
    """``build -o out`` says how to use it; ``run --fmus out`` (or ABS_COSIM_BUILD=out) builds nothing
    into ./build."""
    out = tmp_path / "out"
    p = cli("build", "-o", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert f"abs-cosim run --fmus {out}" in p.stdout
    for extra, env in ((["--fmus", out], None), ([], {"ABS_COSIM_BUILD": str(out)})):
        q = cli("run", "--stop-time", "0.01", *extra, cwd=tmp_path, env=env)
        assert q.returncode == 0 and q.stderr == "", q.stderr
        assert not (tmp_path / "build").exists()


def test_a_car_that_has_not_stopped_gets_no_stopping_distance(cli):
    p = cli("run", "--stop-time", "0.5")
    assert p.returncode == 0, p.stderr
    assert not any(line.startswith("stopping") for line in p.stdout.splitlines()), p.stdout
    assert "stopped by stop time" in p.stdout
    assert re.search(r"the car has not stopped by t = 0\.500 s: \d+\.\d km/h, \d+\.\d{3} m braked so far", p.stdout)


def test_a_huge_parameter_prints_a_short_metric(cli):
    """A torque limit of 1e308 (allowed: its range is (0, inf)) used to print a 309-digit total variation."""
    p = cli("run", "--param", "controller.brake_torque_max=1e308")
    assert p.returncode == 0, p.stderr
    assert max(len(token) for token in p.stdout.split()) < 40, p.stdout


def test_debug_keeps_the_exit_code_of_a_usage_error(cli):
    p = cli("--debug", "run", "--param", "plant.noise_power")
    assert p.returncode == 2
    assert "Traceback (most recent call last)" in p.stderr and p.stderr.strip().endswith("e.g. plant.v0=15")


def test_a_mistyped_option_gets_the_sub_commands_usage_and_a_suggestion(cli):
    p = cli("run", "--stop-tme", "1")
    assert p.returncode == 2
    assert p.stderr.startswith("usage: abs-cosim run ")
    assert "unrecognized arguments: --stop-tme; did you mean --stop-time" in p.stderr
    q = cli("valdate")
    assert q.returncode == 2 and "did you mean validate" in q.stderr


def test_validate_prints_each_files_problems_under_its_header(cli, fmus, tmp_path):
    broken = broken_system(tmp_path, "a", *WIRING["no-variable"])
    p = cli("validate", broken, fmus["AbsRig"])
    lines = p.stdout.splitlines()
    assert lines[0].endswith(f"problem(s): {broken}") and lines[1].startswith("  ")
    assert lines[2] == f"ok: {fmus['AbsRig']}"


def hidden(module: str, *args: str) -> list[str]:
    """The CLI in an interpreter where ``module`` cannot be imported (as if it were not installed)."""
    code = (f"import sys; sys.modules[{module!r}] = None; from cosim.cli import main; "
            f"sys.exit(main({list(args)!r}))")
    return ["-c", code]


def test_validate_says_when_fmutool_did_not_run(cli, fmus):
    p = cli.python(*hidden("fmu_manipulation_toolbox", "validate", str(fmus["AbsRig"])))
    assert p.returncode == 0, p.stderr
    assert "note: fmutool's check did not run" in p.stdout and "abs-cosim[test]" in p.stdout
    assert "note:" not in cli("validate", fmus["AbsRig"]).stdout


def test_engine_libcosim_names_the_test_extra(cli):
    p = cli.python(*hidden("libcosimpy", "validate", "--engine", "libcosim", "gsmc-constant"))
    assert p.returncode == 2 and "pip install 'abs-cosim[test]'" in p.stderr, p.stderr
    assert "abs-cosim[test]" in " ".join(cli("validate", "--help").stdout.split())


def test_report_writes_its_markdown_inside_the_output_folder(cli, tmp_path):
    """``report -o rep`` puts REPORT.md in rep/ (shown without minutes of simulation: a folder in the
    way is refused before any work, naming the path the report would write)."""
    (tmp_path / "rep" / "REPORT.md").mkdir(parents=True)
    p = cli("report", "-o", tmp_path / "rep", "--quick")
    assert p.returncode == 2
    assert f"cannot write the Markdown report {tmp_path / 'rep' / 'REPORT.md'}: it is a folder" in p.stderr

"""The reference results of tests/data/crosscheck (FMI cross-check layout) and the check against them.

* The CI gate: ``python -m cosim.checks.crosscheck check tests/data/crosscheck`` with the FMUs the ``fmus``
  fixture has just built from source, in a fresh process (so that the FMUs run the code they
  bundle, not modules this test process imported), must pass.
* The references are what the committed command writes: on the platform they were written on
  (same fmpy, numpy, Python, OS, as recorded in each crosscheck.json) ``write`` reproduces every
  file byte for byte; elsewhere that test is skipped and the tolerances apply.
* The tolerances (``cosim.checks.crosscheck_cases.rel_tol``) are justified by measurement: the Python cores
  that the FMUs wrap (equal to the FMUs to 1e-12: tests/system/test_cosim_fmus.py for the systems; here
  the unperturbed cores are compared with the stored references) are run again with every result
  of math.tanh, exp, expm1 and sqrt moved by one ulp at random - a stand-in for another platform's
  libm - and every case must stay within a tenth of its RelTol (the values were chosen as the
  smallest power of ten >= 20x the worst of six such runs, and at least 1e-9). A relative change of
  1e-4 in the rig inertia J1 or another noise seed must exceed the RelTol of every system, so the
  check still sees a real change.
"""
import json
import math
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import controllers.reference as reference_module
from cosim.checks import crosscheck
from cosim import registry, scenario

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT / "tests" / "data" / "crosscheck"
CASES = {c.name: c for c in crosscheck.cases()}


def run_crosscheck(*args, timeout=300):
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "cosim.checks.crosscheck", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def stored(case):
    where = REFERENCE / case.folder
    ref = crosscheck.read_csv(where / f"{case.model}_ref.csv")
    inputs = crosscheck.read_csv(where / f"{case.model}_in.csv") if case.kind == "fmu" else None
    return ref, inputs


# -- layout -----------------------------------------------------------------------------------------
def test_references_follow_the_cross_check_layout(fmus):
    from fmpy import read_model_description
    from fmpy.util import read_ref_opt_file

    total = 0
    assert (REFERENCE / "README.md").exists()
    for case in CASES.values():
        where = REFERENCE / case.folder
        files = {p.name for p in where.iterdir()}
        expected = {f"{case.model}_ref.csv", f"{case.model}_ref.opt", "ReadMe.md", "crosscheck.json"}
        if case.kind == "fmu":
            expected.add(f"{case.model}_in.csv")
        assert files == expected, case.name
        opts = read_ref_opt_file(str(where / f"{case.model}_ref.opt"))
        assert opts["StartTime"] == 0.0 and opts["StepSize"] == 1e-3 and opts["RelTol"] == case.rel_tol
        ref, inputs = stored(case)
        assert ref.dtype.names == ("time", *case.outputs) and len(case.outputs) <= 10
        assert ref["time"][-1] == opts["StopTime"] and np.all(np.diff(ref["time"]) > 0)
        assert np.array_equal(ref["time"], np.arange(len(ref)) * 1e-3)
        for p in where.glob("*.csv"):
            assert p.stat().st_size < 1024 ** 2, f"{p} is larger than the rules' 1 MB"
        if case.kind == "fmu":
            md = read_model_description(str(fmus[case.model]))
            causality = {v.name: v.causality for v in md.modelVariables}
            assert all(causality[n] == "output" for n in case.outputs)
            # every input the case drives; an input it does not (the plant's road_factor) keeps its start
            # value, which cosim.checks.crosscheck.run_fmu gives explicitly
            assert set(inputs.dtype.names[1:]) <= {n for n, c in causality.items() if c == "input"}
            assert np.array_equal(inputs["time"], ref["time"])
        info = json.loads((where / "crosscheck.json").read_text())
        assert info["rows"] == len(ref) and info["signals"] == list(case.outputs)
        total += sum(p.stat().st_size for p in where.iterdir())
    assert total < 7 * 1024 ** 2          # 18 cases; the two mu-jump systems run 1.8 and 4.1 s


def test_controller_references_equal_the_closed_loop():
    """Each controller driven alone with the inputs of its velocity system reproduces that system's
    controller columns exactly (fmpy records the feedthrough output after the step, as the Jacobi
    master reads it)."""
    for controller, model in ((c.name, c.fmu) for c in registry.CONTROLLERS.values()):
        ref, inputs = stored(CASES[model])
        loop, _ = stored(CASES[f"{controller}-velocity"])
        assert np.array_equal(inputs["slip"], loop["plant.slip_measured"])
        for name in ("brake_torque", "abs_active") + (("slip_predicted",) if controller == "gpid" else ()):
            assert np.array_equal(ref[name], loop[f"controller.{name}"]), (model, name)


# -- the check through the command ------------------------------------------------------------------
def platform_of_references():
    import fmpy

    recorded = json.loads((REFERENCE / "fmus" / "AbsRig" / "crosscheck.json").read_text())["produced_with"]
    here = {"fmpy": fmpy.__version__, "numpy": np.__version__, "python": platform.python_version(),
            "platform": f"{platform.system()} {platform.machine()}"}
    same = all(recorded[k] == v for k, v in here.items())
    return same, recorded, here


@pytest.fixture(scope="module")
def background_write(fmus, tmp_path_factory):
    """``write`` into a fresh folder, started in the background (it runs while the check runs), only
    on the platform the references were written on."""
    same, recorded, here = platform_of_references()
    if not same:
        yield None, f"references written with {recorded}, this is {here}: the tolerances apply"
        return
    folder = tmp_path_factory.mktemp("written") / "ref"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "cosim.checks.crosscheck", "write", str(folder), "--fmus",
                             str(fmus["AbsRig"].parent)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    yield (proc, folder), None
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


def test_check_passes_with_freshly_built_fmus(fmus, background_write):
    out = run_crosscheck("check", REFERENCE, "--fmus", fmus["AbsRig"].parent)
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"all {len(CASES)} cases match" in out.stdout
    assert out.stdout.count("PASS") == len(CASES)


def test_write_reproduces_the_references_on_their_platform(background_write):
    started, reason = background_write
    if started is None:
        pytest.skip(reason)
    proc, folder = started
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stdout + stderr
    written = sorted(p.relative_to(folder) for p in folder.rglob("*") if p.is_file())
    # the FMI 3.0 references (3.0/...) are written by `write --fmi 3` and checked by tests/system/test_fmi3_systems.py
    committed = sorted(p.relative_to(REFERENCE) for p in REFERENCE.rglob("*") if p.is_file()
                       and p.relative_to(REFERENCE).parts[0] != "3.0")
    assert written == committed
    differ = [str(p) for p in written if (folder / p).read_bytes() != (REFERENCE / p).read_bytes()]
    assert not differ, f"regenerate tests/data/crosscheck: {differ}"


def test_check_reports_a_mismatch_clearly(fmus, tmp_path):
    case = CASES["SlipReference"]
    shutil.copytree(REFERENCE / case.folder, tmp_path / case.folder)
    ref_csv = tmp_path / case.folder / "SlipReference_ref.csv"
    lines = ref_csv.read_text().splitlines()
    t, slip_ref, mu = lines[1001].split(",")
    lines[1001] = ",".join([t, repr(float(slip_ref) * (1 + 1e-3)), mu])
    ref_csv.write_text("\n".join(lines) + "\n")
    out = run_crosscheck("check", tmp_path, "--fmus", fmus["AbsRig"].parent, "--case", "SlipReference")
    assert out.returncode == 1, out.stdout + out.stderr
    assert "FAIL fmus/SlipReference" in out.stdout
    assert "slip_ref: deviates by" in out.stdout and "t = 1 s" in out.stdout
    assert "regenerate them with 'python -m cosim.checks.crosscheck write" in out.stderr
    missing = run_crosscheck("check", tmp_path / "nowhere", "--fmus", fmus["AbsRig"].parent)
    assert missing.returncode == 2 and "not found" in missing.stderr


# -- the tolerances ---------------------------------------------------------------------------------
def core_result(case, ref, inputs, plant_change=None):
    """The case computed by the Python cores with the conventions of the references."""
    from cosim.engines.core_loop import make_controller, run
    from controllers.reference import Reference
    from plant.system import RigSystem

    if case.kind == "system" and case.name in registry.ROAD_SYSTEMS:
        from cosim.engines import road_loop

        return road_loop.run_system(case.name, "jacobi", {"plant": plant_change or {}})
    if case.kind == "system":
        controller, reference = registry.SYSTEMS[case.name]
        sc = scenario.scenario(controller, reference)
        return run(controller, reference, plant_params={**sc["plant"], **(plant_change or {})},
                   controller_params=sc["controller"], reference_params=sc["reference"], algorithm="jacobi")
    n = len(inputs)
    columns = {name: [] for name in case.outputs}
    if case.model == "AbsRig":
        u = inputs["brake_torque"]
        core = RigSystem({**case.start_values, **(plant_change or {})}, brake_torque=float(u[0]))
        record = lambda: [columns[c].append(getattr(core, c)) for c in case.outputs]
        record()
        for k in range(n - 1):
            core.step(float(u[k]), 1e-3, time=k * 1e-3)
            record()
    else:
        if case.model == "SlipReference":
            core = Reference(case.start_values)
            args = lambda k: (float(inputs["vehicle_speed"][k]),)
        elif case.model == "RoadProfile":
            from plant.road import Road

            core = Road(case.start_values)
            args = lambda k: (float(inputs["distance"][k]),)
        else:
            name = {v: k for k, v in ((c.name, c.fmu) for c in registry.CONTROLLERS.values())}[case.model]
            core = make_controller(name, case.start_values)
            args = lambda k: tuple(float(inputs[i][k]) for i in ("slip", "slip_ref", "omega1", "omega2",
                                                                 "vehicle_speed"))
        record = lambda: [columns[c].append(core.outputs()[c]) for c in case.outputs]
        core.evaluate(*args(0))
        record()                      # t_0: evaluated at initialization with the inputs of t_0
        for k in range(n - 1):        # t_k+1: the output computed from the inputs of t_k, then the step
            core.evaluate(*args(k))
            record()
            core.commit()
    return crosscheck._structured({"time": ref["time"], **{c: np.array(v) for c, v in columns.items()}})


def deviation(case, result, ref):
    booleans = [n for n in result.dtype.names if result.dtype[n] == np.bool_]
    problems, signals, _ = crosscheck.compare(result, ref, math.inf, booleans=booleans, band=False)
    return problems, max((s.deviation for s in signals if not s.boolean), default=0.0)


def test_tolerances_cover_round_off(monkeypatch):
    rng = np.random.default_rng(20260613)
    ulp = 2.0 ** -52

    def perturbed(f):
        def g(x):
            return f(x) * (1.0 + ulp * int(rng.integers(-1, 2)))
        return g

    worst = {}
    for case in CASES.values():
        ref, inputs = stored(case)
        problems, exact = deviation(case, core_result(case, ref, inputs), ref)
        assert not problems and exact <= case.rel_tol / 100, (case.name, problems, exact)
        with monkeypatch.context() as m:
            for name in ("tanh", "exp", "expm1", "sqrt"):
                m.setattr(math, name, perturbed(getattr(math, name)))
            # the reference's peak tables are kept per road factor: computed afresh, under the round-off
            m.setattr(reference_module, "_TABLES", {})
            result = core_result(case, ref, inputs)
        problems, worst[case.name] = deviation(case, result, ref)
        assert not problems, (case.name, problems)
    too_close = {n: (d, CASES[n].rel_tol) for n, d in worst.items() if d > CASES[n].rel_tol / 10}
    assert not too_close, f"round-off moves these cases within 10x of their tolerance: {too_close}"


def test_tolerances_detect_small_model_changes():
    for case in CASES.values():
        if case.kind != "system" and case.model != "AbsRig":
            continue
        ref, inputs = stored(case)
        changes = [{"J1": 7.53e-3 * (1 + 1e-4)}]
        if case.kind == "system":
            changes.append({"seed": 1})
        for change in changes:
            problems, dev = deviation(case, core_result(case, ref, inputs, change), ref)
            assert problems or dev > case.rel_tol, (case.name, change, dev)


def test_a_case_not_in_the_tables_gets_the_stated_default(monkeypatch):
    """Cases and tolerances follow cosim.registry: a new system or FMU is no KeyError."""
    from cosim.checks import crosscheck_cases as cc

    monkeypatch.setitem(registry.CONTROLLERS, "new", registry.Controller("new", "NEW", "NewController", object, False))
    monkeypatch.setitem(registry.SYSTEMS, "new-velocity", ("new", "velocity"))
    monkeypatch.setitem(registry.SYSTEMS, "new-constant", ("new", "constant"))
    monkeypatch.setitem(registry.SYSTEMS, "new-wavy", ("new", "wavy"))
    found = {c.name: c for c in crosscheck.cases()}
    assert found["new-velocity"].outputs == cc.SYSTEM_SIGNALS
    assert found["new-velocity"].rel_tol == cc.DEFAULT_SYSTEM_REL_TOL == 1e-3
    assert found["new-wavy"].rel_tol == cc.DEFAULT_SYSTEM_REL_TOL
    assert found["new-constant"].rel_tol == 1e-7
    assert found["NewController"].rel_tol == cc.DEFAULT_FMU_REL_TOL == 1e-9
    assert found["NewController"].source_system == "new-velocity"
    # the committed cases keep their measured tolerances
    assert {n: c.rel_tol for n, c in CASES.items()} == {
        "AbsRig": 1e-9, "AbsRig-options": 1e-9, "SlipReference": 1e-5,
        "PidController": 1e-9, "GrayPidController": 1e-9, "SmcController": 1e-9, "GraySmcController": 1e-9,
        "pid-constant": 1e-7, "gpid-constant": 1e-7, "smc-constant": 1e-7, "gsmc-constant": 1e-7,
        "pid-velocity": 1e-4, "gpid-velocity": 1e-3, "smc-velocity": 1e-5, "gsmc-velocity": 1e-5,
        "RoadProfile": 1e-9, "gsmc-dry-snow-70kmh-known": 1e-6, "pid-snow-dry-70kmh-initial": 1e-5}

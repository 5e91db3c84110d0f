"""Sweeps (cosim.sweep, ``abs-cosim sweep``) on a local Dask cluster, and the report's engine.

Expected values: every row of a sweep is compared with the same run done alone through
:func:`cosim.run.simulate` and :func:`cosim.metrics.compute` in this process (bit for bit; a metric
that is NaN there is null in the Parquet rows); the failing run is the plant with phi = 10 deg, which
the rig refuses at initialization because sin(phi) - mu cos(phi) <= 0 (plant/rig.py) although 10 is
inside the table's range (0, 90): the row must carry that message. Runs are short (stop_time 0.3-1 s)
to keep the tier fast. Every test that starts a cluster does so with a TMPDIR of its own
(tests/sweep_support.py), so that its check for left-over folders sees only its own.
"""
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from sweep_support import FMU_DIR, ROOT, leftovers, private_tmp, rows, same, signalled_at_a_known_point

from cosim import cli, sweep
from cosim.arguments import one_line
from cosim import metrics as M
from cosim.sweep import worker
from cosim.sweep.spec import SpecError

METRICS = ["stopping_distance", "stopping_time", "slip_rms_error", "slip_mean_error", "overshoot",
           "settling_time", "torque_variation"]

BAD_PHI = '{ system = "pid-constant", label = "bad-phi", params = { "plant.phi" = 10.0 } }'


def spec_text(stop_time=0.3, seeds=2, bad=True, extra=""):
    """Two systems (three with the failing one) x 2 speeds x ``seeds`` noise seeds."""
    cases = '"pid-constant", { system = "gsmc-velocity", label = "gsmc" }' + (f", {BAD_PHI}" if bad else "")
    return f"""
name = "test"
stop_time = {stop_time}
metrics = {json.dumps(METRICS)}
{extra}
systems = [{cases}]

[vary."plant.v0"]
values = [10.0, 20.0]

[seeds]
parameter = "plant.seed"
count = {seeds}
"""


SPEC = spec_text()


def write(tmp_path, text, name="spec.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def alone(plan, run):
    """The run through cosim.run.simulate on the system read as the CLI reads it."""
    from cosim.paths import SSP_SOURCES
    from cosim.run import simulate
    from cosim.ssp import read_system

    with read_system(SSP_SOURCES / run.system, fmu_dir=FMU_DIR) as system:
        return simulate(system, plan.spec.algorithm, run.params, stop_time=plan.spec.stop_time)


@pytest.fixture
def tmp(tmp_path):
    """A TMPDIR of the test's own (its left-over check sees no other sweep's folders)."""
    with private_tmp(tmp_path / "tmp") as folder:
        yield folder


@pytest.fixture(scope="module")
def swept(tmp_path_factory, fmus):
    """The spec swept on a 2-worker LocalCluster; (spec, folder, summary, private TMPDIR)."""
    base = tmp_path_factory.mktemp("sweep")
    out = base / "out"
    spec_path = write(base, SPEC)
    with private_tmp(base / "tmp") as tmp:
        summary = sweep.run_sweep(spec_path, out, workers=2, progress=False, fmu_dir=FMU_DIR)
    return spec_path, out, summary, tmp


def test_sweep_equals_runs_one_by_one(swept):
    spec_path, out, summary, _ = swept
    plan = sweep.make_plan(sweep.load(spec_path), FMU_DIR)
    assert len(plan.runs) == 3 * 2 * 2 and summary.planned == 12 and summary.done == 12
    rows = {r["run_id"]: r for r in sweep.read(out).to_pylist()}
    assert sorted(rows) == sorted(r.run_id for r in plan.runs)
    ok = 0
    for run in plan.runs:
        row = rows[run.run_id]
        assert (row["case"], row["plant.v0"], row["seed"]) == (run.case, run.columns["plant.v0"], run.columns["seed"])
        result = alone(plan, run)
        if run.case == "bad-phi":
            assert row["status"] == "failed" and result.error
            assert row["error"] == one_line(result.error)
            assert "phi = 10 deg" in row["error"]
            continue
        assert row["status"] == "ok" and row["failure"] is None and result.error is None
        expected = M.compute(result.data).as_dict()
        for m in METRICS:      # a metric the run does not have is stored as null, never as NaN
            want = None if math.isnan(expected[m]) else expected[m]
            assert row[m] == want, (run.case, m, row[m], expected[m])
        assert row["steps"] == result.steps and row["stopped_by"] == result.stopped_by
        ok += 1
    assert ok == 8
    fingerprints = {r["fingerprint"] for r in rows.values()}
    assert len(fingerprints) == 2          # the PID systems share one set of FMUs, the GSMC has its own
    workers = {r["worker"] for r in rows.values()}
    assert 1 <= len(workers) <= 2 and all(workers), workers      # each row names one of the 2 workers


def test_failed_run_is_one_row_with_the_fmu_message(swept):
    _, out, summary, _ = swept
    failed = [r for r in sweep.read(out).to_pylist() if r["status"] == "failed"]
    assert summary.failed == 4 and len(failed) == 4 and {r["case"] for r in failed} == {"bad-phi"}
    assert all(r["failure"] == "model" for r in failed) and summary.lost == 0
    assert all("sin(phi) - mu cos(phi)" in r["error"] and "\n" not in r["error"] for r in failed)
    assert all(r[m] is None for r in failed for m in METRICS)       # null, not NaN


def test_runs_batched_into_tasks_give_the_same_rows(swept, tmp_path, tmp):
    spec_path, out, _, _ = swept
    batched = sweep.run_sweep(spec_path, tmp_path / "batched", workers=2, progress=False, fmu_dir=FMU_DIR, batch=5)
    assert batched.done == 12
    assert rows(tmp_path / "batched") == rows(out)


def test_summary_draws_lines_and_distributions(swept, capsys):
    _, out, _, _ = swept
    assert cli.main(["sweep", "-o", str(out), "--summary"]) == 0
    names = sorted(p.name for p in (out / "summary").iterdir())
    # one varied factor (plant.v0): a line per metric; 2 seeds: a histogram per metric
    assert names == sorted([f"lines_{m}.png" for m in METRICS] + [f"distribution_{m}.png" for m in METRICS])
    assert all((out / "summary" / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for n in names)
    assert capsys.readouterr().out.count("wrote ") == len(names)


def test_resume_into_the_same_folder_runs_nothing_twice(swept):
    spec_path, out, _, tmp = swept
    with private_tmp(tmp):
        again = sweep.run_sweep(spec_path, out, workers=1, progress=False, fmu_dir=FMU_DIR)
    assert (again.skipped, again.done, again.found_failed) == (12, 0, 4)
    ids = [r["run_id"] for r in sweep.read(out).to_pylist()]
    assert len(ids) == len(set(ids)) == 12
    assert leftovers(tmp) == []          # the local clusters' folders are gone


def test_a_stopped_sweep_resumes_with_the_missing_runs(tmp_path, tmp, fmus):
    spec_path = write(tmp_path, spec_text(seeds=3, bad=False))
    out = tmp_path / "out"

    def stop_after_three(done, total, label):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as stopped:
        sweep.run_sweep(spec_path, out, workers=2, progress=stop_after_three, fmu_dir=FMU_DIR)
    first = stopped.value.summary
    assert first.done == 3 and first.interrupted
    stored = sweep.stored_ids(out)
    assert len(stored) == 3
    rest = sweep.run_sweep(spec_path, out, workers=2, progress=False, fmu_dir=FMU_DIR)
    assert (rest.planned, rest.skipped, rest.done) == (12, 3, 9)
    ids = [r["run_id"] for r in sweep.read(out).to_pylist()]
    assert len(ids) == len(set(ids)) == 12


@pytest.mark.parametrize("workers", [2, 1])
def test_a_killed_worker_costs_a_retry_not_a_run(tmp_path, tmp, fmus, workers):
    """With 2 workers the other one takes the runs; with 1 its nanny starts a new worker, which
    needs the sweep's FMUs and settings again (they died with the only worker that held them)."""
    spec_path = write(tmp_path, spec_text(stop_time=1.0, seeds=4, bad=False))
    out = tmp_path / "out"
    pids = {}

    def started(client):
        pids.update(client.run(os.getpid))

    def kill_one(done, total, label):
        if done == 2 and not pids.get("killed"):
            victim = sorted(v for k, v in pids.items() if k != "killed")[0]
            os.kill(victim, signal.SIGKILL)
            pids["killed"] = victim

    summary = sweep.run_sweep(spec_path, out, workers=workers, progress=kill_one, fmu_dir=FMU_DIR, on_start=started)
    assert pids.get("killed")
    stored = sweep.read(out).to_pylist()
    ids = [r["run_id"] for r in stored]
    assert summary.planned == 16 and len(ids) == len(set(ids)) == 16
    assert all(r["status"] == "ok" for r in stored), [r["error"] for r in stored if r["status"] != "ok"]
    assert any(r["worker"].endswith(f":{pids['killed']}") for r in stored)   # it ran some before it died
    assert any(not r["worker"].endswith(f":{pids['killed']}") for r in stored)


DIE_ONCE = """
import os, pathlib
marker = pathlib.Path(os.environ["ABS_COSIM_TEST_MARKER"])
if not marker.exists():                # the first worker process to start dies while it starts
    marker.write_text(str(os.getpid()))
    os._exit(1)
"""


def test_a_worker_that_dies_while_the_cluster_starts_costs_a_restart(tmp_path, tmp, fmus, monkeypatch):
    import dask

    (tmp_path / "die_once.py").write_text(DIE_ONCE)
    monkeypatch.setenv("ABS_COSIM_TEST_MARKER", str(tmp_path / "died"))
    spec_path = write(tmp_path, spec_text(bad=False, seeds=1))
    with dask.config.set({"distributed.worker.preload": [str(tmp_path / "die_once.py")]}):
        summary = sweep.run_sweep(spec_path, tmp_path / "out", workers=2, progress=False, fmu_dir=FMU_DIR)
    assert (tmp_path / "died").exists()              # a worker did die while starting
    assert summary.done == 4 and summary.failed == 0
    assert leftovers(tmp) == []


def test_reused_instances_equal_fresh_ones(tmp_path, fmus):
    """fmi2Reset between runs gives, bit for bit, what a fresh instance gives (every output recorded)."""
    signals = ["plant.slip", "plant.omega1", "plant.distance", "controller.brake_torque", "reference.slip_ref"]
    spec_path = write(tmp_path, spec_text(extra=f"signals = {json.dumps(signals)}"))
    plan = sweep.make_plan(sweep.load(spec_path), FMU_DIR)
    context = plan.context()
    runs = [r for r in plan.runs if r.case != "bad-phi"]
    bad = next(r for r in plan.runs if r.case == "bad-phi")
    tasks = [sweep.task(r) for r in runs]
    try:
        fresh = []
        for task in tasks:                      # every run on new instances
            worker.release()
            fresh.append(worker.run_task(context, task))
        worker.release()
        made = worker.STATS["instantiations"]
        resets = worker.STATS["resets"]
        reused = [worker.run_task(context, t) for t in tasks]
        worker.run_task(context, sweep.task(bad))            # a failed initialization in between
        reused += [worker.run_task(context, t) for t in reversed(tasks)]
        reused_rows = reused[: len(tasks)] + list(reversed(reused[len(tasks):]))
    finally:
        worker.release()
    # 2 systems x 3 components instantiated once; the failed plant (fmi2Fatal) once more
    assert worker.STATS["instantiations"] - made <= 6 + 1
    assert worker.STATS["resets"] - resets >= 2 * len(tasks) - 6
    for a in fresh:
        for b in (reused_rows[fresh.index(a)], reused_rows[len(tasks) + fresh.index(a)]):
            for m in METRICS:
                assert same(a["row"][m], b["row"][m])
            for name, values in a["series"].items():
                assert np.array_equal(values, b["series"][name]), name


@pytest.mark.parametrize("entry, message", [
    ('"plant.v00" = [20.0]', "plant has no variable 'v00'"),
    ('"plant.v0" = [20.0, 400.0]', "v0 = 400.0 is out of range: must be a finite number in [0, 100] m/s"),
    ('"plant.v0" = []', "the grid is empty"),
    ('"plant.v0" = ["fast"]', "v0 = 'fast' is not a valid Real value"),
    ('"plant.v0" = { start = 5.0, stop = 20.0, num = "six" }', "vary.plant.v0.num: 'six' is not an integer"),
    ('"controller.H" = [0]', "H = 0 is out of range"),
    ('"plant.road" = ["mud"]', "road = 'mud' is not allowed: must be one of 'dry' (0), 'wet' (1), 'snow' (2), 'ice' (3)"),
    ('"plant.slip" = [0.1]', "plant.slip is an output, not a parameter"),
    ('"heater.power" = [1.0]', "system 'gsmc-constant' has no component 'heater'"),
])
def test_bad_spec_is_one_line_before_anything_runs(tmp_path, tmp, capsys, fmus, entry, message):
    spec_path = write(tmp_path, f'systems = ["gsmc-constant"]\n[vary]\n{entry}\n')
    out = tmp_path / "out"
    code = cli.main(["sweep", str(spec_path), "-o", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("abs-cosim: error: ") and message in err, err
    assert str(spec_path) in err
    assert not out.exists() and list(tmp.iterdir()) == []        # no cluster was started


def test_spec_errors_name_the_entry():
    with pytest.raises(SpecError, match="unknown key 'vary_'"):
        sweep.parse('systems = ["pid-constant"]\nvary_ = 1\n')
    with pytest.raises(SpecError, match="sample.n: 0 is not allowed"):
        sweep.parse('systems = ["pid-constant"]\n[sample]\nn = 0\n[sample.params."controller.Kp"]\nlow = 1.0\nhigh = 2.0\n')
    with pytest.raises(SpecError, match="plant.seed is varied twice"):
        sweep.parse('systems = ["pid-constant"]\n[vary]\n"plant.seed" = [1]\n[seeds]\ncount = 2\n')


def test_latin_hypercube_sample_is_seeded_and_stratified():
    spec = sweep.parse('systems = ["pid-constant"]\n[sample]\nmethod = "lhs"\nn = 10\nseed = 3\n'
                       '[sample.params."controller.Kp"]\nlow = 100.0\nhigh = 200.0\n')
    from cosim.sweep.runs import sample_points

    a, b = sample_points(spec.sample), sample_points(spec.sample)
    assert a == b
    # a Latin hypercube puts exactly one of its n points in each of n equal strata of every variable
    strata = sorted(int((p["controller.Kp"] - 100.0) / 10.0) for p in a)
    assert strata == list(range(10))


def test_sigterm_stops_a_sweep_cleanly_and_it_resumes(tmp_path, tmp, fmus):
    spec_path = write(tmp_path, spec_text(stop_time=1.0, seeds=10, bad=False))
    out = tmp_path / "out"
    code, err, children, alive = signalled_at_a_known_point(["sweep", spec_path, "-o", out], tmp_path)
    assert code == 143, err                       # 128 + SIGTERM
    assert "interrupted" in err and "runs stored" in err
    assert children and not alive, f"{len(alive)} processes left running"
    assert leftovers(tmp) == []
    stored = sweep.stored_ids(out)
    assert 3 <= len(stored) < 40                  # the 3 stored before the signal, and what finished with them
    rest = sweep.run_sweep(spec_path, out, workers=2, progress=False, fmu_dir=FMU_DIR)
    assert (rest.skipped, rest.done) == (len(stored), 40 - len(stored))
    ids = [r["run_id"] for r in sweep.read(out).to_pylist()]
    assert len(ids) == len(set(ids)) == 40


def test_sigterm_leaves_no_report_workers(tmp_path, tmp, fmus):
    out = tmp_path / "report"
    code, err, children, alive = signalled_at_a_known_point(
        ["report", "-o", out, "--quick", "--seeds", "2", "--jobs", "2"], tmp_path, after=2)
    assert code == 143, err          # 128 + SIGTERM (it was 130)
    assert children and not alive, f"{len(alive)} worker processes left running: {alive}"
    assert leftovers(tmp) == []


def test_sweep_help_has_examples(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["sweep", "--help"])
    text = capsys.readouterr().out
    assert stop.value.code == 0
    assert "examples:" in text and "abs-cosim sweep" in text.split("examples:", 1)[1]
    assert "--scheduler" in text and "--workers" in text and "--debug" in text

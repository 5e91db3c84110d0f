"""A sweep on a real Dask cluster that the test starts on 127.0.0.1: ``dask scheduler`` and two
``dask worker`` processes (one thread each), stopped at the end.

Expected values: the rows of the same spec swept on a 2-worker LocalCluster (cosim.sweep's default,
itself checked run by run against cosim.run in tests/system/test_sweep.py) - every column but
where and how long each run took (worker, wall_time).
"""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim import sweep

ROOT = Path(__file__).resolve().parents[2]
FMU_DIR = ROOT / "build" / "fmus"
SPEC = """
name = "cluster"
stop_time = 0.3
metrics = ["stopping_distance", "slip_rms_error", "overshoot", "settling_time"]
systems = ["pid-constant", "smc-velocity", { system = "pid-constant", label = "bad-phi", params = { "plant.phi" = 10.0 } }]
[vary."plant.v0"]
values = [12.0, 18.0]
[seeds]
parameter = "plant.seed"
count = 2
"""
WHERE = {"worker", "wall_time"}


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.fixture
def scheduler(tmp_path):
    """tcp://127.0.0.1:PORT of a scheduler and two workers started here (stopped afterwards)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("DASK_SCHEDULER_ADDRESS", None)
    info = tmp_path / "scheduler.json"
    logs = [open(tmp_path / f"{n}.log", "w") for n in ("scheduler", "worker1", "worker2")]
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--scheduler-file", str(info)],
                              cwd=tmp_path, env=env, stdout=logs[0], stderr=subprocess.STDOUT)]
    try:
        deadline = time.monotonic() + 60
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert info.exists(), (tmp_path / "scheduler.log").read_text()
        time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        for i in (1, 2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--nworkers", "1",
                 "--no-dashboard", "--local-directory", str(tmp_path / f"w{i}"), "--host", "127.0.0.1"],
                cwd=tmp_path, env=env, stdout=logs[i], stderr=subprocess.STDOUT))
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=90)
        yield address
    finally:
        _stop(procs)
        for log in logs:
            log.close()


def test_sweep_on_a_started_cluster_gives_the_local_rows(tmp_path, scheduler, fmus):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    remote = sweep.run_sweep(spec, tmp_path / "remote", scheduler=scheduler, progress=False, fmu_dir=FMU_DIR)
    local = sweep.run_sweep(spec, tmp_path / "local", workers=2, progress=False, fmu_dir=FMU_DIR)
    assert remote.planned == local.planned == 12 and remote.done == local.done == 12

    def rows(out):
        table = sweep.read(out).to_pylist()
        return {r["run_id"]: {k: (repr(v) if isinstance(v, float) else v) for k, v in r.items() if k not in WHERE}
                for r in table}

    a, b = rows(tmp_path / "remote"), rows(tmp_path / "local")
    assert a == b
    assert sum(r["status"] == "failed" for r in a.values()) == 4
    workers = {r["worker"].rsplit(":", 1)[1] for r in sweep.read(tmp_path / "remote").to_pylist()}
    assert len(workers) == 2           # both started workers ran some

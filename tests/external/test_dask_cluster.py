"""Sweeps on real Dask clusters that the tests start on 127.0.0.1: ``dask scheduler`` and ``dask worker``
processes (tests/sweep_support.Cluster), as a user starts them, with their defaults where the user
would keep them.

Expected values: the rows of the same spec swept on a 2-worker LocalCluster (cosim.sweep's default,
itself checked run by run against cosim.run in tests/system/test_sweep.py) - every column but where
and how long each run took (worker, wall_time); and every planned run stored exactly once.
"""
import os
import shutil
import signal
import subprocess
import sys

import pytest
from sweep_support import FMU_DIR, Cluster, env, rows, signalled_at_a_known_point

from cosim import sweep
from cosim.sweep import SweepStopped

SPEC = """
name = "cluster"
stop_time = {stop_time}
metrics = ["stopping_distance", "slip_rms_error", "overshoot", "settling_time"]
systems = ["pid-constant", "smc-velocity"{bad}]
[vary."plant.v0"]
values = [12.0, 18.0]
[seeds]
parameter = "plant.seed"
count = {seeds}
"""
BAD = ', { system = "pid-constant", label = "bad-phi", params = { "plant.phi" = 10.0 } }'


def spec(tmp_path, stop_time=0.3, seeds=2, bad=True, name="spec.toml"):
    path = tmp_path / name
    path.write_text(SPEC.format(stop_time=stop_time, seeds=seeds, bad=BAD if bad else ""))
    return path


@pytest.fixture
def cluster(tmp_path):
    """A started scheduler (no worker yet; tests add theirs), stopped with its workers afterwards."""
    c = Cluster(tmp_path)
    c.start_scheduler()
    try:
        yield c
    finally:
        c.close()


@pytest.fixture(scope="module")
def local_rows(tmp_path_factory, fmus):
    """The reference: the spec (with its failing system) swept on a 2-worker LocalCluster."""
    folder = tmp_path_factory.mktemp("local")
    summary = sweep.run_sweep(spec(folder), folder / "out", workers=2, progress=False, fmu_dir=FMU_DIR)
    assert summary.done == 12
    return rows(folder / "out")


def test_sweep_on_a_started_cluster_gives_the_local_rows(tmp_path, cluster, local_rows):
    cluster.add_worker()
    cluster.add_worker()
    cluster.wait_for(2)
    remote = sweep.run_sweep(spec(tmp_path), tmp_path / "remote", scheduler=cluster.address, progress=False,
                             fmu_dir=FMU_DIR)
    assert remote.planned == remote.done == 12
    got = rows(tmp_path / "remote")
    assert got == local_rows
    assert sum(r["status"] == "failed" for r in got.values()) == 4
    workers = {r["worker"].rsplit(":", 1)[1] for r in sweep.read(tmp_path / "remote").to_pylist()}
    assert len(workers) == 2           # both started workers ran some


def test_a_worker_with_two_threads_gives_the_rows_of_one_thread_workers(tmp_path, cluster, local_rows):
    """``dask worker ADDRESS --nthreads 2``: two tasks at once in one process. One task per run keeps
    both threads busy; the process's FMU work still runs one run at a time, on one thread."""
    cluster.add_worker(nthreads=2)
    cluster.wait_for(1)
    summary = sweep.run_sweep(spec(tmp_path), tmp_path / "out", scheduler=cluster.address, progress=False,
                              fmu_dir=FMU_DIR, batch=1)
    assert summary.done == 12 and summary.failed == 4
    assert rows(tmp_path / "out") == local_rows
    assert cluster.workers[0].poll() is None, "the worker process died"


def test_a_killed_scheduler_then_a_new_cluster_stores_every_run_once(tmp_path, cluster, fmus):
    for _ in range(2):
        cluster.add_worker()
    cluster.wait_for(2)
    path, out = spec(tmp_path, stop_time=1.0, seeds=5, bad=False), tmp_path / "out"
    code, err, _, _ = signalled_at_a_known_point(["sweep", path, "-o", out, "--scheduler", cluster.address],
                                                 tmp_path, after=3, signum=signal.SIGKILL, pid=cluster.scheduler.pid)
    message = [line for line in err.splitlines() if line.startswith("abs-cosim:")]
    assert code == 3, err
    assert len(message) == 1 and "lost the Dask scheduler" in message[0] and "run the same sweep again" in message[0]
    first = len(sweep.stored_ids(out))
    assert 3 <= first < 20
    cluster.close()
    fresh = Cluster(tmp_path / "again")
    (tmp_path / "again").mkdir()
    try:
        fresh.start_scheduler()
        fresh.add_worker()
        fresh.wait_for(1)
        again = sweep.run_sweep(path, out, scheduler=fresh.address, progress=False, fmu_dir=FMU_DIR)
    finally:
        fresh.close()
    assert (again.skipped, again.done) == (first, 20 - first)
    stored = sweep.read(out).to_pylist()
    assert len(stored) == len({r["run_id"] for r in stored}) == 20
    assert all(r["status"] == "ok" for r in stored)


@pytest.fixture
def full_tmpdir(tmp_path):
    """A 1 MB tmpfs: too small for the FMUs a worker writes and extracts (~2.4 MB for three)."""
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("a full TMPDIR is made with a small tmpfs, which needs root (mount)")
    folder = tmp_path / "full"
    folder.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(folder)], capture_output=True,
                          text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True)


def test_a_full_tmpdir_then_a_rerun_with_space_stores_every_run_ok(tmp_path, cluster, full_tmpdir, fmus):
    cluster.add_worker(env=env(TMPDIR=str(full_tmpdir)), extra=["--local-directory", str(full_tmpdir)])
    cluster.wait_for(1)
    path, out = spec(tmp_path, bad=False), tmp_path / "out"
    first = sweep.run_sweep(path, out, scheduler=cluster.address, progress=False, fmu_dir=FMU_DIR)
    assert (first.done, first.lost, first.failed) == (8, 8, 0)
    assert first.retried == 8 * 2                     # each run tried three times
    lost = sweep.read(out).to_pylist()
    assert all(r["failure"] == "infrastructure" and "No space left on device" in r["error"] for r in lost), lost[0]
    cluster.workers[0].terminate()
    cluster.workers[0].wait()
    cluster.add_worker()
    cluster.wait_for(1)
    again = sweep.run_sweep(path, out, scheduler=cluster.address, progress=False, fmu_dir=FMU_DIR)
    assert (again.found_lost, again.skipped, again.done, again.lost) == (8, 0, 8, 0)
    import pandas

    direct = pandas.read_parquet(out / "runs")        # as a reader of the folder sees it: every run once
    assert len(direct) == direct["run_id"].nunique() == 8 and (direct["status"] == "ok").all()


def test_workers_that_join_later_widen_the_window(tmp_path, cluster, fmus):
    cluster.add_worker()
    cluster.wait_for(1)
    path = tmp_path / "long.toml"
    path.write_text(SPEC.format(stop_time=1.0, seeds=30, bad=""))

    def join(done, total, label):
        if done == 2:
            cluster.add_worker()
            cluster.add_worker()

    summary = sweep.run_sweep(path, tmp_path / "out", scheduler=cluster.address, progress=join, fmu_dir=FMU_DIR)
    assert summary.done == 120
    assert summary.windows[0] == 4 and max(summary.windows) == 9, summary.windows   # 3 tasks per worker
    workers = {r["worker"] for r in sweep.read(tmp_path / "out").to_pylist()}
    assert len(workers) == 3


HIDE_ABS_COSIM = """
import sys
sys.meta_path[:] = [f for f in sys.meta_path if "abs_cosim" not in getattr(f, "__module__", "")]
sys.path[:] = [p for p in sys.path if p not in ("", ".")]
from distributed.cli.dask_worker import main
sys.argv[0] = "dask-worker"
main()
"""
OTHER_VERSION = """
import plant.version
plant.version.__version__ = "0.0.0.other"
"""


@pytest.mark.parametrize("kind", ["no abs-cosim", "another version"])
def test_a_worker_that_cannot_run_the_sweep_is_refused_before_the_first_task(tmp_path, cluster, fmus, kind):
    if kind == "no abs-cosim":
        cmd = [sys.executable, "-c", HIDE_ABS_COSIM, cluster.address, "--nthreads", "1", "--no-nanny",
               "--no-dashboard", "--host", "127.0.0.1", "--local-directory", str(tmp_path / "w")]
        worker_env = {k: v for k, v in env().items() if k != "PYTHONPATH"}
        cluster.workers.append(cluster.spawn("bare", cmd, env=worker_env))
        expected = "cannot run abs-cosim (ModuleNotFoundError: No module named 'cosim')"
    else:
        (tmp_path / "other.py").write_text(OTHER_VERSION)
        cluster.add_worker(extra=["--preload", str(tmp_path / "other.py")])
        expected = "runs abs-cosim 0.0.0.other, the client"
    cluster.wait_for(1)
    with pytest.raises(SweepStopped) as stopped:
        sweep.run_sweep(spec(tmp_path), tmp_path / "out", scheduler=cluster.address, progress=False, fmu_dir=FMU_DIR)
    text = str(stopped.value)
    assert expected in text and "install abs-cosim==" in text and "\n" not in text, text
    assert stopped.value.summary.done == 0 and not sweep.stored_ids(tmp_path / "out")

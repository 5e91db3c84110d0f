"""What the sweep tests share: a private temporary folder, comparing rows, real Dask processes.

``private_tmp`` points TMPDIR (and Python's ``tempfile``) of this process and of every process it
starts at a folder of the test's own, so that a test that looks for left-over ``abs-cosim-dask-*``
folders sees only its own, never those of another sweep on the machine.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FMU_DIR = ROOT / "build" / "fmus"
#: Columns that say where and how long a run ran, not what it gave.
WHERE = {"worker", "wall_time"}


@contextlib.contextmanager
def private_tmp(folder: Path):
    """TMPDIR = ``folder`` (created) for this process and its children, within the block."""
    folder.mkdir(parents=True, exist_ok=True)
    saved_env, saved_dir = os.environ.get("TMPDIR"), tempfile.tempdir
    os.environ["TMPDIR"] = str(folder)
    tempfile.tempdir = str(folder)
    try:
        yield folder
    finally:
        tempfile.tempdir = saved_dir
        if saved_env is None:
            os.environ.pop("TMPDIR", None)
        else:
            os.environ["TMPDIR"] = saved_env


def leftovers(folder: Path) -> list[Path]:
    """The local clusters' folders left in ``folder``."""
    return sorted(folder.glob("abs-cosim-dask-*"))


def same(a, b) -> bool:
    """Equal, where a null and a NaN both mean "not measured" (math.isnan, never x == x)."""
    def missing(v):
        return v is None or (isinstance(v, float) and math.isnan(v))

    return (missing(a) and missing(b)) or a == b


def rows(out, drop=WHERE) -> dict[str, dict]:
    """run_id -> row (floats as repr, so that equality is bit for bit) of a sweep folder."""
    from cosim import sweep

    return {r["run_id"]: {k: (repr(v) if isinstance(v, float) else v) for k, v in r.items() if k not in drop}
            for r in sweep.read(out).to_pylist()}


def env(**extra) -> dict:
    e = dict(os.environ, PYTHONPATH=str(ROOT), **extra)
    e.pop("DASK_SCHEDULER_ADDRESS", None)
    return e


def stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


class Cluster:
    """A ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1, started by the test."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.procs: list[subprocess.Popen] = []
        self.workers: list[subprocess.Popen] = []
        self.logs: list = []
        self.address = ""

    def spawn(self, name: str, cmd: list[str], **kw) -> subprocess.Popen:
        log = open(self.folder / f"{name}.log", "w")
        self.logs.append(log)
        proc = subprocess.Popen(cmd, cwd=self.folder, env=kw.pop("env", env()), stdout=log, stderr=subprocess.STDOUT,
                                **kw)
        self.procs.append(proc)
        return proc

    def start_scheduler(self) -> str:
        info = self.folder / f"scheduler-{len(self.procs)}.json"
        self.scheduler = self.spawn("scheduler", [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host",
                                                   "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file",
                                                   str(info)])
        deadline = time.monotonic() + 60
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert info.exists(), (self.folder / "scheduler.log").read_text()
        time.sleep(0.2)
        self.address = json.loads(info.read_text())["address"]
        return self.address

    def add_worker(self, nthreads: int = 1, name: str | None = None, extra: list[str] | None = None,
                   **kw) -> subprocess.Popen:
        n = len(self.workers) + 1
        cmd = [sys.executable, "-m", "distributed.cli.dask_worker", self.address, "--nthreads", str(nthreads),
               "--nworkers", "1", "--no-dashboard", "--local-directory", str(self.folder / f"w{n}"),
               "--host", "127.0.0.1", *(extra or [])]
        worker = self.spawn(name or f"worker{n}", cmd, **kw)
        self.workers.append(worker)
        return worker

    def wait_for(self, n: int) -> None:
        from distributed import Client

        with Client(self.address, timeout="30s") as client:
            client.wait_for_workers(n, timeout=120)

    def kill_scheduler(self) -> None:
        self.scheduler.send_signal(signal.SIGKILL)
        self.scheduler.wait()

    def close(self) -> None:
        stop(self.procs)
        for log in self.logs:
            log.close()


#: Runs the command line with one change: after ``STOP_AFTER`` progress updates (each one a run
#: stored, or a report job done) it sends ``STOP_SIGNAL`` to ``STOP_PID`` (default: itself). The
#: signal thus lands at a known point, while the loop runs and the workers are alive, whatever the
#: machine's speed; the line ``children: PID...`` on stderr lists this process's children then.
DRIVER = """
import os, signal, sys
import psutil
from cosim import cli
from cosim.sweep import progress

update = progress.Progress.update
after, signum = int(os.environ["STOP_AFTER"]), int(os.environ["STOP_SIGNAL"])
target = int(os.environ.get("STOP_PID") or os.getpid())

def update_then_signal(self, *args, **kwargs):
    update(self, *args, **kwargs)
    self.stop_count = getattr(self, "stop_count", 0) + 1
    if self.stop_count == after:
        children = " ".join(str(p.pid) for p in psutil.Process().children(recursive=True))
        print("children:", children, file=sys.stderr, flush=True)
        os.kill(target, signum)

if __name__ == "__main__":          # not in the worker processes, which import this file again
    progress.Progress.update = update_then_signal
    sys.exit(cli.main(sys.argv[1:]))
"""


def signalled_at_a_known_point(args, folder: Path, after: int = 3, signum: int = signal.SIGTERM,
                               pid: int | None = None, timeout: float = 300):
    """Run ``abs-cosim ARGS`` through DRIVER (signal ``signum`` to ``pid``, default the command
    itself, after ``after`` progress updates). Returns (exit code, stderr, the children it had when
    the signal was sent, those of them still alive 5 s after it exited)."""
    import psutil

    driver = folder / "driver.py"
    driver.write_text(DRIVER)
    extra = {"STOP_AFTER": str(after), "STOP_SIGNAL": str(int(signum)), "STOP_PID": str(pid or "")}
    proc = subprocess.run([sys.executable, str(driver), *map(str, args)], cwd=ROOT, env=env(**extra),
                          capture_output=True, text=True, timeout=timeout)
    line = next((x for x in proc.stderr.splitlines() if x.startswith("children:")), "")
    pids = [int(p) for p in line.split()[1:]]
    alive = []
    for child in pids:
        with contextlib.suppress(psutil.NoSuchProcess):
            p = psutil.Process(child)
            with contextlib.suppress(psutil.TimeoutExpired):
                p.wait(timeout=5)
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                alive.append(child)
    return proc.returncode, proc.stderr, pids, alive

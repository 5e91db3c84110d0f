"""Ctrl-C (SIGINT) and SIGTERM during ``abs-cosim run``: a clean stop, the previous output intact.

Before: a KeyboardInterrupt raised inside an FMU's Python made pythonfmu return fmi2Fatal, the
master's fast path did not record it and freed the instance (a segfault in 28 of 65 tries), or the
run "failed" and its partial rows replaced the previous output (16 of 65). Now (cosim/interrupts.py)
the signal is held while FMUs run, the master stops between two steps, the FMUs are freed, and the
rows so far go to ``<output stem>.interrupted.csv``; the exit code is 128 + the signal number.

Each try is a fresh ``python -m cosim.cli run --v0 300`` (about 6900 steps: a longer window while the
FMUs step), signalled at a random time between the moment it handles SIGTERM (the CLI's first act,
read from /proc/<pid>/status by cosim.interrupts.handles; before it the interpreter itself is still
starting and ends the default way, with nothing loaded or written) and the duration of the reference
run (tries that finish first exit 0 and write the same result).
12 tries per signal, 24 in all, so an outcome that happens in 1 of 8 tries is missed with probability
(7/8)^24 < 5 %. The random times are seeded so that a failure can be replayed.
"""
import hashlib
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.interrupts import wait_until_handled

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
TRIES = 12
RUN = ("run", "--v0", 300)


def run_cli(*args):
    return subprocess.Popen([sys.executable, "-m", "cosim.cli", *map(str, args)], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def reference(fmus, tmp_path_factory):
    """The full result of the default run: what ``-o`` holds before every interrupted try."""
    out = tmp_path_factory.mktemp("reference") / "results.csv"
    start = time.perf_counter()
    p = run_cli(*RUN, "-o", out)
    p.communicate(timeout=120)
    assert p.returncode == 0
    return out.read_text(), time.perf_counter() - start


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_during_run_stops_cleanly_and_keeps_the_previous_output(reference, tmp_path, signum):
    reference, duration = reference
    rng = random.Random(signum)
    out = tmp_path / "results.csv"
    partial = tmp_path / "results.interrupted.csv"
    reference_rows = reference.splitlines()
    outcomes = []
    for _ in range(TRIES):
        out.write_text(reference)
        partial.unlink(missing_ok=True)
        before = digest(out)
        p = run_cli(*RUN, "-o", out)
        wait_until_handled(p, signal.SIGTERM)
        try:
            p.wait(timeout=rng.uniform(0.0, max(duration, 0.3)))
        except subprocess.TimeoutExpired:
            p.send_signal(signum)
        _, stderr = p.communicate(timeout=30)      # a hang guard, not a speed check
        outcomes.append(p.returncode)
        assert p.returncode in (0, 128 + signum), stderr      # never a crash (negative: killed by a signal)
        assert "Traceback" not in stderr
        assert digest(out) == before, stderr                   # the run is deterministic: rc 0 rewrites the same
        if p.returncode and partial.exists():
            rows = partial.read_text().splitlines()
            # all rows when the signal came after the last step, before the run returned
            assert 1 <= len(rows) - 1 <= len(reference_rows) - 1
            assert rows == reference_rows[:len(rows)]          # the rows so far are the full run's first rows
            assert f"{partial}" in stderr
    assert outcomes.count(128 + signum) >= TRIES // 2, outcomes   # most tries were really interrupted

"""Ctrl-C (SIGINT) and SIGTERM during ``abs-cosim run``: a clean stop, the previous output intact.

Before: a KeyboardInterrupt raised inside an FMU's Python made pythonfmu return fmi2Fatal, the
master's fast path did not record it and freed the instance (a segfault in 28 of 65 tries), or the
run "failed" and its partial rows replaced the previous output (16 of 65). Now (cosim/interrupts.py)
the signal is held while FMUs run, the master stops between two steps, the FMUs are freed, and the
rows so far go to ``<output stem>.interrupted.csv``; the exit code is 128 + the signal number.

Each signal is sent at a point the test observes from outside, so every try lands where it is meant
to (no random delays):

* **while stepping**: stderr is a terminal (a pty), so the run draws its progress bar; the signal is
  sent once the bar shows 10 % (``run --v0 300``: ~6900 steps, the bar moves every 2 % of the stop
  time), i.e. between two steps of a run that has hundreds of steps to go;
* **while the FMUs are unpacked**: the signal is sent as soon as the plant's unpack folder
  (``abs-cosim-plant-*``) appears in the run's own TMPDIR (FMUs are unpacked there, one per
  component, before t_0).

Expected: exit 128 + signal, no traceback, the previous output byte for byte, nothing left in
TMPDIR; while stepping, the rows so far are the first rows of the full run (the run is
deterministic) and there are at least as many as the bar had shown.
"""
import hashlib
import os
import pty
import re
import select
import signal
import time
from pathlib import Path

import pytest

RUN = ("run", "--v0", 300)
SIGNALS = pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def reference(cli, fmus, tmp_path_factory):
    """The full result of the run: what ``-o`` holds before every interrupted try."""
    out = tmp_path_factory.mktemp("reference") / "results.csv"
    p = cli(*RUN, "-o", out)
    assert p.returncode == 0, p.stderr
    return out.read_text()


def read_until(fd: int, pattern: str, proc, timeout: float = 120.0) -> str:
    """Read the pty ``fd`` until ``pattern`` matches what was read (or the process ends)."""
    text, started = "", time.perf_counter()
    while not re.search(pattern, text):
        assert proc.poll() is None, f"ended with {proc.returncode} before {pattern!r}: {text!r}"
        assert time.perf_counter() - started < timeout, f"no {pattern!r} within {timeout} s: {text!r}"
        ready, _, _ = select.select([fd], [], [], 0.5)
        if ready:
            text += os.read(fd, 4096).decode(errors="replace")
    return text


def drain(fd: int) -> str:
    text = ""
    while select.select([fd], [], [], 0.2)[0]:
        try:
            chunk = os.read(fd, 4096)
        except OSError:         # EIO: the child has closed its end
            break
        if not chunk:
            break
        text += chunk.decode(errors="replace")
    return text


@SIGNALS
def test_a_signal_while_stepping_stops_between_steps_and_keeps_the_previous_output(cli, reference, tmp_path,
                                                                                   signum):
    out = tmp_path / "results.csv"
    out.write_text(reference)
    before = digest(out)
    master, child = pty.openpty()
    try:
        p = cli.popen(*RUN, "-o", out, stderr=child)
        os.close(child)
        shown = read_until(master, r"\] +([1-9]\d)% ", p)      # the bar at 10 % or more
        percent = int(re.findall(r"\] +(\d+)% ", shown)[-1])
        p.send_signal(signum)
        stdout, _ = p.communicate(timeout=60)                  # a hang guard, not a speed check
        stderr = drain(master)
    finally:
        os.close(master)
    assert p.returncode == 128 + signum, (stdout, stderr)
    assert "Traceback" not in stderr
    assert digest(out) == before, "the previous output was touched"
    partial = tmp_path / "results.interrupted.csv"
    rows, reference_rows = partial.read_text().splitlines(), reference.splitlines()
    assert rows == reference_rows[:len(rows)], "the rows so far are the full run's first rows"
    stop_time = 10.0                                   # the SSD's; the bar is a fraction of it
    assert (len(rows) - 1) * 1e-3 >= percent / 100 * stop_time - 1e-3
    assert len(rows) < len(reference_rows), "stopped before the end"
    assert f"interrupted by {signal.Signals(signum).name}" in stderr and str(partial) in stderr
    cli.assert_empty(p.tmpdir)


@SIGNALS
def test_a_signal_while_the_fmus_are_unpacked_leaves_nothing(cli, reference, tmp_path, signum):
    out = tmp_path / "results.csv"
    out.write_text(reference)
    before = digest(out)
    p = cli.popen(*RUN, "-o", out)
    started = time.perf_counter()
    while not cli.temporaries(p.tmpdir, "abs-cosim-plant-*"):        # the plant's FMU being unpacked
        assert p.poll() is None, p.communicate()
        assert time.perf_counter() - started < 120, "no FMU was unpacked"
        time.sleep(0.001)
    p.send_signal(signum)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 128 + signum, (stdout, stderr)
    assert "Traceback" not in stderr
    assert digest(out) == before
    assert not (tmp_path / "results.interrupted.csv").exists(), "no rows were computed"
    cli.assert_empty(p.tmpdir)


def test_the_same_run_uninterrupted_writes_the_reference(cli, reference, tmp_path):
    """The control: without a signal the same command exits 0 with the same rows (so the checks
    above compare with a deterministic result)."""
    out = tmp_path / "results.csv"
    p = cli(*RUN, "-o", out)
    assert p.returncode == 0, p.stderr
    assert out.read_text() == reference


def test_a_signal_while_the_command_line_starts_ends_it_quietly(cli):
    """A SIGINT after the command line's module is imported but before main() handles signals (the
    window of its imports): recorded by the handler the module installs first, then main() ends with
    130 and one line. Before: Python's default handler raised a KeyboardInterrupt traceback there."""
    code = ("import os, signal, sys; sys.argv[0] = 'abs-cosim'; import cosim.cli; "
            "os.kill(os.getpid(), signal.SIGINT); sys.exit(cosim.cli.main(['--version']))")
    p = cli.python("-c", code)
    assert p.returncode == 130, (p.stdout, p.stderr)
    assert p.stderr == "abs-cosim: interrupted\n"
    assert p.stdout == "", "stopped before the command ran"


def test_sigterm_during_report_exits_143_and_leaves_nothing_in_tmpdir(cli, fmus, tmp_path):
    """The report runs on a local Dask cluster: its scratch space and the workers' unpacked FMUs live in
    the command's own temporary folder (cosim.files.temporary_files_in), which goes however the
    command ends. Before: 7 entries left in TMPDIR and exit 130. The signal is sent once the workers'
    scratch space exists (the cluster is up)."""
    p = cli.popen("report", "-o", tmp_path / "rep", "--quick", "--seeds", "2", "--jobs", "1")
    started = time.perf_counter()
    while not cli.temporaries(p.tmpdir, "dask-scratch-space"):
        assert p.poll() is None, p.communicate()
        assert time.perf_counter() - started < 300, "the report's cluster did not start"
        time.sleep(0.01)
    p.send_signal(signal.SIGTERM)
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 143, (stdout, stderr)
    assert "Traceback" not in stderr
    cli.assert_empty(p.tmpdir)

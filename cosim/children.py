"""Child processes (pythonfmu's build, the C compiler, fmutool) that leave nothing behind.

A child runs in its own process group with its temporary files in a folder of ours (:func:`child_env`,
a :func:`cosim.files.temporary_folder`). When the wait ends other than normally - a timeout, Ctrl-C or
SIGTERM (raised in the parent as :class:`cosim.interrupts.Interrupted`) - the whole group is killed
(a compiler's ``cc1``/``as``, a wrapper's grandchildren) and reaped before the exception goes on, so
the caller's folder can then be removed with nothing still writing into it.
"""
from __future__ import annotations

import os
import signal
import subprocess
from typing import Mapping, Sequence


def child_env(folder: str | os.PathLike, base: Mapping[str, str] | None = None, **extra: str) -> dict[str, str]:
    """The environment for a child whose temporary files must stay inside ``folder``: ``base``
    (default this process's environment) plus ``extra``, with TMPDIR, TMP and TEMP set to ``folder``."""
    env = dict(os.environ if base is None else base, **extra)
    env.update(TMPDIR=str(folder), TMP=str(folder), TEMP=str(folder))
    return env


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait()


def run_child(cmd: Sequence[str], env: Mapping[str, str] | None = None, cwd: str | os.PathLike | None = None,
              timeout: float | None = None) -> subprocess.CompletedProcess:
    """``cmd`` with its output captured (text); :class:`subprocess.TimeoutExpired` after ``timeout``
    seconds. On any exit but a normal one the child's process group is killed first."""
    proc = subprocess.Popen(list(cmd), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=None if env is None else dict(env), cwd=cwd, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    except BaseException:
        _kill_group(proc)
        raise
    try:   # a grandchild that outlived its parent (a wrapper that did not wait) goes too
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    return subprocess.CompletedProcess(list(cmd), proc.returncode, stdout, stderr)

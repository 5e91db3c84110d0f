"""Ctrl-C (SIGINT) and SIGTERM while FMUs run: deferred to a point between FMI calls.

A pythonfmu FMU runs its model in this process's Python interpreter, so a ``KeyboardInterrupt``
raised by Python's default SIGINT handler lands inside the FMU's own Python code: the FMU then
returns fmi2Fatal, and freeing such an instance afterwards crashes the process (pythonfmu 0.7.0
releases its objects twice). So while FMUs are driven, :func:`hold` replaces the handlers of SIGINT
and SIGTERM by one that only records the signal. The master looks at :func:`pending` between
communication steps and stops there; when the outermost :func:`hold` ends (after the FMUs were
terminated and freed), the signal is raised as :class:`Interrupted`, a ``KeyboardInterrupt``, so
callers that know nothing of this see what they would have seen without it, only at a safe point.

A third signal while one is pending gives up waiting (an FMU that hangs in a call): the previous
handlers are restored and the signal is delivered to them at once.

The command line's handlers raise :class:`Interrupted` at once; when that lands where Python ignores
exceptions (a weakref callback or ``__del__``, e.g. importlib's module-lock clean-up) it would only
print "Exception ignored in ..." and be lost: the command line's ``sys.unraisablehook`` keeps it
quiet and remembers it (:func:`swallowed`), the next :func:`hold` raises it on entry, and the command
line ends with the signal's exit code.

Handlers can only be installed in the main thread; elsewhere :func:`hold` does nothing (signals are
delivered to the main thread only). A signal whose previous handler was ``SIG_IGN`` stays ignored.
"""
from __future__ import annotations

import signal
import sys
import threading
from contextlib import contextmanager
from typing import Any, Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)

_depth = 0
_pending: int | None = None
_count = 0
_previous: dict[int, Any] = {}
_received: int | None = None
_swallowed: int | None = None


class Interrupted(KeyboardInterrupt):
    """The run was stopped by ``signum`` at a safe point; ``result`` holds what was computed, if any."""

    def __init__(self, signum: int, result: Any = None):
        self.signum = signum
        self.result = result
        super().__init__(f"interrupted by {signal.Signals(signum).name}")

    @property
    def exit_code(self) -> int:
        """The shell's convention for a process ended by a signal: 128 + the signal number."""
        return 128 + self.signum


def pending() -> int | None:
    """The signal received while held (not yet raised), or None."""
    return _pending


def _record(signum, _frame) -> None:
    global _pending, _count, _received
    if _pending is None:
        _pending = signum
    if _received is None:
        _received = signum
    _count += 1
    if _count >= 3:           # the user insists: stop waiting for a safe point
        _restore()
        signal.raise_signal(signum)


def _restore() -> None:
    for signum, handler in _previous.items():
        signal.signal(signum, handler)
    _previous.clear()


@contextmanager
def hold() -> Iterator[None]:
    """Defer SIGINT and SIGTERM for the duration (re-entrant); raise :class:`Interrupted` at the end of
    the outermost one if a signal came meanwhile (unless an :class:`Interrupted` is already raised)."""
    global _depth, _pending, _count, _swallowed
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _depth == 0 and _swallowed is not None:     # an interrupt Python ignored: act on it now
        signum, _swallowed = _swallowed, None
        raise Interrupted(signum)
    if _depth == 0:
        for signum in SIGNALS:
            previous = signal.getsignal(signum)
            if previous is signal.SIG_IGN or previous is None:
                continue
            _previous[signum] = previous
            signal.signal(signum, _record)
    _depth += 1
    raised = False
    try:
        yield
    except Interrupted:
        raised = True
        raise
    finally:
        _depth -= 1
        if _depth == 0:
            _restore()
            held, _pending, _count = _pending, None, 0
            if held is not None and not raised:
                raise Interrupted(held)


def swallowed() -> int | None:
    """A signal whose :class:`Interrupted` Python ignored (raised inside a weakref callback or a
    ``__del__``) and nothing has acted on yet, or None."""
    return _swallowed


def received() -> int | None:
    """The first SIGINT/SIGTERM this module's handlers (held or not) received in this process, or None."""
    return _received


def install_command_line_handlers() -> None:
    """For a command line: SIGINT and SIGTERM raise :class:`Interrupted` (so clean-up blocks run and the
    exit code is 130 or 143, instead of dying at once from SIGTERM with temp folders left), and the
    signal is remembered (:func:`received`): C code that imports a module can turn the exception into
    an ImportError, which the command line must still report as the interrupt it was."""
    if threading.current_thread() is not threading.main_thread():
        return

    def raise_interrupted(signum, _frame):
        global _received
        if _received is None:
            _received = signum
        raise Interrupted(signum)

    for signum in SIGNALS:
        if signal.getsignal(signum) in (signal.SIG_DFL, signal.default_int_handler):
            signal.signal(signum, raise_interrupted)
    if getattr(sys.unraisablehook, "__module__", None) != __name__:
        previous = sys.unraisablehook

        def unraisable(info):
            global _swallowed
            if isinstance(info.exc_value, Interrupted):   # not lost, not a traceback: acted on later
                if _swallowed is None:
                    _swallowed = info.exc_value.signum
                return
            previous(info)

        sys.unraisablehook = unraisable


def handles(pid: int, signum: int) -> bool:
    """True when process ``pid`` has a handler installed for ``signum`` (Linux: the SigCgt mask of
    /proc/<pid>/status). Tests use it to signal a command line only once it handles the signal: a
    signal during the interpreter's own start-up ends it the default way, before any of its code ran."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("SigCgt:"):
                    return bool(int(line.split()[1], 16) >> (signum - 1) & 1)
    except OSError:
        pass
    return False


def wait_until_handled(proc, signum: int, timeout: float = 60.0) -> None:
    """Wait until the child ``proc`` (a ``subprocess.Popen``) handles ``signum`` (:func:`handles`), has
    ended, or ``timeout`` seconds have passed."""
    import time

    started = time.perf_counter()
    while not handles(proc.pid, signum) and proc.poll() is None and time.perf_counter() - started < timeout:
        time.sleep(0.002)

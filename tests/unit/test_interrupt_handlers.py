"""The command line's signal handlers (cosim/interrupts.py) when Python ignores the exception they raise.

A SIGINT that arrives while Python runs a weakref callback or a ``__del__`` (seen in CI: importlib's
module-lock clean-up during an import) makes the handler's :class:`Interrupted` an "unraisable"
exception: Python printed "Exception ignored in ..." with a traceback and went on as if nothing had
happened. Now the command line's ``sys.unraisablehook`` keeps it quiet and remembers it, and the next
``hold()`` raises it. Checked in a child interpreter (handlers are process-wide).
"""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

CHILD = r"""
import signal
from cosim import interrupts

interrupts.install_command_line_handlers()

class Finalized:
    def __del__(self):
        signal.raise_signal(signal.SIGINT)
        for _ in range(1000):      # the Python handler runs here, inside __del__
            pass

Finalized()
print("swallowed", interrupts.swallowed())
try:
    with interrupts.hold():
        print("not reached")
except interrupts.Interrupted as stop:
    print("raised", stop.signum, stop.exit_code)
print("after", interrupts.swallowed())
"""


def test_an_interrupt_python_ignores_is_kept_quiet_and_raised_by_the_next_hold():
    p = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split("\n") == ["swallowed 2", "raised 2 130", "after None", ""], p.stdout
    assert p.stderr == ""                      # no "Exception ignored in ..." traceback


def test_other_unraisable_exceptions_still_reach_the_previous_hook():
    code = CHILD.split("class Finalized")[0] + r"""
class Broken:
    def __del__(self):
        raise RuntimeError("a real bug in a finalizer")

Broken()
print("swallowed", interrupts.swallowed())
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout == "swallowed None\n"
    assert "Exception ignored" in p.stderr and "a real bug in a finalizer" in p.stderr

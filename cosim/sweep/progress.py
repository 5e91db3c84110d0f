"""A text progress bar on stderr: runs done, runs per second, time left, failures."""
from __future__ import annotations

import math
import sys
import time
from typing import Callable


class Progress:
    """Redrawn in place on a terminal, a line per 10 % otherwise.

    ``enabled`` False makes it silent; a callable is called as ``callable(done, total, label)``.
    ``title`` starts the line (``report``, ``sweep``).
    """

    def __init__(self, total: int, enabled: bool | Callable[[int, int, str], None] = True, stream=None,
                 title: str = "report"):
        self.total, self.done, self.failed, self.start = max(total, 1), 0, 0, time.perf_counter()
        self.callback = enabled if callable(enabled) else None
        self.enabled = bool(enabled) and self.callback is None
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.title = title
        self._last_decile = -1
        self._counted = 0          # runs done in this process (the rate), not skipped or counted at once
        self.label = ""

    def restart_clock(self) -> None:
        """Measure the rate from now on (after the cluster started)."""
        self.start = time.perf_counter()
        self._counted = 0

    def update(self, label: str = "", n: int = 1, failed: bool = False, timed: bool = True) -> None:
        self.done += n
        self._counted += n if timed else 0
        self.failed += int(failed)
        if label:
            self.label = label
        if self.callback:
            self.callback(self.done, self.total, self.label)
        if not self.enabled:
            return
        frac = min(self.done / self.total, 1.0)
        elapsed = time.perf_counter() - self.start
        rate = self._counted / elapsed if elapsed > 0 else math.nan
        eta = (self.total - self.done) / rate if rate > 0 else math.nan
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        fails = f", {self.failed} failed" if self.failed else ""
        text = (f"{self.title} [{bar}] {self.done}/{self.total} runs {100 * frac:3.0f}%  {rate:.2f} runs/s, "
                f"{duration(elapsed)} elapsed, ~{duration(eta)} left{fails}  {self.label}")
        if self.tty:
            self.stream.write("\r" + text[:160].ljust(160))
        elif int(10 * frac) != self._last_decile:
            self._last_decile = int(10 * frac)
            self.stream.write(text + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        if self.enabled:
            self.stream.write(("\r" + " " * 160 + "\r" if self.tty else "") + text + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def duration(seconds: float) -> str:
    """A duration as "42s" or "3m05s" ("?" if not finite)."""
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    return f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"


def value_text(value, unit: str = "") -> str:
    """A column value for people: numbers to 6 significant digits, with the unit."""
    if isinstance(value, float):
        text = f"{value:.6g}"
    else:
        text = str(value)
    return f"{text} {unit}" if unit else text


def run_label(item: dict, columns: dict[str, dict[str, str]]) -> str:
    """``case name=value unit, ...`` for the progress bar (units as stored, e.g. km/h as written)."""
    values = ", ".join(f"{k}={value_text(v, columns.get(k, {}).get('unit', ''))}" for k, v in item["columns"].items())
    return f"{item['case']} {values}"[:70]

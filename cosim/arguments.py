"""The command line's checks of what a user typed, done before any work (:mod:`cosim.cli`).

Each check raises :class:`UsageError` with one line that names the option, what was given and what is
allowed; the command line prints it and exits 2. Checks that need nothing but the command line (a
number's range, a path's folder, a file format, the form ``component.variable=value``) run before
anything is built or simulated; those that need the system (does ``plant.v0`` exist?) run as soon as
the system is read, before any FMU is instantiated.
"""
from __future__ import annotations

import difflib
import fnmatch
import math
import os
import sys
from pathlib import Path
from typing import Callable, Iterable, Sequence


class UsageError(Exception):
    """A user error: printed as one line, exit code 2."""


def one_line(text: object) -> str:
    """``text`` on one line: an FMU's log message may span several (pythonfmu puts the exception that
    names the bad parameter on the second line), so the lines are joined, not cut."""
    return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())


def close_matches(word: str, choices: Iterable[str], n: int = 3) -> str:
    """``"; did you mean X or Y?"`` for the choices that look like ``word`` ("" when none does)."""
    found = difflib.get_close_matches(word, list(choices), n=n, cutoff=0.6)
    return f"; did you mean {' or '.join(found)}?" if found else ""


# -- numbers --------------------------------------------------------------------------------------
def positive(option: str, value: float | None, unit: str = "s", what: str = "") -> float | None:
    """``value`` when it is a finite number > 0 (or None, not given)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise UsageError(f"{option} {value!r} is not allowed: {what or 'it'} must be a finite number > 0 {unit}")
    return value


def in_range(option: str, value: float | None, low: float, high: float, unit: str, what: str) -> float | None:
    if value is not None and not (math.isfinite(value) and low <= value <= high):
        raise UsageError(f"{option} {value!r} is not allowed: {what} must be in [{low:g}, {high:g}] {unit}")
    return value


# -- paths ----------------------------------------------------------------------------------------
def writable(path: str | None, what: str) -> Path | None:
    """Check before any work that ``path`` can be written (so that nothing is lost at the end)."""
    if path is None:
        return None
    from .files import is_special, target

    out = Path(path)
    real = target(out)               # a symbolic link is written through: check where it leads
    folder = real.parent
    if real.is_dir():
        raise UsageError(f"cannot write {what} {out}: it is a folder")
    if is_special(real):             # a device or FIFO is written in place, never replaced
        if not os.access(real, os.W_OK):
            raise UsageError(f"cannot write {what} {out}: permission denied")
        return out
    if not folder.is_dir():
        raise UsageError(f"cannot write {what} {out}: folder {out.parent} does not exist")
    if not os.access(folder, os.W_OK) or (real.exists() and not os.access(real, os.W_OK)):
        raise UsageError(f"cannot write {what} {out}: permission denied")
    return out


def writable_folder(path: str | Path, what: str) -> Path:
    """Check before any work that the folder ``path`` exists and is writable or can be created."""
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"cannot write {what} into {folder}: it is not a folder")
    existing = folder
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"cannot write {what} into {folder}: {existing} is not writable")
    return folder


def readable_folder(option: str, path: str | None) -> Path | None:
    if path is None:
        return None
    folder = Path(path)
    if not folder.is_dir():
        raise UsageError(f"{option} {folder}: {'not a folder' if folder.exists() else 'no such folder'}")
    return folder


def distinct(*outputs: tuple[str, Path | None]) -> None:
    """Two outputs of one command must not be the same file (the second would overwrite the first)."""
    from .files import target

    seen: dict[Path, str] = {}
    for option, out in outputs:
        if out is None:
            continue
        real = target(out)
        if real in seen:
            raise UsageError(f"{seen[real]} and {option} name the same file {out}: give each its own path")
        seen[real] = option


def write_atomically(out: Path, write: Callable[[str], object]) -> None:
    """``write(tmp_path)`` then rename onto ``out``'s target (:func:`cosim.files.atomic_write`: a
    failure never leaves a half-written file; symlinks followed, permissions kept, devices written)."""
    from .files import atomic_write

    try:
        atomic_write(out, write)
    except OSError as error:            # e.g. a full disk, or -o /dev/full
        raise UsageError(f"cannot write {out}: {error.strerror or error}") from None


# -- parameters and signals -------------------------------------------------------------------------
def param_items(items: Sequence[str]) -> list[tuple[str, str, str]]:
    """``--param`` items as (component, variable, value), checked for their form only."""
    out = []
    for item in items:
        name, eq, value = item.partition("=")
        comp, dot, var = name.partition(".")
        if not eq or not dot or not comp.strip() or not var.strip():
            raise UsageError(f"--param {item!r}: expected component.variable=value, e.g. plant.v0=15")
        out.append((comp.strip(), var.strip(), value.strip()))
    return out


def parse_params(items: Sequence[str], components: Sequence[str]) -> dict[str, dict[str, str]]:
    """``--param`` items as component -> {variable: value}; every component must exist."""
    out: dict[str, dict[str, str]] = {}
    for comp, var, value in param_items(items):
        if comp not in components:
            raise UsageError(f"--param {comp}.{var}={value}: no component {comp!r}; components: "
                             f"{', '.join(components)}{close_matches(comp, components)}")
        out.setdefault(comp, {})[var] = value
    return out


def signal_patterns(items: Sequence[str]) -> list[str]:
    """``--signals`` items (comma-separated, repeatable) as a list of names or shell patterns."""
    patterns = [p.strip() for item in items for p in item.split(",")]
    bad = [p for p in patterns if not p]
    if bad or not patterns:
        raise UsageError("--signals: expected component.variable names or patterns, separated by commas, "
                         "e.g. --signals plant.slip,controller.*")
    return patterns


def select_signals(patterns: Sequence[str], names: Sequence[str]) -> list[str]:
    """The recorded signals that ``patterns`` pick, in the order they are recorded; a pattern that
    picks nothing is an error naming the closest signals."""
    chosen = set()
    for pattern in patterns:
        hits = [n for n in names if fnmatch.fnmatchcase(n, pattern)]
        if not hits:
            raise UsageError(f"--signals {pattern}: no such signal{close_matches(pattern, names)} "
                             f"(signals are component.output; 'abs-cosim info SYSTEM' lists them)")
        chosen.update(hits)
    return [n for n in names if n in chosen]


class Progress:
    """A one-line progress bar on stderr (only when stderr is a terminal)."""

    def __init__(self, label: str):
        self.label = label
        self.tty = sys.stderr.isatty()

    def __call__(self, fraction: float) -> None:
        if self.tty:
            n = int(30 * min(fraction, 1.0))
            sys.stderr.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {100 * fraction:3.0f}% (upper bound)")
            sys.stderr.flush()

    def done(self) -> None:
        if self.tty:
            sys.stderr.write("\r" + " " * (len(self.label) + 60) + "\r")

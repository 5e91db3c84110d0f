"""Build stamps: ``<output>.sha256`` beside each built file (an FMU, a packed ``.ssp``).

A stamp holds two fingerprints: of the inputs the output was made from (the caller's, e.g.
:func:`cosim.build.fingerprint`) and of the output itself as written (SHA-256 of its bytes). An output is
up to date only when both match: a changed input rebuilds it, and so does an output that was damaged
or replaced after it was built (a corrupt file is never reported "up to date"). A stamp of an older
format (the inputs only) is not a match, so the first build after an upgrade rebuilds once.

Stamps are written through :func:`cosim.files.replacing` after their output: two builds running at
once in one folder each write their own files, and a stamp that ends up describing the other build's
output only makes the next build redo the work, never skip it.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

from .files import replacing


def stamp_path(output: str | os.PathLike) -> Path:
    out = Path(output)
    return out.with_name(out.name + ".sha256")


def file_digest(path: str | os.PathLike) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            digest.update(chunk)
    return digest.hexdigest()


def read(output: str | os.PathLike) -> dict[str, str]:
    """The stamp of ``output`` as ``{"inputs": ..., "output": ...}`` ({} when missing or unreadable)."""
    try:
        lines = stamp_path(output).read_text().split("\n")
    except (OSError, UnicodeDecodeError):
        return {}
    fields = dict(line.split(" ", 1) for line in lines if " " in line)
    return fields if {"inputs", "output"} <= set(fields) else {}


def up_to_date(output: str | os.PathLike, inputs: str) -> bool:
    """True when ``output`` exists, was made from ``inputs`` and has not changed since."""
    stamp = read(output)
    if stamp.get("inputs") != inputs or not Path(output).is_file():
        return False
    try:
        return file_digest(output) == stamp["output"]
    except OSError:
        return False


def write(output: str | os.PathLike, inputs: str) -> None:
    """Record that ``output`` (as it is now) was made from ``inputs``."""
    text = f"inputs {inputs}\noutput {file_digest(output)}\n"
    with replacing(stamp_path(output), suffix=".partial") as tmp:
        tmp.write_text(text)

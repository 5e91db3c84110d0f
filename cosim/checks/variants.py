"""Broken copies of systems and FMUs, for the misuse tests and the reliability table
(:mod:`cosim.checks.reliability`): an ``.ssp`` unpacked, changed and packed again, an FMU with members
added or replaced (a zip bomb, a ``../`` member, an empty model description)."""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Callable, Mapping

def one_line(p) -> bool:
    """Did the finished command ``p`` (a CompletedProcess) fail with one line on stderr and no traceback?"""
    return "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1


#: A zip bomb's member: this many bytes of zeros (deflate packs them ~1000:1, so ~300 kB).
BOMB_BYTES = 300 * 2**20


def unpack(archive: Path, folder: Path) -> Path:
    """``archive`` (an .ssp) unpacked into the new folder ``folder``."""
    folder.mkdir(parents=True)
    with zipfile.ZipFile(archive) as zf:
        zf.extractall(folder)
    return folder


def pack(folder: Path, out: Path) -> Path:
    """Every file of ``folder`` into the zip ``out`` (names relative to ``folder``)."""
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(folder).as_posix())
    return out


def edit(path: Path, old: str, new: str) -> None:
    """Replace the first ``old`` in the text file ``path`` by ``new`` (``old`` must be there)."""
    text = path.read_text(encoding="utf-8")
    if old not in text:
        raise ValueError(f"{path}: {old!r} not found")
    path.write_text(text.replace(old, new, 1), encoding="utf-8")


def variant(archive: Path, folder: Path, change: Callable[[Path], object]) -> Path:
    """A copy of the .ssp ``archive`` changed by ``change(unpacked folder)``, packed as ``folder``.ssp."""
    change(unpack(archive, folder))
    return pack(folder, folder.with_suffix(".ssp"))


def fmu(source: Path, out: Path, extra: Mapping[str, bytes | int] | None = None,
        replace: Mapping[str, bytes] | None = None) -> Path:
    """A copy of the FMU ``source`` with members added (``extra``: name -> bytes, or a number of bytes of
    zeros written as one deflated member: a zip bomb) or replaced."""
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            dst.writestr(info.filename, (replace or {}).get(info.filename, src.read(info)))
        for name, data in (extra or {}).items():
            if isinstance(data, int):
                with dst.open(name, "w", force_zip64=True) as f:
                    for _ in range(data // 2**20):
                        f.write(bytes(2**20))
            else:
                dst.writestr(name, data)
    return out


#: Broken FMUs: label -> (the :func:`fmu` arguments, words the refusal names).
BAD_FMUS: dict[str, tuple[dict, tuple[str, ...]]] = {
    "zip bomb (300 MB of zeros)": ({"extra": {"resources/zeros.bin": BOMB_BYTES}}, ("zip bomb", "zeros.bin")),
    "member ../../evil.txt": ({"extra": {"../../evil.txt": b"x"}}, ("climbs out", "evil.txt")),
    "member /tmp/evil.txt": ({"extra": {"/tmp/evil.txt": b"x"}}, ("absolute path",)),
    "empty modelDescription.xml": ({"replace": {"modelDescription.xml": b""}}, ("modelDescription.xml is empty",)),
    "modelDescription.xml not XML": ({"replace": {"modelDescription.xml": b"<fmiModelDescription"}},
                                     ("not well-formed XML",)),
}

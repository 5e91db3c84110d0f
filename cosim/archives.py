"""Reading zip archives (``.fmu``, ``.ssp``) from users without trusting them: one set of limits and one
confinement rule for every archive the project opens.

An archive is checked before anything is read from it (:func:`check`) and unpacked only by
:func:`extract`, which counts the bytes it writes (a member's declared size may lie; Python's
``zipfile`` never yields more than the declared size and raises on a CRC mismatch). Refused, with an
:class:`ArchiveError` that names the archive and the member:

* not a zip file, or a corrupt member (CRC or deflate error);
* more members than :attr:`Limits.members`;
* more unpacked bytes in all than :attr:`Limits.total_bytes`, or one member larger than
  :attr:`Limits.member_bytes`;
* a member compressed more than :attr:`Limits.ratio` : 1 (a zip bomb; members under 1 KiB compressed
  are allowed up to ratio x 1 KiB);
* a member whose name is absolute or climbs out of the archive (``../``), a symbolic link or a
  device (the unpacked folder holds regular files and folders only).

The limits (:data:`FMU_LIMITS`, :data:`SSP_LIMITS`) are far above this project's archives (an FMU
here: 28-36 members, ~0.85 MB unpacked, stored uncompressed; an ``.ssp``: 7 members, ~2.5 MB
unpacked, ratio < 6), while a bomb is refused from its declared sizes before a byte is written.
"""
from __future__ import annotations

import os
import stat
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import PurePosixPath


class ArchiveError(ValueError):
    """An archive that is refused: ``"<path>: <reason>"``, the reason naming the member where there is one."""

    def __init__(self, path: str | os.PathLike, reason: str):
        self.path, self.reason = str(path), reason
        super().__init__(f"{path}: {reason}")


@dataclass(frozen=True)
class Limits:
    """What an archive may hold: member count, unpacked bytes in all and per member, compression ratio."""

    members: int
    total_bytes: int
    member_bytes: int
    ratio: int

    def describe(self) -> str:
        return (f"at most {self.members} members, {self.total_bytes // 2**20} MiB unpacked in all, "
                f"{self.member_bytes // 2**20} MiB per member, compression {self.ratio}:1")


#: An FMU: its model description (which fmpy reads whole into memory) is one member, so the member
#: limit bounds that too.
FMU_LIMITS = Limits(members=10_000, total_bytes=1024 * 2**20, member_bytes=256 * 2**20, ratio=100)
#: An ``.ssp``: its FMUs are members (each then unpacked under :data:`FMU_LIMITS`).
SSP_LIMITS = Limits(members=1000, total_bytes=200 * 2**20, member_bytes=200 * 2**20, ratio=100)


def member_problem(name: str) -> str | None:
    """Why the member name ``name`` cannot be unpacked inside a folder (None: it can): absolute, a
    drive, or a ``..`` that climbs out."""
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        return "is an absolute path"
    if "\\" in name:
        return "contains a backslash (zip members use forward slashes)"
    depth = 0
    for part in PurePosixPath(name).parts:
        depth += -1 if part == ".." else (0 if part == "." else 1)
        if depth < 0:
            return "climbs out of the archive (../)"
    return None


def _kind_problem(info: zipfile.ZipInfo) -> str | None:
    mode = info.external_attr >> 16        # Unix mode bits, when the archiver wrote a file type at all
    if stat.S_IFMT(mode) == stat.S_IFLNK:
        return "is a symbolic link"
    if stat.S_IFMT(mode) and not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        return "is not a regular file"
    return None


def check(path: str | os.PathLike, limits: Limits) -> list[zipfile.ZipInfo]:
    """The members of the archive ``path`` if it is within ``limits`` (module docstring), from the
    declared sizes and names; else :class:`ArchiveError`."""
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
    except (zipfile.BadZipFile, OSError, EOFError) as error:
        raise ArchiveError(path, f"not a zip archive ({error})") from None
    if len(infos) > limits.members:
        raise ArchiveError(path, f"{len(infos)} members; at most {limits.members} are allowed")
    total = 0
    for info in infos:
        why = member_problem(info.filename) or _kind_problem(info)
        if why:
            raise ArchiveError(path, f"member {info.filename!r} {why}: refused")
        if info.file_size > limits.ratio * max(info.compress_size, 1024):
            raise ArchiveError(path, f"member {info.filename!r} unpacks to {info.file_size} bytes from "
                               f"{info.compress_size} (more than {limits.ratio}:1): refused as a zip bomb")
        if info.file_size > limits.member_bytes:
            raise ArchiveError(path, f"member {info.filename!r} unpacks to {info.file_size} bytes; at most "
                               f"{limits.member_bytes // 2**20} MiB per member are allowed")
        total += info.file_size
        if total > limits.total_bytes:
            raise ArchiveError(path, f"unpacks to more than {limits.total_bytes // 2**20} MiB in all "
                               f"(at member {info.filename!r}): refused")
    return infos


def extract(path: str | os.PathLike, folder: str | os.PathLike, limits: Limits) -> None:
    """Unpack the archive ``path`` into the existing ``folder`` after :func:`check`, counting what is
    written: a member that yields more than declared, or more than the limits in all, stops it.
    On an error the caller removes ``folder`` (it may hold part of the archive)."""
    infos = check(path, limits)
    root = os.path.realpath(folder)
    total, member = 0, None
    try:
        with zipfile.ZipFile(path) as zf:
            for info in infos:
                member = info.filename
                target = os.path.realpath(os.path.join(root, member))
                if os.path.commonpath([root, target]) != root:     # the names were checked: belt and braces
                    raise ArchiveError(path, f"member {member!r} would be unpacked outside the folder")
                if info.is_dir():
                    os.makedirs(target, exist_ok=True)
                    continue
                os.makedirs(os.path.dirname(target), exist_ok=True)
                written = 0
                with zf.open(info) as src, open(target, "wb") as dst:
                    while chunk := src.read(1 << 20):
                        written += len(chunk)
                        total += len(chunk)
                        if written > info.file_size or total > limits.total_bytes:
                            raise ArchiveError(path, f"member {member!r} unpacks to more than it declares "
                                               f"or beyond {limits.total_bytes // 2**20} MiB in all: refused")
                        dst.write(chunk)
    except zipfile.BadZipFile as error:
        raise ArchiveError(path, f"member {member!r}: not a valid archive ({error})") from None
    except (zlib.error, EOFError) as error:
        raise ArchiveError(path, f"member {member!r} cannot be unpacked ({error})") from None


def read_member(path: str | os.PathLike, name: str, limits: Limits) -> bytes:
    """One member of the archive ``path`` (e.g. ``modelDescription.xml``) after :func:`check`."""
    check(path, limits)
    try:
        with zipfile.ZipFile(path) as zf:
            return zf.read(name)
    except KeyError:
        raise ArchiveError(path, f"has no member {name!r}") from None
    except (zipfile.BadZipFile, zlib.error, EOFError) as error:
        raise ArchiveError(path, f"member {name!r} cannot be read ({error})") from None


def check_fmu(path: str | os.PathLike) -> None:
    """An FMU within :data:`FMU_LIMITS` whose ``modelDescription.xml`` parses as an
    ``fmiModelDescription``; else :class:`ArchiveError` saying which in words (fmpy reports an empty
    model description as "'NoneType' object has no attribute 'startswith'")."""
    from xml.etree import ElementTree as ET

    data = read_member(path, "modelDescription.xml", FMU_LIMITS)
    if not data.strip():
        raise ArchiveError(path, "modelDescription.xml is empty")
    try:
        root = ET.fromstring(data)
    except ET.ParseError as error:
        raise ArchiveError(path, f"modelDescription.xml is not well-formed XML ({error})") from None
    if root.tag != "fmiModelDescription":
        raise ArchiveError(path, f"modelDescription.xml has the root element <{root.tag}>, "
                           "not <fmiModelDescription>")


def is_inside(path: str | os.PathLike, root: str | os.PathLike) -> bool:
    """True when ``path`` (symbolic links resolved) lies inside the folder ``root``."""
    real, base = os.path.realpath(path), os.path.realpath(root)
    return real == base or os.path.commonpath([base, real]) == base


__all__ = ["ArchiveError", "FMU_LIMITS", "Limits", "SSP_LIMITS", "check", "check_fmu", "extract", "is_inside",
           "member_problem", "read_member"]

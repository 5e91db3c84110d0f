"""Writing an output file so that a failure or an interrupt never leaves it half-written.

:func:`atomic_write` writes to a temporary file beside the target and renames it over the target,
writing *to* the path the user named rather than replacing whatever the name is:

* a symbolic link is followed: the file it points to is replaced and the link stays a link;
* an existing file keeps its permission bits (a 0600 file stays 0600) and, where allowed, its owner;
  a new file gets ``0666 & ~umask`` like any file a program creates;
* a path that exists but is not a regular file (``/dev/null``, ``/dev/full``, a FIFO, a socket) is
  written directly, never renamed over: a device node is never replaced.

Every temporary output of the project goes through two context managers, so that no exit path (an
error, Ctrl-C, SIGTERM turned into :class:`cosim.interrupts.Interrupted`) leaves one behind:

* :func:`replacing` - a uniquely named temporary file beside a target, renamed onto it when the block
  ends normally and removed on every other exit (two processes writing one target each write their
  own file; the target is always a complete one);
* :func:`temporary_folder` - a new folder (in TMPDIR, or where asked), removed with everything in it
  when the block ends, however it ends. Child processes get it as their TMPDIR
  (:func:`cosim.children.child_env`), so that what they leave when they are stopped goes with it;
  the command line runs every command inside one (:func:`temporary_files_in`), so that nothing a
  command or a library it uses leaves in TMPDIR outlives the command.
"""
from __future__ import annotations

import os
import shutil
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator


def target(path: str | os.PathLike) -> Path:
    """The file that writing to ``path`` changes: ``path`` with every symbolic link resolved."""
    return Path(os.path.realpath(path))


def is_special(path: str | os.PathLike) -> bool:
    """True when ``path`` exists and is not a regular file or folder (a device, FIFO or socket)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def replacing(target: str | os.PathLike, mode: int | None = None, suffix: str | None = None) -> Iterator[Path]:
    """A new, uniquely named temporary file beside ``target`` to write; renamed onto ``target`` when
    the block ends normally, removed on every other exit. It ends in ``suffix``, by default the
    target's (writers such as matplotlib infer the format from it; a build passes ``.partial`` so that
    a glob for ``*.fmu`` never sees it). Its permission bits become ``mode``, else ``0666 & ~umask``
    (``mkstemp`` makes it 0600)."""
    out = Path(target)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=out.suffix if suffix is None else suffix,
                               dir=out.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask() if mode is None else mode)
        os.replace(tmp, out)
    finally:
        Path(tmp).unlink(missing_ok=True)


@contextmanager
def temporary_folder(label: str, parent: str | os.PathLike | None = None) -> Iterator[Path]:
    """A new folder ``abs-cosim-<label>-...`` (in TMPDIR unless ``parent``), removed with its contents
    when the block ends, however it ends."""
    folder = tempfile.mkdtemp(prefix=f"abs-cosim-{ascii_name(label)}-", dir=parent)
    try:
        yield Path(folder)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@contextmanager
def temporary_files_in(folder: str | os.PathLike) -> Iterator[None]:
    """Within the block, every temporary file of this process (``tempfile``) and of the processes it
    starts (TMPDIR, TMP, TEMP) goes into ``folder``; the previous settings come back afterwards. With
    a :func:`temporary_folder` around it, whatever a library or a stopped worker process leaves behind
    (Dask's scratch space, a worker's unpacked FMUs) goes with the folder."""
    names = ("TMPDIR", "TMP", "TEMP")
    saved = {name: os.environ.get(name) for name in names}
    saved_tempdir = tempfile.tempdir
    os.environ.update(dict.fromkeys(names, str(folder)))
    tempfile.tempdir = str(folder)
    try:
        yield
    finally:
        tempfile.tempdir = saved_tempdir
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def atomic_write(path: str | os.PathLike, write: Callable[[str], object]) -> Path:
    """``write(tmp_path)`` then rename onto the target of ``path`` (see the module's rules); returns
    the file written. On any error (or KeyboardInterrupt) the temporary file is removed and the
    target is as it was."""
    out = target(path)
    if is_special(out):
        write(str(out))
        return out
    try:
        existing = os.stat(out)
    except FileNotFoundError:
        existing = None
    with replacing(out, None if existing is None else stat.S_IMODE(existing.st_mode)) as tmp:
        write(str(tmp))
        if existing is not None:
            try:
                os.chown(tmp, existing.st_uid, existing.st_gid)
            except OSError:
                pass              # only the owner's group or root may change it: keep ours
    return out


#: Folders tried, in order, for unpacking FMUs when the temporary folder's path is not ASCII.
ASCII_TEMP_CANDIDATES = ("/tmp", "/var/tmp")


def ascii_name(text: str, limit: int = 40) -> str:
    """``text`` as a file-name fragment of ASCII letters, digits, ``-`` and ``_``; when anything had to
    be dropped, a short hash of the original keeps distinct names distinct."""
    import hashlib
    import re

    safe = re.sub(r"[^A-Za-z0-9_-]+", "_", text)[:limit].strip("_")
    if safe == text:
        return safe
    return f"{safe}_{hashlib.sha256(text.encode('utf-8', 'surrogatepass')).hexdigest()[:8]}".lstrip("_")


def ascii_temp_root() -> str:
    """A folder for temporary files whose path is ASCII: the usual one (``TMPDIR`` etc.) when its path
    is ASCII, else the first writable of :data:`ASCII_TEMP_CANDIDATES` (pythonfmu 0.7.0 cannot load
    an FMU unpacked under a non-ASCII path: the process crashes)."""
    usual = tempfile.gettempdir()
    if usual.isascii():
        return usual
    for folder in ASCII_TEMP_CANDIDATES:
        if os.path.isdir(folder) and os.access(folder, os.W_OK | os.X_OK):
            return folder
    raise OSError(f"the temporary folder {usual} is not an ASCII path and none of "
                  f"{', '.join(ASCII_TEMP_CANDIDATES)} is writable: FMUs cannot be unpacked "
                  "(set TMPDIR to an ASCII path)")


def unpack_folder(label: str) -> str:
    """A new temporary folder to unpack an FMU into, named ``abs-cosim-<label>-...``, whose whole path
    is ASCII whatever ``label`` (an instance name) and ``TMPDIR`` are (see :func:`ascii_temp_root`)."""
    return tempfile.mkdtemp(prefix=f"abs-cosim-{ascii_name(label)}-", dir=ascii_temp_root())

"""One sweep at a time per output folder: two sweeps into one folder would each run and store every
run the other has not stored yet, so both would store it.

On a local (or NFS) file system the lock is ``fcntl.flock`` on ``DIR/.lock``: the kernel releases it
when its process ends, however it ends, so a crashed or killed sweep never leaves it stuck. The file
says who holds it (host, pid, since when), for the message of a sweep that finds it taken.

An object store (an fsspec URL such as ``s3://``) has no locks: there the file is a lease that its
holder renews every :data:`LEASE_SECONDS` / 3 while it runs. A lease not renewed for LEASE_SECONDS
(its sweep crashed) is taken over. Two sweeps starting within the same second on an object store may
still both think they won; on a file system the lock is exact.
"""
from __future__ import annotations

import contextlib
import json
import os
import socket
import time
import uuid

from .store import Folder

LOCK_FILE = ".lock"
LEASE_SECONDS = 60.0


class FolderBusy(RuntimeError):
    """Another sweep is writing into the folder."""


def _owner() -> dict:
    return {"host": socket.gethostname(), "pid": os.getpid(), "since": time.strftime("%Y-%m-%d %H:%M:%S"),
            "token": uuid.uuid4().hex}


def _busy(folder: Folder, owner: dict) -> FolderBusy:
    who = f"pid {owner.get('pid', '?')} on {owner.get('host', '?')}, since {owner.get('since', '?')}"
    return FolderBusy(f"{folder} is being written by another sweep ({who}); wait for it to finish, stop it, "
                      f"or choose another folder (-o)")


class FolderLock:
    """``with FolderLock(folder):`` holds the folder for this process; FolderBusy if another holds it."""

    def __init__(self, folder: Folder):
        self.folder = folder
        self.owner = _owner()
        self.fd: int | None = None
        self.renewed = 0.0

    def __enter__(self) -> "FolderLock":
        if self.folder.local:
            self._flock()
        else:
            self._lease()
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            os.close(self.fd)              # closing releases the flock
            self.fd = None
        elif not self.folder.local:
            with contextlib.suppress(Exception):
                if self._read().get("token") == self.owner["token"]:
                    self.folder.fs.rm_file(self.folder.path(LOCK_FILE))

    def _flock(self) -> None:
        import fcntl

        path = self.folder.path(LOCK_FILE)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                owner = json.loads(os.pread(fd, 4096, 0) or b"{}")
            except ValueError:
                owner = {}
            os.close(fd)
            raise _busy(self.folder, owner) from None
        with contextlib.suppress(OSError):        # who holds it only makes the message better: a full
            os.ftruncate(fd, 0)                    # disk must not stop the sweep here (its first part will)
            os.pwrite(fd, json.dumps(self.owner).encode(), 0)
        self.fd = fd

    def _read(self) -> dict:
        try:
            return json.loads(self.folder.read_text(LOCK_FILE) or "{}")
        except (FileNotFoundError, ValueError):
            return {}

    def _lease(self) -> None:
        held = self._read()
        if held and held.get("token") != self.owner["token"] and held.get("expires", 0) > time.time():
            raise _busy(self.folder, held)
        self.renew(force=True)
        time.sleep(0.5)                    # a sweep that wrote at the same moment: the last writer wins
        if self._read().get("token") != self.owner["token"]:
            raise _busy(self.folder, self._read())

    def renew(self, force: bool = False) -> None:
        """Renew a lease (a no-op for a file lock); the sweep calls it as it runs."""
        if self.folder.local or (not force and time.monotonic() - self.renewed < LEASE_SECONDS / 3):
            return
        self.folder.fs.pipe_file(self.folder.path(LOCK_FILE),
                                 json.dumps({**self.owner, "expires": time.time() + LEASE_SECONDS}).encode())
        self.renewed = time.monotonic()

"""cosim.files.atomic_write writes to the path the user named, not over whatever the name is.

Expected behaviour (cosim/files.py's rules): a symbolic link stays a link and its target gets the new
content; an existing file keeps its permission bits; a new file follows the umask; a FIFO (a
non-regular file) is written in place, not replaced by a regular file; a failing writer leaves the
old content and no temporary file.
"""
import os
import stat
import threading

import pytest

from cosim.files import atomic_write, is_special


def write_text(text):
    def write(tmp):
        with open(tmp, "w") as f:
            f.write(text)
    return write


def test_a_symlink_is_followed_and_stays_a_link(tmp_path):
    real = tmp_path / "real.csv"
    real.write_text("old")
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    assert atomic_write(link, write_text("new")) == real
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_text() == "new"


def test_a_dangling_symlink_creates_its_target(tmp_path):
    link = tmp_path / "link.csv"
    link.symlink_to(tmp_path / "later.csv")
    atomic_write(link, write_text("new"))
    assert link.is_symlink() and (tmp_path / "later.csv").read_text() == "new"


def test_an_existing_file_keeps_its_permissions(tmp_path):
    out = tmp_path / "secret.csv"
    out.write_text("old")
    out.chmod(0o600)
    atomic_write(out, write_text("new"))
    assert stat.S_IMODE(out.stat().st_mode) == 0o600 and out.read_text() == "new"


def test_a_new_file_follows_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        atomic_write(tmp_path / "new.csv", write_text("x"))
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "new.csv").stat().st_mode) == 0o640


def test_a_fifo_is_written_in_place(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(open(fifo).read()))
    reader.start()
    atomic_write(fifo, write_text("through the pipe"))
    reader.join(timeout=10)
    assert got == ["through the pipe"]
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)           # still a FIFO, not a regular file
    assert [p.name for p in tmp_path.iterdir()] == ["pipe"]


def test_a_device_is_special_and_a_file_is_not(tmp_path):
    assert is_special("/dev/null")
    (tmp_path / "f").write_text("")
    assert not is_special(tmp_path / "f") and not is_special(tmp_path) and not is_special(tmp_path / "none")


def test_a_failing_writer_leaves_the_old_content_and_no_temporary_file(tmp_path):
    out = tmp_path / "out.csv"
    out.write_text("old")

    def fail(tmp):
        open(tmp, "w").write("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write(out, fail)
    assert out.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["out.csv"]

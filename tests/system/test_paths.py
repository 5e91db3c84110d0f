"""Odd but valid names and paths: a non-ASCII component name, a non-ASCII TMPDIR, an output path
with spaces and non-ASCII letters, an output that is a symbolic link to a 0600 file.

Before: pythonfmu 0.7.0 cannot load an FMU unpacked under a non-ASCII folder, and the unpack folder
carried the component name and lived under TMPDIR: both crashed the process (segfault, exit -11/139).
Now cosim.files.unpack_folder gives an ASCII path (a sanitized name plus a hash; /tmp or /var/tmp
when TMPDIR is not ASCII). Expected numbers: the same system run the plain way - the names change
nothing in the computation, so every column is equal, bit for bit, to the default run's.
"""
import csv
import stat
import zipfile
from pathlib import Path

import pytest

def rows(path: Path) -> list[list[str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.reader(f))


@pytest.fixture(scope="module")
def gsmc(packed):
    return packed["gsmc-constant"]


@pytest.fixture(scope="module")
def default_rows(cli, gsmc, tmp_path_factory):
    out = tmp_path_factory.mktemp("default") / "out.csv"
    p = cli("run", gsmc, "-o", out)
    assert p.returncode == 0, p.stderr
    return rows(out)


def test_a_non_ascii_component_name_runs(cli, gsmc, default_rows, tmp_path):
    folder = tmp_path / "system"
    with zipfile.ZipFile(gsmc) as zf:
        zf.extractall(folder)
    ssd = folder / "SystemStructure.ssd"
    name = "Régler_€"
    text = ssd.read_text(encoding="utf-8")
    text = (text.replace('name="controller"', f'name="{name}"')
                .replace('Element="controller"', f'Element="{name}"'))
    ssd.write_text(text, encoding="utf-8")
    out = tmp_path / "out.csv"
    p = cli("run", folder, "-o", out)
    assert p.returncode == 0, p.stderr
    got = rows(out)
    assert got[0] == [c.replace("controller.", f"{name}.") for c in default_rows[0]]
    assert got[1:] == default_rows[1:]


def test_a_non_ascii_tmpdir_runs(cli, gsmc, default_rows, tmp_path):
    tmpdir = tmp_path / "temp ä€"
    tmpdir.mkdir()
    out = tmp_path / "out.csv"
    p = cli("run", gsmc, "-o", out, env={"TMPDIR": str(tmpdir)})
    assert p.returncode == 0, p.stderr
    assert rows(out) == default_rows


def test_an_output_path_with_spaces_and_non_ascii_letters(cli, gsmc, default_rows, tmp_path):
    folder = tmp_path / "Ergebnisse mit Umlaut ö"
    folder.mkdir()
    p = cli("run", gsmc, "-o", folder / "läuft 1.csv")
    assert p.returncode == 0, p.stderr
    assert rows(folder / "läuft 1.csv") == default_rows


def test_an_output_symlink_is_written_through_and_keeps_the_mode(cli, gsmc, default_rows, tmp_path):
    real = tmp_path / "real.csv"
    real.write_text("old")
    real.chmod(0o600)
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    p = cli("run", gsmc, "-o", link)
    assert p.returncode == 0, p.stderr
    assert link.is_symlink() and rows(real) == default_rows
    assert stat.S_IMODE(real.stat().st_mode) == 0o600

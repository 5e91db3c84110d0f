"""``run --plot`` and ``plot-friction -o`` end to end: the picture is written in the format its suffix names,
and a suffix that names no picture format is refused in one line before anything is built or run.

Expected behaviour: issue "first contact", item 4 (``--plot x.pdf`` used to write PNG data into x.pdf);
the formats are recognised by their magic bytes (PDF files begin with ``%PDF-``, SVG with an XML header).
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}


def cli(*args, cwd=ROOT, timeout=300):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module", autouse=True)
def built(fmus):
    return fmus


@pytest.mark.parametrize("suffix, magic", [(".pdf", b"%PDF-"), (".svg", b"<?xml")])
def test_run_plot_writes_the_format_of_its_suffix(tmp_path, suffix, magic):
    picture = tmp_path / f"slip{suffix}"
    p = cli("run", "pid-constant", "--stop-time", "0.3", "--plot", picture)
    assert p.returncode == 0, p.stderr
    assert picture.read_bytes().startswith(magic), picture.read_bytes()[:12]


@pytest.mark.parametrize("command", [("run", "--plot"), ("plot-friction", "-o")])
def test_an_unknown_picture_suffix_is_refused_before_any_work(tmp_path, command):
    # run in an empty folder: a refusal before any work leaves no build/ behind
    p = cli(*command, tmp_path / "slip.xyz", cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "suffix .xyz names no picture format" in lines[0] and ".pdf" in lines[0], p.stderr
    assert sorted(os.listdir(tmp_path)) == []

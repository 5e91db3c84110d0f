"""Misuse of the command line and broken systems: each refused with one line naming what is wrong,
before anything runs, by ``run`` and by ``validate`` alike, and without leaving temporary folders.

Every case is a fresh ``python -m cosim.cli`` with its own TMPDIR (an empty folder), which must be
empty again afterwards: before, about 25 error paths left 2-5 MB unpacked archives or FMUs behind.
The broken systems are variants of the packed ``gsmc-constant.ssp`` (unpacked, one thing changed).
"""
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cosim.checks.variants import edit as change_text
from cosim.checks.variants import unpack
from cosim.checks.variants import pack as repack

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}


@pytest.fixture
def gsmc(packed):
    return packed["gsmc-constant"]


def one_error_line(p, *words):
    assert "Traceback" not in p.stderr, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


# -- options --------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, words", [
    (("run", "--stop-time", "0.0015"), ("stop time 0.0015", "whole number of communication steps")),
    (("run", "--stop-time", "nan"), ("--stop-time nan", "finite number > 0 s")),
    (("run", "--param", "plant.brake_torque=3"), ("plant.brake_torque", "connected input")),
    (("run", "--param", "plant.Mg=1e300"), ("Mg = ", "out of range", "1000")),
    (("run", "--param", "plant.r1=5e-324"), ("r1 = ", "out of range")),
    (("plot-friction", "-o", "{tmp}/f"), ("suffix (none)", ".png")),
    (("export", "--stop-time", "-1", "-o", "{tmp}/x.fmu"), ("--stop-time -1",)),
    (("export", "--stop-time", "nan", "-o", "{tmp}/x.fmu"), ("--stop-time nan",)),
    (("report", "-o", "{tmp}/file.txt", "--quick"), ("not a folder",)),
], ids=lambda v: " ".join(v) if isinstance(v, tuple) and v and v[0] in ("run", "plot-friction", "export", "report") else "")
def test_bad_options_are_refused_before_anything_runs(cli, gsmc, tmp_path, args, words):
    (tmp_path / "file.txt").write_text("a file, not a folder")
    p = cli(*[a.replace("{tmp}", str(tmp_path)) for a in args])
    assert p.returncode == 2, p.stderr
    one_error_line(p, *words)
    assert not (tmp_path / "x.fmu").exists() and not (tmp_path / "f").exists()


def test_the_same_file_for_results_and_plot_is_refused(cli, gsmc, tmp_path):
    (tmp_path / "a.png").write_text("previous")
    p = cli("run", "-o", tmp_path / "a.png", "--plot", tmp_path / "a.png")
    assert p.returncode == 2
    one_error_line(p, "-o and --plot name the same file")
    assert (tmp_path / "a.png").read_text() == "previous"


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full on this machine")
def test_a_full_device_is_an_error_naming_it_and_stays_a_device(cli, gsmc):
    """-o /dev/full: written in place (never renamed over: as root that replaced the device node)."""
    import stat

    p = cli("run", "-o", "/dev/full")
    assert p.returncode == 2
    one_error_line(p, "/dev/full", "No space left on device")
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_a_closed_pipe_ends_the_output_quietly(gsmc, tmp_path):
    """``abs-cosim run | head -1``: the reader leaves after one line; no error, no traceback."""
    p = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run"], cwd=ROOT, env=ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = p.stdout.readline()
    p.stdout.close()
    stderr = p.stderr.read()
    p.wait(timeout=120)
    assert first.startswith("gsmc-constant: jacobi")
    assert p.returncode == 0 and stderr == ""


# -- broken systems: run and validate refuse the same things --------------------------------------
def variant(packed: Path, folder: Path, change) -> Path:
    change(unpack(packed, folder))
    return folder


def edit(name, old, new):
    return lambda folder: change_text(folder / name, old, new)


SSD = "SystemStructure.ssd"
BROKEN = {
    "step-is-not-Ts": (edit("resources/controller.ssv", '<ssv:Real value="0.001" unit="s" />',
                            '<ssv:Real value="0.002" unit="s" />'), ("sample time Ts = 0.002",), 1),
    "string-for-a-real": (edit("resources/controller.ssv", '<ssv:Real value="0.001" unit="s" />',
                               '<ssv:String value="fast" />'), ("controller.Ts", "'fast'", "Real"), 2),
    "output-as-parameter": (edit("resources/plant.ssv", "<ssv:Parameters>",
                                 '<ssv:Parameters><ssv:Parameter name="omega1"><ssv:Real value="1.0" />'
                                 '</ssv:Parameter>'), ("plant.omega1", "causality output"), 2),
    "doubly-driven-input": (edit(SSD, "<ssd:Connections>",
                                 '<ssd:Connections><ssd:Connection startElement="reference" startConnector="slip_ref" '
                                 'endElement="controller" endConnector="slip" />'), ("controller.slip", "already driven"), 2),
    "algebraic-loop": (edit(SSD, 'startElement="plant" startConnector="vehicle_speed" endElement="reference"',
                            'startElement="controller" startConnector="slip_predicted" endElement="reference"'),
                       ("algebraic loop",), 2),
    "duplicated-component": (edit(SSD, 'name="controller"', 'name="reference"'), ("'reference'", "used twice"), 2),
    "missing-fmu": (lambda f: (f / "resources" / "AbsRig.fmu").unlink(), ("'plant'", "AbsRig.fmu", "not in the archive"), 2),
    "broken-fmu": (lambda f: (f / "resources" / "AbsRig.fmu").write_bytes(b"not a zip file" * 100),
                   ("plant", "AbsRig.fmu", "not a valid FMU"), 2),
}


def test_a_broken_fmu_is_named_as_the_archive_member(cli, gsmc, tmp_path):
    """The error names ``broken.ssp:resources/AbsRig.fmu`` and the component, not the temporary folder
    the archive was unpacked into."""
    ssp = repack(variant(gsmc, tmp_path / "system", BROKEN["broken-fmu"][0]), tmp_path / "broken.ssp")
    p = cli("run", ssp)
    assert p.returncode == 2, p.stderr
    one_error_line(p, f"plant: {ssp}:resources/AbsRig.fmu is not a valid FMU")
    assert "abs-cosim-ssp-" not in p.stderr


@pytest.mark.parametrize("case", list(BROKEN))
def test_validate_reports_what_run_refuses(cli, gsmc, tmp_path, case):
    change, words, run_code = BROKEN[case]
    ssp = repack(variant(gsmc, tmp_path / "system", change), tmp_path / f"{case}.ssp")
    p = cli("validate", ssp)
    assert p.returncode >= 1, p.stdout
    assert all(w in p.stdout for w in words), p.stdout
    p = cli("run", ssp)
    assert p.returncode == run_code, p.stderr
    one_error_line(p, *words)


def test_a_corrupt_archive_member_is_named(cli, gsmc, tmp_path):
    data = bytearray(gsmc.read_bytes())
    with zipfile.ZipFile(gsmc) as zf:
        info = zf.getinfo("SystemStructure.ssd")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    for i in range(start + 10, start + 60):          # inside the member's compressed data
        data[i] ^= 0xFF
    bad = tmp_path / "corrupt.ssp"
    bad.write_bytes(bytes(data))
    p = cli("run", bad)
    assert p.returncode == 2
    one_error_line(p, "SystemStructure.ssd", str(bad))


def test_an_archive_that_unpacks_to_300_mb_is_refused(cli, tmp_path):
    bomb = tmp_path / "bomb.ssp"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zf:
        with zf.open("resources/zeros.bin", "w", force_zip64=True) as f:
            block = bytes(1 << 20)
            for _ in range(300):
                f.write(block)
        zf.writestr("SystemStructure.ssd", "<x/>")
    assert bomb.stat().st_size < 2**20
    p = cli("run", bomb)
    assert p.returncode == 2
    one_error_line(p, "resources/zeros.bin", "zip bomb")
    p = cli("validate", bomb)
    assert p.returncode == 1 and "resources/zeros.bin" in p.stdout and "zip bomb" in p.stdout, p.stdout

"""Archives from users: an ``.ssp`` never reaches outside itself, an FMU never unpacks beyond the limits,
and ``validate`` refuses what ``run`` refuses (cosim/archives.py, cosim/ssp.py's ``member``,
cosim/checks/validate.py).

Before: a component ``source="/abs/AbsRig.fmu"`` or ``"../../x.fmu"`` with no FMU in the archive ran
(exit 0) and ``validate`` found 0 problems; an SSV bound with an absolute source was opened
(``/etc/passwd``); an FMU that unpacks to 300 MB, inside an ``.ssp``, was unpacked in full by fmpy's
``extract`` (no limit); an FMU with a ``../`` member, an SSV value NaN and a start time of 1e20 passed
``validate``. Every case: ``run`` exits 2 with one line naming the file and the reason, ``validate``
counts at least one problem naming it, and nothing is left in TMPDIR (the ``cli`` fixture checks).

The variants are made from the packed ``gsmc-constant.ssp`` and the built ``AbsRig.fmu``.
"""
import shutil
import zipfile
from pathlib import Path

import pytest

from cosim import archives
from cosim.checks.variants import BAD_FMUS, edit, fmu as fmu_variant, pack as packed_folder, unpack as unpacked

SSD = "SystemStructure.ssd"


@pytest.fixture
def system(packed, tmp_path) -> Path:
    """An unpacked copy of gsmc-constant.ssp to change."""
    return unpacked(packed["gsmc-constant"], tmp_path / "system")


def refused(cli, target: Path, *words: str) -> None:
    """``run`` exits 2 with one line holding ``words``; ``validate`` reports it (exit >= 1) with them."""
    p = cli("run", target)
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert "Traceback" not in p.stderr
    line, = p.stderr.strip().splitlines()
    for word in words:
        assert word in line, (word, line)
    v = cli("validate", target)
    assert v.returncode >= 1, v.stdout
    for word in words:
        assert word in v.stdout, (word, v.stdout)


@pytest.mark.parametrize("source", ["{fmu}", "../../AbsRig.fmu", "file:///{fmu}", "resources/../../AbsRig.fmu"])
def test_a_component_outside_the_archive_is_refused(cli, fmus, system, tmp_path, source):
    (system / "resources" / "AbsRig.fmu").unlink()
    shutil.copy(fmus["AbsRig"], tmp_path / "AbsRig.fmu")          # where ../../ and the absolute path lead
    edit(system / SSD, 'source="resources/AbsRig.fmu"', f'source="{source.format(fmu=tmp_path / "AbsRig.fmu")}"')
    ssp = packed_folder(system, tmp_path / "outside.ssp")
    refused(cli, ssp, "component 'plant'", "refused" if "file:" not in source else "URI")


def test_a_parameter_set_outside_the_archive_is_refused(cli, system, tmp_path):
    edit(system / SSD, 'source="resources/plant.ssv"', 'source="/etc/passwd"')
    ssp = packed_folder(system, tmp_path / "passwd.ssp")
    refused(cli, ssp, "parameter set", "/etc/passwd", "absolute path")


def test_a_folder_system_cannot_climb_out_through_a_symbolic_link(cli, fmus, system, tmp_path):
    (system / "resources" / "AbsRig.fmu").unlink()
    (system / "resources" / "AbsRig.fmu").symlink_to(fmus["AbsRig"])    # outside the folder
    refused(cli, system, "component 'plant'", "symbolic link")


def test_an_archive_member_missing_comes_only_from_the_folder_the_user_names(cli, fmus, system, tmp_path):
    (system / "resources" / "AbsRig.fmu").unlink()
    ssp = packed_folder(system, tmp_path / "no-plant.ssp")
    p = cli("run", ssp)
    assert p.returncode == 2 and "not in the archive" in p.stderr and "--fmus" in p.stderr, p.stderr
    p = cli("run", ssp, "--fmus", fmus["AbsRig"].parent, "--stop-time", "0.05")
    assert p.returncode == 0, p.stderr


@pytest.mark.parametrize("kind", list(BAD_FMUS))
def test_a_bad_fmu_inside_an_ssp_is_refused_by_run_and_validate(cli, fmus, system, tmp_path, kind):
    variant, words = BAD_FMUS[kind]
    fmu_variant(fmus["AbsRig"], tmp_path / "AbsRig.fmu", **variant)
    shutil.copy(tmp_path / "AbsRig.fmu", system / "resources" / "AbsRig.fmu")
    ssp = packed_folder(system, tmp_path / "bad-fmu.ssp")
    assert ssp.stat().st_size < 20 * 2**20
    refused(cli, ssp, f"{ssp}:resources/AbsRig.fmu", "not a valid FMU", *words)
    v = cli("validate", tmp_path / "AbsRig.fmu")            # the FMU alone as well
    assert v.returncode >= 1 and all(w in v.stdout for w in words), v.stdout


def test_fmu_extraction_counts_what_it_writes(fmus, tmp_path):
    """A member that yields more bytes than its header declares is stopped (zipfile stops at the
    declared size and checks the CRC: the lie is refused, never written beyond)."""
    fmu = fmu_variant(fmus["AbsRig"], tmp_path / "x.fmu", extra={"resources/big.bin": b"a" * 4096})
    data = bytearray(fmu.read_bytes())
    with zipfile.ZipFile(fmu) as zf:
        info = zf.getinfo("resources/big.bin")
    # shrink the declared size in the central directory: the member then holds more than it says
    central = data.rfind(b"resources/big.bin")
    size_at = central - 46 + 24
    assert int.from_bytes(data[size_at:size_at + 4], "little") == info.file_size
    data[size_at:size_at + 4] = (100).to_bytes(4, "little")
    fmu.write_bytes(bytes(data))
    folder = tmp_path / "out"
    folder.mkdir()
    with pytest.raises(archives.ArchiveError):
        archives.extract(fmu, folder, archives.FMU_LIMITS)
    big = folder / "resources" / "big.bin"
    assert not big.exists() or big.stat().st_size <= 100


@pytest.mark.parametrize("edit_args, words", [
    (("resources/plant.ssv", '<ssv:Real value="1e-08"', '<ssv:Real value="NaN"'), ("noise_power = nan",)),
    ((SSD, 'startTime="0.0"', 'startTime="1e20"'), ("start time 1e+20",)),
    ((SSD, 'startTime="0.0" stopTime="10.0"', 'startTime="1e9" stopTime="1000000010.0"'), ("too coarse",)),
])
def test_validate_reports_the_values_run_refuses(cli, system, tmp_path, edit_args, words):
    name, old, new = edit_args
    edit(system / name, old, new)
    ssp = packed_folder(system, tmp_path / "values.ssp")
    v = cli("validate", ssp)
    assert v.returncode >= 1 and all(w in v.stdout for w in words), v.stdout
    p = cli("run", ssp)
    assert p.returncode == 2 and all(w in p.stderr for w in words), p.stderr


def test_a_start_time_of_5_is_valid_and_runs(cli, system, tmp_path):
    """A start time of 5 s is a valid grid (5 .. 10 s at 1 ms): validate and run agree that it is fine."""
    edit(system / SSD, 'startTime="0.0"', 'startTime="5"')
    ssp = packed_folder(system, tmp_path / "later.ssp")
    assert cli("validate", ssp).returncode == 0
    p = cli("run", ssp)
    assert p.returncode == 0, p.stderr


def test_validate_stopped_while_fmutool_holds_its_unpacked_copy_leaves_nothing(cli, fmus):
    """fmutool unpacks the FMU into its TMPDIR: now a folder of the command's own (cosim/children.py,
    cosim/files.py), so a stop while fmutool runs (its timeout, or a signal as here, sent once its
    unpacked copy exists) leaves nothing. Before: the copy stayed in TMPDIR (200 MB for a 200 MB
    model description)."""
    import signal
    import time

    p = cli.popen("validate", fmus["AbsRig"])
    started = time.perf_counter()
    while not cli.temporaries(p.tmpdir, "abs-cosim-fmutool-*/tmp*"):
        assert p.poll() is None, p.communicate()
        assert time.perf_counter() - started < 300, "fmutool never unpacked the FMU"
        time.sleep(0.005)
    p.send_signal(signal.SIGTERM)
    _, stderr = p.communicate(timeout=60)
    assert p.returncode == 143, stderr
    cli.assert_empty(p.tmpdir)


def test_fmutools_timeout_is_a_problem_and_leaves_nothing(cli, fmus):
    code = ("from cosim.checks.compliance import fmutool_check; "
            f"print(fmutool_check({str(fmus['AbsRig'])!r}, timeout=0.5))")
    p = cli.python("-c", code)
    assert p.returncode == 0, p.stderr
    assert "fmutool -check did not finish within 0.5 s" in p.stdout

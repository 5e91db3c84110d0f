"""``abs-cosim build`` under concurrency, damage and interrupts (cosim/build.py, cosim/stamps.py,
cosim/files.py, cosim/children.py).

Before: two builds at once into one folder raced on one ``<system>.ssp.partial`` (one exited 2 in 13 of
13 rounds; in 1 of 10 the other left an archive with a bad CRC); a stamp fingerprinted the inputs
only, so a damaged output stayed "up to date"; an interrupted build left ``*.ssp.partial``, pythonfmu's
``pythonfmu_*`` folder and the compiler's temporary files behind.

Each build here goes into its own folder (``build -o``); where the FMUs are not the subject, that
folder starts with a copy of the session's up-to-date FMUs and stamps, so only the packing runs.
"""
import os
import shutil
import signal
import time
import zipfile
from pathlib import Path

import pytest

from cosim import registry


def seeded(folder: Path, fmus, but: str | None = None) -> Path:
    """``folder`` holding copies of the built FMUs (all ``but`` one) and their stamps in ``fmus/``, so
    that they are up to date."""
    (folder / "fmus").mkdir(parents=True)
    for name, path in fmus.items():
        if name == but:
            continue
        for name in (path.name, path.name + ".sha256"):
            shutil.copy2(path.parent / name, folder / "fmus" / name)
    return folder


def assert_complete(folder: Path) -> None:
    """Only complete outputs: no partial or hidden temporary file, every archive readable."""
    for path in folder.rglob("*"):
        assert not path.name.startswith(".") and not path.name.endswith(".partial"), path
        if path.suffix in (".fmu", ".ssp"):
            with zipfile.ZipFile(path) as zf:
                assert zf.testzip() is None, path


def test_two_builds_at_once_both_succeed_and_leave_valid_archives(cli, fmus, tmp_path):
    for round_ in range(4):
        out = seeded(tmp_path / f"round{round_}", fmus)
        procs = [cli.popen("build", "-o", out) for _ in range(2)]
        results = [(p, *p.communicate(timeout=600)) for p in procs]
        for p, stdout, stderr in results:
            assert p.returncode == 0, stderr
            cli.assert_empty(p.tmpdir)
        assert sorted(q.name for q in (out / "ssp").glob("*.ssp")) == sorted(f"{n}.ssp" for n in registry.SHIPPED)
        assert_complete(out)


@pytest.mark.parametrize("kind", ["ssp", "fmu"])
def test_a_damaged_output_is_rebuilt_by_the_next_plain_build(cli, fmus, tmp_path, kind):
    out = seeded(tmp_path / "out", fmus)
    assert cli("build", "-o", out).returncode == 0
    victim = out / "ssp" / "gsmc-constant.ssp" if kind == "ssp" else out / "fmus" / "AbsRig.fmu"
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF                   # one flipped byte in the middle of a member
    victim.write_bytes(bytes(data))
    p = cli("build", "-o", out)
    assert p.returncode == 0, p.stderr
    assert f"{'packed' if kind == 'ssp' else 'built'}: {victim}" in p.stdout, p.stdout
    with zipfile.ZipFile(victim) as zf:
        assert zf.testzip() is None
    again = cli("build", "-o", out)
    assert f"up to date: {victim}" in again.stdout


def wait_for(predicate, proc, what: str, timeout: float = 300.0) -> None:
    started = time.perf_counter()
    while not predicate():
        assert proc.poll() is None, f"the build ended ({proc.returncode}) before {what}: {proc.communicate()}"
        assert time.perf_counter() - started < timeout, f"no {what} within {timeout} s"
        time.sleep(0.001)


def inside_build_folder(cli, tmpdir: Path, prefix: str | tuple[str, ...]) -> bool:
    """True once a child of the build has made ``prefix*`` in the build's own temporary folder."""
    for folder in cli.temporaries(tmpdir, "abs-cosim-build-*"):
        try:
            if any(entry.startswith(prefix) for entry in os.listdir(folder)):
                return True
        except OSError:           # the build removed it meanwhile
            pass
    return False


#: Where the signal lands, each observed from outside: pythonfmu building the first FMU (its own
#: temporary folder appears), the C compiler compiling the loader (its output appears), and the
#: packing of the systems (the first .ssp appears). Only AbsRig is built (the other FMUs are copied
#: in, up to date), so the next build has little to do.
POINTS = {
    "pythonfmu": lambda cli, tmpdir, out: inside_build_folder(cli, tmpdir, "pythonfmu"),
    "compiler": lambda cli, tmpdir, out: inside_build_folder(cli, tmpdir, ("cc", "loader")),
    "packing": lambda cli, tmpdir, out: any((out / "ssp").glob("*.ssp*")) if (out / "ssp").is_dir() else False,
}


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("point", list(POINTS))
def test_an_interrupted_build_leaves_only_complete_outputs(cli, fmus, tmp_path, point, signum):
    # one FMU to build (or none, to interrupt the packing): the rest is up to date
    out = seeded(tmp_path / "out", fmus, but=None if point == "packing" else "AbsRig")
    p = cli.popen("build", "-o", out)
    wait_for(lambda: POINTS[point](cli, p.tmpdir, out), p, point)
    p.send_signal(signum)
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 128 + signum, (stdout, stderr)
    assert "Traceback" not in stderr and "interrupted" in stderr
    cli.assert_empty(p.tmpdir, p)
    if out.exists():
        assert_complete(out)
    again = cli("build", "-o", out)            # and the next build completes what is missing
    assert again.returncode == 0, again.stderr
    assert_complete(out)
    assert len(list((out / "ssp").glob("*.ssp"))) == len(registry.SHIPPED)
    assert os.listdir(out / "fmus")

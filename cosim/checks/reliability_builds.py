"""The reliability table's build cases (:mod:`cosim.checks.reliability`): two ``abs-cosim build`` at once
in fresh folders, a damaged output, and a build interrupted at observed points.

Each build goes into a folder of its own with ``build -o`` (what a fresh clone's ``build/`` is: no FMU,
no stamp). The interrupts are sent when the build is seen at a point from outside: pythonfmu's own
temporary folder inside the build's, the C compiler's output there, the first ``.ssp`` being packed.
"""
from __future__ import annotations

import os
import shutil
import signal
import time
import zipfile
from pathlib import Path

from .. import registry

FAMILY = "builds"


def complete(folder: Path) -> tuple[int, int]:
    """(partial or hidden temporary files, archives that do not read back) under ``folder``."""
    partial = bad = 0
    for path in folder.rglob("*") if folder.exists() else []:
        partial += path.name.startswith(".") or path.name.endswith(".partial")
        if path.suffix in (".fmu", ".ssp") and path.is_file():
            try:
                with zipfile.ZipFile(path) as zf:
                    bad += zf.testzip() is not None
            except zipfile.BadZipFile:
                bad += 1
    return partial, bad


def concurrent(r, rounds: int) -> tuple:
    """``rounds`` rounds of two builds started together into one fresh folder."""
    codes, partial, bad, systems = [], 0, 0, 0
    for i in range(rounds):
        out = r.work / f"concurrent{i}"
        procs = [r.popen("build", "-o", out) for _ in range(2)]
        for p in procs:
            p.communicate(timeout=1200)
            codes.append(p.returncode)
        r.left()
        n_partial, n_bad = complete(out)
        partial, bad = partial + n_partial, bad + n_bad
        systems += len(list((out / "ssp").glob("*.ssp")))
        shutil.rmtree(out, ignore_errors=True)
    ok = set(codes) == {0} and partial == 0 and bad == 0 and systems == rounds * len(registry.SHIPPED)
    return (FAMILY, "two `abs-cosim build -o DIR` at once into a fresh folder", rounds * 2,
            f"exit 0: {codes.count(0)} of {len(codes)}; archives that do not read back: {bad}; partial files "
            f"left: {partial}; systems packed: {systems} of {rounds * len(registry.SHIPPED)}", ok)


def damaged(r, fmus: Path) -> tuple:
    """A flipped byte in a built FMU and in a packed .ssp: the next plain build makes each again."""
    out = r.work / "damaged"
    shutil.copytree(fmus, out / "fmus")
    r.cli("build", "-o", out)
    found = []
    for victim in (out / "fmus" / "AbsRig.fmu", out / "ssp" / "gsmc-constant.ssp"):
        data = bytearray(victim.read_bytes())
        data[len(data) // 2] ^= 0xFF
        victim.write_bytes(bytes(data))
        p = r.cli("build", "-o", out)
        again = r.cli("build", "-o", out)
        rebuilt = f"{'built' if victim.suffix == '.fmu' else 'packed'}: {victim}" in p.stdout
        found.append(rebuilt and complete(out) == (0, 0) and f"up to date: {victim}" in again.stdout)
    return (FAMILY, "one flipped byte in a built FMU / a packed .ssp, then a plain build", 2,
            f"rebuilt and read back: {sum(found)} of 2 (then up to date)", all(found))


def _inside_build(r, prefixes: tuple[str, ...]) -> bool:
    for folder in r.temporaries("abs-cosim-build-*"):
        try:
            if any(name.startswith(prefixes) for name in os.listdir(folder)):
                return True
        except OSError:
            pass
    return False


POINTS = {
    "pythonfmu building an FMU": lambda r, out: _inside_build(r, ("pythonfmu",)),
    "the C compiler compiling the loader": lambda r, out: _inside_build(r, ("cc", "loader")),
    "packing the systems": lambda r, out: any((out / "ssp").glob("*.ssp*")) if (out / "ssp").is_dir() else False,
}


def interrupted(r, fmus: Path) -> list[tuple]:
    """SIGINT and SIGTERM at each of :data:`POINTS`; then a plain build completes what is missing."""
    rows: list[tuple] = []
    for point, seen in POINTS.items():
        results = []
        for signum in (signal.SIGINT, signal.SIGTERM):
            out = r.work / f"interrupted-{len(rows)}-{signum}"
            (out / "fmus").mkdir(parents=True)
            for fmu in fmus.glob("*.fmu*"):      # all up to date but the plant (or all, to reach the packing)
                if point.startswith("packing") or not fmu.name.startswith("AbsRig"):
                    shutil.copy2(fmu, out / "fmus" / fmu.name)
            p = r.popen("build", "-o", out)
            started = time.perf_counter()
            while not seen(r, out) and p.poll() is None and time.perf_counter() - started < 600:
                time.sleep(0.001)
            p.send_signal(signum)
            _, err = p.communicate(timeout=300)
            left = r.left()
            partial, bad = complete(out)
            after = r.cli("build", "-o", out)
            results.append((p.returncode == 128 + signum and not left and partial == bad == 0
                            and "Traceback" not in err and after.returncode == 0, p.returncode, left, partial))
            shutil.rmtree(out, ignore_errors=True)
        rows.append((FAMILY, f"SIGINT / SIGTERM while {point}", 2,
                     f"exits {', '.join(str(x[1]) for x in results)} (130/143 expected); left in TMPDIR: "
                     f"{sum(len(x[2]) for x in results)}; partial files: {sum(x[3] for x in results)}; the next "
                     f"build completes: {sum(x[0] for x in results)} of 2", all(x[0] for x in results)))
    return rows


def cases(r, fmus: Path, rounds: int) -> list[tuple]:
    return [concurrent(r, rounds), damaged(r, fmus), *interrupted(r, fmus)]

"""The reliability table's cases of hostile input (:mod:`cosim.checks.reliability`): systems that reach
outside themselves, FMUs that unpack beyond the limits, values ``run`` refuses that ``validate`` must
report too, contradicting options, and signals where the command line is starting or a report runs.

Every case is ``run`` and ``validate`` (or the command named) in a fresh interpreter with its own
TMPDIR, which must be empty afterwards (counted by the runner).
"""
from __future__ import annotations

import shutil
import signal
import time
from pathlib import Path

from .variants import BAD_FMUS, edit, fmu, one_line, pack, unpack

SSD = "SystemStructure.ssd"


def _last(p) -> str:
    lines = p.stderr.strip().splitlines()
    return lines[-1][:110] if lines else "(nothing)"


def _both(r, target: Path, words: tuple[str, ...]) -> tuple[str, bool]:
    """``run`` and ``validate`` of ``target``: (what happened, both refused it naming ``words``)."""

    p, v = r.cli("run", target), r.cli("validate", target)
    ok = (p.returncode == 2 and one_line(p) and all(w in p.stderr for w in words)
          and v.returncode >= 1 and all(w in v.stdout for w in words))
    return f"run: exit {p.returncode}, {_last(p)}; validate: {v.returncode} problem(s)", ok


def confinement(r, packed: Path, fmus: Path) -> list[tuple]:
    rows = []
    outside = r.work / "outside" / "AbsRig.fmu"
    outside.parent.mkdir()
    shutil.copy(fmus / "AbsRig.fmu", outside)
    for i, source in enumerate((str(outside), "../../AbsRig.fmu", f"file://{outside}")):
        folder = unpack(packed, r.work / f"confined{i}")
        (folder / "resources" / "AbsRig.fmu").unlink()
        edit(folder / SSD, 'source="resources/AbsRig.fmu"', f'source="{source}"')
        what, ok = _both(r, pack(folder, folder.with_suffix(".ssp")), ("component 'plant'", "refused"))
        rows.append(("archives", f"component source {source.replace(str(r.work), 'WORK')}, no FMU in the .ssp", 2,
                     what, ok))
    folder = unpack(packed, r.work / "confined-ssv")
    edit(folder / SSD, 'source="resources/plant.ssv"', 'source="/etc/passwd"')
    what, ok = _both(r, pack(folder, folder.with_suffix(".ssp")), ("parameter set", "/etc/passwd", "refused"))
    rows.append(("archives", "parameter set source /etc/passwd", 2, what, ok))
    folder = unpack(packed, r.work / "confined-link")
    (folder / "resources" / "AbsRig.fmu").unlink()
    (folder / "resources" / "AbsRig.fmu").symlink_to(outside)
    what, ok = _both(r, folder, ("symbolic link",))
    rows.append(("archives", "an SSP folder whose FMU is a symbolic link out of it", 2, what, ok))
    return rows


def bad_fmus(r, packed: Path, fmus: Path) -> list[tuple]:
    rows = []
    for i, (label, (change, words)) in enumerate(BAD_FMUS.items()):
        bad = fmu(fmus / "AbsRig.fmu", r.work / f"bad{i}.fmu", **change)
        folder = unpack(packed, r.work / f"bad-fmu{i}")
        shutil.copy(bad, folder / "resources" / "AbsRig.fmu")
        ssp = pack(folder, folder.with_suffix(".ssp"))
        what, ok = _both(r, ssp, ("not a valid FMU", *words))
        alone = r.cli("validate", bad)
        ok = ok and alone.returncode >= 1 and all(w in alone.stdout for w in words)
        rows.append(("archives", f"an FMU with a {label} inside the .ssp ({ssp.stat().st_size // 1024} kB)", 3,
                     f"{what}; validate of the FMU alone: {alone.returncode} problem(s)", ok))
    return rows


def values(r, packed: Path) -> list[tuple]:
    """Values ``run`` refuses, which ``validate`` reports as well (and one it must accept)."""
    cases = {
        "an SSV value NaN (plant.noise_power)": ("resources/plant.ssv", '<ssv:Real value="1e-08"',
                                                 '<ssv:Real value="NaN"', ("noise_power = nan",)),
        "start time 1e20 s": (SSD, 'startTime="0.0"', 'startTime="1e20"', ("start time 1e+20",)),
        "start time 1e9 s (a double cannot resolve 1 ms there)": (
            SSD, 'startTime="0.0" stopTime="10.0"', 'startTime="1e9" stopTime="1000000010.0"', ("too coarse",)),
    }
    rows = []
    for i, (label, (name, old, new, words)) in enumerate(cases.items()):
        folder = unpack(packed, r.work / f"value{i}")
        edit(folder / name, old, new)
        what, ok = _both(r, pack(folder, folder.with_suffix(".ssp")), words)
        rows.append(("validate", label, 2, what, ok))
    folder = unpack(packed, r.work / "start5")
    edit(folder / SSD, 'startTime="0.0"', 'startTime="5"')
    ssp = pack(folder, folder.with_suffix(".ssp"))
    p, v = r.cli("run", ssp), r.cli("validate", ssp)
    rows.append(("validate", "start time 5 s (a valid grid: 5 .. 10 s)", 2,
                 f"run: exit {p.returncode}; validate: {v.returncode} problem(s)", p.returncode == 0 and v.returncode == 0))
    return rows


def command_line(r) -> list[tuple]:
    """Contradicting and extreme options, refused before any work (or printed short)."""

    fresh = r.work / "fresh"
    fresh.mkdir()
    refused = {
        "--controller pid with the system gsmc-constant": ("run", "--controller", "pid", "gsmc-constant"),
        "--stop-time 1e-9 (less than one step)": ("run", "--stop-time", "1e-9"),
        "--param plant.noise_power (no =) in a fresh folder": ("run", "--param", "plant.noise_power"),
        "-o x.xlsx (no result format)": ("run", "-o", fresh / "x.xlsx"),
        "--debug with a usage error": ("--debug", "run", "--param", "plant.noise_power"),
    }
    rows = []
    for label, args in refused.items():
        started = time.perf_counter()
        p = r.cli(*args, cwd=fresh)
        took = time.perf_counter() - started
        ok = p.returncode == 2 and (one_line(p) or args[0] == "--debug") and not (fresh / "build").exists()
        rows.append(("misuse", label, 1, f"exit {p.returncode} after {took:.1f} s, nothing built: "
                     f"{not (fresh / 'build').exists()}: {_last(p)}", ok))
    p = r.cli("run", "--param", "controller.brake_torque_max=1e308")
    longest = max((len(t) for t in p.stdout.split()), default=0)
    rows.append(("misuse", "--param controller.brake_torque_max=1e308 (allowed: range (0, inf))", 1,
                 f"exit {p.returncode}, longest printed token {longest} characters", p.returncode == 0 and longest < 40))
    code = ("import os, signal, sys; sys.argv[0] = 'abs-cosim'; import cosim.cli; "
            "os.kill(os.getpid(), signal.SIGINT); sys.exit(cosim.cli.main(['--version']))")
    p = r.python("-c", code)
    rows.append(("interrupts", "SIGINT after the command line's imports, before main()", 1,
                 f"exit {p.returncode}, stderr {p.stderr.strip()!r}",
                 p.returncode == 130 and p.stderr == "abs-cosim: interrupted\n"))
    return rows


def _signal_when(r, args: tuple, pattern: str, signum: int, timeout: float = 600) -> tuple:
    """Start the CLI with ``args``, send ``signum`` once ``pattern`` exists in its TMPDIR; (exit code,
    stderr, what was left in TMPDIR)."""
    p = r.popen(*args)
    started = time.perf_counter()
    while not r.temporaries(pattern) and p.poll() is None and time.perf_counter() - started < timeout:
        time.sleep(0.005)
    p.send_signal(signum)
    _, err = p.communicate(timeout=300)
    return p.returncode, err, r.left()


def stopped_commands(r, fmus: Path) -> list[tuple]:
    """``report`` and ``validate`` stopped while their workers / fmutool hold temporary files."""
    rows = []
    code, err, left = _signal_when(r, ("report", "-o", r.work / "report", "--quick", "--seeds", "2", "--jobs", "1"),
                                   "dask-scratch-space", signal.SIGTERM)
    rows.append(("interrupts", "SIGTERM during report (once its Dask workers run)", 1,
                 f"exit {code}; left in TMPDIR: {len(left)}", code == 143 and not left and "Traceback" not in err))
    code, err, left = _signal_when(r, ("validate", fmus / "AbsRig.fmu"), "abs-cosim-fmutool-*/tmp*", signal.SIGTERM)
    rows.append(("interrupts", "SIGTERM during validate while fmutool holds its unpacked copy", 1,
                 f"exit {code}; left in TMPDIR: {len(left)}", code == 143 and not left))
    p = r.python("-c", "from cosim.checks.compliance import fmutool_check; "
                       f"print(fmutool_check({str(fmus / 'AbsRig.fmu')!r}, timeout=0.5))")
    left = r.last_left
    rows.append(("validate", "fmutool's timeout (0.5 s here, 120 s by default)", 1,
                 f"{p.stdout.strip()[:80]}; left in TMPDIR: {len(left)}", "did not finish" in p.stdout and not left))
    return rows


def cases(r, packed: Path, fmus: Path) -> list[tuple]:
    return (confinement(r, packed, fmus) + bad_fmus(r, packed, fmus) + values(r, packed) + command_line(r)
            + stopped_commands(r, fmus))

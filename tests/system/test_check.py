"""``abs-cosim check REFERENCES``: the built FMUs against stored references, JUnit XML, pictures of what
differs, per-signal tolerances and ``--update`` (cosim/checks/crosscheck_command.py).

Expected: the committed references (tests/data/crosscheck, written by ``python -m
cosim.checks.crosscheck write``) match the FMUs built from this checkout bit for bit
(tests/system/test_crosscheck.py shows it for every case); a copy with one signal changed by 1 % over
100 rows fails on that signal and no other; ``--update`` of that copy writes back exactly the
committed bytes of the reference CSV (the same FMUs, the same doubles).
"""
import csv
import json
import shutil
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT / "tests" / "data" / "crosscheck"
CASES = ("AbsRig", "pid-constant")      # one FMU alone, one system: a few seconds each


def copy_cases(folder: Path, *names: str) -> Path:
    for name in names:
        kind = "fmus" if (REFERENCE / "fmus" / name).is_dir() else "systems"
        shutil.copytree(REFERENCE / kind / name, folder / kind / name)
    return folder


def scale_rows(path: Path, signal: str, rows: slice, factor: float) -> None:
    with open(path, newline="") as f:
        table = list(csv.reader(f))
    i = table[0].index(signal)
    for row in table[1:][rows]:
        row[i] = repr(float(row[i]) * factor)
    with open(path, "w", newline="\n") as f:
        f.write(",".join(f'"{h}"' for h in table[0]) + "\n")
        for row in table[1:]:
            f.write(",".join(row) + "\n")


def test_the_references_match_and_the_junit_report_says_so(cli, fmus, tmp_path):
    junit = tmp_path / "reports" / "check.xml"          # a folder that does not exist yet is made
    args = [a for name in CASES for a in ("--case", name)]
    p = cli("check", REFERENCE, "--fmus", fmus["AbsRig"].parent, "--junit", junit, *args)
    assert p.returncode == 0, p.stdout + p.stderr
    assert f"all {len(CASES)} cases match" in p.stdout and p.stdout.count("PASS") == len(CASES)
    root = ET.parse(junit).getroot()
    assert root.tag == "testsuites" and root.get("tests") == str(len(CASES)) and root.get("failures") == "0"
    names = sorted(case.get("name") for case in root.iter("testcase"))
    assert names == sorted(CASES)
    assert not (tmp_path / "reports" / "check-plots").exists(), "no picture when nothing fails"


@pytest.fixture
def changed(tmp_path) -> Path:
    """A copy of two references, pid-constant's plant.slip scaled by 1.01 over rows 1000-1099."""
    folder = copy_cases(tmp_path / "refs", *CASES)
    scale_rows(folder / "systems" / "pid-constant" / "pid-constant_ref.csv", "plant.slip", slice(1000, 1100), 1.01)
    return folder


def test_a_changed_reference_fails_with_junit_and_a_picture_of_the_signal(cli, fmus, changed, tmp_path):
    junit = tmp_path / "check.xml"
    p = cli("check", changed, "--fmus", fmus["AbsRig"].parent, "--junit", junit)
    assert p.returncode == 1, p.stdout + p.stderr
    assert "PASS fmus/AbsRig" in p.stdout and "FAIL systems/pid-constant" in p.stdout
    assert "plant.slip: deviates by" in p.stdout and "first beyond the tolerance at t = 1 s" in p.stdout
    picture = tmp_path / "check-plots" / "pid-constant__plant.slip.png"
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(q.name for q in picture.parent.iterdir()) == [picture.name], "only the failing signal"
    root = ET.parse(junit).getroot()
    assert (root.get("tests"), root.get("failures"), root.get("errors")) == ("2", "1", "0")
    failing, = [c for c in root.iter("testcase") if c.find("failure") is not None]
    assert failing.get("name") == "pid-constant"
    assert failing.find("failure").get("message").startswith("plant.slip: deviates by")
    assert f"[[ATTACHMENT|{picture}]]" in failing.find("system-out").text


def test_a_per_signal_tolerance_lets_a_known_difference_pass(cli, fmus, changed):
    info = changed / "systems" / "pid-constant" / "crosscheck.json"
    data = json.loads(info.read_text())
    data["tolerances"] = {"plant.slip": 0.01}           # 1 % of the slip's range: wider than the change
    info.write_text(json.dumps(data))
    p = cli("check", changed, "--fmus", fmus["AbsRig"].parent, "--plots", changed.parent / "pics")
    assert p.returncode == 0, p.stdout
    data["tolerances"] = {"plant.slip": -1}
    info.write_text(json.dumps(data))
    p = cli("check", changed, "--fmus", fmus["AbsRig"].parent)
    assert p.returncode == 2 and "tolerances" in p.stderr


def test_update_writes_the_reference_again_from_the_fmus(cli, fmus, changed):
    p = cli("check", changed, "--fmus", fmus["AbsRig"].parent, "--update")
    assert p.returncode == 0, p.stdout + p.stderr
    for name, kind in (("AbsRig", "fmus"), ("pid-constant", "systems")):
        ref = f"{name}_ref.csv"
        assert (changed / kind / name / ref).read_bytes() == (REFERENCE / kind / name / ref).read_bytes(), ref
    assert cli("check", changed, "--fmus", fmus["AbsRig"].parent).returncode == 0


def test_a_case_in_the_bare_fmi_cross_check_layout_is_checked(cli, fmus, tmp_path):
    """Only what the fmi-cross-check rules define (_ref.csv, _in.csv, _ref.opt): no crosscheck.json."""
    folder = copy_cases(tmp_path / "bare", "AbsRig")
    for extra in ("crosscheck.json", "ReadMe.md"):
        (folder / "fmus" / "AbsRig" / extra).unlink()
    p = cli("check", folder, "--fmus", fmus["AbsRig"].parent)
    assert p.returncode == 0 and "PASS fmus/AbsRig" in p.stdout, p.stdout + p.stderr


def test_a_failing_fmu_is_an_error_in_the_report_not_a_crash(cli, fmus, tmp_path):
    """An FMU whose library cannot start: the case is a JUnit <error>, the command exits 1."""
    fmu_dir = tmp_path / "fmus"
    fmu_dir.mkdir()
    with zipfile.ZipFile(fmus["AbsRig"]) as src, zipfile.ZipFile(fmu_dir / "AbsRig.fmu", "w") as dst:
        for info in src.infolist():
            if not info.filename.startswith("binaries/"):
                dst.writestr(info, src.read(info))
    folder = copy_cases(tmp_path / "refs", "AbsRig")
    p = cli("check", folder, "--fmus", fmu_dir, "--junit", tmp_path / "j.xml")
    assert p.returncode == 1, p.stdout + p.stderr
    root = ET.parse(tmp_path / "j.xml").getroot()
    assert root.get("errors") == "1" and root.find(".//error") is not None

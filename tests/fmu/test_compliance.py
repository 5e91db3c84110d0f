"""Compliance, as a user's CI would check it: every FMU passes ``fmpy validate`` and ``fmutool -check``
(fmu-manipulation-toolbox), every SSD and SSV validates against the SSP 1.0 schema.

Expected values: no problem at all for what we build and commit. That the checks can fail is shown on
copies broken on purpose (a start value on a calculated output, FMI 2.0 section 2.2.7; an SSV
parameter without a value element), and the parser of fmutool's output is tested on the lines
fmu-manipulation-toolbox 2.0 prints (recorded from real runs: a clean check, a semantic error, an
unreadable input, a crash of the tool).
"""
import shutil
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from cosim.checks import compliance
from cosim import registry
from cosim.build import RECIPES
from cosim.ssp import SSP_SOURCES, pack

ROOT = Path(__file__).resolve().parents[2]
FMU_NAMES = list(RECIPES)


@pytest.fixture(scope="module")
def fmutool_results(fmus):
    """fmutool -check of every built FMU, run in parallel (each run is a separate process, ~1-2 s)."""
    with ThreadPoolExecutor(max_workers=3) as pool:
        return dict(zip(fmus, pool.map(compliance.fmutool_check, fmus.values())))


@pytest.mark.parametrize("name", FMU_NAMES)
def test_fmpy_validate(fmus, name):
    assert compliance.fmpy_validate(fmus[name]) == []


@pytest.mark.parametrize("name", FMU_NAMES)
def test_fmutool_check(fmutool_results, name):
    assert fmutool_results[name] == []


@pytest.mark.parametrize("name", list(registry.SYSTEMS))
def test_committed_ssd_and_ssvs_validate(name):
    folder = SSP_SOURCES / name
    assert (folder / "SystemStructure.ssd").exists()
    assert len(list((folder / "resources").glob("*.ssv"))) == 3
    assert compliance.ssp_problems(folder) == []


@pytest.mark.parametrize("name", list(registry.SYSTEMS))
def test_packed_ssp_validates(fmus, name):
    path, _ = pack(name, ROOT / "build" / "ssp", fmu_dir=ROOT / "build" / "fmus")
    assert compliance.ssp_problems(path) == []


# -- the checks can fail ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def broken_fmu(fmus, tmp_path_factory):
    """SlipReference.fmu with a start value on its calculated output slip_ref (not allowed)."""
    tmp = tmp_path_factory.mktemp("broken")
    folder = tmp / "x"
    with zipfile.ZipFile(fmus["SlipReference"]) as zf:
        zf.extractall(folder)
    md = folder / "modelDescription.xml"
    text = md.read_text()
    start = text.index('name="slip_ref"')
    real = text.index("<Real", start)
    assert 'initial="calculated"' in text[start:real]
    md.write_text(text[:real] + '<Real start="0.2"' + text[real + len("<Real"):])
    out = tmp / "Broken.fmu"
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        for p in sorted(folder.rglob("*")):
            if p.is_file():
                zf.write(p, p.relative_to(folder).as_posix())
    return out


def test_fmutool_check_finds_a_start_on_a_calculated_output(broken_fmu):
    problems = compliance.fmutool_check(broken_fmu)
    assert len(problems) == 1
    assert "slip_ref" in problems[0] and "start value is not allowed" in problems[0]


def test_fmpy_validate_finds_it_too(broken_fmu):
    problems = compliance.fmpy_validate(broken_fmu)
    assert problems and any("slip_ref" in p for p in problems)


def test_check_fmu_names_the_tool(broken_fmu):
    problems = compliance.check_fmu(broken_fmu)
    assert any(p.startswith("fmutool -check: ") for p in problems)
    assert any(p.startswith("fmpy validate: ") for p in problems)


def test_not_an_fmu(tmp_path):
    fake = tmp_path / "fake.fmu"
    fake.write_text("not a zip")
    assert compliance.fmutool_check(fake)
    assert compliance.fmpy_validate(fake)
    assert compliance.fmutool_check(tmp_path / "missing.fmu") == [f"{tmp_path / 'missing.fmu'}: no such FMU"]


def test_ssv_schema_problem_is_found(tmp_path):
    folder = tmp_path / "sys"
    shutil.copytree(SSP_SOURCES / "pid-constant", folder)
    ssv = folder / "resources" / "controller.ssv"
    text = ssv.read_text()
    ssv.write_text(text.replace('<ssv:Real value="500.0" unit="N.m" />', ""))
    problems = compliance.ssp_problems(folder)
    assert problems and all("controller.ssv" in p for p in problems)


def test_ssd_schema_problem_is_found(tmp_path):
    folder = tmp_path / "sys"
    shutil.copytree(SSP_SOURCES / "pid-constant", folder)
    ssd = folder / "SystemStructure.ssd"
    ssd.write_text(ssd.read_text().replace('kind="input"', 'kind="sideways"', 1))
    assert compliance.ssp_problems(folder)
    assert compliance.ssp_problems(ssd)


# -- parsing fmutool's output (lines as fmu-manipulation-toolbox 2.0 prints them) -----------------
CLEAN = """\x1b[36mINFO     | FMU Manipulation Toolbox version 2.0
\x1b[36mINFO     | READING Input='build/fmus/AbsRig.fmu'
\x1b[36mINFO     |      => FMU Generic Conformity Checks
\x1b[36mINFO     | This FMU seems to be compliant with FMI-2.0.
\x1b[36mINFO     |      => FMU Semantic Checks
\x1b[36mINFO     | No semantic error against the FMI-2 standard.
\x1b[36mINFO     | INFO    Modified FMU is not saved. If necessary use '-output' option.
"""
SEMANTIC = """INFO     | FMU Manipulation Toolbox version 2.0
INFO     |      => FMU Generic Conformity Checks
INFO     | This FMU seems to be compliant with FMI-2.0.
INFO     |      => FMU Semantic Checks
ERROR    | Variable 'slip_ref': a start value is not allowed (initial=calculated) (FMI-2 §2.2.7).
ERROR    | 1 semantic error(s) against the FMI-2 standard.
INFO     | INFO    Modified FMU is not saved. If necessary use '-output' option.
ERROR    | -check: 2 error(s) found.
"""
UNREADABLE = """INFO     | FMU Manipulation Toolbox version 2.0
INFO     | READING Input='/nonexist.fmu'
CRITICAL | '/nonexist.fmu' does not exist
"""
CRASH = """INFO     | FMU Manipulation Toolbox version 2.0
INFO     |      => FMU Generic Conformity Checks
ERROR    | 'bogus' attribute not allowed for element (at /fmiModelDescription)
Traceback (most recent call last):
  File "/tmp/venv/bin/fmutool", line 8, in <module>
    sys.exit(fmutool())
  File "operations.py", line 437, in unknown_attrs
    new_index = self.port_translation[index-1]
IndexError: list index out of range
"""


def test_parse_clean_output():
    assert compliance.parse_fmutool_output(CLEAN, 0) == []


def test_parse_semantic_error_without_the_summaries():
    assert compliance.parse_fmutool_output(SEMANTIC, 7) == [
        "Variable 'slip_ref': a start value is not allowed (initial=calculated) (FMI-2 §2.2.7)."]


def test_parse_unreadable_input():
    assert compliance.parse_fmutool_output(UNREADABLE, 3) == ["'/nonexist.fmu' does not exist"]


def test_parse_crash_of_the_tool():
    problems = compliance.parse_fmutool_output(CRASH, 1)
    assert problems == ["'bogus' attribute not allowed for element (at /fmiModelDescription)",
                        "fmutool crashed: IndexError: list index out of range"]


def test_parse_failure_without_message():
    assert compliance.parse_fmutool_output("", 7) == [
        "fmutool -check exited with 7 (check failed) without naming a problem"]


def test_parse_success_requires_both_checkers():
    """Exit code 0 but a checker's 'passed' line missing (e.g. it did not run): not a pass."""
    without_semantic = "\n".join(line for line in CLEAN.splitlines() if "semantic" not in line.lower())
    problems = compliance.parse_fmutool_output(without_semantic, 0)
    assert len(problems) == 1 and "No semantic error" in problems[0]


def test_validate_runs_the_compliance_checks(broken_fmu, tmp_path):
    """``abs-cosim validate`` (cosim.checks.validate) reports what both FMU checkers find."""
    from cosim.checks import validate

    problems = validate.validate_path(broken_fmu)
    assert any(p.startswith(f"{broken_fmu}: fmpy validate: ") for p in problems)
    assert any(p.startswith(f"{broken_fmu}: fmutool -check: ") for p in problems) == compliance.fmutool_installed()
    assert validate.validate_path(tmp_path) == [f"{tmp_path}: not an FMU, SSP archive, SSD or SSP folder"]

"""``ABS_COSIM_NO_SKIP`` (set by ``.ci/run``): a skipped test of a listed tier fails the session.

A throw-away test tree with this repository's ``conftest.py`` and one skipped test in ``external/``
runs in a child pytest: exit 0 without the variable (a skip is a skip), exit 1 with it, the skipped
test and its reason named in the summary. A skip in another tier and an expected failure (xfail) do
not count.
"""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def tree(tmp_path):
    tests = tmp_path / "tests"
    for tier in ("external", "unit"):
        (tests / tier).mkdir(parents=True)
    shutil.copyfile(ROOT / "tests" / "conftest.py", tests / "conftest.py")
    (tests / "external" / "test_host.py").write_text(
        "import pytest\n\n"
        "def test_runs():\n    assert True\n\n"
        "@pytest.mark.xfail(reason='known')\ndef test_expected_failure():\n    assert False\n\n"
        "def test_host():\n    pytest.skip('the host is not installed')\n")
    (tests / "unit" / "test_plain.py").write_text(
        "import pytest\n\ndef test_skipped_here():\n    pytest.skip('not this tier')\n")
    return tests


def child(tests: Path, value: str | None):
    env = {k: v for k, v in os.environ.items() if k != "ABS_COSIM_NO_SKIP"}
    env["PYTHONPATH"] = str(ROOT)
    if value is not None:
        env["ABS_COSIM_NO_SKIP"] = value
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:hypothesispytest",
                           str(tests)],
                          cwd=tests.parent, env=env, capture_output=True, text=True, timeout=120)


def test_without_the_variable_a_skip_passes(tree):
    p = child(tree, None)
    assert p.returncode == 0, p.stdout
    assert "2 skipped" in p.stdout


def test_a_skipped_host_test_fails_the_session(tree):
    p = child(tree, "external")
    assert p.returncode == 1, p.stdout
    assert "skipped where ABS_COSIM_NO_SKIP forbids it" in p.stdout
    assert "test_host.py::test_host" in p.stdout and "the host is not installed" in p.stdout
    assert "test_skipped_here" not in p.stdout.split("forbids it", 1)[1]   # another tier's skip is allowed
    assert "test_expected_failure" not in p.stdout.split("forbids it", 1)[1]


def test_all_covers_every_tier(tree):
    p = child(tree, "all")
    assert p.returncode == 1
    assert "test_skipped_here" in p.stdout.split("forbids it", 1)[1]

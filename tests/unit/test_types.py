"""The type check of cosim/ (mypy, configured in pyproject.toml) as a test, so that CI runs it.

It checks every signature of the core and its tools, and that every slave the master is given
(cosim.slave.FmuSlave in cosim.run, the mock slaves of tests/unit/test_master.py) conforms to the
protocol cosim.contract.Slave. Expected: no error (mypy's exit code 0).
"""
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[2]


def test_mypy_passes_over_cosim(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "cache")],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]

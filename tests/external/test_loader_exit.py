"""pythonfmu 0.7.0's use after free at process exit, and the loader's exit hook that avoids it.

pythonfmu's library destructor (onLibraryUnload -> finalizePythonInterpreter) resets its static
std::shared_ptr<PyState> after the C++ runtime's exit handlers have already destroyed it; the write to
freed memory aborts some finished processes ("corrupted double-linked list", measured for the gray
controllers in 12-15 % of plain user scripts on some checkouts, and never in 100 runs of the scripts
below on another: it depends on the heap's state). valgrind sees the invalid access on every run, so
this test asks valgrind: a plain fmpy script (normal interpreter exit, no os._exit) that runs one
instance of GraySmcController, once with the FMU as pythonfmu builds it (pythonfmu's library as the
binary: the access is reported) and once with the loader (the loader's exit handler resets the state
first: nothing reported in pythonfmu's code).
"""
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")

SCRIPT = r"""
import sys, tempfile
from fmpy import read_model_description, extract
from fmpy.fmi2 import FMU2Slave
folder = extract(sys.argv[1], tempfile.mkdtemp())
md = read_model_description(folder)
fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="controller")
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
for k in range(10):
    fmu.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
fmu.terminate()
fmu.freeInstance()
print("done")
"""


def _valgrind(fmu: Path, tmp_path: Path) -> str:
    script = tmp_path / "plain.py"
    script.write_text(SCRIPT)
    env = dict(os.environ, PYTHONMALLOC="malloc")   # plain malloc, so that valgrind tracks every block
    proc = subprocess.run(["valgrind", "--num-callers=8", sys.executable, str(script), str(fmu)],
                          capture_output=True, text=True, env=env, timeout=900, cwd=tmp_path)
    assert "done" in proc.stdout, proc.stderr[-3000:]
    return proc.stderr


def test_pythonfmus_exit_time_use_after_free_is_gone_with_the_loader(fmus, tmp_path):
    from importlib.metadata import distribution

    name = "GraySmcController"
    bare = tmp_path / f"{name}.fmu"
    # the installed package's binary (``import pythonfmu`` may give the copy an FMU loaded in this process
    # bundles, which has no binaries)
    library = next(Path(distribution("pythonfmu").locate_file("pythonfmu/resources/binaries/linux64")).glob("*.so"))
    with zipfile.ZipFile(fmus[name]) as src, zipfile.ZipFile(bare, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            dst.writestr(info, library.read_bytes() if info.filename == f"binaries/linux64/{name}.so" else data)
    (tmp_path / "bare").mkdir()
    (tmp_path / "loader").mkdir()
    before = _valgrind(bare, tmp_path / "bare")
    after = _valgrind(fmus[name], tmp_path / "loader")
    # valgrind: "Invalid read of size 4 / at 0x...: finalizePythonInterpreter (in .../GraySmcController.so)
    # ... Address 0x... is 8 bytes inside a block of size 128 free'd / ... by __run_exit_handlers"
    assert ": finalizePythonInterpreter (in " in before, "the use after free is no longer seen: re-check the note"
    assert "free'd" in before.split(": finalizePythonInterpreter (in ", 1)[1][:800]
    assert "finalizePythonInterpreter" not in after and "onLibraryUnload" not in after, after[-3000:]

"""The FMUs' Linux loader (fmus/loader/: interpreter.c, fmi2.c) as a Python host sees it, and its build.

The loader is each FMU's binaries/linux64/<Model>.so; pythonfmu's library sits next to it as
pythonfmu_export.so. In a process that has Python (fmpy here) it forwards every call to pythonfmu
unchanged, so results are those of pythonfmu's library itself (checked bit for bit below against an
FMU whose binary is pythonfmu's library, as pythonfmu builds it). It also decodes every file: URI
form, refuses calls after fmi2Fatal, and reports why an instantiation failed.

The FMI calls that used to crash run in child processes, so that a regression fails a test instead of
killing the session. The C host (tests/external/test_c_host.py) checks the same loader without Python.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _child(code: str, *args, timeout=300) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=timeout, cwd=ROOT)


def _pythonfmu_binary(kind: str) -> Path:
    from importlib.metadata import distribution

    # the installed package's files (``import pythonfmu`` may give the copy an FMU loaded in this process
    # bundles, which has no binaries)
    folder = Path(distribution("pythonfmu").locate_file("pythonfmu/resources/binaries"))
    return next((folder / kind).glob("*.so" if kind == "linux64" else "*.dll"))


def test_the_fmu_carries_the_loader_and_pythonfmus_own_libraries(fmus, tmp_path):
    with zipfile.ZipFile(fmus["AbsRig"]) as z:
        names = set(z.namelist())
        assert {"binaries/linux64/AbsRig.so", "binaries/linux64/pythonfmu_export.so",
                "binaries/win64/AbsRig.dll", "resources/abs_cosim_python.txt"} <= names
        assert z.read("binaries/linux64/pythonfmu_export.so") == _pythonfmu_binary("linux64").read_bytes()
        assert z.read("binaries/win64/AbsRig.dll") == _pythonfmu_binary("win64").read_bytes(), \
            "the Windows binary is pythonfmu's, unchanged"
        loader = z.read("binaries/linux64/AbsRig.so")
        assert z.read("resources/abs_cosim_python.txt").decode() == sys.executable + "\n"
    assert loader.startswith(b"\x7fELF") and loader != _pythonfmu_binary("linux64").read_bytes()
    if shutil.which("readelf"):
        (tmp_path / "loader.so").write_bytes(loader)
        dynamic = subprocess.run(["readelf", "-d", str(tmp_path / "loader.so")], capture_output=True,
                                 text=True).stdout
        needed = [line for line in dynamic.splitlines() if "(NEEDED)" in line]
        assert needed and not [line for line in needed if "python" in line], needed


def test_the_loader_exports_every_fmi2_cosimulation_function(tmp_path):
    from cosim.build import compile_loader

    lib = compile_loader(tmp_path / "loader.so")
    out = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True).stdout
    exported = sorted(line.split()[-1] for line in out.splitlines() if " T " in line)
    # FMI 2.0 standard, chapter 2.1 and 4.2: the common and the co-simulation functions
    want = sorted(f"fmi2{n}" for n in (
        "GetTypesPlatform GetVersion SetDebugLogging Instantiate FreeInstance SetupExperiment "
        "EnterInitializationMode ExitInitializationMode Terminate Reset GetReal GetInteger GetBoolean "
        "GetString SetReal SetInteger SetBoolean SetString GetFMUstate SetFMUstate FreeFMUstate "
        "SerializedFMUstateSize SerializeFMUstate DeSerializeFMUstate GetDirectionalDerivative "
        "SetRealInputDerivatives GetRealOutputDerivatives DoStep CancelStep GetStatus GetRealStatus "
        "GetIntegerStatus GetBooleanStatus GetStringStatus").split())
    assert exported == want


def _with_binary(fmu: Path, binary: bytes, out: Path) -> Path:
    """A copy of ``fmu`` whose Linux binary is ``binary``."""
    name = fmu.stem
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            data = binary if info.filename == f"binaries/linux64/{name}.so" else src.read(info)
            dst.writestr(info, data)
    return out


def _run_slave(path, parameters, steps=300):
    from cosim.slave import FmuSlave

    with FmuSlave(path, "plant") as fmu:
        fmu.initialize(parameters, stop_time=1.0)
        get = fmu.getter("Real", ["omega1", "omega2", "vehicle_speed", "slip", "distance"])
        set_torque = fmu.setter("Real", ["brake_torque"])
        rows = []
        for k in range(steps):
            rows.append(get())
            set_torque([5.0 if k >= 50 else 0.0])
            fmu.do_step(k * 1e-3, 1e-3)
        return np.array(rows)


def test_in_a_python_host_the_loader_changes_no_result(fmus, tmp_path):
    """The same FMU with pythonfmu's library as its binary (what pythonfmu builds): equal bit for bit."""
    bare = _with_binary(fmus["AbsRig"], _pythonfmu_binary("linux64").read_bytes(), tmp_path / "AbsRig.fmu")
    parameters = {"v0": 14.0, "noise_power": 1e-8, "seed": 3}
    assert np.array_equal(_run_slave(fmus["AbsRig"], parameters), _run_slave(bare, parameters))


@pytest.mark.skipif(not shutil.which("cc") and not shutil.which("gcc"), reason="no system C compiler to compare")
def test_a_loader_built_with_ziglang_gives_the_same_results(fmus, tmp_path):
    """The fallback compiler (python -m ziglang cc, for machines without a C compiler)."""
    pytest.importorskip("ziglang")
    from cosim.build import compile_loader, find_compiler

    zig = find_compiler("zig")
    assert zig.identity.startswith("ziglang ") and zig.identity != find_compiler().identity
    lib = compile_loader(tmp_path / "loader.so", zig)
    fmu = _with_binary(fmus["AbsRig"], lib.read_bytes(), tmp_path / "AbsRig.fmu")
    parameters = {"v0": 14.0}
    assert np.array_equal(_run_slave(fmu, parameters), _run_slave(fmus["AbsRig"], parameters))


def test_without_a_c_compiler_the_build_uses_ziglang():
    """No cc/gcc on PATH (a machine without a C compiler): the loader is compiled with ziglang."""
    pytest.importorskip("ziglang")
    code = "from cosim.build import find_compiler; print(find_compiler().identity)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120,
                            env={"PATH": "/nonexistent", "PYTHONPATH": str(ROOT)})
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("ziglang ") and "x86_64-linux-gnu" in result.stdout, result.stdout


def test_the_build_fingerprint_covers_the_loader_and_the_compiler(monkeypatch, tmp_path):
    from cosim import build

    for fmi, face in build.FACES.items():          # every loader file of each FMI version's FMUs
        recipe = build.recipes(fmi)["AbsRig"]
        base = build.fingerprint(recipe)
        other = build.Compiler(("cc",), "another compiler 1.0")
        assert build.fingerprint(recipe, other) != base
        for name in face.loader:
            folder = tmp_path / f"fmi{fmi}_{name.replace('.', '_')}"
            shutil.copytree(build.LOADER_DIR, folder)
            changed = folder / name
            changed.write_bytes(changed.read_bytes() + b"\n/* changed */\n")
            with monkeypatch.context() as patch:
                patch.setattr(build, "LOADER_DIR", folder)
                assert build.fingerprint(recipe) != base, (fmi, name)


#: The start of the child scripts below: the FMU ``fmu`` extracted to ``folder``, its value
#: references ``vr`` and fmpy callbacks whose logger collects the FMU's messages in ``log``.
CHILD_PRELUDE = r"""
import ctypes, gc, json, os, sys
from fmpy import extract, read_model_description, calloc, free
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CoSimulation)
fmu, folder = sys.argv[1], sys.argv[2]
extract(fmu, folder)
md = read_model_description(folder)
vr = {v.name: v.valueReference for v in md.modelVariables}
log = []
def logger(env, name, status, category, message):
    log.append(message.decode(errors="replace"))
callbacks = fmi2CallbackFunctions()
callbacks.logger = fmi2CallbackLoggerTYPE(logger)
callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
"""


URI_CHILD = CHILD_PRELUDE + r"""
uris = json.loads(sys.argv[3])
out = {}
for uri in uris:
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier="AbsRig", instanceName="plant")
    slave.callbacks = callbacks
    slave.component = slave.fmi2Instantiate(b"plant", fmi2CoSimulation, md.guid.encode(), uri.encode(),
                                            ctypes.byref(callbacks), 0, 0)
    if not slave.component:
        out[uri] = "NULL: " + " | ".join(log)
        continue
    slave.setupExperiment(startTime=0.0, stopTime=1.0)
    slave.setReal([vr["v0"]], [13.0])
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.doStep(0.0, 1e-3)
    out[uri] = slave.getReal([vr["vehicle_speed"]])[0]
    slave.terminate()
    slave.freeInstance()
print(json.dumps(out))
sys.stdout.flush()
os._exit(0)
"""


def test_every_file_uri_form_works_in_a_python_host(fmus, tmp_path):
    """pythonfmu 0.7.0 alone segfaults on file:/p and file://localhost/p (measured); a remote host is
    refused with a message instead of a crash."""
    folder = tmp_path / "AbsRig"
    p = str(folder / "resources")
    uris = [f"file://{p}", f"file:{p}", f"file://localhost{p}", f"file://LocalHost{p}",
            "file://" + p.replace("/resources", "/re%73ources"),
            f"file://example.org{p}"]
    result = _child(URI_CHILD, fmus["AbsRig"], folder, json.dumps(uris))
    assert result.returncode == 0, result.stderr[-3000:]
    got = json.loads(result.stdout)
    for uri in uris[:-1]:
        assert isinstance(got[uri], float) and 12.9 < got[uri] < 13.0, (uri, got[uri])
    assert got[uris[-1]].startswith("NULL: ") and "names the host 'example.org'" in got[uris[-1]]


def test_an_fmu_under_a_non_ascii_folder_loads_through_fmpy(fmus, tmp_path):
    """fmpy hands pythonfmu a percent-encoded URI (pathlib's as_uri) for such a folder, which pythonfmu
    0.7.0 does not decode (it only turns %20 into a space): the loader decodes it."""
    code = r"""
import sys, os
from fmpy import simulate_fmu
r = simulate_fmu(sys.argv[1], stop_time=0.01, output_interval=1e-3, start_values={"v0": 12.5},
                 output=["vehicle_speed"])
print(r["vehicle_speed"][0]); sys.stdout.flush(); os._exit(0)
"""
    folder = tmp_path / "Prüfstand €試験"
    folder.mkdir()
    fmu = folder / "AbsRig.fmu"
    shutil.copyfile(fmus["AbsRig"], fmu)
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(folder))   # fmpy unzips under TMPDIR
    result = subprocess.run([sys.executable, "-c", code, str(fmu)], capture_output=True, text=True, env=env,
                            timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert float(result.stdout.split()[-1]) == 12.5
    # the same FMU with pythonfmu's library as its binary fails there (it crashes or refuses)
    bare = _with_binary(fmus["AbsRig"], _pythonfmu_binary("linux64").read_bytes(), folder / "Bare.fmu")
    result = subprocess.run([sys.executable, "-c", code, str(bare)], capture_output=True, text=True, env=env,
                            timeout=300)
    assert result.returncode != 0, result.stdout


FATAL_CHILD = CHILD_PRELUDE + r"""
def status(call, *args):
    try:
        call(*args)
        return 0
    except FMICallException as e:
        return e.status
statuses = []
for i in range(12):       # the double release used to corrupt the heap after a few such instances
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier="AbsRig", instanceName=f"p{i}")
    slave.instantiate(callbacks=callbacks, loggingOn=True)
    slave.setupExperiment(startTime=0.0)
    slave.setReal([vr["v0"]], [-1.0])
    slave.enterInitializationMode()
    first = status(slave.exitInitializationMode)
    step = status(slave.doStep, 0.0, 1e-3)
    get = status(slave.getReal, [vr["vehicle_speed"]])
    slave.freeInstance()
    statuses.append((first, step, get))
    gc.collect()
print(sorted(set(statuses)))
print("\n".join(log))
sys.stdout.flush()
os._exit(0)
"""


def test_after_fmi2fatal_calls_are_refused_and_free_is_harmless_in_a_python_host(fmus, tmp_path):
    """fmi2ExitInitializationMode with v0 = -1 returns fmi2Fatal (3 is fmi2Error, 4 fmi2Fatal); the
    next calls return fmi2Error without reaching pythonfmu, and freeing the instance twelve times in one
    process, with full garbage collections between, does not crash it."""
    result = _child(FATAL_CHILD, fmus["AbsRig"], tmp_path / "AbsRig")
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.splitlines()[0] == "[(4, 3, 3)]", result.stdout
    assert "fmi2DoStep refused: an earlier call of this instance returned fmi2Fatal" in result.stdout + result.stderr


BROKEN_CHILD = r"""
import os, sys
from fmpy import read_model_description, extract
from fmpy.fmi2 import FMU2Slave
fmu, folder = sys.argv[1], sys.argv[2]
extract(fmu, folder)
md = read_model_description(folder)
slave = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier="AbsRig", instanceName="plant")
try:
    slave.instantiate()
    print("instantiated")
except Exception as e:
    print("failed:", e)
sys.stdout.flush(); sys.stderr.flush()
os._exit(0)
"""


def test_a_python_exception_in_the_fmus_script_is_reported_with_its_traceback(fmus, tmp_path):
    """The script's import fails (here: a module it imports raises): pythonfmu returns NULL and, with
    logging off, says nothing; the loader logs pythonfmu's message and the traceback."""
    broken = tmp_path / "AbsRig.fmu"
    with zipfile.ZipFile(fmus["AbsRig"]) as src, zipfile.ZipFile(broken, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "resources/abs_cosim_fmi.py":
                data += b"\nraise RuntimeError('deliberately broken for the test')\n"
            dst.writestr(info, data)
    result = _child(BROKEN_CHILD, broken, tmp_path / "AbsRig")
    assert result.returncode == 0, result.stderr[-3000:]
    text = result.stdout + result.stderr
    assert "failed: Failed to instantiate model" in text
    assert "fmi2Instantiate failed: the FMU's Python code raised an exception" in text
    assert "Fatal py exception encountered: [ctor] findClass" in text
    assert "Traceback (most recent call last)" in text and "abs_cosim_fmi.py" in text
    assert "RuntimeError: deliberately broken for the test" in text


def test_two_concurrent_builds_in_one_folder_both_succeed(tmp_path):
    """Two `abs-cosim build --force` at once into one output folder: each writes its own temporary file
    and replaces the FMU atomically (a fixed "<Name>.fmu.partial" made one of them fail)."""
    cmd = [sys.executable, "-m", "cosim.cli", "build", "--force", "-o", str(tmp_path / "out"),
           "AbsRig", "SlipReference", "PidController"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]
        assert out.count("built: ") == 3, out
    fmu_dir = tmp_path / "out" / "fmus"
    assert sorted(p.name for p in fmu_dir.iterdir()) == sorted(
        f"{n}{ext}" for n in ("AbsRig", "SlipReference", "PidController") for ext in (".fmu", ".fmu.sha256"))
    for fmu in fmu_dir.glob("*.fmu"):
        with zipfile.ZipFile(fmu) as z:
            assert z.testzip() is None

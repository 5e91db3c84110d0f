"""Build the FMUs of ``fmus/``, FMI 2.0 with pythonfmu and FMI 3.0 with pythonfmu3, skipping those that are
up to date.

Each FMU bundles its script, the version-neutral adapter ``fmus/abs_cosim_fmi.py``, the face of its FMI
version (``abs_cosim_fmi2.py`` or ``abs_cosim_fmi3.py``), its model (``fmus/<Model>.py``) and the Python
modules of the core packages it imports (``plant/``, ``controllers/``: what the FMU runs, nothing
else). The script is written here (:data:`SCRIPT`): one class that joins the face and the model, in a
module named ``<Model>_fmi2`` or ``<Model>_fmi3`` (FMUs of one process share ``sys.modules``, so the two
variants of a model must not share a script name). The sources are staged into a temporary folder
first, so that an FMU built from an installed wheel carries the same files as one built from a checkout
(no ``__pycache__``). An FMU is up to date when the SHA-256 of everything it bundles (and the
pythonfmu/pythonfmu3 version), its build fingerprint, and the SHA-256 of the FMU file itself match the
stamp stored next to it (``<Name>.fmu.sha256``, :mod:`cosim.stamps`): a changed source or a damaged FMU
is rebuilt. Each build works in a temporary folder of its own (its children's temporary files
included) that goes on every exit path, and replaces the FMU by renaming a complete file onto it:
builds running at once, or interrupted, leave only complete FMUs.

Layout (``-o OUT``, default ``build``): FMI 2.0 FMUs in ``OUT/fmus/``, FMI 3.0 FMUs in ``OUT/fmi3/fmus/``
(:func:`fmu_folder`).

The Linux binary of each FMU is our loader (``fmus/loader/``: ``interpreter.c`` with ``fmi2.c`` or
``fmi3.c``), compiled here with the system C compiler (``cc``/``gcc``, on a Linux x86-64 build machine)
or else with the ``ziglang`` package (``python -m ziglang cc -target x86_64-linux-gnu.2.17``);
``ABS_COSIM_CC`` overrides the choice (``zig``, or the path of a C compiler). The export library's own
Linux binary moves next to it (``binaries/linux64/pythonfmu_export.so``,
``binaries/x86_64-linux/pythonfmu3_export.so``), and ``resources/abs_cosim_python.txt`` records the
interpreter that built the FMU (one of the places the loader looks for a Python). The Windows binary is
the export library's, unchanged. The loader's source, the FMI headers it is compiled with, the compiler
and the recorded interpreter are part of the fingerprint.
"""
from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from . import registry, stamps
from .children import child_env, run_child
from .files import replacing, temporary_folder
from .paths import FMU_DIR, FMU_SOURCES, LOADER_DIR, package_folder

DEFAULT_OUT = FMU_DIR
#: The version-neutral adapter every model imports.
SHARED_SCRIPT = "abs_cosim_fmi.py"
#: What ``abs-cosim build --fmi`` takes, and its default.
FMI_CHOICES = {"2": (2,), "3": (3,), "both": (2, 3)}
DEFAULT_FMI = "2"
BUILD_PYTHON_FILE = "abs_cosim_python.txt"
#: The variable table the loader checks value references against (fmus/loader/contract.c).
VARIABLES_FILE = "abs_cosim_variables.txt"
#: The oldest glibc the zig-built loader asks for (pythonfmu's own library needs 2.32 anyway).
ZIG_TARGET = "x86_64-linux-gnu.2.17"


@dataclass(frozen=True)
class Face:
    """One FMI version: the library that packs the FMU, the adapter's face, where the binaries go."""

    fmi: int
    package: str              # pythonfmu or pythonfmu3 (``python -m <package> build``)
    script: str               # the face's module in fmus/, bundled into every FMU of this version
    base: str                 # the export library's slave class, as the face module names it
    linux: str                # binaries/<linux>/<Model>.so
    windows: str              # binaries/<windows>/<Model>.dll
    export_library: str       # the export library's Linux binary, moved next to the loader
    loader: tuple[str, ...]   # the loader's files in paths.LOADER_DIR
    drop: tuple[str, ...] = ()  # folders of the packed FMU that are left out

    def module(self, model: str) -> str:
        return f"{model}_fmi{self.fmi}"


#: The loader's files shared by both FMI versions: finding and starting Python, the call contract.
LOADER_SHARED = ("interpreter.h", "interpreter.c", "probe.h", "probe.c", "resources.c", "text.c", "contract.h",
                 "contract.c")
#: The two FMI versions. pythonfmu3 also packs its C++ sources as ``sources/``: they are the export
#: library's, not the FMU's (whose Linux binary is the loader), so they are left out.
FACES: dict[int, Face] = {
    2: Face(2, "pythonfmu", "abs_cosim_fmi2.py", "Fmi2Slave", "linux64", "win64", "pythonfmu_export.so",
            LOADER_SHARED + ("fmi2.c",)),
    3: Face(3, "pythonfmu3", "abs_cosim_fmi3.py", "Fmi3Slave", "x86_64-linux", "x86_64-windows",
            "pythonfmu3_export.so", LOADER_SHARED + ("fmi3.c",),
            drop=("sources/",)),
}
#: The loader's files of FMI 2.0 (kept for the fingerprint tests).
LOADER_FILES: tuple[str, ...] = FACES[2].loader
#: Names the FMI 2.0 loader expects inside the FMU.
EXPORT_LIBRARY = FACES[2].export_library

#: The script of every FMU: its class has the face first (its methods win), the model, the export
#: library's class last. pythonfmu3 finds the class by matching ``class <Name>(... Fmi3Slave ...):``
#: in this text; pythonfmu runs the script at every instantiation, so its class is made once by
#: ``abs_cosim_fmi2.script_class`` (docs/PYTHONFMU.md#class-per-instance).
SCRIPT = {2: '''"""{model} as an FMI 2.0 co-simulation FMU: the model of {model}.py behind the FMI 2.0 face
(written by abs-cosim build)."""
import {face} as fmi
import {model} as model

{model} = fmi.script_class("{module}", model.{model})
''', 3: '''"""{model} as an FMI 3.0 co-simulation FMU: the model of {model}.py behind the FMI 3.0 face
(written by abs-cosim build)."""
import {face} as fmi
import {model} as model


class {model}(fmi.Face, model.{model}, fmi.{base}):
    pass
'''}


def fmu_folder(out: Path, fmi: int) -> Path:
    """Where ``abs-cosim build -o out`` puts the FMUs of FMI version ``fmi``."""
    return Path(out) / "fmus" if fmi == 2 else Path(out) / f"fmi{fmi}" / "fmus"


@dataclass(frozen=True)
class FmuRecipe:
    """What one FMU is made of: its model (``fmus/<name>.py``), the packages it bundles, its FMI version."""

    name: str
    packages: tuple[str, ...]
    fmi: int = 2

    @property
    def face(self) -> Face:
        return FACES[self.fmi]

    @property
    def capability_flags(self) -> tuple[str, ...]:
        """``pythonfmu build`` / ``pythonfmu3 build`` options that make the model description's
        CoSimulation capabilities what the adapter does (``CoreModel.capabilities``; both write their
        defaults otherwise): every FMU gets and sets its state; a sampled controller refuses every step
        but its sample time, so it cannot handle a variable communication step."""
        fixed_step = self.name in {c.fmu for c in registry.CONTROLLERS.values()}
        return ("--handle-state", *(("--no-variable-step",) if fixed_step else ()))

    @property
    def model(self) -> Path:
        return FMU_SOURCES / f"{self.name}.py"

    def script(self) -> str:
        """The text of the FMU's script (:data:`SCRIPT`)."""
        face = self.face
        return SCRIPT[face.fmi].format(model=self.name, face=Path(face.script).stem, base=face.base,
                                       module=face.module(self.name))

    def sources(self) -> dict[str, Path]:
        """Name inside the FMU's resources -> file, for everything the FMU bundles besides its script."""
        files = {SHARED_SCRIPT: FMU_SOURCES / SHARED_SCRIPT, self.face.script: FMU_SOURCES / self.face.script,
                 self.model.name: self.model}
        for package in self.packages:
            folder = package_folder(package)
            for path in sorted(folder.rglob("*.py")):
                files[f"{package}/{path.relative_to(folder).as_posix()}"] = path
        return files


def recipes(fmi: int = 2) -> dict[str, FmuRecipe]:
    """Every FMU of the project for FMI version ``fmi``: the plant and the road bundle ``plant``; the
    reference and the controllers also ``controllers`` (which reads the plant's parameter tables and
    friction models)."""
    return {name: FmuRecipe(name, ("plant",) if name in (registry.PLANT_FMU, registry.ROAD_FMU)
                            else ("plant", "controllers"), fmi)
            for name in registry.FMU_NAMES}


#: The FMI 2.0 recipes.
RECIPES: dict[str, FmuRecipe] = recipes(2)


class BuildError(RuntimeError):
    """An FMU could not be built."""


@dataclass(frozen=True)
class Compiler:
    """How the loader is compiled: the command prefix and a description that enters the fingerprint."""

    command: tuple[str, ...]
    identity: str


#: The FMI headers the loader of each FMI version is compiled with.
HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
           3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}


def fmi_headers(fmi: int = 2) -> Path:
    """The FMI headers the loader is compiled with: those fmpy ships (``fmpy/c-code``)."""
    import fmpy

    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    if not all((folder / header).is_file() for header in HEADERS[fmi]):
        raise BuildError(f"fmpy ships no FMI {fmi}.0 headers in {folder}: reinstall fmpy")
    return folder


def _zig() -> Compiler:
    try:
        from importlib.metadata import version

        zig_version = version("ziglang")
    except Exception:
        raise BuildError("no C compiler for the FMUs' loader: install one (cc/gcc) or the ziglang package "
                         "(pip install ziglang)") from None
    return Compiler((sys.executable, "-m", "ziglang", "cc", "-target", ZIG_TARGET),
                    f"ziglang {zig_version} cc -target {ZIG_TARGET}")


def _cc(path: str) -> Compiler:
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=60)
    except OSError as error:
        raise BuildError(f"C compiler {path}: cannot run it ({error})") from None
    first = (out.stdout or out.stderr).strip().splitlines()[:1]
    return Compiler((path,), f"{Path(path).resolve()}: {first[0] if first else '?'}")


@lru_cache(maxsize=None)
def find_compiler(choice: str | None = None) -> Compiler:
    """``ABS_COSIM_CC`` (``zig`` or a compiler), else cc/gcc on a Linux x86-64 machine, else ziglang."""
    choice = os.environ.get("ABS_COSIM_CC", "") if choice is None else choice
    if choice == "zig":
        return _zig()
    if choice:
        found = shutil.which(choice)
        if not found:
            raise BuildError(f"ABS_COSIM_CC={choice}: no such compiler (use 'zig' or the path of a C compiler)")
        return _cc(found)
    if sys.platform == "linux" and platform.machine() == "x86_64":   # a native compiler makes linux64 binaries
        for name in ("cc", "gcc"):
            path = shutil.which(name)
            if path:
                return _cc(path)
    return _zig()


def _loader_inputs(compiler: Compiler, fmi: int = 2) -> bytes:
    """What the compiled loader depends on: its source, the headers, the compiler (for the fingerprint)."""
    parts = [b"compiler\0", compiler.identity.encode()]
    for name in FACES[fmi].loader:
        parts += [b"loader/" + name.encode() + b"\0", (LOADER_DIR / name).read_bytes()]
    for header in HEADERS[fmi]:
        parts += [header.encode() + b"\0", (fmi_headers(fmi) / header).read_bytes()]
    return b"".join(parts)


def compile_loader(out: Path, compiler: Compiler | None = None, fmi: int = 2) -> Path:
    """Compile the loader of FMI version ``fmi`` into the shared library ``out``."""
    compiler = compiler or find_compiler()
    files = FACES[fmi].loader
    missing = [name for name in files if not (LOADER_DIR / name).is_file()]
    if missing:
        raise BuildError(f"the FMU loader's source is missing ({', '.join(missing)} in {LOADER_DIR}): "
                         "reinstall abs-cosim")
    sources = [str(LOADER_DIR / name) for name in files if name.endswith(".c")]
    cmd = [*compiler.command, "-shared", "-fPIC", "-O2", "-std=c11", "-Wall", "-fvisibility=hidden",
           f"-I{fmi_headers(fmi)}", f"-I{LOADER_DIR}", "-o", str(out), *sources, "-ldl", "-lpthread"]
    proc = run_child(cmd, env=child_env(out.parent), timeout=600)   # the compiler's temporary files beside out
    if proc.returncode != 0 or not out.is_file():
        raise BuildError(f"compiling the FMU loader failed ({compiler.identity}):\n{' '.join(cmd)}\n"
                         f"{proc.stdout}{proc.stderr}")
    return out


def fingerprint(recipe: FmuRecipe, compiler: Compiler | None = None) -> str:
    """SHA-256 over the pythonfmu/pythonfmu3 version, the script and every bundled file (name and
    content), the loader (source, headers, compiler) and the interpreter recorded in the FMU."""
    from importlib.metadata import version

    face = recipe.face
    digest = hashlib.sha256(f"{face.package} {version(face.package)}\n".encode())
    digest.update(" ".join(recipe.capability_flags).encode() + b"\0")
    digest.update(recipe.script().encode() + b"\0")
    for name, path in recipe.sources().items():
        digest.update(name.encode() + b"\0")
        digest.update(path.read_bytes())
    digest.update(_loader_inputs(compiler or find_compiler(), recipe.fmi))
    digest.update(b"python\0" + sys.executable.encode())
    return digest.hexdigest()


def _install_loader(built: Path, recipe: FmuRecipe, loader: Path, out: Path) -> None:
    """Copy the FMU ``built`` to ``out`` with the loader as its Linux binary and the export library next
    to it; record this interpreter in the resources."""
    face = recipe.face
    binary = f"binaries/{face.linux}/{recipe.name}.so"
    with zipfile.ZipFile(built) as src, zipfile.ZipFile(out, "w") as dst:
        names = src.namelist()
        if binary not in names:
            raise BuildError(f"{face.package}'s {built.name} has no {binary}")
        for info in src.infolist():
            if info.filename.startswith(face.drop):
                continue
            data = src.read(info)
            if info.filename == binary:
                moved = zipfile.ZipInfo(f"binaries/{face.linux}/{face.export_library}", info.date_time)
                own = zipfile.ZipInfo(binary, info.date_time)
                for entry, content in ((moved, data), (own, loader.read_bytes())):
                    entry.compress_type = info.compress_type
                    entry.external_attr = 0o100755 << 16
                    dst.writestr(entry, content)
            else:
                dst.writestr(info, data)
        stamp = src.getinfo("modelDescription.xml").date_time
        for name, text in ((BUILD_PYTHON_FILE, sys.executable + "\n"), (VARIABLES_FILE, _variable_table(built))):
            record = zipfile.ZipInfo(f"resources/{name}", stamp)
            record.external_attr = 0o100644 << 16
            dst.writestr(record, text)


def _variable_table(fmu: Path) -> str:
    """``<value reference> <type> <causality> <variability>`` per variable of the built FMU: what the
    loader's call contract checks a get or set against (fmus/loader/contract.c)."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    return "".join(f"{v.valueReference} {v.type} {v.causality} {v.variability}\n" for v in md.modelVariables)


def result_fingerprint(path: str | os.PathLike) -> str:
    """SHA-256 over what decides the results of the FMU ``path``: every file in the archive (name and
    content, in name order) and the model description without its ``generationDateAndTime``. Left out
    is what only says where and when it was built: the interpreter an abs-cosim FMU records
    (``resources/abs_cosim_python.txt``) and its loader binary (``binaries/<platform>/<model>.so``, which
    finds that Python and forwards the FMI calls; what runs is the bundled Python). The same sources
    built from another venv or on another machine give the same fingerprint; the build fingerprint
    (:func:`fingerprint`) also covers the interpreter and the compiler, which decide whether to rebuild."""
    import re

    digest = hashlib.sha256(b"fmu-results-v1\0")
    with zipfile.ZipFile(path) as archive:
        names = sorted(archive.namelist())
        ours = f"resources/{BUILD_PYTHON_FILE}" in names
        skip = {f"resources/{BUILD_PYTHON_FILE}"}
        if ours:                      # the loader: a Linux binary that is not the export library
            for face in FACES.values():
                skip |= {n for n in names
                         if n.startswith(f"binaries/{face.linux}/") and Path(n).name != face.export_library}
        for name in names:
            if name in skip or name.endswith("/"):
                continue
            data = archive.read(name)
            if name == "modelDescription.xml":
                data = re.sub(rb'\sgenerationDateAndTime="[^"]*"', b"", data, count=1)
            digest.update(name.encode() + b"\0" + len(data).to_bytes(8, "little") + data)
    return digest.hexdigest()


def check_sources() -> None:
    if not all((FMU_SOURCES / name).is_file() for name in (SHARED_SCRIPT, *(f.script for f in FACES.values()))):
        raise BuildError(f"FMU sources not found at {FMU_SOURCES}: this installation of abs-cosim is "
                         f"incomplete; reinstall it (pip install abs-cosim, or pip install -e . in a checkout)")


def _stage(recipe: FmuRecipe, folder: Path) -> tuple[Path, list[str]]:
    """Write the script and copy the bundled files into ``folder``; returns the script and the project
    arguments of ``pythonfmu build``."""
    for name, path in recipe.sources().items():
        target = folder / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, target)
    script = folder / f"{recipe.face.module(recipe.name)}.py"
    script.write_text(recipe.script(), encoding="utf-8")
    loose = [name for name in recipe.sources() if "/" not in name]
    return script, [str(folder / name) for name in loose] + [str(folder / p) for p in recipe.packages]


def build_fmu(recipe: FmuRecipe, out_dir: Path, force: bool = False) -> tuple[Path, bool]:
    """Build one FMU into ``out_dir``; returns (path, built) with built False when it was up to date."""
    check_sources()
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{recipe.name}.fmu"
    compiler = find_compiler()
    digest = fingerprint(recipe, compiler)
    if not force and stamps.up_to_date(target, digest):
        return target, False
    # every temporary file of the build, the children's too (TMPDIR), is in this folder: removed on
    # every exit path, an interrupt included (cosim.files)
    with temporary_folder("build") as folder:
        tmp = str(folder)
        staged = Path(tmp) / "src"
        script, project = _stage(recipe, staged)
        cmd = [sys.executable, "-m", recipe.face.package, "build", "-f", str(script), "-d", tmp,
               *recipe.capability_flags, *project]
        env = child_env(folder, PYTHONPATH=str(staged), PYTHONDONTWRITEBYTECODE="1")
        proc = run_child(cmd, env=env, cwd=tmp)
        built = Path(tmp) / f"{recipe.name}.fmu"
        if proc.returncode != 0 or not built.exists():
            raise BuildError(f"building {recipe.name}.fmu (FMI {recipe.fmi}.0) failed:\n{proc.stdout}{proc.stderr}")
        loader = compile_loader(Path(tmp) / "loader.so", compiler, recipe.fmi)
        # replace atomically: a failed build never leaves a half-written FMU behind, and two builds
        # running at once in one folder each write their own temporary file
        with replacing(target, suffix=".partial") as partial:
            _install_loader(built, recipe, loader, partial)
        stamps.write(target, digest)
    return target, True


def build_all(out_dir: Path = DEFAULT_OUT, names: list[str] | None = None, force: bool = False,
              progress=None, fmi: int = 2) -> list[Path]:
    """Build the FMI ``fmi`` FMUs ``names`` (default: all) into ``out_dir`` and return their paths."""
    known = recipes(fmi)
    unknown = sorted(set(names or ()) - set(known))
    if unknown:
        raise BuildError(f"unknown FMU {', '.join(unknown)}; known: {', '.join(known)}")
    paths = []
    for name in names or list(known):
        path, built = build_fmu(known[name], Path(out_dir), force)
        if progress:
            progress(f"{'built' if built else 'up to date'}: {path}")
        paths.append(path)
    return paths


def out_of_date(out_dir: Path = DEFAULT_OUT, names: list[str] | None = None, fmi: int = 2) -> list[str]:
    """The FMI ``fmi`` FMUs among ``names`` (default: all) that :func:`build_all` would build into
    ``out_dir`` now (missing, changed sources, or a damaged FMU): so a command can say what it is about
    to spend time on."""
    check_sources()
    compiler = find_compiler()
    known = recipes(fmi)
    return [name for name in names or list(known)
            if not stamps.up_to_date(Path(out_dir) / f"{name}.fmu", fingerprint(known[name], compiler))]

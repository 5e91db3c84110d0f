"""Build the FMUs of ``fmus/`` with pythonfmu, skipping those that are up to date.

Each FMU bundles its adapter script, the shared machinery ``fmus/abs_cosim_fmi.py`` and the Python
modules of the core packages it imports (``plant/``, ``controllers/``: what the FMU runs, nothing
else). The sources are staged into a temporary folder first, so that an FMU built from an installed
wheel carries the same files as one built from a checkout (no ``__pycache__``). An FMU is up to date
when the SHA-256 of everything it bundles (and the pythonfmu version), its build fingerprint, and the
SHA-256 of the FMU file itself match the stamp stored next to it (``<Name>.fmu.sha256``,
:mod:`cosim.stamps`): a changed source or a damaged FMU is rebuilt. Each build works in a temporary
folder of its own (its children's temporary files included) that goes on every exit path, and
replaces the FMU by renaming a complete file onto it: builds running at once, or interrupted, leave
only complete FMUs.

The Linux binary of each FMU is our loader (``fmus/loader/abs_cosim_loader.c``), compiled here with
the system C compiler (``cc``/``gcc``, on a Linux x86-64 build machine) or else with the ``ziglang``
package (``python -m ziglang cc -target x86_64-linux-gnu.2.17``); ``ABS_COSIM_CC`` overrides the
choice (``zig``, or the path of a C compiler). pythonfmu's own Linux library moves to
``binaries/linux64/pythonfmu_export.so``, and ``resources/abs_cosim_python.txt`` records the
interpreter that built the FMU (one of the places the loader looks for a Python). The Windows binary is
pythonfmu's, unchanged. The loader's source, the FMI headers it is compiled with, the compiler and
the recorded interpreter are part of the fingerprint.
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
from .paths import FMU_DIR, FMU_SOURCES, LOADER_SOURCE, package_folder

DEFAULT_OUT = FMU_DIR
#: The machinery every adapter script imports.
SHARED_SCRIPT = "abs_cosim_fmi.py"
#: The names the loader (``paths.LOADER_SOURCE``) expects inside the FMU.
EXPORT_LIBRARY = "pythonfmu_export.so"
BUILD_PYTHON_FILE = "abs_cosim_python.txt"
#: The oldest glibc the zig-built loader asks for (pythonfmu's own library needs 2.32 anyway).
ZIG_TARGET = "x86_64-linux-gnu.2.17"


@dataclass(frozen=True)
class FmuRecipe:
    """What one FMU is made of: its adapter script (named like the model) and the packages it bundles."""

    name: str
    packages: tuple[str, ...]

    @property
    def capability_flags(self) -> tuple[str, ...]:
        """``pythonfmu build`` options that make the model description's CoSimulation capabilities
        what the adapter does (``CoreSlave.capabilities``; pythonfmu writes its defaults otherwise):
        every FMU gets and sets its state; a sampled controller refuses every step but its sample
        time, so it cannot handle a variable communication step."""
        fixed_step = self.name in {c.fmu for c in registry.CONTROLLERS.values()}
        return ("--handle-state", *(("--no-variable-step",) if fixed_step else ()))

    @property
    def script(self) -> Path:
        return FMU_SOURCES / f"{self.name}.py"

    def sources(self) -> dict[str, Path]:
        """Name inside the FMU's resources -> file, for everything the FMU bundles besides its script."""
        files = {SHARED_SCRIPT: FMU_SOURCES / SHARED_SCRIPT}
        for package in self.packages:
            folder = package_folder(package)
            for path in sorted(folder.rglob("*.py")):
                files[f"{package}/{path.relative_to(folder).as_posix()}"] = path
        return files


#: Every FMU of the project: the plant bundles ``plant``; the reference and the controllers also
#: ``controllers`` (which reads the plant's parameter tables and friction models).
RECIPES: dict[str, FmuRecipe] = {name: FmuRecipe(name, ("plant",) if name == registry.PLANT_FMU
                                                 else ("plant", "controllers"))
                                 for name in registry.FMU_NAMES}


class BuildError(RuntimeError):
    """An FMU could not be built."""


@dataclass(frozen=True)
class Compiler:
    """How the loader is compiled: the command prefix and a description that enters the fingerprint."""

    command: tuple[str, ...]
    identity: str


def fmi_headers() -> Path:
    """The FMI 2.0 headers the loader is compiled with: those fmpy ships (``fmpy/c-code``)."""
    import fmpy

    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise BuildError(f"fmpy ships no FMI 2.0 headers in {folder}: reinstall fmpy")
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


def _loader_inputs(compiler: Compiler) -> bytes:
    """What the compiled loader depends on: its source, the headers, the compiler (for the fingerprint)."""
    parts = [b"loader\0", LOADER_SOURCE.read_bytes(), b"compiler\0", compiler.identity.encode()]
    for header in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
        parts += [header.encode() + b"\0", (fmi_headers() / header).read_bytes()]
    return b"".join(parts)


def compile_loader(out: Path, compiler: Compiler | None = None) -> Path:
    """Compile the loader into the shared library ``out``."""
    compiler = compiler or find_compiler()
    if not LOADER_SOURCE.is_file():
        raise BuildError(f"the FMU loader's source is missing ({LOADER_SOURCE}): reinstall abs-cosim")
    cmd = [*compiler.command, "-shared", "-fPIC", "-O2", "-std=c11", "-Wall", "-fvisibility=hidden",
           f"-I{fmi_headers()}", "-o", str(out), str(LOADER_SOURCE), "-ldl", "-lpthread"]
    proc = run_child(cmd, env=child_env(out.parent), timeout=600)   # the compiler's temporary files beside out
    if proc.returncode != 0 or not out.is_file():
        raise BuildError(f"compiling the FMU loader failed ({compiler.identity}):\n{' '.join(cmd)}\n"
                         f"{proc.stdout}{proc.stderr}")
    return out


def fingerprint(recipe: FmuRecipe, compiler: Compiler | None = None) -> str:
    """SHA-256 over the pythonfmu version, the script and every bundled file (name and content), the
    loader (source, headers, compiler) and the interpreter recorded in the FMU."""
    import pythonfmu

    digest = hashlib.sha256(f"pythonfmu {pythonfmu.__version__}\n".encode())
    digest.update(" ".join(recipe.capability_flags).encode() + b"\0")
    for name, path in [(recipe.script.name, recipe.script), *recipe.sources().items()]:
        digest.update(name.encode() + b"\0")
        digest.update(path.read_bytes())
    digest.update(_loader_inputs(compiler or find_compiler()))
    digest.update(b"python\0" + sys.executable.encode())
    return digest.hexdigest()


def _install_loader(built: Path, model: str, loader: Path, out: Path) -> None:
    """Copy the FMU ``built`` to ``out`` with the loader as its Linux binary and pythonfmu's library
    next to it as ``pythonfmu_export.so``; record this interpreter in the resources."""
    binary = f"binaries/linux64/{model}.so"
    with zipfile.ZipFile(built) as src, zipfile.ZipFile(out, "w") as dst:
        names = src.namelist()
        if binary not in names:
            raise BuildError(f"pythonfmu's {built.name} has no {binary}")
        for info in src.infolist():
            data = src.read(info)
            if info.filename == binary:
                moved = zipfile.ZipInfo(f"binaries/linux64/{EXPORT_LIBRARY}", info.date_time)
                own = zipfile.ZipInfo(binary, info.date_time)
                for entry, content in ((moved, data), (own, loader.read_bytes())):
                    entry.compress_type = info.compress_type
                    entry.external_attr = 0o100755 << 16
                    dst.writestr(entry, content)
            else:
                dst.writestr(info, data)
        record = zipfile.ZipInfo(f"resources/{BUILD_PYTHON_FILE}", src.getinfo("modelDescription.xml").date_time)
        record.external_attr = 0o100644 << 16
        dst.writestr(record, sys.executable + "\n")


def result_fingerprint(path: str | os.PathLike) -> str:
    """SHA-256 over what decides the results of the FMU ``path``: every file in the archive (name and
    content, in name order) and the model description without its ``generationDateAndTime``. Left out
    is what only says where and when it was built: the interpreter an abs-cosim FMU records
    (``resources/abs_cosim_python.txt``) and its loader binary (``binaries/linux64/<model>.so``, which
    finds that Python and forwards the FMI calls; what runs is the bundled Python). The same sources
    built from another venv or on another machine give the same fingerprint; the build fingerprint
    (:func:`fingerprint`) also covers the interpreter and the compiler, which decide whether to rebuild."""
    import re

    digest = hashlib.sha256(b"fmu-results-v1\0")
    with zipfile.ZipFile(path) as archive:
        names = sorted(archive.namelist())
        ours = f"resources/{BUILD_PYTHON_FILE}" in names
        skip = {f"resources/{BUILD_PYTHON_FILE}"}
        if ours:
            skip |= {n for n in names if n.startswith("binaries/linux64/") and Path(n).name != EXPORT_LIBRARY}
        for name in names:
            if name in skip or name.endswith("/"):
                continue
            data = archive.read(name)
            if name == "modelDescription.xml":
                data = re.sub(rb'\sgenerationDateAndTime="[^"]*"', b"", data, count=1)
            digest.update(name.encode() + b"\0" + len(data).to_bytes(8, "little") + data)
    return digest.hexdigest()


def check_sources() -> None:
    if not (FMU_SOURCES / SHARED_SCRIPT).is_file():
        raise BuildError(f"FMU sources not found at {FMU_SOURCES}: this installation of abs-cosim is "
                         f"incomplete; reinstall it (pip install abs-cosim, or pip install -e . in a checkout)")


def _stage(recipe: FmuRecipe, folder: Path) -> list[str]:
    """Copy the bundled files into ``folder``; returns the project arguments of ``pythonfmu build``."""
    for name, path in recipe.sources().items():
        target = folder / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, target)
    return [str(folder / SHARED_SCRIPT)] + [str(folder / p) for p in recipe.packages]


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
        project = _stage(recipe, staged)
        shutil.copyfile(recipe.script, staged / recipe.script.name)
        cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(staged / recipe.script.name),
               "-d", tmp, *recipe.capability_flags, *project]
        env = child_env(folder, PYTHONPATH=str(staged), PYTHONDONTWRITEBYTECODE="1")
        proc = run_child(cmd, env=env, cwd=tmp)
        built = Path(tmp) / f"{recipe.name}.fmu"
        if proc.returncode != 0 or not built.exists():
            raise BuildError(f"building {recipe.name}.fmu failed:\n{proc.stdout}{proc.stderr}")
        loader = compile_loader(Path(tmp) / "loader.so", compiler)
        # replace atomically: a failed build never leaves a half-written FMU behind, and two builds
        # running at once in one folder each write their own temporary file
        with replacing(target, suffix=".partial") as partial:
            _install_loader(built, recipe.name, loader, partial)
        stamps.write(target, digest)
    return target, True


def build_all(out_dir: Path = DEFAULT_OUT, names: list[str] | None = None, force: bool = False,
              progress=None) -> list[Path]:
    """Build the FMUs ``names`` (default: all) and return their paths."""
    unknown = sorted(set(names or ()) - set(RECIPES))
    if unknown:
        raise BuildError(f"unknown FMU {', '.join(unknown)}; known: {', '.join(RECIPES)}")
    paths = []
    for name in names or list(RECIPES):
        path, built = build_fmu(RECIPES[name], Path(out_dir), force)
        if progress:
            progress(f"{'built' if built else 'up to date'}: {path}")
        paths.append(path)
    return paths


def out_of_date(out_dir: Path = DEFAULT_OUT, names: list[str] | None = None) -> list[str]:
    """The FMUs among ``names`` (default: all) that :func:`build_all` would build into ``out_dir`` now
    (missing, changed sources, or a damaged FMU): so a command can say what it is about to spend time on."""
    check_sources()
    compiler = find_compiler()
    return [name for name in names or list(RECIPES)
            if not stamps.up_to_date(Path(out_dir) / f"{name}.fmu", fingerprint(RECIPES[name], compiler))]

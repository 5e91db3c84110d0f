"""Build the FMUs of ``fmus/`` with pythonfmu, skipping those that are up to date.

Each FMU bundles its adapter script, the shared machinery ``fmus/abs_cosim_fmi.py`` and the Python
modules of the core packages it imports (``plant/``, ``controllers/``: what the FMU runs, nothing
else). The sources are staged into a temporary folder first, so that an FMU built from an installed
wheel carries the same files as one built from a checkout (no ``__pycache__``). An FMU is up to date
when the SHA-256 of everything it bundles (and the pythonfmu version) matches the stamp stored next
to it (``<Name>.fmu.sha256``): its build fingerprint.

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
import tempfile
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from . import registry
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


#: Every FMU of the project: the plant and the road bundle ``plant``; the reference and the controllers
#: also ``controllers`` (which reads the plant's parameter tables and friction models).
RECIPES: dict[str, FmuRecipe] = {name: FmuRecipe(name, ("plant",) if name in (registry.PLANT_FMU, registry.ROAD_FMU)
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
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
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


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def build_fmu(recipe: FmuRecipe, out_dir: Path, force: bool = False) -> tuple[Path, bool]:
    """Build one FMU into ``out_dir``; returns (path, built) with built False when it was up to date."""
    check_sources()
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{recipe.name}.fmu"
    stamp = out_dir / f"{recipe.name}.fmu.sha256"
    compiler = find_compiler()
    digest = fingerprint(recipe, compiler)
    if not force and target.exists() and stamp.exists() and stamp.read_text().strip() == digest:
        return target, False
    with tempfile.TemporaryDirectory(prefix="abs-cosim-build-") as tmp:
        staged = Path(tmp) / "src"
        project = _stage(recipe, staged)
        shutil.copyfile(recipe.script, staged / recipe.script.name)
        cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(staged / recipe.script.name),
               "-d", tmp, *recipe.capability_flags, *project]
        env = dict(os.environ, PYTHONPATH=str(staged), PYTHONDONTWRITEBYTECODE="1")
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp)
        built = Path(tmp) / f"{recipe.name}.fmu"
        if proc.returncode != 0 or not built.exists():
            raise BuildError(f"building {recipe.name}.fmu failed:\n{proc.stdout}{proc.stderr}")
        loader = compile_loader(Path(tmp) / "loader.so", compiler)
        # replace atomically: a failed build never leaves a half-written FMU behind, and two builds
        # running at once in one folder each write their own temporary file
        fd, partial = tempfile.mkstemp(prefix=f".{recipe.name}.", suffix=".fmu.partial", dir=out_dir)
        os.close(fd)
        try:
            os.chmod(partial, 0o666 & ~_umask())   # mkstemp makes it 0600; an FMU is as readable as any file
            _install_loader(built, recipe.name, loader, Path(partial))
            os.replace(partial, target)
        finally:
            if os.path.exists(partial):
                os.unlink(partial)
        fd, partial = tempfile.mkstemp(prefix=f".{recipe.name}.", suffix=".sha256.partial", dir=out_dir)
        os.chmod(partial, 0o666 & ~_umask())
        with os.fdopen(fd, "w") as f:
            f.write(digest + "\n")
        os.replace(partial, stamp)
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

"""Build the FMUs of ``fmus/`` with pythonfmu, skipping those that are up to date.

Each FMU bundles its adapter script, the shared machinery ``fmus/abs_cosim_fmi.py`` and the Python
modules of the core packages it imports (``plant/``, ``controllers/``: what the FMU runs, nothing
else). The sources are staged into a temporary folder first, so that an FMU built from an installed
wheel carries the same files as one built from a checkout (no ``__pycache__``). An FMU is up to date
when the SHA-256 of everything it bundles (and the pythonfmu version) matches the stamp stored next
to it (``<Name>.fmu.sha256``): its build fingerprint.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from . import registry
from .paths import FMU_DIR, FMU_SOURCES, package_folder

DEFAULT_OUT = FMU_DIR
#: The machinery every adapter script imports.
SHARED_SCRIPT = "abs_cosim_fmi.py"


@dataclass(frozen=True)
class FmuRecipe:
    """What one FMU is made of: its adapter script (named like the model) and the packages it bundles."""

    name: str
    packages: tuple[str, ...]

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


def fingerprint(recipe: FmuRecipe) -> str:
    """SHA-256 over the pythonfmu version, the script and every bundled file (name and content)."""
    import pythonfmu

    digest = hashlib.sha256(f"pythonfmu {pythonfmu.__version__}\n".encode())
    for name, path in [(recipe.script.name, recipe.script), *recipe.sources().items()]:
        digest.update(name.encode() + b"\0")
        digest.update(path.read_bytes())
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
    stamp = out_dir / f"{recipe.name}.fmu.sha256"
    digest = fingerprint(recipe)
    if not force and target.exists() and stamp.exists() and stamp.read_text().strip() == digest:
        return target, False
    with tempfile.TemporaryDirectory(prefix="abs-cosim-build-") as tmp:
        staged = Path(tmp) / "src"
        project = _stage(recipe, staged)
        shutil.copyfile(recipe.script, staged / recipe.script.name)
        cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(staged / recipe.script.name),
               "-d", tmp, *project]
        env = dict(os.environ, PYTHONPATH=str(staged), PYTHONDONTWRITEBYTECODE="1")
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp)
        built = Path(tmp) / f"{recipe.name}.fmu"
        if proc.returncode != 0 or not built.exists():
            raise BuildError(f"building {recipe.name}.fmu failed:\n{proc.stdout}{proc.stderr}")
        # replace atomically: a failed build never leaves a half-written FMU behind
        partial = target.with_suffix(".fmu.partial")
        shutil.copyfile(built, partial)
        os.replace(partial, target)
    stamp.write_text(digest + "\n")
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

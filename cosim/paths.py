"""Where things are: the sources shipped with the package, and where outputs go by default.

The FMU adapter scripts (``fmus/``) and the SSP templates (``ssp/``) live at the top of the
repository. A wheel carries them as package data (``cosim/fmu_sources``, ``cosim/ssp_templates``,
mapped in ``pyproject.toml``); a source checkout or an editable install reads them in place. Nothing
is ever written next to them: outputs go under :data:`BUILD` in the current directory, or where
``-o`` says.
"""
from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def _shipped(packaged: str, checkout: str) -> Path:
    inside = _PACKAGE / packaged
    return inside if inside.is_dir() else _PACKAGE.parent / checkout


#: The FMU adapter scripts, one per FMU, and their shared machinery ``abs_cosim_fmi.py``.
FMU_SOURCES: Path = _shipped("fmu_sources", "fmus")
#: The C loader that becomes every FMU's Linux binary (package data ``cosim/fmu_sources/loader/`` in a wheel).
LOADER_SOURCE: Path = FMU_SOURCES / "loader" / "abs_cosim_loader.c"
#: The SSP templates: ``<system>/SystemStructure.ssd`` and ``<system>/resources/*.ssv``.
SSP_SOURCES: Path = _shipped("ssp_templates", "ssp")

#: Default output folder, relative to the current directory.
BUILD = Path("build")
FMU_DIR = BUILD / "fmus"
SSP_DIR = BUILD / "ssp"


def package_folder(name: str) -> Path:
    """The folder of the importable package ``name`` (``plant``, ``controllers``), wherever installed."""
    import importlib

    module = importlib.import_module(name)
    if module.__file__ is None:
        raise ImportError(f"{name} is a namespace package: its folder is not defined")
    return Path(module.__file__).resolve().parent

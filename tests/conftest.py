"""Shared fixtures and the test tiers.

Each folder of ``tests/`` is a tier with a marker of the same name (``unit``, ``fmu``, ``system``,
``external``), so ``python -m pytest -m unit`` picks one; docs/TESTING.md lists them.
"""
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TIERS = ("unit", "fmu", "system", "external")
_status = {"code": 0}


def pytest_collection_modifyitems(config, items):
    for item in items:
        tier = Path(str(item.fspath)).parent.name
        if tier in TIERS:
            item.add_marker(getattr(pytest.mark, tier))


def pytest_sessionfinish(session, exitstatus):
    _status["code"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """After the summary is printed: leave as cosim.slave.exit_process does, so that pythonfmu's
    exit-time abort (a static destructor running after the C++ runtime freed it) cannot turn a
    finished session into a crash. The exit status is pytest's own."""
    from cosim import slave

    if slave._loaded:
        slave.exit_process(_status["code"])


@pytest.fixture(scope="session")
def fmus():
    """Name -> path of every built FMU (``abs-cosim build`` into build/fmus, skipping what is up to date)."""
    from cosim.build import build_all

    return {p.stem: p for p in build_all(ROOT / "build" / "fmus")}


@pytest.fixture(scope="session")
def fmus3():
    """Name -> path of every FMI 3.0 FMU (``abs-cosim build --fmi 3`` into build/fmi3/fmus)."""
    from cosim.build import build_all, fmu_folder

    return {p.stem: p for p in build_all(fmu_folder(ROOT / "build", 3), fmi=3)}

"""Shared fixtures and the test tiers.

Each folder of ``tests/`` is a tier with a marker of the same name (``unit``, ``fmu``, ``system``,
``external``), so ``python -m pytest -m unit`` picks one; docs/TESTING.md lists them.

Fixtures every tier may use:

* ``fmus``: name -> path of every built FMU (``build/fmus`` of the checkout, built if out of date);
* ``packed``: system name -> its packed ``.ssp`` in ``build/ssp`` (as ``abs-cosim build`` packs it);
* ``cli``: runs ``python -m cosim.cli`` in a fresh interpreter from the checkout, each call with its
  own empty TMPDIR that must still be empty when the call has ended (:class:`Cli`).

With ``ABS_COSIM_NO_SKIP`` set (``.ci/run`` sets it to ``external``), a skipped test of a tier listed
there fails the session: CI must never skip the host matrix silently.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TIERS = ("unit", "fmu", "system", "external")
#: The environment of a CLI call: the checkout importable, one BLAS thread (the machine is shared).
CLI_ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
_status = {"code": 0}
_skipped: list[str] = []


def tier(item) -> str | None:
    name = Path(str(item.fspath)).parent.name
    return name if name in TIERS else None


def pytest_configure(config):
    """A session started in the background of a non-interactive shell (``nohup ... &``, some CI
    runners) has SIGINT ignored, and every child it starts inherits that: the CLI then rightly keeps
    ignoring it, and each test that sends a child SIGINT tests nothing and fails. A handler in this
    process (unlike "ignored") is not inherited: children start with SIGINT at its default."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    _private_tmpdir()


#: The session's own TMPDIR (:func:`_private_tmpdir`) and the TMPDIR it replaced.
_session_tmp: dict[str, str | None] = {}


def _private_tmpdir() -> None:
    """Every temporary file of the session - this process's, its CLI children's, Dask's workers', what
    ecos and pythonfmu write under TMPDIR, pytest's own tmp_path - goes into one new folder of the
    user's TMPDIR, removed when the session ends (:func:`_remove_private_tmpdir`). Processes that the
    tests kill on purpose (workers, schedulers, interrupted builds) cannot clean up after themselves,
    and this process leaves through ``os._exit`` (:func:`pytest_unconfigure`): without the folder
    their files would stay in the user's TMPDIR."""
    _session_tmp["original"] = os.environ.get("TMPDIR")
    _session_tmp["folder"] = tempfile.mkdtemp(prefix="abs-cosim-tests-")
    os.environ["TMPDIR"] = _session_tmp["folder"]
    tempfile.tempdir = None                  # gettempdir() reads TMPDIR again


def _remove_private_tmpdir() -> int:
    """Remove the session's TMPDIR and restore the user's; the number of entries that were left in it."""
    folder = _session_tmp.pop("folder", None)
    if not folder:
        return 0
    left = len(os.listdir(folder)) if os.path.isdir(folder) else 0
    shutil.rmtree(folder, ignore_errors=True)
    if _session_tmp.get("original") is None:
        os.environ.pop("TMPDIR", None)
    else:
        os.environ["TMPDIR"] = str(_session_tmp["original"])
    tempfile.tempdir = None
    return left


def pytest_collection_modifyitems(config, items):
    for item in items:
        if tier(item):
            item.add_marker(getattr(pytest.mark, tier(item)))


def no_skip_tiers() -> set[str]:
    """The tiers whose skipped tests fail the session (``ABS_COSIM_NO_SKIP``: comma-separated, or ``all``)."""
    value = os.environ.get("ABS_COSIM_NO_SKIP", "")
    names = {v.strip() for v in value.split(",") if v.strip()}
    return set(TIERS) if "all" in names else names


def pytest_runtest_logreport(report):
    if report.skipped and not hasattr(report, "wasxfail") and no_skip_tiers():
        folder = Path(report.fspath).parent.name
        if folder in no_skip_tiers():
            reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
            _skipped.append(f"{report.nodeid}: {reason}")


def pytest_terminal_summary(terminalreporter):
    folder = _session_tmp.get("folder")
    if folder and os.path.isdir(folder):
        terminalreporter.line(f"session TMPDIR {folder}: {len(os.listdir(folder))} entries at the end "
                              "(pytest's own and those of processes the tests kill); removed now")
    if _skipped:
        terminalreporter.section("skipped where ABS_COSIM_NO_SKIP forbids it", red=True)
        for line in _skipped:
            terminalreporter.line(line)


def pytest_sessionfinish(session, exitstatus):
    if _skipped and int(exitstatus) == 0:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
    _status["code"] = int(session.exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """After the summary is printed: leave as cosim.slave.exit_process does, so that pythonfmu's
    exit-time abort (a static destructor running after the C++ runtime freed it) cannot turn a
    finished session into a crash. The exit status is pytest's own."""
    from cosim import slave

    _remove_private_tmpdir()
    if slave._loaded:
        slave.exit_process(_status["code"])


@pytest.fixture(scope="session")
def fmus():
    """Name -> path of every built FMU (``abs-cosim build`` into build/fmus, skipping what is up to date)."""
    from cosim.build import build_all

    return {p.stem: p for p in build_all(ROOT / "build" / "fmus")}


@pytest.fixture(scope="session")
def packed(fmus):
    """System name -> its ``.ssp``, packed into build/ssp as ``abs-cosim build`` does (skipped when
    up to date)."""
    from cosim import registry
    from cosim.ssp import pack

    return {name: pack(name, ROOT / "build" / "ssp", fmu_dir=ROOT / "build" / "fmus")[0]
            for name in registry.SYSTEMS}


class Cli:
    """``python -m cosim.cli ARGS`` from the checkout in a fresh interpreter.

    Every call gets a new, empty TMPDIR; after the call it must still be empty (an AssertionError
    names what was left), unless ``tmp_ok=True``. ``env`` adds to :data:`CLI_ENV`; ``cwd`` defaults
    to the checkout (where the CLI builds into ``build/``)."""

    def __init__(self, scratch: Path):
        self.scratch = scratch

    def _tmpdir(self) -> Path:
        return Path(tempfile.mkdtemp(prefix="tmpdir-", dir=self.scratch))

    def _env(self, env: dict | None, tmpdir: Path) -> dict:
        return {**CLI_ENV, "TMPDIR": str(tmpdir), **(env or {})}

    def __call__(self, *args, env: dict | None = None, cwd: Path = ROOT, timeout: float = 300,
                 tmp_ok: bool = False, input: str | None = None) -> subprocess.CompletedProcess:
        return self.python("-m", "cosim.cli", *args, env=env, cwd=cwd, timeout=timeout, tmp_ok=tmp_ok, input=input)

    def python(self, *args, env: dict | None = None, cwd: Path = ROOT, timeout: float = 300,
               tmp_ok: bool = False, input: str | None = None) -> subprocess.CompletedProcess:
        """``python ARGS`` under the same rules (e.g. ``-c`` code that calls :func:`cosim.cli.main`)."""
        tmpdir = self._tmpdir()
        p = subprocess.run([sys.executable, *map(str, args)], cwd=cwd, env=self._env(env, tmpdir),
                           capture_output=True, text=True, timeout=timeout, input=input)
        if not tmp_ok:
            self.assert_empty(tmpdir, p)
        return p

    def popen(self, *args, env: dict | None = None, cwd: Path = ROOT, **kwargs) -> subprocess.Popen:
        """The call started, not waited for; ``proc.tmpdir`` is its TMPDIR (check it with
        :meth:`assert_empty` once it has ended)."""
        tmpdir = self._tmpdir()
        kwargs = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True, **kwargs}
        proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", *map(str, args)], cwd=cwd,
                                env=self._env(env, tmpdir), **kwargs)
        proc.tmpdir = tmpdir
        return proc

    @staticmethod
    def temporaries(tmpdir: Path, pattern: str) -> list[Path]:
        """What a running call has made in its TMPDIR that matches ``pattern``, at any depth (the CLI
        runs each command inside a folder of its own there, cosim.files.temporary_files_in)."""
        try:
            return list(tmpdir.rglob(pattern))
        except OSError:          # removed while being listed
            return []

    @staticmethod
    def assert_empty(tmpdir: Path, p=None) -> None:
        left = sorted(os.listdir(tmpdir))
        assert left == [], f"temporary files left in TMPDIR: {left}" + (f"; stderr: {p.stderr}" if p else "")


@pytest.fixture(scope="session")
def cli(tmp_path_factory) -> Cli:
    return Cli(tmp_path_factory.mktemp("cli"))


@pytest.fixture(scope="session")
def fmus3():
    """Name -> path of every FMI 3.0 FMU (``abs-cosim build --fmi 3`` into build/fmi3/fmus)."""
    from cosim.build import build_all, fmu_folder

    return {p.stem: p for p in build_all(fmu_folder(ROOT / "build", 3), fmi=3)}

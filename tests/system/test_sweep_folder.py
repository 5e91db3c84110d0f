"""A sweep's output folder: one writer at a time, resume from any interpreter, failures kept or
redone, parts merged, a Parquet dataset that the usual readers read, units as the spec wrote them.

Expected values: every planned run stored exactly once (distinct run_ids = planned); rows compared bit
for bit with the same spec swept another way (tests/sweep_support.rows) or, for the speed given in
km/h, with cosim.run.simulate of the same run with v0 = value / 3.6 m/s.
"""
import os
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from sweep_support import FMU_DIR, ROOT, env, private_tmp, rows, same

from cosim import sweep
from cosim.build import result_fingerprint
from cosim.sweep import SweepStopped
from cosim.sweep.store import Folder

SPEC = """
name = "folder"
stop_time = {stop_time}
metrics = ["stopping_distance", "slip_rms_error", "settling_time"]
systems = ["pid-constant", {{ system = "pid-constant", label = "bad-phi", params = {{ "plant.phi" = 10.0 }} }}]
[vary."plant.v0"]
values = [36.0, 54.0]
unit = "km/h"
[seeds]
parameter = "plant.seed"
count = {seeds}
"""


def write(folder: Path, stop_time=0.3, seeds=2, name="spec.toml") -> Path:
    path = folder / name
    path.write_text(SPEC.format(stop_time=stop_time, seeds=seeds))
    return path


@pytest.fixture(autouse=True)
def tmp(tmp_path):
    with private_tmp(tmp_path / "tmp") as folder:
        yield folder


@pytest.fixture(scope="module")
def swept(tmp_path_factory, fmus):
    base = tmp_path_factory.mktemp("folder")
    with private_tmp(base / "tmp"):
        sweep.run_sweep(write(base), base / "out", workers=2, progress=False, fmu_dir=FMU_DIR)
    return base / "out"


def cli(*args, cwd=ROOT, timeout=600, executable=None):
    command = [executable] if executable else [sys.executable, "-m", "cosim.cli"]
    return subprocess.Popen([*command, *map(str, args)], cwd=cwd, env=env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_a_speed_in_km_h_is_stored_as_written_and_set_in_m_per_s(swept):
    from cosim.paths import SSP_SOURCES
    from cosim.run import simulate
    from cosim.ssp import read_system
    from cosim import metrics

    table = sweep.read(swept)
    field = table.schema.field("plant.v0")
    assert field.metadata[b"unit"] == b"km/h" and b"value * 1 / 3.6 in m/s" in field.metadata[b"description"]
    row = next(r for r in table.to_pylist() if r["case"] == "pid-constant" and r["plant.v0"] == 54.0 and r["seed"] == 1)
    with read_system(SSP_SOURCES / "pid-constant", fmu_dir=FMU_DIR) as system:
        result = simulate(system, "jacobi", {"plant": {"v0": 54.0 / 3.6, "seed": 1}}, stop_time=0.3)
    expected = metrics.compute(result.data).as_dict()
    assert all(same(row[m], expected[m]) for m in ("stopping_distance", "slip_rms_error", "settling_time"))


def test_the_usual_readers_read_the_folder_with_nulls_and_units(swept):
    import dask.dataframe as dd
    import duckdb
    import pandas
    import polars

    frames = {"pandas": pandas.read_parquet(swept / "runs"),
              "dask": dd.read_parquet(str(swept / "runs")).compute(),
              "polars": polars.read_parquet(str(swept / "runs" / "*.parquet")).to_pandas(),
              "duckdb": duckdb.sql(f"select * from read_parquet('{swept}/runs/*.parquet')").df()}
    for name, df in frames.items():
        assert len(df) == df["run_id"].nunique() == 8, name
        failed = df[df["status"] == "failed"]
        assert len(failed) == 4 and (failed["failure"] == "model").all() and failed["stopping_distance"].isna().all()
    nulls = polars.read_parquet(str(swept / "runs" / "*.parquet")).filter(polars.col("status") == "failed")
    assert nulls["stopping_distance"].null_count() == 4                 # null, not NaN
    counted = duckdb.sql(f"select count(*) from read_parquet('{swept}/runs/*.parquet') "
                         f"where stopping_distance is null and status = 'failed'").fetchall()
    assert counted == [(4,)]
    import pyarrow.parquet as pq

    schema = pq.read_schema(next((swept / "runs").glob("*.parquet")))
    assert schema.field("stopping_distance").metadata[b"unit"] == b"m"
    assert schema.field("wall_time").metadata[b"unit"] == b"s"


def test_model_failures_are_kept_and_retry_failed_redoes_them(swept, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(swept, out)
    kept = sweep.run_sweep(write(tmp_path), out, workers=1, progress=False, fmu_dir=FMU_DIR)
    assert (kept.skipped, kept.done, kept.found_failed) == (8, 0, 4)
    redone = sweep.run_sweep(write(tmp_path), out, workers=1, progress=False, fmu_dir=FMU_DIR, retry_failed=True)
    assert (redone.skipped, redone.done, redone.failed, redone.found_failed) == (4, 4, 4, 4)
    assert rows(out) == rows(swept)                   # the same rows, each once
    assert len(list((out / "runs").glob("*.parquet"))) == 1


def test_small_parts_are_merged_and_a_part_is_never_half_written(tmp_path, fmus):
    out = tmp_path / "out"
    summary = sweep.run_sweep(write(tmp_path), out, workers=2, progress=False, fmu_dir=FMU_DIR, rows_per_part=1)
    assert summary.done == 8
    parts = list((out / "runs").iterdir())
    assert [p.suffix for p in parts] == [".parquet"]          # 8 parts of one row merged into one, no .tmp
    assert len(sweep.stored_ids(out)) == 8


def test_two_sweeps_into_one_folder_store_every_run_once(tmp_path, fmus):
    spec, out = write(tmp_path, stop_time=1.0, seeds=10), tmp_path / "out"
    logs = [open(tmp_path / f"sweep{n}.err", "w+") for n in (1, 2)]
    command = [sys.executable, "-m", "cosim.cli", "sweep", str(spec), "-o", str(out), "--workers", "1"]
    first = subprocess.Popen(command, cwd=ROOT, env=env(), stdout=subprocess.DEVNULL, stderr=logs[0])
    deadline = time.monotonic() + 300
    while "runs/s" not in (tmp_path / "sweep1.err").read_text():          # the first one is running
        assert first.poll() is None and time.monotonic() < deadline, (tmp_path / "sweep1.err").read_text()
        time.sleep(0.1)
    second = subprocess.Popen(command, cwd=ROOT, env=env(), stdout=subprocess.DEVNULL, stderr=logs[1])
    codes = [p.wait(timeout=600) for p in (first, second)]
    errs = [(tmp_path / f"sweep{n}.err").read_text() for n in (1, 2)]
    for log in logs:
        log.close()
    assert codes[0] == 1, errs[0]                              # done; 20 of its runs failed (phi = 10 deg)
    if codes[1] == 3:                                          # refused while the first one wrote
        assert f"is being written by another sweep (pid {first.pid} on " in errs[1]
    else:                                                      # or it came after, with nothing left to do
        assert codes[1] == 1 and "40 already in" in errs[1] and "0 to do" in errs[1], errs[1]
    ids = sweep.read(out).column("run_id").to_pylist()
    assert len(ids) == len(set(ids)) == 40
    assert len(pandas_rows(out)) == 40                         # as a reader of the folder sees it


def pandas_rows(out):
    import pandas

    return pandas.read_parquet(out / "runs")


def test_a_folder_held_by_another_sweep_is_refused_before_anything_runs(tmp_path, fmus):
    from cosim.sweep.lock import FolderBusy, FolderLock

    out = tmp_path / "out"
    out.mkdir()
    with FolderLock(Folder(out)):
        with pytest.raises(FolderBusy, match=f"pid {os.getpid()} on "):
            sweep.run_sweep(write(tmp_path), out, workers=1, progress=False, fmu_dir=FMU_DIR)
    assert not list((out / "runs").glob("*.parquet"))


def test_workers_store_their_rows_in_a_url_every_worker_reaches(swept, tmp_path):
    url, runs = f"file://{tmp_path / 'shared'}", tmp_path / "shared" / "runs"
    seen: set[str] = set()

    def look(done, total, label):            # the parts as the sweep goes (merged at its end)
        seen.update(p.name for p in runs.glob("part-*.parquet"))

    summary = sweep.run_sweep(write(tmp_path), url, workers=2, progress=look, fmu_dir=FMU_DIR, workers_write=True)
    assert summary.done == 8
    assert rows(url) == rows(swept)
    pids = {r["worker"].rsplit(":", 1)[1] for r in sweep.read(url).to_pylist()}
    writers = {pid for pid in pids if any(f"-{pid}-" in name for name in seen)}    # part-<time>-<host>-<pid>-...
    assert writers, (seen, pids)                                       # written by the workers themselves
    assert sweep.run_sweep(write(tmp_path), url, workers=1, progress=False, fmu_dir=FMU_DIR).skipped == 8


def test_the_result_fingerprint_ignores_where_and_when_an_fmu_was_built(tmp_path, fmus):
    """What another venv or machine changes in a build (the recorded interpreter, the loader binary,
    the build time) leaves the fingerprint; a changed model source changes it."""
    original = fmus["AbsRig"]

    def rebuilt(name, change):
        target = tmp_path / name
        with zipfile.ZipFile(original) as src, zipfile.ZipFile(target, "w") as dst:
            for info in src.infolist():
                dst.writestr(info, change(info.filename, src.read(info)))
        return target

    def elsewhere(name, data):
        if name == "resources/abs_cosim_python.txt":
            return b"/opt/other-venv/bin/python\n"
        if name == "binaries/linux64/AbsRig.so":
            return data + b"\0other compiler"
        if name == "modelDescription.xml":
            return data.replace(b'generationDateAndTime="', b'generationDateAndTime="1999-')
        return data

    def edited(name, data):
        return data + b"\n# changed\n" if name == "resources/plant/rig.py" else data

    assert result_fingerprint(rebuilt("elsewhere.fmu", elsewhere)) == result_fingerprint(original)
    assert result_fingerprint(rebuilt("edited.fmu", edited)) != result_fingerprint(original)


API = """
import sys
from cosim import sweep
s = sweep.run_sweep(sys.argv[1], sys.argv[2], workers=1, progress=False)
print(s.skipped, s.done)
"""


def test_the_cli_and_the_python_api_resume_each_others_folder(tmp_path, fmus):
    """The CLI (its console script runs .../bin/python3) and the API run as .../bin/python build the
    FMUs with different recorded interpreters, in a folder of their own: nothing is run twice."""
    python = Path(sys.executable).with_name("python")
    script = Path(sys.executable).with_name("abs-cosim")
    if not script.is_file() or not python.is_file():
        pytest.skip("needs the venv's python and its abs-cosim console script")
    work = tmp_path / "work"
    work.mkdir()
    small, large = write(tmp_path, seeds=1, name="small.toml"), write(tmp_path, seeds=2, name="large.toml")
    first = subprocess.run([str(script), "sweep", small, "-o", "out", "--workers", "1", "--quiet"], cwd=work,
                           env=env(), capture_output=True, text=True, timeout=900)
    assert first.returncode == 1 and "4 done now" in first.stdout, first.stderr      # 2 of them failed (phi)
    second = subprocess.run([str(python), "-c", API, large, "out"], cwd=work, env=env(), capture_output=True,
                            text=True, timeout=900)
    assert second.stdout.split() == ["4", "4"], second.stderr
    third = subprocess.run([str(script), "sweep", large, "-o", "out", "--quiet"], cwd=work, env=env(),
                           capture_output=True, text=True, timeout=900)
    assert "8 already stored, 0 done now" in third.stdout, third.stderr
    assert len(sweep.stored_ids(work / "out")) == 8


@pytest.fixture
def full_disk(tmp_path):
    """A small tmpfs, filled up (a full output file system)."""
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("a full file system is made with a small tmpfs, which needs root (mount)")
    folder = tmp_path / "disk"
    folder.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(folder)], capture_output=True,
                          text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    try:
        (folder / "out" / "runs").mkdir(parents=True)
        (folder / "out" / "series").mkdir()
        fd = os.open(folder / "filler", os.O_WRONLY | os.O_CREAT)
        try:
            while os.write(fd, b"\0" * 4096):
                pass
        except OSError:                   # ENOSPC: full
            pass
        finally:
            os.close(fd)
        yield folder / "out"
    finally:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True)


def test_a_full_output_disk_stops_the_sweep_naming_the_file(tmp_path, full_disk, fmus):
    with pytest.raises(SweepStopped) as stopped:
        sweep.run_sweep(write(tmp_path), full_disk, workers=1, progress=False, fmu_dir=FMU_DIR)
    text = str(stopped.value)
    assert "No space left on device" in text and f"{full_disk}/runs/.part-" in text, text
    assert "run the same sweep again to resume" in text and "\n" not in text
    assert not [p for p in full_disk.rglob("*") if p.name.endswith(".tmp")]


ROAD_SPEED = """
name = "maps"
stop_time = 0.3
metrics = ["stopping_distance"]
systems = ["pid-velocity", { system = "pid-velocity", label = "locked wheel", params = { "controller.v_min" = 100.0 } }]
[fixed]
"plant.friction_model" = "lugre"
[vary.road]
values = ["wet", "ice"]
set = ["plant.road", "reference.road"]
[vary."plant.v0"]
values = [20.0, 40.0, 60.0]
unit = "km/h"
"""


def test_the_heat_map_has_a_panel_per_road_values_in_cells_and_units(tmp_path, fmus, monkeypatch):
    from cosim.sweep import summary

    spec = tmp_path / "maps.toml"
    spec.write_text(ROAD_SPEED)
    sweep.run_sweep(spec, tmp_path / "out", workers=2, progress=False, fmu_dir=FMU_DIR)
    figures = []
    monkeypatch.setattr(summary, "_save", lambda fig, path: figures.append((fig, path)) or path)
    data = summary.Results.load(tmp_path / "out")
    summary.heat_map(data, "stopping_distance", "plant.v0", "road", tmp_path)
    fig, path = figures[0]
    panels = [ax for ax in fig.axes if ax.get_title(loc="left")]
    assert [ax.get_title(loc="left") for ax in panels] == ["road = wet", "road = ice"]      # the spec's order
    bars = [ax for ax in fig.axes if ax not in panels]
    assert [b.get_ylabel() for b in bars] == ["stopping distance [m]"] * 2                  # the unit on each bar
    assert panels[-1].get_xlabel() == "plant.v0 [km/h]"
    for ax, road in zip(panels, ("wet", "ice")):
        shown = sorted(float(t.get_text()) for t in ax.texts)
        means = sorted(data.mean(c, {"road": road, "plant.v0": v}, "stopping_distance") for c in data.cases
                       for v in (20.0, 40.0, 60.0))
        assert shown == [float(f"{m:.3g}") for m in means]                                # every cell's value
        low, high = ax.images[0].norm.vmin, ax.images[0].norm.vmax
        assert (low, high) == (min(means), max(means))                                    # its own scale

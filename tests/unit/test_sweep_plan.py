"""Sweep specs, their lazy runs, the resume index, the merging of parts and the folder lock, without
an FMU (cosim.sweep.spec, .runs, .index, .store, .lock).

Expected values: counts are products of the spec's sizes; a run made from its index equals the same
run met by iterating (the order cases x grid x sample x seeds); rows written through the store are
read back by the index with the state their status and failure give (ok over failed over lost).
"""
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cosim import sweep
from cosim.sweep import index as ix
from cosim.sweep.lock import FolderBusy, FolderLock
from cosim.sweep.runs import CaseRuns, Runs
from cosim.sweep.spec import MAX_RUNS, SpecError
from cosim.sweep.store import Folder, Store, schema

BASE = 'systems = ["pid-constant", "gsmc-constant"]\n'


@pytest.mark.parametrize("body, message", [
    ('[vary."plant.v0"]\nstart = 1.0\nstop = 20.0\nnum = 1_000_000_000\n', "vary.plant.v0.num: 1000000000 is not"),
    ('[vary]\n"plant.v0" = { start = 1.0, stop = 20.0, num = 1000 }\n"plant.phi" = { start = 20.0, stop = 40.0, '
     'num = 1000 }\n"controller.Kp" = { start = 1.0, stop = 2.0, num = 1000 }\n',
     "the spec plans 2,000,000,000 runs (2 systems x 1,000 plant.v0 x 1,000 plant.phi x 1,000 controller.Kp)"),
    ('[seeds]\ncount = 1_000_000_000\n', "seeds.count: 1000000000 is not allowed: a sweep plans at most"),
    ('[seeds]\ncount = 1e9\n', "seeds.count: 1000000000.0 is not an integer"),
    ('[sample]\nn = 6_000_000\n[sample.params."controller.Kp"]\nlow = 1.0\nhigh = 2.0\n', "plans 12,000,000 runs"),
])
def test_a_spec_beyond_the_cap_is_refused_before_a_run_is_made(body, message):
    with pytest.raises(SpecError) as refused:
        sweep.parse(BASE + body, "big.toml")
    text = str(refused.value)
    assert message in text and text.startswith("big.toml: ") and "\n" not in text, text
    if "not an integer" not in message:      # a count that is no integer is refused as such, before the cap
        assert f"{MAX_RUNS:,}" in text, text


@pytest.mark.parametrize("body, message", [
    ('[vary]\n"plant.v0" = [10.0, 20.0, 10.0]\n', "vary.plant.v0.values: 10.0 is given twice"),
    ('[seeds]\nvalues = [1, 2, 1]\n', "seeds.values: 1 is given twice"),
    ('[vary."plant.v0"]\nstart = 5.0\nstop = 5.0\nnum = 3\n', "every value would be the same run"),
    ('[vary."plant.v0"]\nvalues = [10.0]\nunit = "mph"\n', "vary.plant.v0.unit: 'mph' is not known; known: km/h"),
    ('[vary."plant.v0"]\nvalues = [10.0]\nunit = "km/h"\nscale = 2.0\n', "give unit or scale, not both"),
])
def test_identical_runs_and_unknown_units_are_refused(body, message):
    with pytest.raises(SpecError, match=message):
        sweep.parse(BASE + body)


def _runs(spec_text):
    spec = sweep.parse(spec_text)
    cases = [CaseRuns(c.label, c.system, f"{k:064x}", {**spec.fixed, **c.params}) for k, c in enumerate(spec.cases)]
    return spec, Runs(spec, cases)


def test_a_run_made_from_its_index_is_the_run_met_by_iterating():
    spec, runs = _runs(BASE + '[vary.road]\nvalues = ["dry", "ice"]\nset = ["plant.road"]\n'
                       '[vary."plant.v0"]\nstart = 20.0\nstop = 120.0\nnum = 6\nunit = "km/h"\n'
                       '[sample]\nn = 3\nseed = 1\n[sample.params."controller.Kp"]\nlow = 1.0\nhigh = 2.0\n'
                       '[seeds]\ncount = 2\n')
    assert len(runs) == spec.size == 2 * 2 * 6 * 3 * 2
    listed = list(runs)
    assert [runs[i] for i in range(len(runs))] == listed and runs[-1] == listed[-1]
    assert len({r.run_id for r in listed}) == len(listed)
    first = listed[0]
    assert (first.case, first.columns["road"], first.columns["plant.v0"], first.columns["seed"]) == \
        ("pid-constant", "dry", 20.0, 0)
    assert first.params["plant"]["v0"] == 20.0 / 3.6       # km/h as written; the FMU gets m/s
    assert listed[1].columns["seed"] == 1 and listed[2].columns["controller.Kp"] != first.columns["controller.Kp"]
    assert listed[len(listed) // 2].case == "gsmc-constant"


def test_a_plan_of_ten_million_runs_is_counted_not_listed():
    spec, runs = _runs(BASE + '[vary."plant.v0"]\nstart = 1.0\nstop = 20.0\nnum = 5000\n[seeds]\ncount = 1000\n')
    assert len(runs) == MAX_RUNS
    last = runs[MAX_RUNS - 1]
    assert (last.case, last.columns) == ("gsmc-constant", {"plant.v0": 20.0, "seed": 999})


def _row(run_id, status="ok", failure=None, metric=1.0):
    return {"run_id": run_id, "case": "c", "system": "s", "status": status, "failure": failure,
            "error": None if status == "ok" else "why", "steps": 3, "end_time": 0.003,
            "stopping_distance": metric, "fingerprint": "{}", "worker": "w", "wall_time": 0.1}


def _folder(tmp_path, batches):
    spec = sweep.parse('systems = ["pid-constant"]\nmetrics = ["stopping_distance"]\n')
    folder = Folder(tmp_path / "out")
    folder.make()
    store = Store(folder, schema(spec), rows=10**6)
    for batch in batches:
        for row in batch:
            store.add(row)
        store.flush()
    return folder


ID = [f"{k:024x}" for k in range(1, 8)]


def test_the_index_counts_each_run_by_its_best_row(tmp_path):
    folder = _folder(tmp_path, [[_row(ID[0]), _row(ID[1], "failed", "model"), _row(ID[2], "failed", "infrastructure")],
                                [_row(ID[2], metric=2.0), _row(ID[3], "failed", "infrastructure")]])
    index = ix.Index.load(folder)
    assert list(index.lookup([ID[0], ID[1], ID[2], ID[3], ID[4]])) == [ix.OK, ix.FAILED, ix.OK, ix.LOST, -1]
    assert (len(index), index.rows, index.count(ix.LOST)) == (4, 5, 1)
    assert [len(v) for v in index.stale.values()] == [1]     # ID[2]'s lost row, superseded by its ok row
    table = sweep.read(folder.location)
    assert sorted(table.column("run_id").to_pylist()) == ID[:4]
    assert dict(zip(table.column("run_id").to_pylist(), table.column("stopping_distance").to_pylist()))[ID[2]] == 2.0


def test_merging_leaves_few_parts_and_every_run_once(tmp_path):
    batches = [[_row(ID[k % 7], "failed", "infrastructure")] for k in range(3)] + [[_row(i)] for i in ID]
    folder = _folder(tmp_path, batches)
    assert len(folder.parts()) == 10
    assert ix.compact(folder, "t", final=False) == 0                     # fewer than MAX_SMALL_PARTS
    removed = ix.compact(folder, "t", final=True, index=ix.Index.load(folder))
    assert removed == 10 and len(folder.parts()) == 1
    direct = pq.read_table(tmp_path / "out" / "runs")
    assert sorted(direct.column("run_id").to_pylist()) == ID and set(direct.column("status").to_pylist()) == {"ok"}
    assert direct.schema.field("stopping_distance").metadata[b"unit"] == b"m"


def test_nan_is_stored_as_null(tmp_path):
    folder = _folder(tmp_path, [[_row(ID[0], metric=float("nan")), _row(ID[1], "failed", "model", metric=None)]])
    table = sweep.read(folder.location)
    assert table.column("stopping_distance").null_count == 2
    assert json.loads(table.schema.metadata[b"abs_cosim"])["units"].startswith("SI")


def test_the_mu_jump_example_has_a_schema_with_its_metrics_units():
    # every metric a spec may name (cosim.sweep.spec.metric_names) has a unit and a label in the schema:
    # the mu-jump metrics of examples/mu_jump.toml included (a KeyError in schema() before)
    spec = sweep.load(Path(__file__).resolve().parents[2] / "examples" / "mu_jump.toml")
    fields = schema(spec)
    assert fields.field("lock_time").metadata[b"unit"] == b"s"
    assert fields.field("utilisation").metadata[b"unit"] == b""
    assert b"adhesion utilisation" in fields.field("utilisation").metadata[b"description"]


def test_one_sweep_at_a_time_per_folder(tmp_path):
    folder = Folder(tmp_path)
    with FolderLock(folder):
        with pytest.raises(FolderBusy, match=r"is being written by another sweep \(pid \d+ on "):
            with FolderLock(Folder(tmp_path)):
                pass
    with FolderLock(folder):            # released: taken again
        pass


def test_a_lease_on_an_object_store_is_taken_over_when_it_expires(monkeypatch):
    from cosim.sweep import lock

    folder = Folder("memory://abs-cosim-lease-test")
    folder.make()
    first = FolderLock(folder).__enter__()
    with pytest.raises(FolderBusy):
        FolderLock(folder).__enter__()
    monkeypatch.setattr(lock.time, "time", lambda: 1e12)           # long after its expiry: a crashed sweep
    second = FolderLock(folder).__enter__()
    assert json.loads(folder.read_text(lock.LOCK_FILE))["token"] == second.owner["token"] != first.owner["token"]
    second.__exit__(None, None, None)
    assert not folder.exists(lock.LOCK_FILE)


def test_keys_from_arrow_buffers_equal_keys_from_strings():
    column = pa.chunked_array([pa.array(ID[:3]), pa.array(ID[3:]).slice(1)])
    (hi, lo), (hi2, lo2) = ix.keys(column), ix.keys(ID[:3] + ID[4:])
    assert hi.tolist() == hi2.tolist() and lo.tolist() == lo2.tolist()
    assert hi[0] == 0 and lo.tolist()[:2] == [1, 2]          # the key's value: 24 hex digits = 96 bits


def test_keys_that_share_their_first_eight_bytes_are_told_apart():
    index = ix.Index(*ix.keys(["00000000000000aa00000001", "00000000000000aa00000003"]), state=np.array([2, 1], np.int8))
    assert index.lookup(["00000000000000aa00000003", "00000000000000aa00000002", "00000000000000aa00000001"]).tolist() \
        == [1, -1, 2]


def test_the_fast_run_key_is_the_hash_of_the_parameters_json():
    """Runs.key fills a template per case; it must equal run_key, the SHA-256 of json.dumps of the
    run's parameters (sorted keys), for every kind of value and every source of a value."""
    from cosim.sweep.runs import run_key

    spec, runs = _runs('systems = ["pid-constant", { system = "gsmc-constant", label = "g", params = '
                       '{ "controller.friction_model" = "lugre", "plant.encoder" = true } }]\n'
                       '[fixed]\n"plant.phi" = 12\n"plant.road" = "wet \\"x\\" é"\n'
                       '[vary.road]\nvalues = ["dry", "ice"]\nset = ["reference.road", "controller.road"]\n'
                       '[vary."plant.v0"]\nstart = 20.0\nstop = 120.0\nnum = 3\nunit = "km/h"\n'
                       '[sample]\nn = 2\n[sample.params."controller.Kp"]\nlow = 1.0\nhigh = 2.0\n'
                       '[sample.params."controller.H"]\nlow = 1.0\nhigh = 9.0\ninteger = true\n'
                       '[seeds]\nvalues = [0, 2147483647]\n')
    assert list(runs.keys(3, len(runs) - 2)) == [runs[i].run_id for i in range(3, len(runs) - 2)]
    for i in range(len(runs)):
        run = runs[i]
        assert runs.key(i) == run.run_id == run_key(runs.cases[0 if run.case == "pid-constant" else 1].digest,
                                                     run.params)
    _, unseeded = _runs(BASE + '[vary]\n"plant.v0" = [1.0, 2.0]\n')
    assert list(unseeded.keys(0, 4)) == [r.run_id for r in unseeded] == [
        run_key(c.digest, r.params) for c, r in zip([unseeded.cases[0]] * 2 + [unseeded.cases[1]] * 2, unseeded)]


def test_states_read_from_the_buffers_equal_a_plain_comparison():
    status = pa.chunked_array([pa.array(["ok", "failed", "ok", "okay", None]), pa.array(["failed", "ok"]).slice(1)])
    failure = pa.chunked_array([pa.array([None, "model", None, "infrastructure", "infrastructure"]),
                                pa.array([None, None], pa.string()).slice(1)])
    table = pa.table({"status": status, "failure": failure})
    assert ix.states(table).tolist() == [ix.OK, ix.FAILED, ix.OK, ix.LOST, ix.LOST, ix.OK]


def test_the_progress_bar_shows_values_in_their_stored_units():
    from cosim.sweep.progress import run_label

    item = {"case": "GSMC", "columns": {"road": "ice", "plant.v0": 40.0, "speed": 11.11111111111111, "seed": 3}}
    units = {"plant.v0": {"unit": "km/h"}, "speed": {"unit": "m/s"}}
    assert run_label(item, units) == "GSMC road=ice, plant.v0=40 km/h, speed=11.1111 m/s, seed=3"

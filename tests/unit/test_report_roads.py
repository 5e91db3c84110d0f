"""The analysis of the report's "Roads that change" (cosim.report.roads) on constructed outcomes.

Expected values are set by construction: per system and seed the metrics are given, so the table's
means, the lock count, the verdicts (which controller never locks, recovers fastest, uses the most
adhesion) and each claim's count of contexts follow by hand.
"""
import math

from cosim import registry
from cosim.report import roads, templates
from cosim.report.experiment import Outcome, Runs, Settings


def metrics(c, seed, **over):
    base = {"lock_time": 0.0, "change_speed": 16.0, "peak_slip_after": 0.1, "recovery_time": 0.02,
            "decel_before": 26.0, "decel_after": 7.0, "distance": 21.0, "utilisation": 0.95,
            "utilisation_before": 0.98, "utilisation_after": 0.95, "late_mean_error": 0.01,
            "tracking_fraction": 0.95, "ideal_distance": 20.0}
    tweaks = {"pid": {"distance": 20.5, "utilisation": 0.97, "recovery_time": 0.03},
              "gpid": {"distance": 20.6, "recovery_time": 0.01 + 0.001 * seed},
              "smc": {"lock_time": 1.0 if seed == 0 else 0.0, "late_mean_error": 0.05, "distance": 28.0},
              "gsmc": {"late_mean_error": -0.001, "recovery_time": math.nan}}
    return {**base, **tweaks.get(c, {}), **over}


def constructed(seeds=3):
    out = {}
    for n, r in registry.ROAD_SYSTEMS.items():
        for seed in range(seeds):
            out[(roads.KIND, n, seed)] = Outcome((roads.KIND, n, seed), metrics(r.controller, seed))
    for t, v in roads.CONTEXTS:
        key = (roads.FULL, roads.name("pid", t, v, "known"), 0)
        out[key] = Outcome(key, metrics("full", 0, distance=25.0, lock_time=0.4, utilisation=0.8))
    return Runs(out)


def test_jobs_cover_every_system_and_seed_and_the_full_brakes():
    s = Settings(seeds=3, grid_h=(1,), grid_n=(4,), grid_seeds=1, control_seeds=1, noise_seeds=1)
    jobs = roads.jobs(s)
    assert len(jobs) == 32 * 3 + 4 and sum(j.keep for j in jobs) == 32 + 4
    quick = roads.jobs(Settings(seeds=2, grid_h=(1,), grid_n=(4,), grid_seeds=1, control_seeds=1, noise_seeds=1,
                                road_speeds=roads.QUICK_SPEEDS))
    assert len(quick) == 16 * 2 + 2 and all("70kmh" in j.system for j in quick)
    assert all(j.params["controller"]["v_min"] == 100.0 for j in jobs if j.key[0] == roads.FULL)


def test_table_means_gains_and_what_is_left():
    rows = roads.table(constructed())
    assert len(rows) == 4 * (8 + 1)
    pid = next(r for r in rows if r["system"] == "pid-dry-snow-70kmh-known")
    assert pid["distance"] == 20.5 and pid["gain_over_full_brake"] == 25.0 - 20.5
    assert pid["left_to_ideal"] == 0.5 and pid["locked_runs"] == 0
    smc = next(r for r in rows if r["system"] == "smc-snow-dry-40kmh-initial")
    assert smc["locked_runs"] == 1 and smc["lock_time"] == 1.0 / 3
    full = next(r for r in rows if r["controller"] == "full" and r["transition"] == "dry-snow" and r["speed"] == 70)
    assert full["distance"] == 25.0 and full["utilisation"] == 0.8


def test_verdicts_and_claims():
    runs = constructed()
    v = roads.verdicts(runs, "dry-snow", 70, "known")
    assert v == {"no_lock": ["pid", "gpid", "gsmc"], "fastest": ["gpid"], "most": ["pid"]}
    found = {key: (k, n) for key, k, n, _ in roads.claims(runs)}
    assert found["gpid"] == (8, 8)            # 0.010-0.012 s against 0.03 s in every seed
    assert found["gsmc"] == (8, 8)            # |-0.001| < |0.05|
    assert found["distance"] == (0, 8)        # 28 m against 20.5 m
    assert found["tracking"] == (8, 8)


def _section(runs, seeds):
    """The section's Markdown as REPORT.md has it (its template filled with its fields)."""
    settings = Settings(seeds=seeds, grid_h=(1,), grid_n=(4,), grid_seeds=1, control_seeds=1, noise_seeds=1)
    return templates.fill("roads", {"links": {}, **roads.fields(runs, settings)})


def test_section_names_every_context_and_never_prints_nan():
    text = _section(constructed(), 3)
    assert text.startswith("## Roads that change")
    assert text.count("### ") == 4 and "nan" not in text.lower().replace("nanny", "")
    assert "GSMC | known | 0 | 0.100 | never" in text
    assert "holds in 0 of 8 contexts" in text


def test_no_section_without_road_runs():
    assert _section(Runs({}), 2).strip() == ""

"""The report (``cosim.report.main_report``, ``abs-cosim report``) on a reduced setting.

Expected values: the metric helpers are checked on synthetic recordings whose numbers follow from their
construction; the report itself is run with 2 noise seeds (1 per alternative noise reading) and a 2 x 2
gray-predictor grid into a temporary folder, and the test checks that every figure and table is produced, that every picture
REPORT.md embeds exists, and that every number is finite (NaN only where a metric is documented as
undefined: never converged / never settled, or a slip metric of the locked-wheel run, whose ABS is
never active).
"""
import ast
import csv
import math
import re
from pathlib import Path

import numpy as np
import pytest

from cosim import metrics
from cosim import report as R
from cosim.report import analysis, config, context, experiment, sections, templates

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
FIGURES = ("fig03_friction.png", "fig06_slip_pid_gpid_constant.png", "fig07_distance_pid_gpid_constant.png",
           "fig08_slip_smc_gsmc_constant.png", "fig09_slip_pid_gpid_velocity.png", "fig10_slip_smc_gsmc_velocity.png",
           "distance_all.png", "stopping_distance.png", "baseline_locked_wheel.png", "noise.png",
           "grid_dry.png", "grid_snow.png", "road_dry_snow.png", "road_snow_dry.png", "road_utilisation.png")
TABLES = ("metrics.csv", "metrics.md", "claims.csv", "claims.md", "claims_numbers.csv", "noise.csv", "noise.md",
          "grid_dry.csv", "grid_snow.csv", "runs.csv", "robustness.csv", "robustness.md", "roads.csv", "roads_runs.csv")
#: Metrics that are NaN by definition when the slip never enters the band.
MAY_BE_UNDEFINED = {"settling_time", "reach_time"}


def recording(slip, ref=0.2, dt=1e-3, active=None):
    """A structured result with the fields the metrics read; the car stops at the last row."""
    slip = np.asarray(slip, dtype=float)
    k = len(slip)
    names = ["time", "plant.slip", "plant.slip_measured", "reference.slip_ref", "controller.abs_active",
             "controller.brake_torque", "plant.distance", "plant.stopped", "plant.vehicle_speed"]
    data = np.zeros(k, dtype=[(n, np.bool_ if n in ("controller.abs_active", "plant.stopped") else float)
                              for n in names])
    data["time"] = np.arange(k) * dt
    data["plant.slip"] = slip
    data["plant.slip_measured"] = slip + 0.01 * (-1.0) ** np.arange(k)      # noise of std exactly 0.01
    data["reference.slip_ref"] = ref
    data["controller.abs_active"] = True if active is None else active
    data["plant.distance"] = np.linspace(0.0, 10.0, k)
    data["plant.stopped"][-1] = True
    data["plant.vehicle_speed"] = np.linspace(5.0, 0.0, k)
    return data


def test_tracking_metrics_on_a_ramp_with_an_offset():
    # slip ramps 0 -> 0.19 over 100 samples, then holds 0.19: reaches |e| < 0.02 once slip > 0.18
    ramp = np.linspace(0.0, 0.19, 101)
    slip = np.concatenate([ramp, np.full(900, 0.19)])
    m = metrics.tracking_metrics(recording(slip))
    first = np.flatnonzero(np.abs(slip - 0.2) < 0.02)[0]
    assert m["reach_time"] == pytest.approx(first * 1e-3)
    assert m["transient_overshoot"] == 0.0
    assert m["late_mean_error"] == pytest.approx(-0.01)
    assert m["late_std"] == pytest.approx(0.0, abs=1e-12)
    assert m["tracking_fraction"] == 1.0            # after 0.3 s |e| = 0.01 <= 0.02 throughout
    assert m["error_p90"] == pytest.approx(0.01)
    assert m["max_slip_active"] == pytest.approx(0.19)
    assert m["noise_std"] == pytest.approx(0.01)


def test_tracking_metrics_overshoot_and_never_converging():
    slip = np.full(1000, 0.1)
    slip[50:60] = 0.25                               # a peak 0.05 over the reference inside the first 0.3 s
    m = metrics.tracking_metrics(recording(slip))
    assert m["transient_overshoot"] == pytest.approx(0.05)
    assert math.isnan(m["reach_time"])               # |e| is 0.1, or 0.05 at the peak: never < 0.02
    assert m["late_mean_error"] == pytest.approx(-0.1)
    assert m["tracking_fraction"] == 0.0


def test_stop_to_the_low_speed():
    # the recording's speed falls linearly from 5 m/s to 0 over 500 samples, 5 - 5 r / 499 at row r: first
    # <= 1 m/s at row 400 (r >= 399.2), t = 0.4 s, distance 10 * 400 / 499 m (its linear distance)
    m = metrics.tracking_metrics(recording(np.full(500, 0.2)))
    assert m["time_to_low_speed"] == pytest.approx(0.4)
    assert m["distance_to_low_speed"] == pytest.approx(10.0 * 400 / 499)


def test_tracking_metrics_without_abs_are_nan():
    m = metrics.tracking_metrics(recording(np.full(500, 1.0), active=np.zeros(500, bool)))
    assert math.isnan(m["reach_time"]) and math.isnan(m["late_mean_error"]) and math.isnan(m["tracking_fraction"])
    assert m["noise_std"] == pytest.approx(0.01)


def test_stats_and_formatting():
    assert analysis.stats([1.0, 3.0]) == (2.0, pytest.approx(math.sqrt(2.0)), 2, 2)
    assert analysis.stats([1.0, math.nan]) == (1.0, 0.0, 1, 2)
    mean, std, k, n = analysis.stats([math.nan])
    assert math.isnan(mean) and (k, n) == (0, 1)
    assert analysis.fmt_stats("settling_time", [math.nan, math.nan]) == "never"
    assert analysis.fmt_stats("stopping_distance", [1.0, 3.0, math.nan]) == "2.000 ± 1.414 (2/3)"


def test_a_claim_without_paired_seeds_says_so_instead_of_failing():
    # no run at all: no seed pairs, every mean NaN (round(NaN) raised ValueError here before)
    claim = analysis._compare(experiment.Runs({}), config.MAIN_READING, "GPID converges faster than PID",
                              "reach_time", "gpid", "pid", "constant")
    assert claim.consistency == "GPID < PID in 0/0 seeds"
    assert claim.verdict.startswith("does not hold")


def test_main_report_rejects_bad_settings(tmp_path):
    with pytest.raises(ValueError, match="seeds"):
        R.main_report(tmp_path / "r", seeds=1, progress=False)
    with pytest.raises(ValueError, match="jobs"):
        R.main_report(tmp_path / "r", seeds=2, jobs=0, progress=False)
    with pytest.raises(ValueError, match="grid"):
        R.main_report(tmp_path / "r", seeds=2, grid=((1,), (3,)), progress=False)


@pytest.fixture(scope="module")
def report(tmp_path_factory, fmus):
    out = tmp_path_factory.mktemp("report") / "report"
    calls = []
    md = R.main_report(out, seeds=2, quick=True, grid=((1, 10), (4, 5)), noise_seeds=1,
                       progress=lambda done, total, label: calls.append((done, total)))
    return out, md, calls


def _numbers(path: Path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows, f"{path.name} has no rows"
    return rows


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def test_every_figure_is_a_png(report):
    out, _, _ = report
    for name in FIGURES:
        path = out / name
        assert path.is_file(), name
        data = path.read_bytes()
        assert data[:8] == PNG_SIGNATURE, name
        assert len(data) > 10_000, f"{name} is suspiciously small ({len(data)} bytes)"


def test_every_table_is_produced(report):
    out, _, _ = report
    for name in TABLES:
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name


def test_report_md_embeds_every_figure_and_no_undefined_number(report):
    out, md, _ = report
    assert md == out.parent / "REPORT.md"
    text = md.read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert {Path(link).name for link in links} == set(FIGURES)
    for link in links:
        assert (md.parent / link).is_file(), link
    assert not re.search(r"\b(nan|inf)\b", text, re.IGNORECASE), "REPORT.md shows an undefined number"
    assert "runs failed" not in text
    for heading in ("## Summary", "## The claims, measured", "## The noise question", "## How robust are the verdicts?",
                    "## The open question", "## Roads that change"):
        assert heading in text


def test_no_run_failed_and_run_numbers_are_finite(report):
    out, _, _ = report
    rows = _numbers(out / "runs.csv")
    metrics = [k for k in rows[0] if k in R.columns()]
    assert set(metrics) == set(R.columns())
    for row in rows:
        assert row["error"] == "", row
        for key in metrics:
            value = float(row[key])
            if row["set"] == "locked" and key not in ("stopping_distance", "stopping_time", "torque_variation",
                                                      "torque_variation_rate", "abs_active_time", "noise_std"):
                continue                               # ABS never active: slip metrics undefined
            assert math.isfinite(value) or key in MAY_BE_UNDEFINED, (row["set"], row["system"], key, value)


def test_metrics_table_is_finite_and_covers_every_system(report):
    out, _, _ = report
    rows = _numbers(out / "metrics.csv")
    assert {r["system"] for r in rows} == set(config.SYSTEM_NAMES)
    for r in rows:
        assert int(r["runs"]) == 2
        if int(r["finite_runs"]) > 0:
            assert math.isfinite(float(r["mean"])) and math.isfinite(float(r["std"])), r
        else:
            assert r["metric"] in MAY_BE_UNDEFINED, r


def test_claims_have_verdicts_and_finite_numbers(report):
    out, _, _ = report
    claims = _numbers(out / "claims.csv")
    assert len(claims) >= 15
    assert all(c["verdict"].startswith(("holds", "does not hold")) for c in claims)
    for row in _numbers(out / "claims_numbers.csv"):
        assert math.isfinite(float(row["value"])), row


def test_noise_and_grid_tables_are_finite(report):
    out, _, _ = report
    rows = _numbers(out / "noise.csv")
    assert {r["reading"] for r in rows} == set(config.NOISE_READINGS)
    for r in rows:
        for key, value in r.items():
            if _is_number(value):
                assert math.isfinite(float(value)), (r["reading"], r["system"], key)
    for road in config.ROADS:
        rows = _numbers(out / f"grid_{road}.csv")
        assert {(int(r["H"]), int(r["n"])) for r in rows} == {(1, 4), (1, 5), (10, 4), (10, 5)}
        for r in rows:
            for key in R.columns():
                assert math.isfinite(float(r[key])) or key in MAY_BE_UNDEFINED, (road, r["H"], r["n"], key)


def test_progress_reaches_the_total(report):
    _, _, calls = report
    assert calls and calls[-1][0] == calls[-1][1]
    assert [c[0] for c in calls] == list(range(1, len(calls) + 1))


#: Numbers that may stand in the prose: the paper's figure and equation numbers, the year of the paper,
#: seed 0, and the constants of formulas and definitions (max(e, 0), (n - 1)/2, the 90th percentile).
_ALLOWED = re.compile(r"Fig\. \d+|\(\d+\)|GM\(1,\s?1\)|\b2009\b|[Ss]eeds?[- ]0|t = 0|2nd half|90th percentile|90 % of the time|"
                      r"max\(e, 0\)|\(n − 1\)/2|between 0 and full|slip ≈ 1|\b1/V\b|≈ 2e")
_NUMBER = re.compile(r"(?<![\w.])\d+(?:\.\d+)?(?:e-?\d+)?(?!\w)")


def _prose_literals(path: Path):
    """(line, text) of every string literal of ``path`` but the format specs of f-strings."""
    tree = ast.parse(path.read_text())
    specs = {id(c) for n in ast.walk(tree) if isinstance(n, ast.FormattedValue) and n.format_spec is not None
             for c in ast.walk(n.format_spec)}
    return [(n.lineno, n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in specs]


@pytest.mark.parametrize("module", ["markdown", "sections", "context", "templates", "tables", "roads"])
def test_report_prose_types_in_no_number(module):
    # every number of REPORT.md is computed or read from the parameters: a finding typed into the text
    # (e.g. "≈ 6 N·m·s") belongs in docs/FINDINGS.md or must be computed
    path = Path(R.__file__).parent / f"{module}.py"
    typed = [(line, _NUMBER.findall(_ALLOWED.sub("", text)), text[:80]) for line, text in _prose_literals(path)]
    assert [t for t in typed if t[1]] == []


#: The numbers a template may compute with: an index (0, 1: the first, the last with -1), a percentage
#: (100 *) and milliseconds (1e3 *); every other number comes from the section's analysis.
_TEMPLATE_ARITHMETIC = {0, 1, 100, 1e3}


@pytest.mark.parametrize("name", sorted(p.stem for p in templates.FOLDER.glob("*.md")))
def test_report_templates_type_in_no_number(name):
    # the same rule for the words of the templates: their Markdown and their string constants (what
    # Jinja2 parses them into: TemplateData and Const nodes; comments are not part of the text)
    from jinja2 import nodes

    tree = templates.environment().parse((templates.FOLDER / f"{name}.md").read_text())
    words = [(n.lineno, n.data) for n in tree.find_all(nodes.TemplateData)]
    words += [(n.lineno, n.value) for n in tree.find_all(nodes.Const) if isinstance(n.value, str)]
    typed = [(line, found, text[:80]) for line, text in words if (found := _NUMBER.findall(_ALLOWED.sub("", text)))]
    assert typed == []
    numbers = [n for n in tree.find_all(nodes.Const) if type(n.value) in (int, float)]
    assert [(n.lineno, n.value) for n in numbers if n.value not in _TEMPLATE_ARITHMETIC] == []
    printed = [n for out in tree.find_all(nodes.Output) for n in out.nodes
               if isinstance(n, nodes.Const) and not isinstance(n.value, str)]
    assert [(n.lineno, n.value) for n in printed] == []


# -- how robust are the verdicts -------------------------------------------------------------------------

def _robust_csv(out):
    return {(r["claim"], r["reference"], r["subject"], r["reading"]): r for r in _numbers(out / "robustness.csv")}


def _per_seed(rows, reading, system, key, seeds):
    """``key`` by seed of ``system`` under ``reading``, from runs.csv: the reading's own runs, else (a system it
    does not change) the default runs of its seeds, as the report pairs them."""
    r = config.READINGS[reading]
    sets = {"main": ("main", ""), "algo": ("algo", config.GAUSS_SEIDEL), "noise": ("noise", reading),
            "robust": ("robust", reading)}[r.source]
    if r.source == "robust" and system.split("-")[0] not in r.controllers:
        sets = ("main", "")
    got = {int(x["seed_or_H"]): float(x[key]) for x in rows
           if (x["set"], x["case"], x["system"]) == (sets[0], sets[1], system)}
    return {k: v for k, v in got.items() if sets[0] != "main" or r.source == "main" or k < seeds}


def test_robustness_verdicts_are_recomputed_from_the_runs(report):
    # every comparison and tracking cell of robustness.csv, recounted from the per-run metrics of runs.csv
    out, _, _ = report
    runs = _numbers(out / "runs.csv")
    cells = _robust_csv(out)
    robust_seeds = config.QUICK_ROBUST_SEEDS
    checked = 0
    for reading in config.READINGS:
        for text, key, better, worse, transform, _ in analysis.COMPARISONS:
            for ref in config.REFERENCES:
                a = _per_seed(runs, reading, f"{better}-{ref}", key, robust_seeds)
                b = _per_seed(runs, reading, f"{worse}-{ref}", key, robust_seeds)
                seeds = sorted(set(a) & set(b))
                f = lambda v: transform(v) if math.isfinite(v) else math.inf
                ok = sum(1 for k in seeds if f(a[k]) < f(b[k]))
                opposite = sum(1 for k in seeds if f(a[k]) > f(b[k]))
                row = cells[(text, ref, f"{better}/{worse}", reading)]
                assert (int(row["seeds_ok"]), int(row["seeds"]), int(row["ties"])) == (
                    ok, len(seeds), len(seeds) - ok - opposite), (reading, text, ref)
                expected = ("holds" if ok >= config.CONSISTENT * len(seeds) else
                            "opposite" if opposite >= config.CONSISTENT * len(seeds) else "no")
                assert row["verdict"] == expected, (reading, text, ref)
                checked += 1
        for c in config.CONTROLLERS:
            vals = _per_seed(runs, reading, f"{c}-velocity", "tracking_fraction", robust_seeds)
            ok = sum(1 for v in vals.values() if v >= config.TRACK_FRACTION)
            row = cells[("all controllers track the velocity-dependent reference", "velocity", c, reading)]
            assert (int(row["seeds_ok"]), int(row["seeds"])) == (ok, len(vals)), (reading, c)
            checked += 1
    assert checked == len(config.READINGS) * (len(analysis.COMPARISONS) * len(config.REFERENCES)
                                              + len(config.CONTROLLERS))


def _section(text, heading):
    start = text.index(heading)
    end = text.index("\n## ", start + len(heading))
    return text[start:end]


def test_robustness_table_and_text_agree_with_the_csv(report):
    out, md, _ = report
    cells = _robust_csv(out)
    section = _section(md.read_text(), "## How robust are the verdicts?")
    table = [line for line in section.splitlines() if line.startswith("| ") and not line.startswith("| claim")]
    labels = [config.READINGS[r].label for r in config.READINGS]
    header = next(line for line in section.splitlines() if line.startswith("| claim"))
    assert [h.strip() for h in header.strip("|").split("|")][2:] == labels
    rows = {}
    for line in table:
        parts = [p.strip() for p in line.strip("|").split("|")]
        rows[(parts[0], parts[1])] = dict(zip(config.READINGS, parts[2:]))
    by_claim = {}
    for (claim, ref, subject, reading), row in cells.items():
        label = claim + (f" ({config.LABELS[subject]})" if claim.startswith("all controllers") else "")
        by_claim.setdefault((label, ref), {})[reading] = row
    assert set(rows) == set(by_claim)
    same, flipped = set(), {}
    for key, readings in by_claim.items():
        base = readings["default"]["verdict"]
        for reading, row in readings.items():
            shown = f"{row['verdict']} {row['seeds_ok']}/{row['seeds']}" + (f", {row['ties']} ties"
                                                                            if int(row["ties"]) else "")
            bold = row["verdict"] != base
            assert rows[key][reading] == (f"**{shown}**" if bold else shown), (key, reading)
        changed = [r for r, row in readings.items() if row["verdict"] != base]
        if changed:
            flipped[key] = changed
        else:
            same.add(key)
    # the text: the claims the same under every reading, and for each flip the readings named
    same_line = next(line for line in section.splitlines() if line.startswith("**The same under every reading**"))
    assert f"({len(same)} of {len(by_claim)})" in same_line
    for label, ref in same:
        assert f"{label} ({ref}:" in same_line
    flips = [line for line in section.splitlines() if line.startswith("* *") and not line.startswith("* **")]
    assert len(flips) == len(flipped)
    for (label, ref), changed in flipped.items():
        line = next(x for x in flips if x.startswith(f"* *{label}* ({ref};"))
        named = [item.rsplit(": ", 1)[0] for item in line.split(" — ", 1)[1].split("; ")]
        assert named == [config.READINGS[r].label for r in changed], (label, ref, line)


def test_robustness_text_when_the_main_noise_reading_does_not_fit():
    # failed runs can leave the main noise reading (the table's default column) short of the paper's
    # description; the text then lists the unfit readings that are columns of the table (it used to stop
    # the report with KeyError: 'variance', after every run)
    fits = {r: {"fits": r == "none"} for r in config.NOISE_READINGS}
    settings = experiment.Settings(seeds=2, grid_h=(1,), grid_n=(4,), grid_seeds=1, control_seeds=1, noise_seeds=1,
                                   algorithm_seeds=1, robust_seeds=1)
    report = context.Context(experiment.Runs({}), settings, {}, {}, [], {}, {}, fits, {}, [], [])
    text = templates.fill("robustness", {"links": {}, **sections.robustness_fields(report)})
    unfit = ", ".join(config.READINGS[r].label for r in ("simulink", "simulink-tn0.1"))
    assert f"do not fit the paper** ({unfit}; [the noise question]" in text

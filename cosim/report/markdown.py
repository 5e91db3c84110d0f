"""REPORT.md: the sections of :data:`SECTIONS`, each the analysis of :mod:`.sections` filled into its template.

A section is a name and a function: ``templates/<name>.md`` holds its words (see :mod:`.templates` for the
rules), the function (``Context -> fields``) computes every number and choice the words need. The
sections share one :class:`.context.Context`, the runs and their analysis computed once.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, Mapping, NamedTuple

from . import sections as S
from .context import Context, analyse
from .experiment import Runs, Settings
from .templates import fill

#: The hand-written pages REPORT.md links to: the analysis behind its findings, and the pythonfmu pitfalls.
FINDINGS = Path(__file__).resolve().parents[2] / "docs" / "FINDINGS.md"
PYTHONFMU = FINDINGS.with_name("PYTHONFMU.md")


class Section(NamedTuple):
    """A section of REPORT.md: its template ``templates/<name>.md`` and the analysis that fills it."""

    name: str
    fields: Callable[[Context], Mapping[str, Any]]


#: The sections of REPORT.md, in order.
SECTIONS: tuple[Section, ...] = (
    Section("header", S.header_fields),
    Section("setup", S.setup_fields),
    Section("summary", S.summary_fields),
    Section("figures", S.figures_fields),
    Section("metrics", S.metrics_section_fields),
    Section("claims", S.claims_fields),
    Section("why_gpid", S.why_gpid_fields),
    Section("why_gsmc", S.why_gsmc_fields),
    Section("why_distances", S.why_distances_fields),
    Section("why_tracking", S.why_tracking_fields),
    Section("algorithm", S.algorithm_fields),
    Section("noise", S.noise_fields),
    Section("robustness", S.robustness_fields),
    Section("standstill", S.standstill_fields),
    Section("grid_intro", S.grid_intro_fields),
    Section("grid_table", S.grid_table_fields),
    Section("grid_recommendation", S.grid_recommendation_fields),
    Section("roads", S.roads_fields),
    Section("odd_things", S.odd_things_fields),
    Section("files", S.files_fields),
)


def render(runs: Runs, settings: Settings, links: Mapping[str, str], timing: Mapping[str, float]) -> str:
    """The text of REPORT.md, from the measured numbers: the sections of :data:`SECTIONS`, one after the other."""
    report = analyse(runs, settings, links, timing)
    text = "".join(fill(section.name, {"links": links, **section.fields(report)}) for section in SECTIONS)
    return text.rstrip("\n") + "\n"


def write_markdown(path: Path, out: Path, runs: Runs, s: Settings, figures: Mapping[str, Path],
                   tables: Mapping[str, Path], timing: Mapping[str, float]) -> None:
    """REPORT.md at ``path``, linking the files of ``out`` (and docs/FINDINGS.md, docs/PYTHONFMU.md) relative
    to it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    links = {k: os.path.relpath(v, path.parent).replace(os.sep, "/")
             for k, v in {**figures, **tables, "findings": FINDINGS, "pythonfmu": PYTHONFMU}.items()}
    path.write_text(render(runs, s, links, timing))

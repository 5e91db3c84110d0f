"""What every section of REPORT.md reads: the runs and settings, the file links, and the analysis of the runs."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from ..figures import PeakRow, friction_peaks
from .analysis import (Claim, RobustRow, claims, control_experiment, evidence, find_claim, mean_std, noise_fit,
                       recommend, robustness, stats)
from .config import LABELS, LOCKED, SYSTEM_NAMES
from .experiment import Runs, Settings


@dataclass
class Context:
    """The runs and the analysis of them that the sections of REPORT.md share (computed once)."""

    runs: Runs
    settings: Settings
    links: Mapping[str, str]                       # file key -> path relative to REPORT.md
    timing: Mapping[str, float]                    # "simulation", "total" [s], "workers", "runs"
    claims: list[Claim]                            # analysis.claims
    evidence: dict[str, float]                     # analysis.evidence: the seed-0 recordings, measured
    control: dict[str, dict[str, float]]           # analysis.control_experiment, per reference
    noise_fits: dict[str, dict[str, Any]]          # analysis.noise_fit, per noise reading
    best_cells: dict[str, tuple[int, int]]         # analysis.recommend: road (or "both") -> (H, n)
    peaks: list[PeakRow]                           # cosim.figures.friction_peaks: Inteco first
    robustness: list[RobustRow]                    # analysis.robustness: every claim under every reading

    @property
    def seeds(self) -> int:
        return self.settings.seeds

    def claim(self, claim_text: str, reference: str, subject: str | None = None) -> Claim | None:
        return find_claim(self.claims, claim_text, reference, subject)

    @property
    def tracking(self) -> list[Claim]:
        """The tracking claim of each controller."""
        return [c for c in self.claims if c.claim.startswith("all controllers track")]

    @property
    def tracking_ok(self) -> list[str]:
        """Labels of the controllers that track the velocity-dependent reference."""
        return [LABELS[c.subject] for c in self.tracking if c.holds]

    @property
    def locked_distance(self) -> float:
        """The mean stopping distance of the locked wheel [m]."""
        return stats(self.runs.values((LOCKED,), "stopping_distance"))[0]

    @property
    def distances(self) -> dict[str, float]:
        """The mean stopping distance of every system [m]."""
        return {name: mean_std(self.runs, name, "stopping_distance")[0] for name in SYSTEM_NAMES}


def analyse(runs: Runs, settings: Settings, links: Mapping[str, str], timing: Mapping[str, float]) -> Context:
    """The analysis of the runs that the sections share."""
    return Context(runs, settings, links, timing, claims(runs, settings), evidence(runs), control_experiment(runs),
                   noise_fit(runs, settings), recommend(runs, settings), friction_peaks(),
                   robustness(runs, settings))

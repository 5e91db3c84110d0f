"""Scenario sweeps and Monte Carlo on Dask: ``abs-cosim sweep SPEC.toml -o results/``.

A spec (TOML, :mod:`.spec`) names the systems, the parameters to vary (grids, ranges, random or
Latin-hypercube samples, noise seeds), the algorithm, the stop condition and what to keep. The sweep
(:mod:`.orchestrator`)

1. reads the systems and checks every value against the FMUs' model descriptions and parameter
   tables (:mod:`.plan`): a bad spec fails before anything runs; the runs are made when needed
   (:mod:`.runs`), so a plan of a million runs costs next to nothing;
2. takes the output folder (:mod:`.lock`: one sweep at a time) and skips every run already stored
   there (:mod:`.index`; runs are keyed by a hash of their parameters and the FMUs' result
   fingerprints: re-running a spec resumes it, from the CLI, from Python or from another machine);
3. runs the rest on a Dask cluster (:mod:`.engine`; a LocalCluster of one-thread worker processes by
   default), each worker writing the FMUs once and reusing its FMU instances (:mod:`.worker`);
4. writes one row per run into a Parquet dataset as runs finish, and merges small parts
   (:mod:`.store`, :mod:`.index`); ``--summary`` draws the pictures (:mod:`.summary`).

This module only hands those names on.
"""
from __future__ import annotations

from .index import read
from .orchestrator import Summary, SweepInterrupted, SweepStopped, plain_loop, run_sweep, task
from .plan import Plan, make_plan
from .spec import Spec, SpecError, load, parse
from .store import stored_ids

__all__ = ["Plan", "Spec", "SpecError", "Summary", "SweepInterrupted", "SweepStopped", "load", "make_plan",
           "parse", "plain_loop", "read", "run_sweep", "stored_ids", "task"]

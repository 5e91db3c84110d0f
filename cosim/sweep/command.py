"""``abs-cosim sweep``: what the command line does with its arguments, and its exit codes.

0 every run ok; 1 some runs failed (the model's failures, stored as failed); 2 a bad spec or option
(one line, raised as ValueError for the command line to print); 3 the cluster or the storage
failed, runs were lost to the infrastructure, or another sweep holds the folder (every finished run
is stored: the same command resumes); 130/143 Ctrl-C/SIGTERM (likewise).
"""
from __future__ import annotations

import sys
from pathlib import Path


def one_line(text: str) -> str:
    return " ".join(str(text).split())


def summary_pictures(out: str) -> int:
    from .summary import write_summary

    try:
        paths = write_summary(out)
    except FileNotFoundError as error:
        raise ValueError(str(error)) from None
    for path in paths:
        print(f"wrote {path}")
    return 0


def main(args) -> int:
    """Run ``abs-cosim sweep`` with the parsed ``args``; returns the exit code."""
    from . import SweepStopped, run_sweep
    from .lock import FolderBusy

    out = args.output
    if "://" not in out and Path(out).exists() and not Path(out).is_dir():
        raise ValueError(f"-o {out}: not a folder")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers {args.workers} is not allowed: the number of worker processes must be >= 1")
    if args.summary:
        return summary_pictures(out)
    if not args.spec:
        raise ValueError("sweep needs a spec: abs-cosim sweep SPEC.toml -o FOLDER (see examples/)")
    try:
        s = run_sweep(args.spec, out, workers=args.workers, scheduler=args.scheduler, progress=not args.quiet,
                      retry_failed=args.retry_failed, workers_write=args.workers_write)
    except (SweepStopped, FolderBusy) as error:
        print(f"abs-cosim: sweep stopped: {one_line(str(error))}", file=sys.stderr)
        return 3
    except KeyboardInterrupt as stop:
        done = getattr(stop, "summary", None)
        if done is None:
            raise
        print(f"abs-cosim: interrupted: {done.skipped + done.done} of {done.planned} runs stored in {done.out} "
              f"(run the same command again to resume)", file=sys.stderr)
        return getattr(stop, "exit_code", 130)
    print(f"{s.out}: {s.planned} runs, {s.skipped} already stored, {s.done} done now ({s.failed} failed, "
          f"{s.lost} lost to the infrastructure) in {s.seconds:.1f} s")
    if s.lost:
        print(f"abs-cosim: {s.lost} runs lost to the infrastructure (see their error column): run the same command "
              f"again to redo them", file=sys.stderr)
        return 3
    return 1 if s.failed else 0

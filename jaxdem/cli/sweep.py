"""``jaxdem sweep``: a whole parameter study, vmapped or one process per core."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from .common import apply_cores, err, guarded


def cmd_sweep(args) -> int:
    from ..config import ConfigError, apply_overrides, read_toml

    try:
        from .. import sweep

        cfg = apply_overrides(read_toml(args.config), args.set)
    except (ConfigError, OSError) as e:
        err(e)
        return 2
    out_dir = Path(args.out) if args.out else Path("runs") / Path(args.config).stem
    workers = getattr(args, "workers", None)
    if workers is not None and args.cores != "all":
        err("--cores and --workers do not combine: each worker runs on one core of its own; drop --cores")
        return 2
    if args.cores != "all":
        apply_cores(args, None)
    if workers is None and args.cores == "all":
        sweep_hint(cfg)
    resume_cmd = f"jaxdem sweep {args.config} --out {out_dir}" + (f" --workers {workers}" if workers else "") + " --resume"
    rows = []

    def job():
        if workers is not None:
            rows.extend(sweep.run_workers(cfg, out_dir, workers, resume=args.resume, progress=not args.no_progress))
        else:
            rows.extend(sweep.run_sweep(cfg, out_dir, resume=args.resume, progress=not args.no_progress))

    try:
        code = guarded(job, out_dir, resume_cmd)
    except sweep.WorkerError as e:
        err(e)
        if e.returncode != 2:
            print(f"jaxdem: `{resume_cmd}` carries on", file=sys.stderr)
        return e.returncode
    if code:
        return code
    print(f"jaxdem: sweep completed: {len(rows)} points; outputs in {out_dir}/")
    return 0


def sweep_hint(cfg):
    """On a CPU-only machine with several cores, a sweep of small scenes runs faster as one
    process per core (``--workers``) than as one vmapped batch: say so."""
    from .. import _xla, sweep

    try:
        _, _, pts, cfgs = sweep._checked_points(cfg)
        ns = [c["channel"].get("N") for c in cfgs]
    except Exception:  # the run reports it
        return
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if len(pts) < 2 or cores < 2 or None in ns or max(ns) >= _xla.SMALL_SCENE or _xla._has_accelerator_plugin():
        return
    print(f"jaxdem: note: on this CPU a sweep of scenes under {_xla.SMALL_SCENE} grains runs faster as one process "
          f"per core: add --workers {min(cores, len(pts))} (see the README, Sweeps)", file=sys.stderr)

"""``jaxdem sweep``: a whole parameter study, vmapped or one process per core."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from jaxdem.cli.common import apply_cores, err, guarded, output_dir, read_scene

#: what a sweep carries on from: the batch's checkpoint, or the plan of its worker processes
CHECKPOINTS = ("checkpoint.npz", "workers/plan.json")


def cmd_sweep(args) -> int:
    from jaxdem.scene import ConfigError, apply_overrides

    workers = getattr(args, "workers", None)
    if workers is not None and args.cores != "all":
        err("--cores and --workers do not combine: each worker runs on one core of its own; drop --cores")
        return 2
    if workers is not None and getattr(args, "batch", False):
        err("--batch and --workers do not combine: --batch runs the grid as one vmapped batch in this process")
        return 2
    try:
        from jaxdem.studies import sweep

        distributed = sweep.distributed.requested()
        if workers is not None and distributed:
            err("--workers and JAXDEM_DISTRIBUTED=1 do not combine: a distributed sweep is one vmapped batch sharded "
                "over the processes; drop --workers")
            return 2
        sweep.distributed.initialize()  # before the checks below, whose dt check starts the jax backend
        cfg = apply_overrides(read_scene(args.config), args.set)
        if "sweep" not in cfg:
            raise ConfigError(f"{args.config} has no [sweep] section: run a scene file with `jaxdem run {args.config}`, "
                              "or add a [sweep] section (configs/README.md)")
        sweep.checked_points(cfg)  # a bad axis or point is named before the output folder is looked at
        out_dir = Path(args.out) if args.out else Path("runs") / Path(args.config).stem
    except (ConfigError, OSError) as e:  # a SweepError is a ConfigError
        err(e)
        return 2
    try:
        output_dir(out_dir, resume=args.resume, overwrite=args.overwrite, checkpoints=CHECKPOINTS)
    except ConfigError as e:
        err(e)
        return 2
    if args.cores != "all":
        apply_cores(args, None)
    if workers is None and args.cores == "all" and not getattr(args, "batch", False) and not distributed:
        workers = auto_workers(cfg)
    resume_cmd = f"jaxdem sweep {args.config} --out {out_dir}" + (f" --workers {workers}" if workers else "") + " --resume"
    rows = []

    def job():
        if workers is not None:
            rows.extend(sweep.run_workers(cfg, out_dir, workers, resume=args.resume, progress=not args.no_progress))
        else:
            rows.extend(sweep.run_sweep(cfg, out_dir, resume=args.resume, progress=not args.no_progress))

    try:
        code = guarded(job, out_dir, resume_cmd, checkpoints=CHECKPOINTS)
    except sweep.WorkerError as e:
        err(e)
        if e.returncode != 2:
            print(f"jaxdem: `{resume_cmd}` carries on", file=sys.stderr)
        return e.returncode
    if code:
        return code
    print(f"jaxdem: sweep completed: {len(rows)} points; outputs in {out_dir}/")
    return 0


def auto_workers(cfg, log=None):
    """The mode ``jaxdem sweep`` picks when neither --workers nor --batch is given: on a
    CPU-only machine with several cores, a sweep of two or more points of small scenes
    runs as one process per core (K = min(cores, points) workers; a vmapped batch costs
    more per copy there: 2.9x slower than --workers 2 on the 2-core CPU of the README),
    else as one vmapped batch (None).  The choice is printed on stderr."""
    from jaxdem.engine import backend
    from jaxdem.studies import sweep

    say = log or (lambda m: print(m, file=sys.stderr))
    try:
        _, _, pts, cfgs = sweep.checked_points(cfg)
        ns = [c["channel"].get("N_resolved", c["channel"].get("N")) for c in cfgs]
    except Exception:  # the run reports it
        return None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if len(pts) < 2 or cores < 2 or None in ns or max(ns) >= backend.SMALL_SCENE or backend.has_accelerator_plugin():
        why = ("an accelerator" if backend.has_accelerator_plugin() else f"{cores} core(s)" if cores < 2
               else f"{len(pts)} point(s)" if len(pts) < 2 else f"scenes of up to {max(n or 0 for n in ns)} grains")
        say(f"jaxdem: mode: one vmapped batch in this process ({why}); --workers K for one process per core")
        return None
    k = min(cores, len(pts))
    say(f"jaxdem: mode: {k} worker processes, one core each (a CPU-only host with {cores} cores and scenes under "
        f"{backend.SMALL_SCENE} grains, where a vmapped batch costs more per copy); --batch for one vmapped batch")
    return k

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
        cfg = apply_overrides(read_scene(args.config), args.set)
    except (ConfigError, OSError) as e:
        err(e)
        return 2
    pool = start_pool(cfg, getattr(args, "workers", None), args.cores, getattr(args, "batch", False))
    try:
        return _cmd_sweep(args, cfg, pool)
    finally:
        if pool:  # those given no job end (run_workers hands the others theirs)
            from jaxdem.studies.sweep.workers import release

            release(pool)


def _cmd_sweep(args, cfg, pool) -> int:
    from jaxdem.scene import ConfigError

    workers = getattr(args, "workers", None)
    try:
        from jaxdem.studies import sweep

        distributed = sweep.distributed.requested()
        if workers is not None and distributed:
            err("--workers and JAXDEM_DISTRIBUTED=1 do not combine: a distributed sweep is one vmapped batch sharded "
                "over the processes; drop --workers")
            return 2
        sweep.distributed.initialize()  # before the checks below, whose dt check starts the jax backend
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
            rows.extend(sweep.run_workers(cfg, out_dir, workers, resume=args.resume, progress=not args.no_progress,
                                          pool=pool))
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


#: a sweep worker started before its job is known (jaxdem.studies.sweep.worker --wait)
POOL_CMD = (sys.executable, "-m", "jaxdem.studies.sweep.worker", "--wait")


def start_pool(cfg, workers, cores, batch) -> list:
    """Worker processes started at once where the file alone says that the sweep runs as
    --workers K (given, or as :func:`auto_workers` chooses for a CPU-only host, a grid of
    two or more points and a scene of N < SMALL_SCENE grains, N given in [channel]:
    :func:`auto_count`).
    Each imports jax while this process imports it too and checks the sweep, then
    waits for the job that run_workers hands it; a start that took 1.1 s before the
    workers began (the 16-point sweep of the benchmarks page) now overlaps theirs.
    Returns [] where the mode is not clear from the file, or not workers."""
    import math
    import subprocess

    axes = cfg.get("sweep") if isinstance(cfg, dict) else None
    if batch or not isinstance(axes, dict) or not axes or os.environ.get("JAXDEM_DISTRIBUTED") == "1":
        return []
    if not all(isinstance(v, list) and v for v in axes.values()):
        return []
    n_points = math.prod(len(v) for v in axes.values())
    if workers is not None:
        k = min(workers, n_points) if isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1 else 0
    else:
        ch = cfg.get("channel")
        n = ch.get("N") if isinstance(ch, dict) and not {"N", "eta"} & set(axes) else None
        known = isinstance(n, int) and not isinstance(n, bool) and n > 0
        k = auto_count(n_points, [n]) if cores == "all" and known else 0
    return [subprocess.Popen(POOL_CMD, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             text=True) for _ in range(k)]


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def auto_count(n_points: int, ns) -> int:
    """K for a sweep run without --workers or --batch (0: one vmapped batch): one worker
    per core, at most one per point, on a CPU-only host with two or more cores, for two
    or more points of scenes of known N (``ns``) under SMALL_SCENE grains."""
    from jaxdem.engine import backend

    ns = list(ns)
    cores = _cores()
    if n_points < 2 or cores < 2 or not ns or None in ns or max(ns) >= backend.SMALL_SCENE or backend.has_accelerator_plugin():
        return 0
    return min(cores, n_points)


def auto_workers(cfg, log=None):
    """The mode ``jaxdem sweep`` picks when neither --workers nor --batch is given
    (:func:`auto_count`): on a CPU-only machine with several cores, a sweep of two or more
    points of small scenes runs as one process per core (K = min(cores, points) workers;
    a vmapped batch costs more per copy there: 2.9x slower than --workers 2 on the 2-core
    CPU of the README), else as one vmapped batch (None).  The choice is printed on stderr."""
    from jaxdem.engine import backend
    from jaxdem.studies import sweep

    say = log or (lambda m: print(m, file=sys.stderr))
    try:
        _, _, pts, cfgs = sweep.checked_points(cfg)
        ns = [c["channel"].get("N_resolved", c["channel"].get("N")) for c in cfgs]
    except Exception:  # the run reports it
        return None
    cores = _cores()
    k = auto_count(len(pts), ns)
    if not k:
        why = ("an accelerator" if backend.has_accelerator_plugin() else f"{cores} core(s)" if cores < 2
               else f"{len(pts)} point(s)" if len(pts) < 2 else f"scenes of up to {max(n or 0 for n in ns)} grains")
        say(f"jaxdem: mode: one vmapped batch in this process ({why}); --workers K for one process per core")
        return None
    say(f"jaxdem: mode: {k} worker processes, one core each (a CPU-only host with {cores} cores and scenes under "
        f"{backend.SMALL_SCENE} grains, where a vmapped batch costs more per copy); --batch for one vmapped batch")
    return k

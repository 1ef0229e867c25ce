"""``jaxdem sweep --workers K``: the grid over K processes on this host (:func:`run_workers`).

Each worker (:mod:`jaxdem.studies.sweep.worker`) is pinned to one CPU core and runs its points
one by one with :func:`jaxdem.studies.sweep.run_sweep`; this process starts them, shows one
progress bar over the points done (read from the workers' checkpoints and rows files),
and combines their rows into the same outputs as a single run's.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from jaxdem.studies.sorter import remember_slack
from jaxdem.studies.sweep.outputs import read_rows, write_outputs
from jaxdem.studies.sweep.points import SweepError, checked_points

#: How run_workers starts a worker (the job file's path is appended).
WORKER_CMD = (sys.executable, "-m", "jaxdem.studies.sweep.worker")


class WorkerError(RuntimeError):
    """A worker of :func:`run_workers` failed; ``returncode`` is the command's exit code
    (2 invalid input, 1 a simulation stopped, 130 interrupted)."""

    def __init__(self, msg, returncode=1):
        super().__init__(msg)
        self.returncode = returncode


def _points_done(wdir, split):
    """How many points the workers have finished: all of a worker with its rows.json,
    else the groups (one point each) its checkpoint lists as done."""
    done = 0
    for k, idx in enumerate(split):
        d = wdir / f"w{k}"
        if (d / "rows.json").exists():
            done += len(idx)
            continue
        try:
            done += len(json.loads((d / "checkpoint.json").read_text())["done_groups"])
        except (OSError, ValueError, KeyError):
            pass
    return done


def _plan(out, points, base, K, resume):
    """The workers' folder: kept (and checked) on resume, else made anew."""
    import shutil

    wdir = out / "workers"
    fingerprint = json.dumps({"points": points, "base": base}, sort_keys=True, default=str)
    plan_path = wdir / "plan.json"
    if resume and plan_path.exists():
        plan = json.loads(plan_path.read_text())
        if plan["fingerprint"] != fingerprint:
            raise SweepError(f"--resume: {out} holds a checkpoint of a different sweep; use another --out or drop --resume")
        if plan["workers"] != K:
            raise SweepError(f"--resume: {out} was started with --workers {plan['workers']}; resume with "
                             f"--workers {plan['workers']} (or drop --resume to start again)")
    elif wdir.exists():
        shutil.rmtree(wdir)
    wdir.mkdir(parents=True, exist_ok=True)
    plan_path.write_text(json.dumps({"fingerprint": fingerprint, "workers": K}))
    return wdir


def _prefetch_outputs():
    """Import what :func:`write_outputs` needs (scipy's special functions for the error
    bars, matplotlib for the figures): run while a core is idle, when the first worker
    has finished and the others are still running, these imports leave the last
    worker's end and the outputs, 0.5 s on the 2-core CPU of the benchmarks page."""
    import jaxdem.observe.flowstats  # noqa: F401
    from jaxdem.output.io import agg_unless_notebook

    agg_unless_notebook()
    import matplotlib.pyplot  # noqa: F401


def _wait(procs, bar, wdir, split, poll=0.5):
    """Wait for the workers, moving the bar every ``poll`` seconds and returning as soon as
    the last one ends; on Ctrl-C interrupt them and re-raise."""
    import signal
    import subprocess

    fetched = False
    try:
        while True:
            live = [p for p in procs if p is not None and p.poll() is None]
            if not live:
                break
            if not fetched and len(live) < sum(p is not None for p in procs):
                _prefetch_outputs()
                fetched = True
                continue
            try:
                live[0].wait(timeout=poll)
            except subprocess.TimeoutExpired:
                pass
            if bar.active:
                bar.update(_points_done(wdir, split))
    except KeyboardInterrupt:
        for p in procs:
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            if p is not None:
                try:
                    p.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    p.kill()
        raise
    if bar.active:
        bar.update(_points_done(wdir, split))


def _failure(procs, wdir, split):
    """A WorkerError naming each failed worker with the tail of its log, or None."""
    failed = [(k, p.returncode) for k, p in enumerate(procs) if p is not None and p.returncode != 0]
    if not failed:
        return None
    parts = []
    for k, rc in failed:
        tail = (wdir / f"w{k}" / "log.txt").read_text().strip().splitlines()[-12:]
        parts.append(f"worker {k} (points {split[k]}) exited with code {rc}:\n    " + "\n    ".join(tail))
    ok = len(procs) - len(failed)
    rcs = {rc for _, rc in failed}
    return WorkerError("\n".join(parts) + f"\n{ok} of {len(procs)} workers finished; their results are kept in {wdir}/ "
                       "(rerun with --resume to carry on)", 2 if rcs == {2} else 130 if rcs == {130} else 1)


def _hand_over(proc, job_path):
    """Give a waiting worker of the pool its job file; returns the process."""
    try:
        proc.stdin.write(f"{job_path}\n")
        proc.stdin.close()
    except OSError:  # it ended before: _failure reports its exit code
        pass
    return proc


def release(pool):
    """End the pool's workers that were given no job (their stdin closes: they exit)."""
    for p in pool or ():
        if p.stdin is not None and not p.stdin.closed:
            try:
                p.stdin.close()
            except OSError:
                pass


def run_workers(cfg: dict, out_dir, workers: int, resume=False, progress=True, log=print, pool=None):
    """The grid split over ``workers`` processes on this host, each pinned to one CPU core
    (``jaxdem sweep --workers K``); writes the same sweep.csv, sweep.json and figures as
    :func:`run_sweep` and returns the rows.

    Every point runs alone (``one_by_one``), so its numbers do not depend on ``workers``
    (they are bit for bit those of ``--workers 1``).  They differ from a vmapped run's by
    round-off grown chaotic: a vmapped batch shares its neighbour-rebuild steps.  On a
    CPU below a few thousand grains this is the fast way to use several cores: one scene
    runs faster on one core than on two, and a vmapped batch is no cheaper per copy than
    one scene (experiments/bench/README.md).  Point k goes to worker k mod K.  Each worker
    keeps its own checkpoint in DIR/workers/w<k>/ (its log is log.txt there); a failed or
    killed worker leaves the others' results, and ``resume`` carries on from them.
    ``progress``: one bar on stderr over the points done (quiet off a terminal).
    ``pool``: worker processes started earlier and waiting for their jobs
    (``jaxdem.cli.sweep.start_pool``: they import jax while this process checks the
    sweep); worker k takes pool[k]'s process, and a process given no job ends."""
    import subprocess

    from jaxdem.output.io import jsonable
    from jaxdem.output.progress import Progress

    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise SweepError(f"--workers must be a whole number >= 1, got {workers!r}")
    if os.environ.get("JAXDEM_DISTRIBUTED") == "1":
        raise SweepError("--workers starts processes on this host and does not combine with JAXDEM_DISTRIBUTED=1; "
                         "drop one of them")
    base, axes, points, _ = checked_points(cfg)
    K = min(workers, len(points))
    out = Path(out_dir)
    wdir = _plan(out, points, base, K, resume)
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    core_of = [None if cores is None else cores[k % len(cores)] for k in range(K)]
    split = [list(range(k, len(points), K)) for k in range(K)]
    procs = []
    t0 = time.time()
    for k, idx in enumerate(split):
        d = wdir / f"w{k}"
        d.mkdir(exist_ok=True)
        if resume and (d / "rows.json").exists():
            log(f"resume: worker {k} had finished its {len(idx)} point(s)")
            procs.append(None)
            continue
        job = {"cfg": cfg, "points": idx, "out": str(d), "resume": bool(resume), "core": core_of[k]}
        (d / "job.json").write_text(json.dumps(job, default=jsonable))
        if pool and k < len(pool) and pool[k].poll() is None:
            procs.append(_hand_over(pool[k], d / "job.json"))
            continue
        with open(d / "log.txt", "a") as fh:
            procs.append(subprocess.Popen([*WORKER_CMD, str(d / "job.json")], stdout=fh, stderr=subprocess.STDOUT))
    release(pool)
    with Progress(len(points), unit="points", desc=f"sweep, {K} workers", enabled=progress,
                  initial=_points_done(wdir, split)) as bar:
        _wait(procs, bar, wdir, split)
    err = _failure(procs, wdir, split)
    if err is not None:
        raise err
    rows = [None] * len(points)
    group_info = []
    for k in range(K):
        done = read_rows(wdir / f"w{k}")
        for i, r in zip(done["indices"], done["rows"]):
            rows[i] = r
        group_info += [dict(g, worker=k) for g in done["groups"]]
    wall = time.time() - t0
    # the next run of this sweep starts every point with the largest slack its workers grew to
    remember_slack(cfg, max([0] + [int(g.get("extra_capacity", 0)) for g in group_info]))
    p_steps = sum(g["n"] * g["points"] * g["steps"] for g in group_info)
    # the whole command's rate; a resumed run did part of the work before, so it has none
    rate = p_steps / wall if wall > 0 and not resume else None
    write_outputs(out, rows, axes, base, group_info, wall,
                  extra={"workers": K, "worker_cores": core_of, "one_by_one": True, "particle_steps_per_s": rate})
    return rows

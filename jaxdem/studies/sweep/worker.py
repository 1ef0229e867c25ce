"""One worker of ``jaxdem sweep --workers K``: ``python -m jaxdem.studies.sweep.worker JOB.json``,
or ``... worker --wait`` (started before its job is known: it reads the job's path from stdin).

Started by :func:`jaxdem.studies.sweep.run_workers`.  The job file names the sweep config, the
grid points to run, the output directory and the CPU core.  The worker pins itself to
that core before the jax backend starts (XLA:CPU sizes its thread pool from the affinity
then), runs its points one by one and writes rows.json.  Exit codes as ``jaxdem``'s:
0 done, 1 a simulation stopped, 2 invalid input, 130 interrupted."""

from __future__ import annotations

import json
import os
import sys


def _wait_for_job():
    """``--wait``: import what a worker runs first, then read the job file's path from
    stdin (None at end of input: the sweep needs this worker no more) and send stdout
    and stderr to the log beside it, as a worker started with its job has them."""
    import jaxdem.studies.sweep.command  # noqa: F401  (jax, the engine: the slow part of a start)

    line = sys.stdin.readline().strip()
    if not line:
        return None
    log = os.open(os.path.join(os.path.dirname(line), "log.txt"), os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    for fd in (1, 2):
        os.dup2(log, fd)
    os.close(log)
    return line


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    path = _wait_for_job() if argv[0] == "--wait" else argv[0]
    if path is None:
        return 0
    with open(path) as fh:
        job = json.load(fh)
    if job.get("core") is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {int(job["core"])})
    from jaxdem.engine.backend import setup_jax
    from jaxdem.engine.cache import use_compile_cache
    from jaxdem.engine.run import SimulationError
    from jaxdem.engine.timestep import TimeStepError
    from jaxdem.scene import ConfigError
    from jaxdem.studies.sweep.command import run_sweep
    from jaxdem.studies.sweep.points import SweepError

    setup_jax()
    use_compile_cache()
    try:
        run_sweep(job["cfg"], job["out"], resume=job["resume"], progress=False, points_subset=job["points"],
                  one_by_one=True, write=False)
    except (SweepError, ConfigError, TimeStepError) as err:
        print(f"jaxdem: error: {err}", file=sys.stderr)
        return 2
    except SimulationError as err:
        print(f"jaxdem: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("jaxdem: worker interrupted; its last checkpoint is kept", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    from jaxdem.engine.backend import exit_process

    exit_process(main())

"""One worker of ``jaxdem sweep --workers K``: ``python -m jaxdem.studies.sweep.worker JOB.json``.

Started by :func:`jaxdem.studies.sweep.run_workers`.  The job file names the sweep config, the
grid points to run, the output directory and the CPU core.  The worker pins itself to
that core before the jax backend starts (XLA:CPU sizes its thread pool from the affinity
then), runs its points one by one and writes rows.json.  Exit codes as ``jaxdem``'s:
0 done, 1 a simulation stopped, 2 invalid input, 130 interrupted."""

from __future__ import annotations

import json
import os
import sys


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    with open(argv[0]) as fh:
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

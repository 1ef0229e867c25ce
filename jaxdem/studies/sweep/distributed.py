"""A sweep across several processes or hosts (``jax.distributed``), set up from the environment.

``JAXDEM_DISTRIBUTED=1`` makes :func:`jaxdem.studies.sweep.run_sweep` call
``jax.distributed.initialize`` before any jax computation.  The batch of each group is
then sharded over the devices of all processes (:func:`jaxdem.studies.sweep.batch.shard`),
every process computes its shards, the host-side checks and records gather across
processes, and only process 0 writes ``sweep.csv``, ``sweep.json``, the figures and the
checkpoints.  Every process runs the same command.

* ``JAXDEM_COORDINATOR=host:port``: the address of process 0 (any free port there);
* ``JAXDEM_NUM_PROCESSES``: how many processes take part;
* ``JAXDEM_PROCESS_ID``: this process's rank, 0 .. JAXDEM_NUM_PROCESSES - 1.

Those left unset are detected by jax (SLURM, Open MPI, TPU pods), so on a SLURM cluster
``JAXDEM_DISTRIBUTED=1`` alone is enough (one task per host or per GPU).  On CPU, the
cross-process collectives are gloo's (``jax_cpu_collectives_implementation``, unless
``JAX_CPU_COLLECTIVES_IMPLEMENTATION`` picks another).
"""

from __future__ import annotations

import os

from jaxdem.studies.sweep.points import SweepError

ENV = ("JAXDEM_COORDINATOR", "JAXDEM_NUM_PROCESSES", "JAXDEM_PROCESS_ID")


def requested(environ=None) -> bool:
    """Does the environment ask for a distributed run (``JAXDEM_DISTRIBUTED``)?"""
    env = os.environ if environ is None else environ
    v = env.get("JAXDEM_DISTRIBUTED", "").strip()
    if v in ("", "0"):
        return False
    if v != "1":
        raise SweepError(f"JAXDEM_DISTRIBUTED={v!r}: set it to 1 for a run over several processes "
                         "(with JAXDEM_COORDINATOR, JAXDEM_NUM_PROCESSES, JAXDEM_PROCESS_ID) or unset it")
    return True


def _int(env, name, low):
    v = env.get(name, "").strip()
    if not v:
        return None
    try:
        n = int(v)
    except ValueError:
        n = None
    if n is None or n < low:
        raise SweepError(f"{name}={v!r}: must be a whole number >= {low}")
    return n


def arguments(environ=None) -> dict:
    """The keyword arguments of ``jax.distributed.initialize`` that the environment
    sets (those unset are left to jax's cluster detection); errors name the variable."""
    env = os.environ if environ is None else environ
    kw = {}
    addr = env.get("JAXDEM_COORDINATOR", "").strip()
    if addr:
        host, _, port = addr.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise SweepError(f"JAXDEM_COORDINATOR={addr!r}: must be host:port, the address of process 0 and a "
                             "free port there (e.g. localhost:12345, or the first host's name on a cluster)")
        kw["coordinator_address"] = addr
    n = _int(env, "JAXDEM_NUM_PROCESSES", 1)
    pid = _int(env, "JAXDEM_PROCESS_ID", 0)
    if n is not None:
        kw["num_processes"] = n
    if pid is not None:
        kw["process_id"] = pid
    if n is not None and pid is not None and pid >= n:
        raise SweepError(f"JAXDEM_PROCESS_ID={pid}: must be below JAXDEM_NUM_PROCESSES={n} (ranks 0..{n - 1})")
    return kw


def initialize(environ=None) -> bool:
    """``jax.distributed.initialize`` from the environment when ``JAXDEM_DISTRIBUTED=1``
    (once per process; call it before any jax computation).  Returns whether the run
    is distributed."""
    env = os.environ if environ is None else environ
    if not requested(env):
        return False
    import jax

    kw = arguments(env)
    if jax.distributed.is_initialized():
        return True
    if "JAX_CPU_COLLECTIVES_IMPLEMENTATION" not in env:  # only the CPU client reads it
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(**kw)
    except (ValueError, TypeError) as e:  # what jax could not detect or accept
        missing = [v for v in ENV if not env.get(v, "").strip()]
        raise SweepError(f"JAXDEM_DISTRIBUTED=1: jax.distributed.initialize failed ({e}); outside a cluster jax "
                         f"detects (SLURM, Open MPI), set {', '.join(missing) or 'the variables'} "
                         "(JAXDEM_COORDINATOR=host:port of process 0, JAXDEM_NUM_PROCESSES, JAXDEM_PROCESS_ID)") from None
    except RuntimeError as e:  # this process ran jax before (a notebook, a test process)
        raise SweepError(f"JAXDEM_DISTRIBUTED=1: {e} Start the distributed sweep in a fresh process "
                         "(`jaxdem sweep ...` on every host), or unset JAXDEM_DISTRIBUTED") from None
    return True

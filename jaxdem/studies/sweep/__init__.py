"""Whole parameter studies as one vectorised computation: ``jaxdem sweep``.

A sweep file is a channel scene file (see :mod:`jaxdem.studies.sorter`) plus a ``[sweep]``
section naming axes and their values, e.g.::

    [sweep]
    frequency_hz = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    A = [1.0, 2.0]
    seed = [0, 1]

The grid is the Cartesian product.  Points are grouped by their static scene spec:
axes that only change parameter values (frequency, amplitude, incline, mu, seed, ...)
share one group and run as ONE jitted, vmapped computation along a leading batch axis;
axes that change static shapes (N changes the capacity, the taper phi changes the exit
plane, the domain and the insertion block) make separate groups, one compilation each.
We chose grouping over padding: a padded slot would look like a waiting grain to the
exits, and N and phi sweeps are short lists, so a handful of compilations is cheaper
than the padded work.

Within a group one neighbour-rebuild and insertion decision serves the whole batch,
all copies share one neighbour capacity, and the batch axis is sharded over all visible
devices (:mod:`jaxdem.studies.sweep.batch`).  The state and the records are checkpointed after
every chunk (:mod:`jaxdem.output.checkpoint`); ``--resume`` carries on and gives the same
numbers as a run that was never stopped (:mod:`jaxdem.studies.sweep.command`).

On a CPU, ``--workers K`` (:func:`run_workers`) runs the grid as K processes on this
host, one core each, every point alone: below a few thousand grains that beats the
vmapped batch (2.9x for an 8-point N = 250 sweep on 2 cores), and a point's numbers do
not depend on K.

Across processes or hosts: start the same ``jaxdem sweep`` command in every process with
``JAXDEM_DISTRIBUTED=1`` (and ``JAXDEM_COORDINATOR``, ``JAXDEM_NUM_PROCESSES``,
``JAXDEM_PROCESS_ID``, or a cluster jax detects, e.g. SLURM;
:mod:`~jaxdem.studies.sweep.distributed`); ``jax.devices()`` then lists every process's devices,
the batch is sharded across all of them, and only process 0 writes outputs
(:mod:`jaxdem.studies.sweep.outputs`).  The rows equal those of one process with as many
devices (``tests/test_distributed.py``: two CPU processes against one with two).

The rooms: :mod:`~jaxdem.studies.sweep.points` (axes, grid, point configs),
:mod:`~jaxdem.studies.sweep.batch` (vmapped, sharded chunks), :mod:`~jaxdem.studies.sweep.command`
(:func:`run_sweep`), :mod:`~jaxdem.studies.sweep.workers` (:func:`run_workers`; each worker is
``python -m jaxdem.studies.sweep.worker``), :mod:`~jaxdem.studies.sweep.outputs` (tables, sweep.json,
figures), :mod:`~jaxdem.studies.sweep.distributed` (``jax.distributed`` from the environment).  This package
re-exports their public names.
"""

from __future__ import annotations

from jaxdem.studies.sweep import distributed  # noqa: F401
from jaxdem.studies.sweep.batch import (
    TRACE_COUNT,
    allocate_batch,
    batch_overflowed,
    prepare_batch,
    reallocate_batch,
    run_batch,
    shard,
)
from jaxdem.studies.sweep.command import run_sweep  # noqa: F401
from jaxdem.studies.sweep.outputs import combined_over_seeds, plot_sweep, write_outputs  # noqa: F401
from jaxdem.studies.sweep.points import ALTERNATIVES, AXES, SweepError, checked_points, grid, point_config, split_config  # noqa: F401
from jaxdem.studies.sweep.workers import WORKER_CMD, WorkerError, run_workers  # noqa: F401

__all__ = [
    "AXES", "ALTERNATIVES", "SweepError", "split_config", "grid", "point_config",
    "TRACE_COUNT", "allocate_batch", "batch_overflowed", "prepare_batch", "reallocate_batch", "run_batch", "shard",
    "run_sweep", "run_workers", "WorkerError", "WORKER_CMD", "combined_over_seeds", "plot_sweep", "write_outputs",
]

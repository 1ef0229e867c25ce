"""Checks shared by the fused kernels' tests (pair, wall, body): agreement relative to the
reference's largest value, counting the traces of a jitted function, and the benchmark
scenes (experiments/bench/scenes.py) the tests step."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import jax
import numpy as np


def close(a, b, rtol=1e-12):
    """max |a - b| <= rtol max |b| (b the reference)."""
    a, b = np.asarray(a), np.asarray(b)
    scale = max(float(np.max(np.abs(b))), 1e-300)
    assert float(np.max(np.abs(a - b))) <= rtol * scale, (float(np.max(np.abs(a - b))), scale)


def counting_traces(fn):
    """(jax.jit of fn, the list that gets one entry per trace of it)."""
    traces = []

    def traced(*args):
        traces.append(1)
        return fn(*args)

    return jax.jit(traced), traces


def bench_scenes():
    """The module experiments/bench/scenes.py (the sorter, the beds, a squeezed start)."""
    bench = str(Path(__file__).parents[1] / "experiments" / "bench")
    if bench not in sys.path:
        sys.path.insert(0, bench)
    return importlib.import_module("scenes")

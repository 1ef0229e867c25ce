"""Checks shared by the fused kernels' tests (pair, wall, body): agreement relative to the
reference's largest value, and counting the traces of a jitted function."""

from __future__ import annotations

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

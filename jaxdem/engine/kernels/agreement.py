"""The check a platform's fused kernel passes before it is trusted: the kernel's pass
against its XLA reference on one state, each timed (:func:`jaxdem.engine.pairs.fused_agreement`,
:func:`jaxdem.engine.wall_pass.fused_agreement`; experiments/bench/gpu_bench.py runs them
first on a GPU)."""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp


def run_both(fused, xla, args, repeats: int) -> tuple[dict, dict]:
    """({"fused": out, "xla": out}, {"fused": s, "xla": s}): each function jitted, called on
    ``args`` once to compile, then the best time of ``repeats`` calls (seconds)."""
    out, times = {}, {}
    for name, f in (("fused", jax.jit(fused)), ("xla", jax.jit(xla))):
        out[name] = jax.block_until_ready(f(args))
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(f(args))
            best = min(best, time.perf_counter() - t0)
        times[name] = best
    return out, times


def rel_diff(a, b) -> float:
    """max |a - b| over max |b| (b the reference)."""
    return float(jnp.max(jnp.abs(a - b)) / jnp.maximum(jnp.max(jnp.abs(b)), jnp.finfo(b.dtype).tiny))

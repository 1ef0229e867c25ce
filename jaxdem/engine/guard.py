"""The runtime guard: the first NaN/Inf, overlap past ``spec.max_overlap`` or grain
outside the domain, recorded in ``State.guard`` (the host stops the run between chunks,
:class:`jaxdem.engine.run.SimulationError`)."""

from __future__ import annotations

import jax.numpy as jnp

from jaxdem.engine.state import ERR_DOMAIN, ERR_NONE, ERR_NONFINITE, ERR_OVERLAP, Guard


def worst(rel, who):
    """The largest relative overlap over the last axis and the grain it belongs to (the
    lowest such index; two plain reductions, cheaper on CPU than an argmax)."""
    top = jnp.max(rel, axis=-1)
    n_big = jnp.iinfo(jnp.int32).max
    pick = jnp.min(jnp.where(rel == top[..., None], who.astype(jnp.int32), n_big), axis=-1)
    return top, pick


def merge_worst(a, b):
    """The larger of two (overlap, grain) pairs (a on ties)."""
    take_b = b[0] > a[0]
    return jnp.where(take_b, b[0], a[0]), jnp.where(take_b, b[1], a[1])


def update(spec, st, rel):
    """``st.guard`` with this step's failure recorded, if it is the first; ``rel`` is the
    step's worst overlap (value, grain), relative to the smaller diameter."""
    g = st.guard
    act = st.active
    bad_f = ~(jnp.all(jnp.isfinite(st.pos), axis=1) & jnp.all(jnp.isfinite(st.vel), axis=1)) & act
    code = jnp.where(jnp.any(bad_f), ERR_NONFINITE, ERR_NONE)
    part = jnp.argmax(bad_f)
    val = jnp.asarray(jnp.nan, st.pos.dtype)
    axis = jnp.asarray(-1, jnp.int32)
    if spec.max_overlap is not None:
        ov, who = rel  # contacts of inactive grains are masked out
        is_ov = (code == ERR_NONE) & (ov > spec.max_overlap)
        code = jnp.where(is_ov, ERR_OVERLAP, code)
        part = jnp.where(is_ov, who, part)
        val = jnp.where(is_ov, ov, val)
    if spec.check_domain and spec.domain_lo is not None and spec.domain_hi is not None:
        lo = jnp.asarray(spec.domain_lo, st.pos.dtype)
        hi = jnp.asarray(spec.domain_hi, st.pos.dtype)
        bad = ((st.pos < lo) | (st.pos > hi)) & act[:, None]
        out = jnp.any(bad, axis=1)
        is_out = (code == ERR_NONE) & jnp.any(out)
        code = jnp.where(is_out, ERR_DOMAIN, code)
        po = jnp.argmax(out)
        ax = jnp.argmax(bad[po])
        part = jnp.where(is_out, po, part)
        # encode the axis with the signed coordinate: value = coordinate, axis in guard.axis
        val = jnp.where(is_out, st.pos[po, ax], val)
        axis = jnp.where(is_out, ax, axis)
    first = (g.code == ERR_NONE) & (code != ERR_NONE)
    return Guard(
        code=jnp.where(first, code, g.code).astype(jnp.int32),
        step=jnp.where(first, st.step, g.step).astype(jnp.int32),
        particle=jnp.where(first, part, g.particle).astype(jnp.int32),
        value=jnp.where(first, val, g.value),
        axis=jnp.where(first, axis, g.axis).astype(jnp.int32),
    )

"""The fused pair kernel (pairs.cc) called from JAX: the grain-grain pass of one scene,
or of a batch flattened into one half list, as one FFI call.

Under ``vmap`` the call runs once per copy (``vmap_method="sequential"``): each copy is
then exact.  Folding a vmapped batch into the kernel's first axis without offsetting
the neighbour indices would read the wrong grains, so the batched step does not vmap
this call; it flattens the copies itself (:func:`jaxdem.engine.pairs.batched_pair_pass`)
and passes ``n_copies``.

:func:`jaxdem.engine.pairs.fused_agreement` holds the kernel of the running backend (the
CPU's, or CUDA's on a GPU) against the XLA pass on a state.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxdem.engine.kernels import build, laws


def pair_pass(spec, params, g, pos, vel, omega, ps, hist=None, half=None, B: int = 1, batched: bool = False):
    """(force (3, N), torque (3, N), worst overlap (B,), its grain (B,), history (C, 3)) of
    the half list whose static part is ``ps`` (:class:`jaxdem.engine.pairs.PairStatic`),
    from the component-first pos, vel, omega (3, N); N = B x the grains of one copy.  ``g``
    holds the grains' radius, mass, active, material and body
    (:class:`jaxdem.engine.pairs.Grains`).  With a history law, ``hist`` (C, 3) is the
    springs and ``half`` the half-step (vel, omega) their increment is taken at (onset
    "touch"); without one the history returned is a (1, 3) placeholder.  On a GPU the call
    is the CUDA kernel's (pairs.cu), registered under the same target names."""
    build.load_for(jax.default_backend())
    dtype = pos.dtype
    target = "jaxdem_pair_pass_f64" if dtype == jnp.float64 else "jaxdem_pair_pass_f32"
    N = pos.shape[1]
    tab = laws.table(spec, params, B, batched).astype(dtype)
    dt = jnp.broadcast_to(jnp.asarray(params.dt, dtype), (B,))
    body = g.body.astype(jnp.int32) if g.body is not None else np.zeros((1,), np.int32)
    C = ps.i.shape[0]
    h = hist.astype(dtype) if spec.history else np.zeros((1, 3), dtype)
    vh, wh = half if half is not None else (np.zeros((3, 1), dtype),) * 2
    out = (jax.ShapeDtypeStruct((3, N), dtype), jax.ShapeDtypeStruct((3, N), dtype),
           jax.ShapeDtypeStruct((B,), dtype), jax.ShapeDtypeStruct((B,), jnp.int32),
           jax.ShapeDtypeStruct((C, 3) if spec.history else (1, 3), dtype))
    attrs = {k: np.int64(v) for k, v in laws.codes(spec).items()}
    attrs.update(has_body=np.int64(g.body is not None), n_copies=np.int64(B), n_materials=np.int64(spec.n_materials))
    call = jax.ffi.ffi_call(target, out, vmap_method="sequential")
    u32 = lambda a: a.astype(jnp.uint32)
    return call(pos, vel, omega, g.active.astype(jnp.bool_), g.material.astype(jnp.int32), body, u32(ps.i), u32(ps.j),
                ps.Ri, ps.Rj, ps.sigma, ps.sqrt_R_eff, ps.m_eff, tab, dt, h, vh, wh, **attrs)

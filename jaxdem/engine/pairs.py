"""The grain-grain contact pass over the half list (thesis Secs. 3.4.1-3.4.2).

Each contact of the half list (:class:`jaxdem.engine.neighbors.Pairs`, i < j) is evaluated
once; F_ij goes to i and -F_ij to j.  The pass works component-first: a vector over
contacts of shape S is an array (3, *S), so the innermost axis is the contact axis and a
scalar field of shape S broadcasts against it with no added axis.  pos, vel and omega
enter as (3, N) (``x.T``), and the passes return (3, N) forces and torques.

What the pass reads of a slot that changes only with the list (the grains, their radii,
R_eff, sqrt(R_eff), m_eff) is computed at each rebuild and carried with the list
(:class:`PairStatic`, :func:`with_static`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from jaxdem.engine import neighbors as nb
from jaxdem.engine.contact.geometry import BatchConstants, Constants, Contact, cross, dot, take
from jaxdem.engine.contact.table import NORMAL, TANGENTIAL, normal_forces, touch_mask
from jaxdem.engine.guard import worst
from jaxdem.engine.kernels import build as kernel_build
from jaxdem.engine.kernels import pair_kernel
from jaxdem.engine.spec import Params, SceneSpec
from jaxdem.engine.state import State

# the worst overlap of a pass: (largest xi / (2 min(R_i, R_j)), its grain); per copy (B,) for a batch
Worst = tuple[Float[Array, " *B"], Int[Array, " *B"]]


def pair_list(spec: SceneSpec, st: State) -> nb.Pairs:
    """The half list the pair pass runs over: static in all-pairs mode, else the state's."""
    if spec.resolved_neighbor == "all_pairs":
        return nb.all_pairs(spec.n)
    assert st.pairs is not None, "a cell-list scene needs its half list: run step.prepare first"
    return st.pairs


class Grains(NamedTuple):
    """The per-grain fields the pair pass reads (one scene, or a batch flattened)."""

    radius: Any
    mass: Any
    active: Any
    material: Any
    body: Any = None  # (N,) each sphere's clump (spec.n_bodies > 0): spheres of one clump never touch

    @classmethod
    def of(cls, st):
        return cls(st.radius, st.mass, st.active, st.material, None if st.bodies is None else st.bodies.of)


class PairStatic(NamedTuple):
    """What the pair pass reads of a half-list slot that changes only when the list does:
    the grains (padding clamped to 0), their radii, R_eff and m_eff.  Computed at each
    rebuild and carried with the list (:func:`with_static`), so the step does not gather
    and divide them anew."""

    i: Any
    j: Any
    Ri: Any
    Rj: Any
    sigma: Any
    R_eff: Any
    sqrt_R_eff: Any
    m_eff: Any

    @classmethod
    def of(cls, pairs, radius, mass, N):
        # padding clamped to grain N-1, which keeps a sorted i sorted; its forces are
        # masked to zero, so the scatters need no bounds check
        # unsigned indices: jnp indexing then adds no negative-index wrap to each gather
        # and scatter of the step
        valid = pairs.i < N
        i = jnp.where(valid, pairs.i, N - 1).astype(jnp.uint32)
        j = jnp.where(valid, pairs.j, N - 1).astype(jnp.uint32)
        Ri, Rj, mi, mj = radius[i], radius[j], mass[i], mass[j]
        sigma = Ri + Rj
        R_eff = Ri * Rj / sigma
        return cls(i, j, Ri, Rj, sigma, R_eff, jnp.sqrt(R_eff), mi * mj / (mi + mj))


@jax.jit
def with_static(pairs: nb.Pairs, radius: Float[Array, " N"], mass: Float[Array, " N"]) -> nb.Pairs:
    """The half list with its :class:`PairStatic` part computed for these radii and masses."""
    return pairs._replace(static=PairStatic.of(pairs, radius, mass, radius.shape[0]))


def pair_contacts(spec: SceneSpec, consts: Callable[..., Constants], g: Grains, pos: Float[Array, "3 N"],
                  vel: Float[Array, "3 N"], pairs: nb.Pairs, N: int, dt: Float[Array, " *C"] | None = None
                  ) -> tuple[Contact, Constants, PairStatic, Float[Array, "3 C"], Float[Array, "3 C"]]:
    """Contacts over a half list (C,) of N grains; pos, vel component-first (3, N).
    ``consts(mat_i, mat_j, R_eff, sqrt_R_eff)`` gives the pair constants.  With
    ``spec.touch_onset`` (and ``dt``) the contacts include the pairs whose step window
    reaches a touch (:func:`jaxdem.engine.contact.table.touch_mask`).  Returns (contact,
    constants, static part, r_ij, v_ij)."""
    ps = pairs.static if pairs.static is not None else PairStatic.of(pairs, g.radius, g.mass, N)
    i, j, sigma, R_eff, m_eff = ps.i, ps.j, ps.sigma, ps.R_eff, ps.m_eff
    dr = take(pos, i) - take(pos, j)  # r_ij = r_i - r_j, (3, C)
    r2 = dot(dr, dr)
    vij = take(vel, i) - take(vel, j)
    # a padding slot is the pair (N-1, N-1): r2 = 0 masks it
    mask = g.active[i] & g.active[j] & (r2 > 0)
    if g.body is not None:
        mask = mask & (g.body[i] != g.body[j])
    touch = spec.touch_onset and dt is not None
    if not touch:
        rng = sigma * NORMAL[spec.normal].range_factor
        mask = mask & (r2 < rng * rng)
    r = jnp.sqrt(jnp.where(mask, r2, 1.0))
    n = jnp.where(mask, dr / r, 0.0)
    vn = dot(vij, n)
    c = Contact(xi=sigma - r, r=r, sigma=sigma, R_eff=R_eff, m_eff=m_eff, n=n, vn=vn, mask=mask)
    if touch and dt is not None:  # n and vn stay unmasked by it: every use of them off the mask is masked downstream
        c = c._replace(mask=touch_mask(c, dt))
    k = consts(g.material[i], g.material[j], R_eff, ps.sqrt_R_eff)
    return c, k, ps, dr, vij


def _scatter_pairs(ps, on_i, on_j, N, i_sorted):
    """Sum per-pair values (3, C) onto their grains, (3, N): on_i to i, on_j to j.  ps is
    the :class:`PairStatic` (padding clamped in range, its values zero)."""
    out = jnp.zeros(on_i.shape[:-1] + (N,), on_i.dtype)
    out = out.at[..., ps.i].add(on_i, mode="drop", indices_are_sorted=i_sorted)
    return out.at[..., ps.j].add(on_j, mode="drop")


def pair_pass(spec: SceneSpec, params: Params, st: State, pos: Float[Array, "3 N"], vel: Float[Array, "3 N"],
              omega: Float[Array, "3 N"], pairs: nb.Pairs, hist: Float[Array, "C 3"] | None
              ) -> tuple[Float[Array, "3 N"], Float[Array, "3 N"] | None, Float[Array, "C 3"] | None, Worst]:
    """Forces and torques from grain-grain contacts over the half list: each contact is
    evaluated once, F_ij goes to i and -F_ij to j.

    pos, vel, omega are component-first (3, N); hist is stored (C, 3).  Returns
    (force (3,N), torque (3,N) or None, history, worst overlap), the worst overlap being
    (largest xi / (2 min(R_i, R_j)), its grain)."""
    half = (st.vel.T, st.omega.T) if _spring_at_half_step(spec) else None
    if kernel_build.as_kernel(spec, "pairs"):
        g = Grains.of(st)
        ps = pairs.static if pairs.static is not None else PairStatic.of(pairs, g.radius, g.mass, spec.n)
        F, T, top, pick, h = _fused((spec, 1, False), (params, g, pos, vel, omega, ps, hist, half))
        return F, (T if spec.friction else None), (h if spec.history else hist), (top[0], pick[0])
    consts = functools.partial(Constants, params)
    F, T, hist, rel = _pair_forces(spec, consts, params.dt, Grains.of(st), pos, vel, omega, pairs, hist, spec.n, True,
                                   half)
    return F, T, hist, worst(rel, pairs.i)


def batched_pair_pass(spec: SceneSpec, params_b: Params, st_b: State, pos_b: Float[Array, "B N 3"],
                      vel_b: Float[Array, "B N 3"], omega_b: Float[Array, "B N 3"]
                      ) -> tuple[Float[Array, "B N 3"], Float[Array, "B N 3"] | None, Float[Array, "B C 3"] | None, Worst]:
    """The pair pass of a batch (leading axis B) run as ONE half list over B N grains.

    Under ``vmap`` the pair gathers and scatters become batched gathers and scatters;
    with the copies flattened they are plain ones (a 10-copy sweep on one CPU core: 0.75x
    the sequential runs' speed vmapped, 0.85x flattened; docs/benchmarks.md).  Pair c of copy b reads its constants
    from ``params_b[b]``.  Inputs (B, N, 3); returns (force (B,N,3), torque (B,N,3) or
    None, history (B,C,3) or None, worst overlap per copy ((B,), (B,)))."""
    B, N = st_b.pos.shape[:2]
    pairs = st_b.pairs if spec.resolved_neighbor != "all_pairs" else None
    if pairs is None:
        p1 = nb.all_pairs(N)
        pairs = nb.Pairs(*(jnp.broadcast_to(x, (B,) + x.shape) for x in p1[:3]))
    C = pairs.i.shape[1]
    off = (jnp.arange(B, dtype=jnp.int32) * N)[:, None]
    flat = nb.Pairs(jnp.where(pairs.i < N, pairs.i + off, B * N).reshape(-1),
                    jnp.where(pairs.j < N, pairs.j + off, B * N).reshape(-1), None)
    if pairs.static is not None:  # each copy's static part, shifted to the flat numbering
        ps = pairs.static
        uoff = off.astype(ps.i.dtype)
        flat = flat._replace(static=PairStatic(*((a + uoff).reshape(-1) if k < 2 else a.reshape(-1)
                                                  for k, a in enumerate(ps))))
    g = Grains(*(None if a is None else a.reshape(-1) for a in Grains.of(st_b)))
    to_t = lambda x: x.reshape(B * N, 3).T
    back = lambda x: x.T.reshape(B, N, 3)
    hist = None if st_b.history is None else st_b.history.reshape(B * C, 3)
    half = (to_t(st_b.vel), to_t(st_b.omega)) if _spring_at_half_step(spec) else None
    if kernel_build.as_kernel(spec, "pairs"):
        ps = flat.static if flat.static is not None else PairStatic.of(flat, g.radius, g.mass, B * N)
        F, T, top, pick, h = _fused((spec, B, True), (params_b, g, to_t(pos_b), to_t(vel_b), to_t(omega_b), ps, hist, half))
        return (back(F), (back(T) if spec.friction else None), (h.reshape(B, C, 3) if spec.history else st_b.history),
                (top, pick))
    copy = jnp.repeat(jnp.arange(B, dtype=jnp.int32), C)
    consts = lambda mi, mj, R, sR: BatchConstants(params_b, mi, mj, R, copy, sR)
    dt = params_b.dt[copy]
    F, T, hist, rel = _pair_forces(spec, consts, dt, g, to_t(pos_b), to_t(vel_b), to_t(omega_b), flat, hist,
                                   B * N, False, half)
    return (back(F), None if T is None else back(T), None if hist is None else hist.reshape(B, C, 3),
            worst(rel.reshape(B, C), pairs.i))


def _spring_at_half_step(spec):
    """With ``onset = "touch"`` a history spring (eq. 3.18) grows by the relative
    tangential displacement of the step, dt v_t(t - dt/2), from the half-step
    velocities the drift used (the state's ``vel``, ``omega`` in the force pass):
    dt v_t(t) (the right end of the step, as with ``"step"``) is a first-order
    quadrature of int v_t dt."""
    return spec.history and spec.touch_onset


def _tangential_velocity(vij, vn, n, omega, i, j, Ri, Rj, sigma, dr):
    """eq. 3.16: v_t = v_ij - (n.v_ij) n - ((s_i w_i + s_j w_j)/(s_i + s_j)) x r_ij"""
    w_avg = (Ri * take(omega, i) + Rj * take(omega, j)) / sigma
    return vij - vn * n - cross(w_avg, dr)


def _pair_forces(spec, consts, dt, g, pos, vel, omega, pairs, hist, N, i_sorted, half=None):
    c, k, ps, dr, vij = pair_contacts(spec, consts, g, pos, vel, pairs, N, dt)
    i, j, Ri, Rj = ps.i, ps.j, ps.Ri, ps.Rj
    with jax.named_scope("pair_normal"):
        fn, onset = normal_forces(spec, c, k, dt)
        f = fn * c.n
    x = None
    if spec.friction:
        with jax.named_scope("pair_tangential"):
            v_t = _tangential_velocity(vij, c.vn, c.n, omega, i, j, Ri, Rj, c.sigma, dr)
            h = None if hist is None else hist.T
            kw = {} if onset is None else {"onset": onset}
            if half is not None:  # the spring's increment from the half-step velocities
                vh = take(half[0], i) - take(half[0], j)
                kw["v_inc"] = _tangential_velocity(vh, dot(vh, c.n), c.n, half[1], i, j, Ri, Rj, c.sigma, dr)
            f_t, h = TANGENTIAL[spec.tangential].force(v_t, fn, c.n, k, c.mask, h, dt, **kw)
            hist = None if h is None else h.T
            f = f + f_t
            # the contact point is -(R_i/sigma) r_ij from i and +(R_j/sigma) r_ij from j;
            # with -F_t on j both torques are -R (r_ij x F_t)/sigma
            x = cross(dr, f_t) / c.sigma
    with jax.named_scope("pair_scatter"):
        force = _scatter_pairs(ps, f, -f, N, i_sorted)
        torque = None if x is None else _scatter_pairs(ps, -Ri * x, -Rj * x, N, i_sorted)
    rel = jnp.where(c.mask, c.xi / (2.0 * jnp.minimum(Ri, Rj)), 0.0)
    return force, torque, hist, rel


# -- the fused pass (spec.kernel = "fused"): forward by the kernel, derivatives by the XLA pass

@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _fused(key, args):
    """(force (3,N), torque (3,N), worst overlap (B,), its grain (B,), history) by the fused
    kernel (:mod:`jaxdem.engine.kernels.pair_kernel`).  key = (spec, B, batched); args =
    (params, grains, pos, vel, omega, pair static part, history or None, half-step (vel,
    omega) or None), pos, vel, omega (3, N)."""
    spec, B, batched = key
    params, g, pos, vel, omega, ps, hist, half = args
    return pair_kernel.pair_pass(spec, params, g, pos, vel, omega, ps, hist, half, B, batched)


def _fused_reference(key, args):
    """:func:`_fused` by the XLA pass (the worst overlap's grain left out: it has no
    derivative).  Its jvp is the fused pass's: linear in the tangents, so reverse mode
    transposes it."""
    spec, B, batched = key
    params, g, pos, vel, omega, ps, hist, half = args
    N = pos.shape[1]
    pairs = nb.Pairs(ps.i, ps.j, None, ps)
    if batched:
        copy = jnp.repeat(jnp.arange(B, dtype=jnp.int32), ps.i.shape[0] // B)
        consts = lambda mi, mj, R, sR: BatchConstants(params, mi, mj, R, copy, sR)
        dt = params.dt[copy]
    else:
        consts, dt = functools.partial(Constants, params), params.dt
    F, T, h, rel = _pair_forces(spec, consts, dt, g, pos, vel, omega, pairs, hist, N, not batched, half)
    top = jnp.max(rel.reshape(B, -1), axis=-1)
    return (F, jnp.zeros_like(F) if T is None else T, top, jnp.zeros((B,), jnp.int32),
            h if spec.history else jnp.zeros((1, 3), F.dtype))


@_fused.defjvp
def _fused_jvp(key, primals, tangents):
    out = _fused(key, *primals)
    _, t_out = jax.jvp(functools.partial(_fused_reference, key), primals, tangents)
    return out, t_out


def fused_agreement(spec, params, st, repeats: int = 5) -> dict:
    """The fused pair pass of the default backend against the XLA pass at the state ``st``
    (a scene with a pair list): the largest differences of force and torque relative to
    the largest of the XLA pass's, whether the worst overlaps agree, and each pass's time
    per call (seconds, the best of ``repeats`` after a compiling call).  The check a new
    platform's kernel must pass before it is trusted (experiments/bench/gpu_bench.py runs
    it first)."""
    from jaxdem.engine.kernels.agreement import rel_diff as rel
    from jaxdem.engine.kernels.agreement import run_both

    g = Grains.of(st)
    pairs = pair_list(spec, st)
    ps = pairs.static if pairs.static is not None else PairStatic.of(pairs, g.radius, g.mass, spec.n)
    hist = st.history if spec.history else None
    half = (st.vel.T, st.omega.T) if spec.history and spec.touch_onset else None
    args = (params, g, st.pos.T, st.vel.T, st.omega.T, ps, hist, half)
    out, times = run_both(lambda a: _fused((spec, 1, False), a), lambda a: _fused_reference((spec, 1, False), a), args,
                          repeats)
    (F, T, top, _, _), (Fx, Tx, topx, _, _) = out["fused"], out["xla"]
    return {"backend": jax.default_backend(), "dtype": str(st.pos.dtype), "slots": int(ps.i.shape[0]),
            "force_rel_diff": rel(F, Fx), "torque_rel_diff": rel(T, Tx) if spec.rotation else 0.0,
            "worst_overlap_rel_diff": rel(top, topx), "fused_s": times["fused"], "xla_s": times["xla"]}

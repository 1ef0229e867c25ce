"""Open ends for rigid clumps (``spec.n_bodies`` > 0): whole bodies leave and come back.

The same rules as for spheres (:mod:`jaxdem.engine.exits`), with the body as the unit:

1. a clump whose centre of mass is past an end is counted (up / down, and per species: a
   body's species is its spheres' material) and masked out with all its spheres; it waits
   where it left, at rest, feeling no force;
2. up to ``max_insert`` waiting clumps (lowest body index first) are re-inserted: each
   draws ``n_candidates`` centres in the lab-frame insertion block, each with its own
   orientation uniform on the rotation group (a normalised 4-D Gaussian quaternion), and
   takes the first candidate whose every sphere overlaps no active sphere and no wall;
   clumps placed earlier in the same step are obstacles;
3. a re-inserted clump is at rest in the lab frame (velocity -x_drive'(t) in the driven
   frame, no spin), as a sphere is.

The centres are drawn from the same random numbers as the spheres' (the orientations from
a stream folded off them), so a scene of one-sphere clumps inserts where the sphere scene
does.  Bodies are conserved: active + waiting = B at every step, and
exits_up + exits_down = inserted + waiting for a start with every body active.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax import lax

from jaxdem.engine import rigid
from jaxdem.engine import walls as wl
from jaxdem.engine.clump_step import body_active
from jaxdem.engine.contact.table import NORMAL
from jaxdem.engine.frame import body_acceleration, lab_shift
from jaxdem.engine.pairs import pair_list
from jaxdem.engine.state import Flow, State, book_insertions, replace


def count_exits(spec, st: State) -> State:
    """Mask out and count the clumps whose centre of mass crossed an end."""
    ex, b = spec.exits, st.bodies
    assert b is not None
    on = body_active(st)
    x = b.pos[:, ex.axis]
    down, up = on & (x < ex.lo), on & (x > ex.hi)
    gone_b = up | down
    gone = gone_b[b.of]
    f = st.flow
    per = f.species
    if per is not None:
        S = spec.n_species
        kind = st.material[b.members[:, 0]]
        add = lambda m: jnp.zeros(S, jnp.int32).at[kind].add(m.astype(jnp.int32), mode="drop")  # noqa: E731
        per = per + jnp.stack([add(up), add(down), jnp.zeros(S, jnp.int32)], axis=1)
    flow = Flow(up=f.up + jnp.sum(up, dtype=jnp.int32), down=f.down + jnp.sum(down, dtype=jnp.int32),
                inserted=f.inserted, species=per)
    z, zb = jnp.zeros_like(st.vel), jnp.zeros_like(b.vel)
    keep = lambda a, m, zz: jnp.where(m[:, None], zz, a)  # noqa: E731
    bodies = dataclasses.replace(b, vel=keep(b.vel, gone_b, zb), L=keep(b.L, gone_b, zb), force=keep(b.force, gone_b, zb),
                                 torque=keep(b.torque, gone_b, zb))
    return replace(st, active=st.active & ~gone, vel=keep(st.vel, gone, z), omega=keep(st.omega, gone, z),
                   force=keep(st.force, gone, z), torque=keep(st.torque, gone, z), flow=flow, bodies=bodies)


def random_quaternions(key, shape, dtype):
    """Unit quaternions uniform on the rotation group (normalised 4-D Gaussians)."""
    g = jax.random.normal(key, (*shape, 4), dtype=dtype)
    return g / jnp.linalg.norm(g, axis=-1, keepdims=True)


def _free(spec, params, st, cand, R, real):
    """Which candidate placements (K, M, 3) of a clump's M spheres (radii R (M,), ``real``:
    the spheres that exist, the rest padding) overlap no active sphere and no wall: (K,)."""
    rf = NORMAL[spec.normal].range_factor
    d2 = jnp.sum((cand[:, :, None, :] - st.pos[None, None, :, :]) ** 2, axis=-1)  # (K, M, N)
    reach = (R[:, None] + st.radius[None, :]) * rf
    ok = ~st.active[None, None, :] | (d2 >= reach * reach) | ~real[None, :, None]
    ok = jnp.all(ok, axis=(1, 2))
    K, M = cand.shape[:2]
    for ws, wp in zip(spec.walls, params.walls):
        shift, _ = wl.offset(ws, wp, st.t)
        _, _, d = wl.foot_point(ws, wp, cand.reshape(K * M, 3), shift)
        ok = ok & jnp.all((d.reshape(K, M) >= R[None, :] * rf) | ~real[None, :], axis=1)
    return ok


def insert(spec, params, st: State) -> State:
    """Re-insert up to ``max_insert`` waiting clumps (see module docstring)."""
    ex, b = spec.exits, st.bodies
    assert b is not None
    N, B, K, S = spec.n, spec.n_bodies, ex.n_candidates, ex.max_insert
    dtype = st.pos.dtype
    key, sub = jax.random.split(st.key)
    slots = jnp.nonzero(~body_active(st), size=S, fill_value=B)[0]
    if ex.feed_rate is not None:
        budget = jnp.floor(ex.feed_rate * st.t + 1e-9).astype(jnp.int32) - st.flow.inserted
        slots = jnp.where(jnp.arange(S) < budget, slots, B)
    lo, hi = jnp.asarray(ex.insert_lo, dtype), jnp.asarray(ex.insert_hi, dtype)
    u = jax.random.uniform(sub, (S, K, 3), dtype=dtype)
    qs = random_quaternions(jax.random.fold_in(sub, 1), (S, K), dtype)
    shift, v_in = lab_shift(spec, params, st.t)
    cands = lo + u * (hi - lo) + shift
    a_body = body_acceleration(spec, params, st.t)

    def place_one(s, carry):
        st, placed = carry
        bo = st.bodies
        j = slots[s]
        jj = jnp.where(j < B, j, 0)
        idx = bo.members[jj]  # (M,), padded with N
        real = idx < N
        ii = jnp.where(real, idx, 0)
        R = st.radius[ii]
        sph = cands[s][:, None, :] + rigid.rotate(qs[s][:, None, :], bo.offset[ii][None, :, :])  # (K, M, 3)
        ok = _free(spec, params, st, sph, R, real)
        k = jnp.argmax(ok)
        place = (j < B) & ok[k]
        w = jnp.where(place & real, idx, N)  # the rows written; N (out of range) is dropped
        put = lambda a, v: a.at[w].set(v, mode="drop")  # noqa: E731
        zM = jnp.zeros((idx.shape[0], 3), dtype)
        v_rows = jnp.broadcast_to(v_in, zM.shape)
        st = replace(st, pos=put(st.pos, sph[k]), vel=put(st.vel, v_rows), omega=put(st.omega, zM),
                     force=put(st.force, st.mass[ii][:, None] * a_body), torque=put(st.torque, zM),
                     active=st.active.at[w].set(True, mode="drop"))
        wb = jnp.where(place, jj, B)
        putb = lambda a, v: a.at[wb].set(v, mode="drop")  # noqa: E731
        z3 = jnp.zeros(3, dtype)
        bo = dataclasses.replace(bo, pos=putb(bo.pos, cands[s, k]), vel=putb(bo.vel, v_in), q=putb(bo.q, qs[s, k]),
                                 L=putb(bo.L, z3), force=putb(bo.force, bo.mass[jj] * a_body), torque=putb(bo.torque, z3))
        st = replace(st, bodies=bo)
        if st.history is not None:  # a clump can leave and come back within one step: clear its springs
            pl = pair_list(spec, st)
            mine = jnp.zeros(N + 1, bool).at[w].set(True, mode="drop")
            hit = mine[jnp.minimum(pl.i, N)] | mine[jnp.minimum(pl.j, N)]
            st = replace(st, history=jnp.where(hit[:, None], 0.0, st.history))
        if st.wall_history is not None:
            st = replace(st, wall_history=st.wall_history.at[w].set(0.0, mode="drop"))
        if spec.n_species > 1:
            placed = placed.at[st.material[ii[0]]].add(place.astype(jnp.int32))
        else:
            placed = placed + place.astype(jnp.int32)
        return st, placed

    zero = jnp.zeros(spec.n_species, jnp.int32) if spec.n_species > 1 else jnp.asarray(0, jnp.int32)
    st, placed = lax.fori_loop(0, S, place_one, (st, zero))
    key = jnp.where(jnp.any(slots < B), key, st.key)

    return book_insertions(st, key, placed)

"""The grain-wall contact pass: each wall acts as a virtual grain at the foot point
(thesis Fig. 3.7), with the same normal, damping and tangential laws as a pair.

Component-first like the pair pass (:mod:`jaxdem.pairs`): pos, vel, omega enter (3, N).
A static wall with a near-wall list (:mod:`jaxdem.wall_lists`) is evaluated for its
listed grains only."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import walls as wl
from .contact.geometry import Constants, Contact, cross, dot, take
from .contact.table import NORMAL, TANGENTIAL, normal_forces, touch_mask
from .guard import merge_worst, worst


def wall_contact(spec, params, st, k_wall, pos, vel, t, g=None):
    """Contacts of every grain with one wall; pos, vel component-first (3, N).  With
    ``g`` (K,), the grains g only: pos and vel are then theirs, (3, K).  Returns
    (contact, constants, distance to the foot point, velocity relative to the wall).

    One wall at a time: computing the geometry of all walls as one batch was measured
    1.6x slower (XLA:CPU recomputed the batched geometry in each consumer fusion)."""
    wspec = spec.walls[k_wall]
    wp = params.walls[k_wall]
    shift, vw = wl.offset(wspec, wp, t)
    _, n, d = wl.foot_point_t(wspec, wp, pos, shift)
    sub = (lambda a: a) if g is None else (lambda a: a[g])
    R = sub(st.radius)
    r = jnp.where(d > 1e-6 * R, d, 1e-6 * R)
    v_rel = vel - vw[:, None]
    vn = dot(v_rel, n)
    mask = sub(st.active)
    if not spec.touch_onset:
        mask = mask & (d < R * NORMAL[spec.normal].range_factor)
    c = Contact(xi=R - d, r=r, sigma=R, R_eff=R, m_eff=sub(st.mass), n=n, vn=vn, mask=mask)
    if spec.touch_onset:  # the grains whose step window reaches the wall (contact.table.touch_mask)
        c = c._replace(mask=touch_mask(c, params.dt))
    k = Constants(params, sub(st.material), wspec.material, R)
    return c, k, d, v_rel


def wall_pass(spec, params, st, pos, vel, omega, t, whist):
    """Forces and torques from all walls (a virtual grain at the foot point, Fig. 3.7).

    pos, vel, omega are component-first (3, N); whist is stored (N, W, 3).  Returns
    (force (3,N), torque (3,N) or None, wall history, force on each wall (W,3), worst
    overlap (largest xi / (2R), its grain))."""
    N = pos.shape[1]
    F = jnp.zeros_like(pos)
    T = jnp.zeros_like(pos) if spec.friction else None
    on_wall = []
    rel = jnp.zeros(N, pos.dtype)
    worst_listed = (jnp.zeros((), pos.dtype), jnp.zeros((), jnp.int32))
    new_hist = []
    lists = None if st.wall_lists is None else st.wall_lists.idx
    for kw in range(len(spec.walls)):
        with jax.named_scope(f"wall_{kw}"):
            idx = None if lists is None else lists[kw]
            listed = idx is not None and idx.shape[0] < N
            if listed:  # the grains near the wall only (padding: grain N-1, masked out)
                ok = idx < N
                g = jnp.where(ok, idx, N - 1).astype(jnp.uint32)
                x, v, w = take(pos, g), take(vel, g), take(omega, g)
                c, k, d, v_rel = wall_contact(spec, params, st, kw, x, v, t, g)
                c = c._replace(mask=c.mask & ok)
                put = lambda a, g=g: jnp.zeros((a.shape[0], N), a.dtype).at[:, g].add(a)
            else:
                w = omega
                c, k, d, v_rel = wall_contact(spec, params, st, kw, pos, vel, t)
                put = lambda a: a
            fn, onset = normal_forces(spec, c, k, params.dt)
            f = fn * c.n
            if spec.friction:
                lever = d * c.n  # x - foot
                v_t = v_rel - c.vn * c.n - cross(w, lever)
                h = whist[:, kw, :].T if spec.history else None
                extra = {} if onset is None else {"onset": onset}
                if spec.history and spec.touch_onset:  # the spring's increment at the half step (pairs.py)
                    vh, wh = st.vel.T, st.omega.T
                    if listed:
                        vh, wh = take(vh, g), take(wh, g)
                    _, vw_k = wl.offset(spec.walls[kw], params.walls[kw], t - 0.5 * params.dt)
                    vr = vh - vw_k[:, None]
                    extra["v_inc"] = vr - dot(vr, c.n) * c.n - cross(wh, lever)
                f_t, h = TANGENTIAL[spec.tangential].force(v_t, fn, c.n, k, c.mask, h, params.dt, **extra)
                if spec.history:
                    new_hist.append(h.T)
                f = f + f_t
                T = T - put(cross(lever, f_t))
            F = F + put(f)
            on_wall.append(-jnp.sum(f, axis=1))
            r_k = jnp.where(c.mask, c.xi / (2.0 * c.sigma), 0.0)
            if listed:
                worst_listed = merge_worst(worst_listed, worst(r_k, g))
            else:
                rel = jnp.maximum(rel, r_k)
    if spec.history:
        whist = jnp.stack(new_hist, axis=1)
    return F, T, whist, jnp.stack(on_wall), merge_worst(worst(rel, jnp.arange(N)), worst_listed)

"""Forces and velocity Verlet (thesis eqs. 3.27-3.28) for a pure, jittable step.

One step, for translation and rotation alike:

1. half kick and drift:  v' = v + dt/2 F/m,  x(t+dt) = x + dt v'          (3.27)
2. neighbour list: rebuilt only if a grain moved more than skin/2
3. forces at t+dt.  Velocity-dependent forces (damping, friction) use the predicted
   velocity v* = v' + dt/2 F(t)/m = v(t+dt) + O(dt^2) (v' alone lags by dt/2).  For
   laws that vanish at first touch (Tsuji, Brilliantov) the restitution error is then
   second order; a linear dashpot jumps from 0 to gamma m v0 at first touch, and a
   fixed step misplaces that impulse by up to dt/2, so its restitution error is first
   order in dt and depends on the touch phase (3e-3 at 100 steps per contact,
   measured in tests/test_validation_restitution.py; resolve contacts finely).
4. second half kick: v(t+dt) = v' + dt/2 F(t+dt)/m                          (3.28)

Everything a scene does not need is dropped at trace time by Python ``if`` on the
static spec: a frictionless scene has no tangential force, no torque and no rotation;
a scene without walls has no wall pass; a one-grain scene has no pair pass; laws
without history carry none.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax

from . import exits as ex
from . import neighbors as nb
from . import walls as wl
from .contact.geometry import Constants, Contact
from .contact.table import DAMPING, NORMAL, TANGENTIAL
from .state import ERR_DOMAIN, ERR_NONE, ERR_NONFINITE, ERR_OVERLAP, Guard, inertia, replace


# ----------------------------------------------------------------------------------
# contact passes
# ----------------------------------------------------------------------------------


def _normal_force(spec, c, k):
    law = NORMAL[spec.normal]
    fn = law.force(c, k) + DAMPING[spec.damping](c, k)
    if spec.clamp_normal:
        fn = jnp.maximum(fn, 0.0)
    return jnp.where(c.mask, fn, 0.0)


def pair_idx(spec, st):
    if spec.resolved_neighbor == "all_pairs":
        return nb.all_pairs_idx(spec.n)
    return st.nbrs.idx


def _pair_contacts(spec, params, st, pos, vel, idx):
    N = spec.n
    valid = idx < N
    j = jnp.where(valid, idx, 0)
    dr = pos[:, None, :] - pos[j]  # r_ij = r_i - r_j
    r2 = jnp.sum(dr * dr, axis=-1)
    Ri = st.radius[:, None]
    Rj = st.radius[j]
    sigma = Ri + Rj
    rng = sigma * NORMAL[spec.normal].range_factor
    mask = valid & st.active[:, None] & st.active[j] & (r2 < rng * rng) & (r2 > 0)
    r = jnp.sqrt(jnp.where(mask, r2, 1.0))
    n = jnp.where(mask[..., None], dr / r[..., None], 0.0)
    R_eff = Ri * Rj / sigma
    mi = st.mass[:, None]
    mj = st.mass[j]
    m_eff = mi * mj / (mi + mj)
    vij = vel[:, None, :] - vel[j]
    vn = jnp.sum(vij * n, axis=-1)
    c = Contact(xi=sigma - r, r=r, sigma=sigma, R_eff=R_eff, m_eff=m_eff, n=n, vn=vn, mask=mask)
    k = Constants(params, st.material[:, None], st.material[j], R_eff)
    return c, k, j, dr, vij


def pair_pass(spec, params, st, pos, vel, omega, idx, hist):
    """Forces and torques from grain-grain contacts over a Dense neighbour list.

    Returns (force (N,3), torque (N,3) or None, history, max relative overlap (N,))."""
    c, k, j, dr, vij = _pair_contacts(spec, params, st, pos, vel, idx)
    with jax.named_scope("pair_normal"):
        fn = _normal_force(spec, c, k)
        f = fn[..., None] * c.n
    torque = None
    if spec.friction:
        with jax.named_scope("pair_tangential"):
            Ri = st.radius[:, None]
            Rj = st.radius[j]
            # eq. 3.16: v_t = v_ij - (n.v_ij) n - ((s_i w_i + s_j w_j)/(s_i + s_j)) x r_ij
            w_avg = (Ri[..., None] * omega[:, None, :] + Rj[..., None] * omega[j]) / c.sigma[..., None]
            v_t = vij - c.vn[..., None] * c.n - jnp.cross(w_avg, dr)
            f_t, hist = TANGENTIAL[spec.tangential].force(v_t, fn, c.n, k, c.mask, hist, params.dt)
            f = f + f_t
            # lever arm from the centre of i to the contact point: -(R_i/(R_i+R_j)) r_ij
            arm = -(Ri / c.sigma)[..., None] * dr
            torque = jnp.sum(jnp.cross(arm, f_t), axis=1)
    rel = jnp.where(c.mask, c.xi / (2.0 * jnp.minimum(st.radius[:, None], st.radius[j])), 0.0)
    return jnp.sum(f, axis=1), torque, hist, jnp.max(rel, axis=1, initial=0.0)


def _wall_contact(spec, params, st, k_wall, pos, vel, t):
    wspec = spec.walls[k_wall]
    wp = params.walls[k_wall]
    shift, vw = wl.offset(wspec, wp, t)
    foot, n, d = wl.foot_point(wspec, wp, pos, shift)
    R = st.radius
    rng = R * NORMAL[spec.normal].range_factor
    mask = st.active & (d < rng)
    r = jnp.where(d > 1e-6 * R, d, 1e-6 * R)
    v_rel = vel - vw
    vn = jnp.sum(v_rel * n, axis=-1)
    c = Contact(xi=R - d, r=r, sigma=R, R_eff=R, m_eff=st.mass, n=n, vn=vn, mask=mask)
    k = Constants(params, st.material, wspec.material, R)
    return c, k, d, v_rel


def wall_pass(spec, params, st, pos, vel, omega, t, whist):
    """Forces and torques from all walls (a virtual grain at the foot point, Fig. 3.7).

    Returns (force (N,3), torque (N,3) or None, wall history, force on each wall (W,3),
    max relative overlap (N,))."""
    F = jnp.zeros_like(pos)
    T = jnp.zeros_like(pos) if spec.friction else None
    on_wall = []
    rel = jnp.zeros(pos.shape[0], pos.dtype)
    new_hist = []
    for kw in range(len(spec.walls)):
        with jax.named_scope(f"wall_{kw}"):
            c, k, d, v_rel = _wall_contact(spec, params, st, kw, pos, vel, t)
            fn = _normal_force(spec, c, k)
            f = fn[:, None] * c.n
            if spec.friction:
                lever = d[:, None] * c.n  # x - foot
                v_t = v_rel - c.vn[:, None] * c.n - jnp.cross(omega, lever)
                h = whist[:, kw, :] if spec.history else None
                f_t, h = TANGENTIAL[spec.tangential].force(v_t, fn, c.n, k, c.mask, h, params.dt)
                if spec.history:
                    new_hist.append(h)
                f = f + f_t
                T = T + jnp.cross(-lever, f_t)
            F = F + f
            on_wall.append(-jnp.sum(f, axis=0))
            rel = jnp.maximum(rel, jnp.where(c.mask, c.xi / (2.0 * st.radius), 0.0))
    if spec.history:
        whist = jnp.stack(new_hist, axis=1)
    return F, T, whist, jnp.stack(on_wall), rel


def body_acceleration(spec, params, t):
    """Uniform acceleration: gravity, plus -x_drive''(t) in the driven frame."""
    a = params.gravity
    if spec.frame == "drive":
        a = a - params.drive.acceleration(t)
    return a


def forces(spec, params, st, pos, vel, omega, t):
    """All forces and torques at (pos, vel, omega, t).

    Returns (force, torque, history, wall_history, wall_force, max_rel_overlap)."""
    F = st.mass[:, None] * body_acceleration(spec, params, t)[None, :]
    T = jnp.zeros_like(pos) if spec.friction else None
    hist, whist, wforce = st.history, st.wall_history, st.wall_force
    rel = jnp.zeros(pos.shape[0], pos.dtype)
    if spec.has_pairs:
        with jax.named_scope("pairs"):
            fp, tp, hist, rp = pair_pass(spec, params, st, pos, vel, omega, pair_idx(spec, st), hist)
        F = F + fp
        if spec.friction:
            T = T + tp
        rel = jnp.maximum(rel, rp)
    if spec.walls:
        with jax.named_scope("walls"):
            fw, tw, whist, wforce, rw = wall_pass(spec, params, st, pos, vel, omega, t, whist)
        F = F + fw
        if spec.friction:
            T = T + tw
        rel = jnp.maximum(rel, rw)
    act = st.active[:, None]
    F = jnp.where(act, F, 0.0)
    if spec.friction:
        T = jnp.where(act, T, 0.0)
    return F, T, hist, whist, wforce, rel


# ----------------------------------------------------------------------------------
# the step, in stages (so a batch can make one neighbour decision between them)
# ----------------------------------------------------------------------------------


@functools.lru_cache(maxsize=128)
def layout(spec):
    return nb.Layout(spec, spec.max_radius)


def predict(spec, params, st):
    """Half kick and drift (3.27).  Leaves the half-step velocity in ``vel``."""
    with jax.named_scope("predict"):
        dt = params.dt
        act = st.active[:, None]
        v_half = st.vel + 0.5 * dt * st.force / st.mass[:, None]
        pos = jnp.where(act, st.pos + dt * v_half, st.pos)
        st = replace(st, pos=pos, vel=jnp.where(act, v_half, st.vel), t=st.t + dt)
        if spec.rotation:
            w_half = st.omega + 0.5 * dt * st.torque / inertia(st)[:, None]
            st = replace(st, omega=jnp.where(act, w_half, st.omega))
    return st


def uses_cell_list(spec):
    return spec.has_pairs and spec.resolved_neighbor == "cell"


def needs_rebuild(spec, st):
    return nb.needs_rebuild(layout(spec), st.pos, st.active, st.nbrs)


def rebuild(spec, st):
    """Rebuild the neighbour list and carry the contact history over to its slots."""
    with jax.named_scope("neighbors"):
        new = nb.rebuild(layout(spec), st.pos, st.active, st.nbrs)
        hist = st.history
        if spec.history:
            hist = nb.remap_history(st.nbrs.idx, new.idx, hist)
    return replace(st, nbrs=new, history=hist)


def correct(spec, params, st):
    """Forces at t+dt and the second half kick (3.28), then the runtime guard."""
    dt = params.dt
    inv_m = 1.0 / st.mass[:, None]
    v_pred = st.vel + 0.5 * dt * st.force * inv_m
    w_pred = st.omega
    if spec.rotation:
        I = inertia(st)[:, None]
        w_pred = st.omega + 0.5 * dt * st.torque / I
    with jax.named_scope("forces"):
        F, T, hist, whist, wforce, rel = forces(spec, params, st, st.pos, v_pred, w_pred, st.t)
    with jax.named_scope("correct"):
        vel = st.vel + 0.5 * dt * F * inv_m
        st = replace(st, vel=vel, force=F, history=hist, wall_history=whist, wall_force=wforce, step=st.step + 1)
        if spec.rotation:
            st = replace(st, omega=st.omega + 0.5 * dt * T / I, torque=T)
    with jax.named_scope("guard"):
        st = replace(st, guard=_guard(spec, st, rel))
    return st


def _guard(spec, st, rel):
    g = st.guard
    act = st.active
    bad_f = ~(jnp.all(jnp.isfinite(st.pos), axis=1) & jnp.all(jnp.isfinite(st.vel), axis=1)) & act
    code = jnp.where(jnp.any(bad_f), ERR_NONFINITE, ERR_NONE)
    part = jnp.argmax(bad_f)
    val = jnp.asarray(jnp.nan, st.pos.dtype)
    axis = jnp.asarray(-1, jnp.int32)
    if spec.max_overlap is not None:
        ov = jnp.where(act, rel, 0.0)
        worst = jnp.argmax(ov)
        is_ov = (code == ERR_NONE) & (ov[worst] > spec.max_overlap)
        code = jnp.where(is_ov, ERR_OVERLAP, code)
        part = jnp.where(is_ov, worst, part)
        val = jnp.where(is_ov, ov[worst], val)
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


def step(spec, params, st):
    """One velocity-Verlet step of a single scene (pure)."""
    st = predict(spec, params, st)
    if uses_cell_list(spec):
        st = lax.cond(needs_rebuild(spec, st), lambda s: rebuild(spec, s), lambda s: s, st)
    st = correct(spec, params, st)
    if spec.exits is not None:
        with jax.named_scope("exits"):
            st = ex.exits_stage(spec, params, st)
    return st


def batched_step(spec, params, st):
    """One step of a batch of scenes (leading axis), with ONE neighbour decision.

    Under vmap a per-copy ``lax.cond`` turns into a select that rebuilds every copy
    every step; here the test is an ``any`` over the whole batch outside the vmap."""
    st = jax.vmap(predict, in_axes=(None, 0, 0))(spec, params, st)
    if uses_cell_list(spec):
        need = jnp.any(jax.vmap(needs_rebuild, in_axes=(None, 0))(spec, st))
        st = lax.cond(need, lambda s: jax.vmap(rebuild, in_axes=(None, 0))(spec, s), lambda s: s, st)
    st = jax.vmap(correct, in_axes=(None, 0, 0))(spec, params, st)
    if spec.exits is not None:
        st = ex.batched_exits_stage(spec, params, st)
    return st


# ----------------------------------------------------------------------------------
# initialisation and observables
# ----------------------------------------------------------------------------------


def prepare(spec, params, st, extra_capacity=0):
    """Host-side: allocate the neighbour list and the history, and fill the forces at t.

    Not jittable (allocation sizes buffers from the data)."""
    if uses_cell_list(spec):
        r_max = float(jnp.max(jnp.where(st.active, st.radius, 0.0)))
        if r_max > spec.max_radius * (1 + 1e-12):
            i = int(jnp.argmax(jnp.where(st.active, st.radius, 0.0)))
            raise ValueError(
                f"particle {i} has radius {r_max:.4g} > spec.max_radius = {spec.max_radius:.4g}, which sets "
                "the neighbour cutoff: contacts would be missed; raise spec.max_radius (scene.max_radius)"
            )
        old = st.nbrs
        nbrs = nb.allocate(layout(spec), st.pos, st.active, extra_capacity=extra_capacity)
        hist = st.history
        if spec.history and old is not None and hist is not None:
            hist = _remap(old.idx, nbrs.idx, hist)  # a continued run keeps its springs
        st = replace(st, nbrs=nbrs, history=hist)
    if spec.history and spec.has_pairs:
        M = pair_idx(spec, st).shape[1]
        if st.history is None or st.history.shape[1] != M:
            st = replace(st, history=jnp.zeros((spec.n, M, 3), st.pos.dtype))
    return _init_forces(spec, params, st)


_remap = jax.jit(nb.remap_history)


@functools.partial(jax.jit, static_argnums=0)
def _init_forces(spec, params, st):
    F, T, hist, whist, wforce, _ = forces(spec, params, st, st.pos, st.vel, st.omega, st.t)
    st = replace(st, force=F, wall_force=wforce)
    if spec.rotation:
        st = replace(st, torque=T)
    return st


def energy(spec, params, st):
    """Kinetic, rotational, gravitational and elastic energy (dict of scalars).

    The gravitational energy is -m g.x; in the driven frame the pseudo-force is not
    included (it is time dependent)."""
    act = st.active
    m = jnp.where(act, st.mass, 0.0)
    ke = 0.5 * jnp.sum(m[:, None] * st.vel**2)
    rot = 0.5 * jnp.sum((inertia(st) * act)[:, None] * st.omega**2) if spec.rotation else jnp.zeros_like(ke)
    pe_g = -jnp.sum(m[:, None] * params.gravity[None, :] * st.pos)
    law = NORMAL[spec.normal]
    el = jnp.zeros_like(ke)
    if spec.has_pairs:
        c, k, *_ = _pair_contacts(spec, params, st, st.pos, st.vel, pair_idx(spec, st))
        el = el + 0.5 * jnp.sum(law.energy(c, k))  # each pair appears twice
    for kw in range(len(spec.walls)):
        c, k, *_ = _wall_contact(spec, params, st, kw, st.pos, st.vel, st.t)
        el = el + jnp.sum(law.energy(c, k))
    return {"kinetic": ke, "rotational": rot, "gravity": pe_g, "elastic": el, "total": ke + rot + pe_g + el}

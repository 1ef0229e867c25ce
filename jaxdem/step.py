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
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import exits as ex
from . import neighbors as nb
from . import walls as wl
from .contact.geometry import BatchConstants, Constants, Contact, cross, dot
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


def pair_list(spec, st):
    """The half list the pair pass runs over: static in all-pairs mode, else the state's."""
    if spec.resolved_neighbor == "all_pairs":
        return nb.all_pairs(spec.n)
    return st.pairs


# The contact passes work component-first: a vector over contacts of shape S is an array
# (3, *S), so the innermost axis is the contact axis and a scalar field of shape S
# broadcasts against it with no added axis.  pos, vel and omega enter as (3, N)
# (``x.T``), and the passes return (3, N) forces and torques.


class Grains(NamedTuple):
    """The per-grain fields the pair pass reads (one scene, or a batch flattened)."""

    radius: Any
    mass: Any
    active: Any
    material: Any

    @classmethod
    def of(cls, st):
        return cls(st.radius, st.mass, st.active, st.material)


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
def with_static(pairs, radius, mass):
    return pairs._replace(static=PairStatic.of(pairs, radius, mass, radius.shape[0]))


def _take(a, idx):
    """Columns idx of a component-first (3, N) array, as one 1-D gather per component."""
    return jnp.stack([a[k][idx] for k in range(a.shape[0])])


def _pair_contacts(spec, consts, g, pos, vel, pairs, N):
    """Contacts over a half list (C,) of N grains; pos, vel component-first (3, N).
    ``consts(mat_i, mat_j, R_eff)`` gives the pair constants."""
    ps = pairs.static if pairs.static is not None else PairStatic.of(pairs, g.radius, g.mass, N)
    i, j, sigma, R_eff, m_eff = ps.i, ps.j, ps.sigma, ps.R_eff, ps.m_eff
    dr = _take(pos, i) - _take(pos, j)  # r_ij = r_i - r_j, (3, C)
    r2 = dot(dr, dr)
    rng = sigma * NORMAL[spec.normal].range_factor
    # a padding slot is the pair (N-1, N-1): r2 = 0 masks it
    mask = g.active[i] & g.active[j] & (r2 < rng * rng) & (r2 > 0)
    r = jnp.sqrt(jnp.where(mask, r2, 1.0))
    n = jnp.where(mask, dr / r, 0.0)
    vij = _take(vel, i) - _take(vel, j)
    vn = dot(vij, n)
    c = Contact(xi=sigma - r, r=r, sigma=sigma, R_eff=R_eff, m_eff=m_eff, n=n, vn=vn, mask=mask)
    k = consts(g.material[i], g.material[j], R_eff, ps.sqrt_R_eff)
    return c, k, ps, dr, vij


def _scatter_pairs(ps, on_i, on_j, N, i_sorted):
    """Sum per-pair values (3, C) onto their grains, (3, N): on_i to i, on_j to j.  ps is
    the :class:`PairStatic` (padding clamped in range, its values zero)."""
    out = jnp.zeros(on_i.shape[:-1] + (N,), on_i.dtype)
    out = out.at[..., ps.i].add(on_i, mode="drop", indices_are_sorted=i_sorted)
    return out.at[..., ps.j].add(on_j, mode="drop")


def _worst(rel, who):
    """The largest relative overlap over the last axis and the grain it belongs to (the
    lowest such index; two plain reductions, cheaper on CPU than an argmax)."""
    top = jnp.max(rel, axis=-1)
    n_big = jnp.iinfo(jnp.int32).max
    pick = jnp.min(jnp.where(rel == top[..., None], who.astype(jnp.int32), n_big), axis=-1)
    return top, pick


def pair_pass(spec, params, st, pos, vel, omega, pairs, hist):
    """Forces and torques from grain-grain contacts over the half list: each contact is
    evaluated once, F_ij goes to i and -F_ij to j.

    pos, vel, omega are component-first (3, N); hist is stored (C, 3).  Returns
    (force (3,N), torque (3,N) or None, history, worst overlap), the worst overlap being
    (largest xi / (2 min(R_i, R_j)), its grain)."""
    consts = functools.partial(Constants, params)
    F, T, hist, rel = _pair_forces(spec, consts, params.dt, Grains.of(st), pos, vel, omega, pairs, hist, spec.n, True)
    return F, T, hist, _worst(rel, pairs.i)


def batched_pair_pass(spec, params_b, st_b, pos_b, vel_b, omega_b):
    """The pair pass of a batch (leading axis B) run as ONE half list over B N grains.

    Under ``vmap`` the pair gathers and scatters become batched gathers and scatters;
    with the copies flattened they are plain ones (a 10-copy sweep on one CPU core: 0.75x
    the sequential runs' speed vmapped, 0.85x flattened; experiments/bench_sweep.py).  Pair c of copy b reads its constants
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
    copy = jnp.repeat(jnp.arange(B, dtype=jnp.int32), C)
    g = Grains(*(a.reshape(-1) for a in Grains.of(st_b)))
    to_t = lambda x: x.reshape(B * N, 3).T
    consts = lambda mi, mj, R, sR: BatchConstants(params_b, mi, mj, R, copy, sR)
    hist = None if st_b.history is None else st_b.history.reshape(B * C, 3)
    dt = params_b.dt[copy]
    F, T, hist, rel = _pair_forces(spec, consts, dt, g, to_t(pos_b), to_t(vel_b), to_t(omega_b), flat, hist,
                                   B * N, False)
    back = lambda x: x.T.reshape(B, N, 3)
    return (back(F), None if T is None else back(T), None if hist is None else hist.reshape(B, C, 3),
            _worst(rel.reshape(B, C), pairs.i))


def _pair_forces(spec, consts, dt, g, pos, vel, omega, pairs, hist, N, i_sorted):
    c, k, ps, dr, vij = _pair_contacts(spec, consts, g, pos, vel, pairs, N)
    i, j, Ri, Rj = ps.i, ps.j, ps.Ri, ps.Rj
    with jax.named_scope("pair_normal"):
        fn = _normal_force(spec, c, k)
        f = fn * c.n
    x = None
    if spec.friction:
        with jax.named_scope("pair_tangential"):
            # eq. 3.16: v_t = v_ij - (n.v_ij) n - ((s_i w_i + s_j w_j)/(s_i + s_j)) x r_ij
            w_avg = (Ri * _take(omega, i) + Rj * _take(omega, j)) / c.sigma
            v_t = vij - c.vn * c.n - cross(w_avg, dr)
            h = None if hist is None else hist.T
            f_t, h = TANGENTIAL[spec.tangential].force(v_t, fn, c.n, k, c.mask, h, dt)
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


def _wall_contact(spec, params, st, k_wall, pos, vel, t, g=None):
    """Contacts of every grain with one wall; pos, vel component-first (3, N).  With
    ``g`` (K,), the grains g only: pos and vel are then theirs, (3, K).

    One wall at a time: computing the geometry of all walls as one batch was measured
    1.6x slower (XLA:CPU recomputed the batched geometry in each consumer fusion)."""
    wspec = spec.walls[k_wall]
    wp = params.walls[k_wall]
    shift, vw = wl.offset(wspec, wp, t)
    _, n, d = wl.foot_point_t(wspec, wp, pos, shift)
    sub = (lambda a: a) if g is None else (lambda a: a[g])
    R = sub(st.radius)
    rng = R * NORMAL[spec.normal].range_factor
    mask = sub(st.active) & (d < rng)
    r = jnp.where(d > 1e-6 * R, d, 1e-6 * R)
    v_rel = vel - vw[:, None]
    vn = dot(v_rel, n)
    c = Contact(xi=R - d, r=r, sigma=R, R_eff=R, m_eff=sub(st.mass), n=n, vn=vn, mask=mask)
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
                x, v, w = _take(pos, g), _take(vel, g), _take(omega, g)
                c, k, d, v_rel = _wall_contact(spec, params, st, kw, x, v, t, g)
                c = c._replace(mask=c.mask & ok)
                put = lambda a, g=g: jnp.zeros((a.shape[0], N), a.dtype).at[:, g].add(a)
            else:
                w = omega
                c, k, d, v_rel = _wall_contact(spec, params, st, kw, pos, vel, t)
                put = lambda a: a
            fn = _normal_force(spec, c, k)
            f = fn * c.n
            if spec.friction:
                lever = d * c.n  # x - foot
                v_t = v_rel - c.vn * c.n - cross(w, lever)
                h = whist[:, kw, :].T if spec.history else None
                f_t, h = TANGENTIAL[spec.tangential].force(v_t, fn, c.n, k, c.mask, h, params.dt)
                if spec.history:
                    new_hist.append(h.T)
                f = f + f_t
                T = T - put(cross(lever, f_t))
            F = F + put(f)
            on_wall.append(-jnp.sum(f, axis=1))
            r_k = jnp.where(c.mask, c.xi / (2.0 * c.sigma), 0.0)
            if listed:
                worst_listed = _merge_worst(worst_listed, _worst(r_k, g))
            else:
                rel = jnp.maximum(rel, r_k)
    if spec.history:
        whist = jnp.stack(new_hist, axis=1)
    return F, T, whist, jnp.stack(on_wall), _merge_worst(_worst(rel, jnp.arange(N)), worst_listed)


class WallLists(NamedTuple):
    """The grains near each static wall, rebuilt with the neighbour list.

    idx: one entry per wall: (K,) grain indices padded with N, for a wall that does not
    move and a law without history; None otherwise (that wall always sees every grain).
    A wall with K = N is handled as if it had no list (every grain is near it).
    overflow: sticky flag, set when a rebuild found more grains near a wall than its K.

    A grain farther than R range_factor + skin from a static wall at the build cannot
    reach it before it has moved skin/2, which triggers the next rebuild (the same
    argument as for the pair list), so the wall pass skips it exactly."""

    idx: Any
    overflow: Any


def _listable(spec, kw):
    return uses_cell_list(spec) and not spec.walls[kw].moving and not spec.history


def _near_wall(spec, params, kw, pos, radius, active):
    """Grains within reach of static wall kw for as long as the current lists hold."""
    wspec, wp = spec.walls[kw], params.walls[kw]
    _, _, d = wl.foot_point_t(wspec, wp, pos.T, jnp.zeros(3, pos.dtype))
    return active & (d < radius * NORMAL[spec.normal].range_factor + spec.skin)


@functools.partial(jax.jit, static_argnums=0)
def _build_wall_lists(spec, params, pos, radius, active, old):
    """New wall lists with the capacities of ``old`` (jittable)."""
    N = pos.shape[0]
    idx, ovf = [], old.overflow
    for kw, o in enumerate(old.idx):
        if o is None or o.shape[0] >= N:
            idx.append(o)
            continue
        sel = _near_wall(spec, params, kw, pos, radius, active)
        idx.append(jnp.nonzero(sel, size=o.shape[0], fill_value=N)[0].astype(jnp.int32))
        ovf = ovf | (jnp.sum(sel) > o.shape[0])
    return WallLists(tuple(idx), jnp.asarray(ovf))


_WALL_SLACK = 8  # list slots every wall list gets on top of count x multiplier
_WALL_SLACK_PER_UNIT = 2  # and per unit of extra capacity (a grain count near a wall is a bulk
# quantity that the multiplier covers; every slot costs the wall pass each step)


def wall_capacity(count: int, multiplier: float, extra_capacity: int, n: int) -> int:
    """Slots of one wall's list: the count times the multiplier plus slack; a list of
    more than N/2 slots is not worth its gathers, so the wall takes every grain (K = N)."""
    k = int(count * multiplier) + _WALL_SLACK + _WALL_SLACK_PER_UNIT * extra_capacity
    return n if k > n // 2 else k


def allocate_wall_lists(spec, params, pos, radius, active, extra_capacity=0, counts=None):
    """Host side: wall lists sized for these positions (``counts``: per-wall counts to size
    from instead, e.g. the largest over a batch)."""
    if not spec.walls or not uses_cell_list(spec):
        return None
    N = spec.n
    if counts is None:
        counts = wall_counts(spec, params, pos, radius, active)
    caps = [None if c is None else wall_capacity(c, spec.capacity_multiplier, extra_capacity, N) for c in counts]
    template = WallLists(tuple(None if k is None else jnp.full((k,), N, jnp.int32) for k in caps), jnp.asarray(False))
    return _build_wall_lists(spec, params, pos, radius, active, template)


def wall_counts(spec, params, pos, radius, active):
    """Host side: how many grains are near each listable wall (None for the others)."""
    return [None if c is None else int(c) for c in _wall_counts(spec, params, pos, radius, active)]


@functools.partial(jax.jit, static_argnums=0)
def _wall_counts(spec, params, pos, radius, active):
    return tuple(jnp.sum(_near_wall(spec, params, kw, pos, radius, active)) if _listable(spec, kw) else None
                 for kw in range(len(spec.walls)))


def overflowed_walls(wall_lists) -> bool:
    """Host-side check of the wall lists' sticky overflow flag (any copy of a batch)."""
    return wall_lists is not None and bool(np.any(np.asarray(wall_lists.overflow)))


def _merge_worst(a, b):
    take_b = b[0] > a[0]
    return jnp.where(take_b, b[0], a[0]), jnp.where(take_b, b[1], a[1])


def body_acceleration(spec, params, t):
    """Uniform acceleration: gravity, plus -x_drive''(t) in the driven frame."""
    a = params.gravity
    if spec.frame == "drive":
        a = a - params.drive.acceleration(t)
    return a


def forces(spec, params, st, pos, vel, omega, t, pair_out=None):
    """All forces and torques at (pos, vel, omega, t), each (N, 3).

    ``pair_out``: the pair pass's result (force (N,3), torque, history, overlap), when it
    was computed outside (for a whole batch at once, :func:`batched_pair_pass`).
    Returns (force, torque, history, wall_history, wall_force, worst overlap); the worst
    overlap is (value, grain): the largest overlap relative to the smaller diameter."""
    F = st.mass[None, :] * body_acceleration(spec, params, t)[:, None]  # component-first
    T = jnp.zeros_like(F) if spec.friction else None
    hist, whist, wforce = st.history, st.wall_history, st.wall_force
    rel = (jnp.zeros((), pos.dtype), jnp.zeros((), jnp.int32))
    pos, vel, omega = pos.T, vel.T, omega.T
    if spec.has_pairs:
        if pair_out is None:
            with jax.named_scope("pairs"):
                fp, tp, hist, rp = pair_pass(spec, params, st, pos, vel, omega, pair_list(spec, st), hist)
        else:
            fp, tp, hist, rp = pair_out
            fp, tp = fp.T, (None if tp is None else tp.T)
        F = F + fp
        if spec.friction:
            T = T + tp
        rel = _merge_worst(rel, rp)
    if spec.walls:
        with jax.named_scope("walls"):
            fw, tw, whist, wforce, rw = wall_pass(spec, params, st, pos, vel, omega, t, whist)
        F = F + fw
        if spec.friction:
            T = T + tw
        rel = _merge_worst(rel, rw)
    act = st.active[:, None]
    F = jnp.where(act, F.T, 0.0)
    if spec.friction:
        T = jnp.where(act, T.T, 0.0)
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


def rebuild(spec, st, params=None):
    """Rebuild the neighbour list (and the wall lists: they need ``params``) and carry
    the contact history over to its slots."""
    _check_params_for_walls(st, params)
    out = _rebuild_lists(spec, params, (st.pos, st.active, st.radius, st.mass, st.nbrs, st.pairs, st.history,
                                        st.wall_lists))
    return replace(st, nbrs=out[0], pairs=out[1], history=out[2], wall_lists=out[3])


def _check_params_for_walls(st, params):
    if st.wall_lists is not None and params is None:
        raise ValueError("rebuilding the neighbour lists of a scene with wall lists needs the params (the walls' "
                         "geometry): pass params= to maybe_rebuild / rebuild")


def _rebuild_lists(spec, params, ops):
    pos, active, radius, mass, nbrs, old_pairs, hist, wlists = ops
    with jax.named_scope("neighbors"):
        new = nb.rebuild(layout(spec), pos, active, nbrs)
        pairs = with_static(nb.pairs_from_dense(new.idx, old_pairs.i.shape[0], old_pairs.overflow), radius, mass)
        if spec.history:
            hist = nb.remap_history(old_pairs, pairs, hist, spec.n)
        if wlists is not None:
            wlists = _build_wall_lists(spec, params, pos, radius, active, wlists)
    return new, pairs, hist, wlists


def maybe_rebuild(spec, st, need, batched=False, params=None):
    """Rebuild the lists if ``need`` (one scalar, for a batch too).

    The ``lax.cond`` carries only what a rebuild reads and writes: with the whole state as
    its operand XLA:CPU copied the state through the cond every step, which cost more
    than the rest of the step for a batch of 10 (1.77e6 against 2.32e6 p-steps/s)."""
    pairs = st.pairs
    if pairs.static is None:  # a list made by hand: the rebuild branch returns it with one
        pairs = (jax.vmap(with_static) if batched else with_static)(pairs, st.radius, st.mass)
    _check_params_for_walls(st, params)
    ops = (st.pos, st.active, st.radius, st.mass, st.nbrs, pairs, st.history, st.wall_lists)
    if batched:
        fn = lambda o: jax.vmap(functools.partial(_rebuild_lists, spec))(params, o)  # noqa: E731
    else:
        fn = functools.partial(_rebuild_lists, spec, params)
    nbrs, pairs, hist, wlists = lax.cond(need, fn, lambda o: o[4:], ops)
    return replace(st, nbrs=nbrs, pairs=pairs, history=hist, wall_lists=wlists)


def predicted_velocities(spec, params, st):
    """v* = v' + dt/2 F(t)/m and the same for omega (see the module docstring)."""
    dt = params.dt
    v_pred = st.vel + 0.5 * dt * st.force / st.mass[:, None]
    w_pred = st.omega
    if spec.rotation:
        w_pred = st.omega + 0.5 * dt * st.torque / inertia(st)[:, None]
    return v_pred, w_pred


def correct(spec, params, st, pair_out=None):
    """Forces at t+dt and the second half kick (3.28), then the runtime guard.

    ``pair_out``: the pair forces, if computed for the whole batch (see batched_step)."""
    dt = params.dt
    inv_m = 1.0 / st.mass[:, None]
    v_pred, w_pred = predicted_velocities(spec, params, st)
    if spec.rotation:
        I = inertia(st)[:, None]
    with jax.named_scope("forces"):
        F, T, hist, whist, wforce, rel = forces(spec, params, st, st.pos, v_pred, w_pred, st.t, pair_out)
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
        ov, worst = rel  # contacts of inactive grains are masked out
        is_ov = (code == ERR_NONE) & (ov > spec.max_overlap)
        code = jnp.where(is_ov, ERR_OVERLAP, code)
        part = jnp.where(is_ov, worst, part)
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


def step(spec, params, st):
    """One velocity-Verlet step of a single scene (pure)."""
    st = predict(spec, params, st)
    if uses_cell_list(spec):
        st = maybe_rebuild(spec, st, needs_rebuild(spec, st), params=params)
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
        st = maybe_rebuild(spec, st, need, batched=True, params=params)
    pair_out = None
    if spec.has_pairs:
        # the pair pass of all copies as one flattened half list (not vmapped)
        with jax.named_scope("pairs"):
            v_pred, w_pred = jax.vmap(predicted_velocities, in_axes=(None, 0, 0))(spec, params, st)
            pair_out = batched_pair_pass(spec, params, st, st.pos, v_pred, w_pred)
    st = jax.vmap(correct, in_axes=(None, 0, 0, 0))(spec, params, st, pair_out)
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
        st = allocate(spec, st, extra_capacity, params)  # a continued run keeps its springs
    if spec.history and spec.has_pairs:
        C = pair_list(spec, st).i.shape[0]
        if st.history is None or st.history.shape != (C, 3):
            st = replace(st, history=jnp.zeros((C, 3), st.pos.dtype))
    return _init_forces(spec, params, st)


def allocate(spec, st, extra_capacity=0, params=None):
    """Host side: a new neighbour list, half list and (with ``params``) wall lists sized
    for st (the springs follow their pairs to the new slots)."""
    nbrs = nb.allocate(layout(spec), st.pos, st.active, extra_capacity=extra_capacity)
    pairs = with_static(nb.allocate_pairs(nbrs.idx, spec.capacity_multiplier, extra_capacity), st.radius, st.mass)
    hist = st.history
    if spec.history and st.pairs is not None and hist is not None:
        hist = _remap(st.pairs, pairs, hist, spec.n)
    wlists = None if params is None else allocate_wall_lists(spec, params, st.pos, st.radius, st.active,
                                                             extra_capacity)
    return replace(st, nbrs=nbrs, pairs=pairs, history=hist, wall_lists=wlists)


_remap = jax.jit(nb.remap_history, static_argnums=3)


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
        consts = functools.partial(Constants, params)
        c, k, *_ = _pair_contacts(spec, consts, Grains.of(st), st.pos.T, st.vel.T, pair_list(spec, st), spec.n)
        el = el + jnp.sum(law.energy(c, k))  # each pair once (half list)
    for kw in range(len(spec.walls)):
        c, k, *_ = _wall_contact(spec, params, st, kw, st.pos.T, st.vel.T, st.t)
        el = el + jnp.sum(law.energy(c, k))
    return {"kinetic": ke, "rotational": rot, "gravity": pe_g, "elastic": el, "total": ke + rot + pe_g + el}

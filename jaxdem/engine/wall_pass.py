"""The grain-wall contact pass, with the same normal, damping and tangential laws as a pair.

Two wall models (``SceneSpec.wall_model``), both measured from the foot of the
perpendicular dropped from the grain's centre onto the wall, distance d:

* ``"flat"``: a flat contact, overlap xi = R - d, R_eff = R, m_eff = m, the grain-wall
  material pair's constants (LAMMPS ``wall/gran``, EDEM).  Its Hertz stiffness is sqrt(2)
  times that of two like grains.
* ``"virtual_grain"``: the thesis's wall (Sec. 3.4.2, Fig. 3.7): a virtual grain "with
  similar properties to the ones in the mixture" is created at the foot of the
  perpendicular and the grain collides with it by the particle-particle laws.  The
  virtual grain is a copy of the colliding grain (its radius R, mass m, Young's modulus
  and Poisson ratio) that touches the wall at the foot point: its centre lies R behind
  the wall, so the contact opens at d = R as for the flat wall and the wall stays where
  the scene puts it (U, L and H keep their meaning, and the area fraction of Table 5.2
  too).  Placing its centre on the wall instead would hold every grain one radius
  further off, narrowing the chamber by a diameter.  The pair is then (3.8, 3.11,
  3.16): r = d + R, sigma = 2R, xi = R - d, R_eff = R/2, m_eff = m/2; the virtual grain
  moves with the wall and does not spin, so eq. 3.16's spin term is (w/2) x r n and the
  contact point is r/2 from the centre.  Its damping and friction constants (gamma_n,
  e, gamma_t, mu, k_t) are the grain-wall pair's, which a channel scene sets to the
  grains' own unless ``mu_wall`` says otherwise.

Component-first like the pair pass (:mod:`jaxdem.engine.pairs`): pos, vel, omega enter (3, N).
A static wall with a near-wall list (:mod:`jaxdem.engine.wall_lists`) is evaluated for its
listed grains only.  The planes and rectangles of a scene run as one pass over all
their slots (:func:`_flat_walls_pass`), each other wall on its own; the fused kernel
takes every wall, convex polygons included, in one pass."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int, UInt32

from jaxdem.engine import walls as wl
from jaxdem.engine.contact.geometry import Constants, Contact, cross, dot, take
from jaxdem.engine.contact.table import NORMAL, TANGENTIAL, normal_forces, touch_mask
from jaxdem.engine.guard import merge_worst, worst
from jaxdem.engine.kernels import wall_kernel
from jaxdem.engine.spec import Params, SceneSpec
from jaxdem.engine.state import State


def wall_contact(spec: SceneSpec, params: Params, st: State, k_wall: int, pos: Float[Array, "3 K"], vel: Float[Array, "3 K"],
                 t: Float[Array, ""], g: UInt32[Array, " K"] | None = None
                 ) -> tuple[Contact, Constants, Float[Array, " K"], Float[Array, "3 K"]]:
    """Contacts of every grain with one wall; pos, vel component-first (3, N).  With
    ``g`` (K,), the grains g only: pos and vel are then theirs, (3, K).  Returns
    (contact, constants, distance to the foot point, velocity relative to the wall).

    On the XLA path the general polygons run through this one wall at a time; the planes
    and rectangles run together through :func:`_flat_walls_pass` (on the fused path every
    wall does).  (Computing the geometry of all walls
    as one (W, N) batch was measured 1.6x slower: XLA:CPU recomputed the batched geometry
    in each consumer fusion.)"""
    wspec = spec.walls[k_wall]
    wp = params.walls[k_wall]
    shift, vw = wl.offset(wspec, wp, t)
    _, n, d = wl.foot_point_t(wspec, wp, pos, shift)
    sub = (lambda a: a) if g is None else (lambda a: a[g])
    R = sub(st.radius)
    v_rel = vel - vw[:, None]
    c = _contact(spec, params.dt, d, n, v_rel, R, sub(st.mass), sub(st.active))
    return c, _constants(spec, params, sub(st.material), wspec.material, c), d, v_rel


def _constants(spec, params, mat, mat_wall, c):
    """The grain-wall constants: the grain-wall material pair's, at the contact's R_eff;
    a virtual grain's elasticity is the grain's own."""
    return Constants(params, mat, mat_wall, c.R_eff, elastic_j=mat if spec.virtual_grain else None)


def overlap_ratio(spec: SceneSpec, c: Contact) -> Float[Array, " *S"]:
    """xi / (2R) of each wall contact (the guard's measure: the overlap over the grain's
    diameter); 0 off contact."""
    return jnp.where(c.mask, c.xi / (c.sigma if spec.virtual_grain else 2.0 * c.sigma), 0.0)


def _contact(spec, dt, d, n, v_rel, R, m, mask):
    """The grain-wall contacts of slots at distance d (normal n, velocity v_rel relative
    to the wall) from their foot points, by ``spec.wall_model`` (module docstring): flat,
    r = d, sigma = R, R_eff = R, m_eff = m; virtual grain, r = d + R, sigma = 2R,
    R_eff = R/2, m_eff = m/2.  xi = R - d in both.  ``mask``: the slots that count
    (active grains)."""
    if spec.virtual_grain:
        rc, sigma, R_eff, m_eff = d + R, 2.0 * R, 0.5 * R, 0.5 * m
    else:
        rc, sigma, R_eff, m_eff = d, R, R, m
    r = jnp.where(rc > 1e-6 * R, rc, 1e-6 * R)
    vn = dot(v_rel, n)
    if not spec.touch_onset:
        mask = mask & (rc < sigma * NORMAL[spec.normal].range_factor)
    c = Contact(xi=R - d, r=r, sigma=sigma, R_eff=R_eff, m_eff=m_eff, n=n, vn=vn, mask=mask)
    if spec.touch_onset:  # the grains whose step window reaches the wall (contact.table.touch_mask)
        c = c._replace(mask=touch_mask(c, dt))
    return c


def _tangential(spec, dt, c, k, fn, onset, d, v_rel, w, h, half=None):
    """The friction at the wall (eq. 3.16 with the wall's spin zero): v_t = v_rel -
    (n.v_rel) n - w x (x - contact point), the contact point at the foot (flat) or
    halfway to the virtual grain's centre (R_i / (R_i + R_j) of r = d + R, as for a
    pair); with ``spec.wall_lever = "radius"`` at R from the centre, as LAMMPS's wall/gran
    takes it (the relative velocity R omega x n and the torque R n x f_t).  ``half``: the
    half-step (velocity relative to the wall, spin) for a history spring's increment
    (pairs.py).  Returns (f_t, history, lever x - contact point)."""
    if spec.wall_lever == "radius":
        arm = _radius(c) if spec.virtual_grain else c.sigma  # R (a flat contact's sigma is R)
    else:
        arm = 0.5 * (d + _radius(c)) if spec.virtual_grain else d
    lever = arm * c.n  # x - contact point
    v_t = v_rel - c.vn * c.n - cross(w, lever)
    extra = {} if onset is None else {"onset": onset}
    if half is not None:
        vr, wh = half
        extra["v_inc"] = vr - dot(vr, c.n) * c.n - cross(wh, lever)
    f_t, h = TANGENTIAL[spec.tangential].force(v_t, fn, c.n, k, c.mask, h, dt, **extra)
    return f_t, h, lever


def _radius(c: Contact) -> Float[Array, " *S"]:
    """The grain's radius from a virtual-grain wall contact (sigma = 2R)."""
    return 0.5 * c.sigma


def _flat_wall(wspec):
    """A wall the XLA path's one pass handles: a plane or a rectangle (one foot-point formula)."""
    return wspec.kind == "plane" or (wspec.kind == "polygon" and wspec.rectangle)


def _one_pass_walls(spec: SceneSpec) -> tuple[int, ...]:
    """The walls of the one pass: every wall for the fused kernel (its slot finds a convex
    polygon's foot point too), the planes and rectangles for the XLA pass."""
    fused = wall_kernel.supports(spec)
    return tuple(kw for kw, ws in enumerate(spec.walls) if fused or _flat_wall(ws))


def wall_pass(spec: SceneSpec, params: Params, st: State, pos: Float[Array, "3 N"], vel: Float[Array, "3 N"],
              omega: Float[Array, "3 N"], t: Float[Array, ""], whist: Float[Array, "N W 3"] | None, one_pass: bool = True
              ) -> tuple[Float[Array, "3 N"], Float[Array, "3 N"] | None, Float[Array, "N W 3"] | None, Float[Array, "W 3"],
                         tuple[Float[Array, ""], Int[Array, ""]]]:
    """Forces and torques from all walls (a virtual grain at the foot point, Fig. 3.7).

    pos, vel, omega are component-first (3, N); whist is stored (N, W, 3).  Returns
    (force (3,N), torque (3,N) or None, wall history, force on each wall (W,3), worst
    overlap (largest xi / (2R), its grain)).

    The planes and rectangles run as ONE pass over their slots together (every grain for
    a wall without a near-wall list, the listed grains for one with):
    :func:`_flat_walls_pass`, or with ``spec.kernel = "fused"`` the fused kernel, which
    takes the convex polygons too.  On the XLA path each other wall (a general polygon)
    runs on its own.
    ``one_pass=False`` runs every wall on its own (the reference the tests compare with)."""
    N = pos.shape[1]
    W = len(spec.walls)
    lists = None if st.wall_lists is None else st.wall_lists.idx
    flat = list(_one_pass_walls(spec)) if one_pass else []
    F = jnp.zeros_like(pos)
    T = jnp.zeros_like(pos) if spec.friction else None
    on_wall: list[Array] = [jnp.zeros(3, pos.dtype)] * W  # each filled below
    hists: list[Array | None] = [None] * W
    rel = jnp.zeros(N, pos.dtype)
    worst_listed = (jnp.zeros((), pos.dtype), jnp.zeros((), jnp.int32))
    if flat:
        with jax.named_scope("flat_walls"):
            if wall_kernel.supports(spec):  # the fused kernel (kernels/walls.cc), differentiated as the XLA pass
                F, T, fw, worst_listed, hw = _fused_walls((spec, tuple(flat)), (params, st, pos, vel, omega, t, lists, whist))
            else:
                F, T, fw, hw, worst_listed = _flat_walls_pass(spec, params, st, pos, vel, omega, t, whist, flat, lists)
        for a, kw in enumerate(flat):
            on_wall[kw] = fw[a]
            hists[kw] = None if hw is None else hw[a]
    for kw in range(W):
        if kw in flat:
            continue
        with jax.named_scope(f"wall_{kw}"):
            idx = None if lists is None else lists[kw]
            listed = idx is not None and idx.shape[0] < N
            if listed and idx is not None:  # the grains near the wall only (padding: grain N-1, masked out)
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
                h = whist[:, kw, :].T if spec.history else None
                half = None
                if spec.history and spec.touch_onset:  # the spring's increment at the half step (pairs.py)
                    vh, wh = st.vel.T, st.omega.T
                    if listed:
                        vh, wh = take(vh, g), take(wh, g)
                    _, vw_k = wl.offset(spec.walls[kw], params.walls[kw], t - 0.5 * params.dt)
                    half = (vh - vw_k[:, None], wh)
                f_t, h, lever = _tangential(spec, params.dt, c, k, fn, onset, d, v_rel, w, h, half)
                if spec.history:
                    hists[kw] = h.T
                f = f + f_t
                T = T - put(cross(lever, f_t))
            F = F + put(f)
            on_wall[kw] = -jnp.sum(f, axis=1)
            r_k = overlap_ratio(spec, c)
            if listed:
                worst_listed = merge_worst(worst_listed, worst(r_k, g))
            else:
                rel = jnp.maximum(rel, r_k)
    if spec.history:
        whist = jnp.stack(hists, axis=1)  # pyright: ignore[reportArgumentType]  # with spec.history every wall set its own
    return F, T, whist, jnp.stack(on_wall), merge_worst(worst(rel, jnp.arange(N)), worst_listed)


def _flat_walls_pass(spec, params, st, pos, vel, omega, t, whist, ks, lists):
    """The planes and rectangles ``ks`` as one contact pass over their slots (convex
    polygons too, as the fused kernel's reference).

    The slots are the walls' in turn: every grain for a wall without a near-wall list
    (no gather), the listed grains for a wall with one (one gather per run of such
    walls).  Each wall's foot point is computed on its own slots with its own formula
    (plane: foot of the perpendicular, signed distance; rectangle: the grain's
    coordinates along the two edges clamped; polygon: the edge search,
    :func:`jaxdem.engine.walls.foot_point_t`)
    and the results are concatenated; the laws, the scatter onto the grains and the
    worst overlap then run once for all the slots.  The walls' forces reach a grain in
    the same order as one wall at a time, so the forces agree with that path to
    round-off, and mostly to the bit (tests/test_wall_pass.py; XLA may contract the two
    programs' arithmetic differently by an ulp).

    Why: one at a time, the micro-sorter's four walls took 87 XLA:CPU kernels a step
    (44 in one pass; docs/benchmarks.md); the step is 1.12-1.2x faster
    (experiments/bench/README.md).  Batching
    the walls with a per-slot select between the formulas was slower (every slot paid for
    both).

    Returns (force (3,N), torque (3,N) or None, force on each wall (len(ks),3),
    history per wall (len(ks) of (N,3)) or None, worst overlap)."""
    N = pos.shape[1]
    dt = params.dt
    dtype = pos.dtype
    full = lambda kw: lists is None or lists[kw] is None or lists[kw].shape[0] >= N
    order = list(ks)  # the slots in wall order: the forces reach a grain in that order
    sizes = [N if full(kw) else lists[kw].shape[0] for kw in order]
    # runs of consecutive walls alike: a run without lists reads the grains as they are
    # (no gather), a run with lists reads its grains through one gather and is summed
    # back by one scatter
    runs = []
    for kw in order:
        if runs and runs[-1][0] == full(kw):
            runs[-1][1].append(kw)
        else:
            runs.append((full(kw), [kw]))
    gathers = {}
    for r, (is_full, kws) in enumerate(runs):
        if not is_full:
            idx = jnp.concatenate([lists[kw] for kw in kws])
            gathers[r] = (idx < N, jnp.where(idx < N, idx, N - 1).astype(jnp.uint32))
    per_slot = lambda vecs: jnp.concatenate([jnp.broadcast_to(jnp.asarray(u, dtype)[:, None], (3, m))  # (3,) each
                                             for u, m in zip(vecs, sizes)], axis=-1)

    def slots(a):  # a per-grain array ((3, N) or (N,)) at every slot
        return jnp.concatenate([a[..., gathers[r][1]] if r in gathers else jnp.concatenate([a] * len(kws), axis=-1)
                                for r, (_, kws) in enumerate(runs)], axis=-1)

    x, v, w = slots(pos), slots(vel), slots(omega)
    R, m, act = slots(st.radius), slots(st.mass), slots(st.active)
    ok = act & jnp.concatenate([gathers[r][0] if r in gathers else jnp.ones(N * len(kws), bool)
                                for r, (_, kws) in enumerate(runs)]) if gathers else act
    # each wall's foot point on its own slots, with its own formula (walls.foot_point_t),
    # concatenated
    cut = np.cumsum([0] + sizes)
    offsets = [wl.offset(spec.walls[kw], params.walls[kw], t) for kw in order]
    ds, ns = [], []
    for a, kw in enumerate(order):
        _, n_a, d_a = wl.foot_point_t(spec.walls[kw], params.walls[kw], x[:, cut[a]:cut[a + 1]], offsets[a][0])
        ds.append(d_a)
        ns.append(n_a)
    d, nrm = jnp.concatenate(ds), jnp.concatenate(ns, axis=1)
    moving = any(spec.walls[kw].moving for kw in order)
    v_rel = v - per_slot([vw for _, vw in offsets]) if moving else v
    c = _contact(spec, dt, d, nrm, v_rel, R, m, ok)
    mats = {spec.walls[kw].material for kw in order}
    mat_w = mats.pop() if len(mats) == 1 else jnp.concatenate(
        [jnp.full((mm,), spec.walls[kw].material, jnp.int32) for kw, mm in zip(order, sizes)])
    k = _constants(spec, params, slots(st.material), mat_w, c)
    fn, onset = normal_forces(spec, c, k, dt)
    f = fn * c.n
    hist_out = None
    tq = None
    if spec.friction:
        # with a history law no wall has a list (wall_lists._listable): every slot set is all N
        hs = jnp.concatenate([whist[:, kw, :].T for kw in order], axis=1) if spec.history else None
        half = None
        if spec.history and spec.touch_onset:  # the spring's increment at the half step (pairs.py)
            vh, wh = slots(st.vel.T), slots(st.omega.T)
            vwh = per_slot([wl.offset(spec.walls[kw], params.walls[kw], t - 0.5 * dt)[1] for kw in order])
            half = (vh - vwh if moving else vh, wh)
        f_t, hs, lever = _tangential(spec, dt, c, k, fn, onset, d, v_rel, w, hs, half)
        if spec.history:
            hist_out = [hs[:, cut[a]:cut[a + 1]].T for a in range(len(order))]
        f = f + f_t
        tq = -cross(lever, f_t)

    def back(a):  # per-slot (3, K) summed onto the grains (3, N), wall after wall
        out = jnp.zeros((3, N), dtype)
        s0 = 0
        for r, (_, kws) in enumerate(runs):
            s1 = s0 + sum(sizes[order.index(kw)] for kw in kws)
            if r in gathers:
                out = out.at[:, gathers[r][1]].add(a[:, s0:s1])
            else:
                for a0 in range(s0, s1, N):
                    out = out + a[:, a0:a0 + N]
            s0 = s1
        return out

    F = back(f)
    T = back(tq) if spec.friction else None
    fw = [-jnp.sum(f[:, cut[a]:cut[a + 1]], axis=1) for a in range(len(order))]
    r_k = overlap_ratio(spec, c)
    who = jnp.concatenate([gathers[r][1].astype(jnp.int32) if r in gathers else
                           jnp.tile(jnp.arange(N, dtype=jnp.int32), len(kws)) for r, (_, kws) in enumerate(runs)])
    return F, T, fw, hist_out, worst(r_k, who)


# -- the fused pass (spec.kernel = "fused"): forward by the kernel, derivatives by the XLA pass


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _fused_walls(key, args):
    """(force, torque or None, force on each wall (W,3), worst overlap, the walls' history
    springs (W, N, 3) or None) of the walls ``order`` by the fused kernel
    (:func:`jaxdem.engine.kernels.wall_kernel.flat_walls`); key = (spec, the walls in
    order), args = (params, st, pos, vel, omega, t, lists, the springs (N, W_all, 3) or None)."""
    spec, order = key
    params, st, pos, vel, omega, t, lists, whist = args
    return wall_kernel.flat_walls(spec, params, st, pos, vel, omega, t, order, lists, whist)


def _fused_walls_reference(key, args):
    """:func:`_fused_walls` by the XLA pass (:func:`_flat_walls_pass`): its jvp is the
    fused pass's, linear in the tangents, so reverse mode works too."""
    spec, order = key
    params, st, pos, vel, omega, t, lists, whist = args
    F, T, fw, hw, top = _flat_walls_pass(spec, params, st, pos, vel, omega, t, whist, list(order), lists)
    return F, T, jnp.stack(fw), top, (None if hw is None else jnp.stack(hw))


@_fused_walls.defjvp
def _fused_walls_jvp(key, primals, tangents):
    _, t_out = jax.jvp(functools.partial(_fused_walls_reference, key), primals, tangents)
    return _fused_walls(key, *primals), t_out


def fused_agreement(spec: SceneSpec, params: Params, st: State, repeats: int = 5) -> dict:
    """The fused walls' pass of the default backend (on a GPU walls.cu)
    against the XLA pass at the state ``st``: the largest differences of force, torque and
    the walls' forces relative to the XLA pass's largest, of the worst overlap, and each
    pass's time per call (seconds, the best of ``repeats`` after a compiling call), as
    :func:`jaxdem.engine.pairs.fused_agreement` for the pair pass."""
    from jaxdem.engine.kernels.agreement import rel_diff as rel
    from jaxdem.engine.kernels.agreement import run_both

    sf = spec.replace(kernel="fused")
    flat = _one_pass_walls(sf)
    key = (sf, flat)
    lists = None if st.wall_lists is None else st.wall_lists.idx
    args = (params, st, st.pos.T, st.vel.T, st.omega.T, st.t, lists, st.wall_history)
    out, times = run_both(lambda a: _fused_walls(key, a), lambda a: _fused_walls_reference(key, a), args, repeats)
    a, b = out["fused"], out["xla"]
    return {"backend": jax.default_backend(), "dtype": str(st.pos.dtype), "walls": len(flat),
            "force_rel_diff": rel(a[0], b[0]), "torque_rel_diff": rel(a[1], b[1]) if spec.friction else 0.0,
            "wall_force_rel_diff": rel(a[2], b[2]), "worst_overlap_rel_diff": rel(a[3][0], b[3][0]),
            "fused_s": times["fused"], "xla_s": times["xla"]}

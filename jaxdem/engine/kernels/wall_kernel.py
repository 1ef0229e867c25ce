"""The walls' contact pass (planes, rectangles and convex polygons) by the fused kernel
(walls.cc; on a GPU walls.cu), for :func:`jaxdem.engine.wall_pass.wall_pass` when
``spec.kernel == "fused"``.

Its XLA reference is the one wall pass of the XLA path (wall_pass._flat_walls_pass,
which takes the polygons too as the reference); wall_pass wraps
the kernel in a ``jax.custom_jvp`` that takes the reference's ``jvp`` as its rule, so
forward and reverse derivatives are the reference's (its tangents are linear).  Under ``vmap`` every
argument carries the batch axis (``vmap_method="broadcast_all"``) and the kernel runs all
copies in one call.  The walls' geometry at time t (each wall's shifted origin, a
rectangle's shifted vertex and unit edges, its velocity and, for a history spring's
increment at the half step, its velocity then; a polygon's shifted vertices) is computed
here, in XLA, as a (W, 25 + 3 V) table, V the most vertices of a polygon that is not a
rectangle (0 without one): a few dozen numbers a step.  The history springs enter as the
scene's (N, W_all, 3) and the walls' new ones come back as (W, N, 3).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxdem.engine import walls as wl
from jaxdem.engine.kernels import build, laws

# a wall's row of the geometry table (wall_slot.h enum Geo), then a polygon's vertices
GEO_COLUMNS = ("kind", "nx", "ny", "nz", "ox", "oy", "oz", "vx", "vy", "vz", "ux", "uy", "uz", "wx", "wy", "wz", "lu", "lv",
               "vwx", "vwy", "vwz", "hwx", "hwy", "hwz", "nv")
#: a row's kind (wall_slot.h enum WallKind)
PLANE, RECTANGLE, POLYGON = 0.0, 1.0, 2.0


def supports(spec) -> bool:
    """Whether the kernel computes this spec's walls (planes, rectangles and convex
    polygons): with the fused pass, every law of the pair kernel
    (:mod:`jaxdem.engine.kernels.laws`)."""
    return build.as_kernel(spec, "walls") and laws.unsupported(spec) is None


def geometry(spec, params, t, order):
    """The walls ``order``'s rows of the geometry table at time t (len(order), 25 + 3 V);
    the half-step velocity only where a history spring's increment reads it (else zero);
    a polygon that is not a rectangle: its vertex count, and its shifted vertices after
    the GEO columns (V: the most of any such polygon, zero padded)."""
    rows = []
    half = spec.history and spec.touch_onset
    # the most vertices of a polygon that is not a rectangle (its foot point by the edge search)
    V = max([ws.n_vertices for ws in (spec.walls[kw] for kw in order) if ws.kind == "polygon" and not ws.rectangle],
            default=0)
    for kw in order:
        ws, wp = spec.walls[kw], params.walls[kw]
        dtype = wp.origin.dtype
        shift, vw = wl.offset(ws, wp, t)
        vh = wl.offset(ws, wp, t - 0.5 * params.dt)[1] if half else jnp.zeros(3, dtype)
        z3, z1 = jnp.zeros(3, dtype), jnp.zeros(1, dtype)
        nv, verts = z1, jnp.zeros(3 * V, dtype)
        if ws.kind == "plane":
            kind, v0, u, w, lu, lv = jnp.full(1, PLANE, dtype), z3, z3, z3, z1, z1
        elif ws.rectangle:  # walls._rectangle_foot
            v = wp.vertices + shift
            eu, ev = v[1] - v[0], v[3] - v[0]
            lu, lv = jnp.sqrt(jnp.sum(eu * eu)), jnp.sqrt(jnp.sum(ev * ev))
            kind, v0, u, w = jnp.full(1, RECTANGLE, dtype), v[0], eu / lu, ev / lv
            lu, lv = lu[None], lv[None]
        else:  # a convex polygon (walls.foot_point_t's edge search)
            kind, v0, u, w, lu, lv = jnp.full(1, POLYGON, dtype), z3, z3, z3, z1, z1
            nv = jnp.full(1, ws.n_vertices, dtype)
            verts = jnp.zeros((V, 3), dtype).at[:ws.n_vertices].set(wp.vertices + shift).reshape(-1)
        rows.append(jnp.concatenate([kind, wp.normal, wp.origin + shift, v0, u, w, lu, lv, vw, jnp.asarray(vh, dtype), nv,
                                     verts]))
    geo = jnp.stack(rows)
    assert geo.shape[1] == len(GEO_COLUMNS) + 3 * V  # the kernel reads the rows by these columns
    return geo


def _slots(order, lists, N):
    """(each slot's grain (S,) uint32, each wall's first slot (W+1,) int32): every grain for
    a wall without a near-wall list, the listed grains for one with."""
    full = lambda kw: lists is None or lists[kw] is None or lists[kw].shape[0] >= N  # noqa: E731
    parts = [jnp.arange(N, dtype=jnp.uint32) if full(kw) else lists[kw].astype(jnp.uint32) for kw in order]
    start = np.cumsum([0] + [p.shape[0] for p in parts]).astype(np.int32)
    return jnp.concatenate(parts), jnp.asarray(start)


def flat_walls(spec, params, st, pos, vel, omega, t, order, lists, whist=None):
    """(force (3,N), torque (3,N) or None, force on each wall (len(order),3), worst overlap
    (value, grain), the walls' new history springs (len(order), N, 3) or None) of the
    walls ``order`` (planes, rectangles, convex polygons) on the grains at component-first
    pos, vel, omega (3, N) at time t by the kernel; ``lists``: the near-wall lists (or None); ``whist``:
    the scene's springs (N, W, 3) with a history law.  No derivative rule:
    :func:`jaxdem.engine.wall_pass.wall_pass` gives it one."""
    build.load_for(jax.default_backend())  # the CPU kernel, or on a GPU the CUDA one (walls.cu)
    dtype = pos.dtype
    N = pos.shape[1]
    grain, start = _slots(order, lists, N)
    geo = geometry(spec, params, t, order).astype(dtype)
    wmat = jnp.asarray([spec.walls[kw].material for kw in order], jnp.int32)
    tab = laws.table(spec, params, 1, False).astype(dtype)
    dt = jnp.reshape(jnp.asarray(params.dt, dtype), (1,))
    W = len(order)
    if spec.history:
        assert whist is not None  # a history law carries the springs
        hist, hist_wall = whist.astype(dtype), jnp.asarray(np.asarray(order, np.int32))
        out_hist = jax.ShapeDtypeStruct((W, N, 3), dtype)
    else:
        hist, hist_wall, out_hist = np.zeros((1, 3), dtype), np.zeros((1,), np.int32), jax.ShapeDtypeStruct((1, 3), dtype)
    half = spec.history and spec.touch_onset
    vh, wh = (st.vel.T.astype(dtype), st.omega.T.astype(dtype)) if half else (np.zeros((3, 1), dtype),) * 2
    attrs = {k: np.int64(v) for k, v in laws.codes(spec).items()}
    attrs.update(virtual_grain=np.int64(spec.virtual_grain), lever_radius=np.int64(spec.wall_lever == "radius"),
                 n_materials=np.int64(spec.n_materials))
    target = "jaxdem_wall_pass_f64" if dtype == jnp.float64 else "jaxdem_wall_pass_f32"
    out = (jax.ShapeDtypeStruct((3, N), dtype), jax.ShapeDtypeStruct((3, N), dtype),
           jax.ShapeDtypeStruct((W, 3), dtype), jax.ShapeDtypeStruct((1,), dtype),
           jax.ShapeDtypeStruct((1,), jnp.int32), out_hist)
    F, T, fw, top, pick, h = jax.ffi.ffi_call(target, out, vmap_method="broadcast_all")(
        pos, vel, omega, st.radius.astype(dtype), st.mass.astype(dtype), st.active.astype(jnp.bool_),
        st.material.astype(jnp.int32), grain, start, geo, wmat, tab, dt, hist, hist_wall, vh, wh, **attrs)
    return F, (T if spec.friction else None), fw, (top[0], pick[0]), (h if spec.history else None)

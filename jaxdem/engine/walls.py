"""Walls: infinite planes and finite convex polygons, with a prescribed motion.

A grain touches a wall through a *virtual grain* at the foot of the perpendicular
(thesis Fig. 3.7): overlap xi = R - distance, R_eff = R, m_eff = m, and the wall's
velocity enters the relative velocity.  The wall's material is its own
(``WallSpec.material``, by default the grains').
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxdem.engine.contact.geometry import cross, dot
from jaxdem.engine.spec import Motion, WallParams, WallSpec


def motion(A=0.0, nu=0.0, direction=(0.0, 1.0, 0.0), phase=0.0) -> Motion:
    """x_w(t) = x0 + A sin(2 pi nu t + phase) direction (nu in cycles per time unit)."""
    d = np.asarray(direction, dtype=np.float64)
    nrm = np.linalg.norm(d)
    if not nrm > 0:
        raise ValueError(f"wall motion direction must be non-zero, got {direction}")
    return Motion(A=A, nu=nu, phase=phase, direction=tuple(d / nrm))  # pyright: ignore[reportArgumentType]  # host values until make_params casts them (spec.cast_tree)


def plane(origin, normal, move: Motion | None = None, material=0, name=""):
    """An infinite plane through ``origin`` whose unit ``normal`` points into the domain.

    Returns (WallSpec, WallParams)."""
    n = np.asarray(normal, dtype=np.float64)
    nrm = np.linalg.norm(n)
    if n.shape != (3,) or not nrm > 0:
        raise ValueError(f"wall '{name}': normal must be a non-zero 3-vector, got {normal}")
    o = np.asarray(origin, dtype=np.float64)
    if o.shape != (3,):
        raise ValueError(f"wall '{name}': origin must be a 3-vector, got {origin}")
    spec = WallSpec(kind="plane", n_vertices=0, moving=move is not None, material=material, name=name)
    prm = WallParams(origin=o, normal=n / nrm, vertices=np.zeros((0, 3)), motion=move or motion())  # pyright: ignore[reportArgumentType]  # host values until make_params casts them (spec.cast_tree)
    return spec, prm


def polygon(vertices, move: Motion | None = None, material=0, name=""):
    """A finite convex planar polygon with the given vertices (V, 3), in order.

    Contact is two-sided: the normal points from the closest point of the polygon to
    the grain.  Returns (WallSpec, WallParams)."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 3:
        raise ValueError(f"wall '{name}': vertices must have shape (V>=3, 3), got {v.shape}")
    # the polygon's area vector (Newell): well conditioned for any convex polygon
    c = v.mean(axis=0)
    n = np.sum(np.cross(v - c, np.roll(v, -1, axis=0) - c), axis=0)
    nrm = np.linalg.norm(n)
    if not nrm > 0:
        raise ValueError(f"wall '{name}': polygon vertices are degenerate (zero area)")
    n = n / nrm
    off = np.abs((v - v[0]) @ n)
    scale = np.max(np.linalg.norm(v - c, axis=1))
    if np.max(off) > 1e-9 * max(scale, 1.0):
        raise ValueError(f"wall '{name}': polygon vertices are not coplanar (off by {np.max(off):.3g})")
    # convexity: every edge turns the same way about n
    e = np.roll(v, -1, axis=0) - v
    turn = np.cross(e, np.roll(e, -1, axis=0)) @ n
    if np.any(turn < -1e-12 * scale**2):
        raise ValueError(f"wall '{name}': polygon must be convex with vertices in order")
    rect = v.shape[0] == 4 and bool(np.all(np.abs(np.sum(e * np.roll(e, -1, axis=0), axis=1)) <= 1e-12 * scale**2))
    spec = WallSpec(kind="polygon", n_vertices=v.shape[0], moving=move is not None, material=material, name=name,
                    rectangle=rect)
    prm = WallParams(origin=v[0], normal=n, vertices=v, motion=move or motion())  # pyright: ignore[reportArgumentType]  # host values until make_params casts them (spec.cast_tree)
    return spec, prm


def rectangle(center, u, v, half_u, half_v, move=None, material=0, name=""):
    """A rectangle center +- half_u * u +- half_v * v (u, v orthogonal unit vectors)."""
    c, u, v = (np.asarray(a, dtype=np.float64) for a in (center, u, v))
    u = u / np.linalg.norm(u)
    v = v / np.linalg.norm(v)
    verts = [c - half_u * u - half_v * v, c + half_u * u - half_v * v, c + half_u * u + half_v * v, c - half_u * u + half_v * v]
    return polygon(verts, move=move, material=material, name=name)


def box_walls(lo, hi, names=("x-", "x+", "y-", "y+", "z-", "z+")):
    """Six inward-facing planes enclosing the box [lo, hi]."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    out = []
    for ax in range(3):
        n = np.zeros(3)
        n[ax] = 1.0
        out.append(plane(lo, n, name=names[2 * ax]))
        out.append(plane(hi, -n, name=names[2 * ax + 1]))
    return out


# ----------------------------------------------------------------------------------
# geometry used by the step
# ----------------------------------------------------------------------------------


def offset(wspec: WallSpec, wp: WallParams, t):
    """The wall's displacement and velocity at time t (zero for a static wall)."""
    if not wspec.moving:
        z = jnp.zeros(3, dtype=wp.origin.dtype)
        return z, z
    return wp.motion.displacement(t), wp.motion.velocity(t)


def foot_point(wspec: WallSpec, wp: WallParams, x, shift):
    """Closest point of the wall to each grain x (N, 3), with the wall shifted by shift.

    Plane: the foot of the perpendicular.  Polygon: the projection if it falls inside,
    else the closest point on the boundary edges.  Returns (foot (N,3), normal (N,3),
    signed distance (N,)) with the normal from the foot to the grain (for planes, the
    plane's normal, so the distance is negative behind the plane).  The step uses the
    component-first form :func:`foot_point_t`.
    """
    foot, nrm, dist = foot_point_t(wspec, wp, x.T, shift)
    return foot.T, nrm.T, dist


def foot_point_t(wspec: WallSpec, wp: WallParams, x, shift):
    """:func:`foot_point` for component-first positions x (3, N): returns (3, N) foot
    and normal and the (N,) distance (the layout the contact passes use)."""
    n = wp.normal[:, None]  # (3, 1)
    o = (wp.origin + shift)[:, None]
    h = dot(x - o, n)  # height above the plane (N,)
    if wspec.kind == "plane":
        return x - h * n, jnp.broadcast_to(n, x.shape), h
    if wspec.rectangle:
        return _rectangle_foot(wp, x, shift, h, n)
    q = x - h * n  # projection (3, N)
    a = (wp.vertices + shift).T[:, None, :]  # (3, 1, V)
    e = jnp.roll(a, -1, axis=2) - a  # edges
    inward = -cross(e, n[:, :, None])  # in-plane normal of each edge, pointing inside
    # inside test: q on the inner side of every edge
    inside = jnp.all(dot(inward, q[:, :, None] - a) >= 0, axis=1)
    # closest point on each edge segment
    rel = x[:, :, None] - a  # (3, N, V)
    s = jnp.clip(dot(rel, e) / dot(e, e), 0.0, 1.0)
    off = rel - s * e  # grain minus the closest point of each edge
    d2 = dot(off, off)  # (N, V)
    pick = jnp.arange(d2.shape[1]) == jnp.argmin(d2, axis=1)[:, None]
    dvec = jnp.where(inside, h * n, jnp.sum(jnp.where(pick, off, 0.0), axis=2))  # grain minus foot
    return _foot_from_offset(x, dvec, h, n)


def _rectangle_foot(wp: WallParams, x, shift, h, n):
    """:func:`foot_point_t` for a rectangle: clamp the grain's coordinates along the two
    edge directions from vertex 0 (same result as the edge search, at a fraction of the
    cost)."""
    v = wp.vertices + shift  # (4, 3)
    eu, ev = v[1] - v[0], v[3] - v[0]
    lu, lv = jnp.sqrt(jnp.sum(eu * eu)), jnp.sqrt(jnp.sum(ev * ev))
    u, w = (eu / lu)[:, None], (ev / lv)[:, None]
    rel = x - v[0][:, None]  # (3, N)
    s = jnp.clip(dot(rel, u), 0.0, lu)
    t = jnp.clip(dot(rel, w), 0.0, lv)
    dvec = rel - s * u - t * w  # grain minus foot
    return _foot_from_offset(x, dvec, h, n)


def _foot_from_offset(x, dvec, h, n):
    """(foot, unit normal from the foot to the grain, distance) from dvec = grain - foot;
    a grain on the wall takes the plane normal on its side."""
    d2f = dot(dvec, dvec)
    nz = d2f > 0
    dist = jnp.where(nz, jnp.sqrt(jnp.where(nz, d2f, 1.0)), 0.0)
    sign = jnp.where(h >= 0, 1.0, -1.0)
    nrm = jnp.where(nz, dvec / jnp.where(nz, dist, 1.0), sign * n)
    return x - dvec, nrm, dist

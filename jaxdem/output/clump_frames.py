"""The rigid clumps' part of a trajectory frame (:mod:`jaxdem.output.trajectory`).

A clump scene's grain frames hold its component spheres, one row (or VTK vertex) each,
so OVITO and ParaView draw every clump as the spheres it is made of; each sphere also
carries ``body`` (its clump's index) and ``orientation``, its clump's unit quaternion
in OVITO's order (x, y, z, w: OVITO's extended-XYZ column ``orientation`` maps to its
Orientation property).  Beside them, one row per clump (``bodies.xyz``, or
``frames/bodies_NNNNNN.vtu`` with the series ``bodies.pvd``): ``pos`` (centre of mass),
``velo``, ``omega``, ``orientation``, ``aspherical_shape`` (the template's half-extents
along its principal axes, OVITO's Aspherical Shape: an ellipsoid glyph of the clump's
size), ``radius`` (the bounding sphere's), ``masses`` / ``mass``, ``material`` and
``id`` (the clump's index).  jaxdem's quaternions are scalar first (w, x, y, z);
:func:`ovito_order` converts.

The centre of mass, its velocity and the angular velocity follow from the first
sphere of each clump and the clump's orientation: x = x_s - R(q) s,
v = v_s - omega x (x_s - x), omega = omega_s (every sphere of a rigid clump has it).
"""

from __future__ import annotations

import numpy as np

BODY_FIELDS = {"body": "clumps: the sphere's clump (its index)",
               "orientation": "clumps: the clump's unit quaternion (x, y, z, w), OVITO's Orientation",
               "aspherical_shape": "clumps, bodies file: the template's half-extents on its principal axes"}


def ovito_order(q):
    """(..., 4) scalar-first quaternions (w, x, y, z) -> OVITO's (x, y, z, w)."""
    q = np.asarray(q, dtype=np.float64)
    return q[..., [1, 2, 3, 0]]


def rotate(q, v):
    """v (..., 3) rotated by the scalar-first unit quaternions q (..., 4) (numpy)."""
    q = np.asarray(q, dtype=np.float64)
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def body_static(bodies, radius, material):
    """What the writer keeps of ``State.bodies``: each sphere's body, the first sphere of
    each body and its offset, the bodies' masses, materials, half-extents and bounding radii."""
    of = np.asarray(bodies.of, dtype=np.int64)
    off = np.asarray(bodies.offset, dtype=np.float64)
    r = np.asarray(radius, dtype=np.float64)
    B = int(np.asarray(bodies.mass).shape[0])
    half = np.zeros((B, 3))
    np.maximum.at(half, of, np.abs(off) + r[:, None])
    bound = np.zeros(B)
    np.maximum.at(bound, of, np.linalg.norm(off, axis=1) + r)
    first = np.asarray(bodies.members, dtype=np.int64)[:, 0]
    return {"body": of, "first": first, "first_offset": off[first], "body_mass": np.asarray(bodies.mass, np.float64),
            "body_material": np.asarray(material, dtype=np.int32)[first],
            "half_extents": half, "bound_radius": bound}


def body_rows(static, pos, vel, omega, active, q, off, dv):
    """(positions, fields) of the active clumps in the lab frame, and the per-sphere
    fields (``body``, ``orientation``) for the active spheres; ``pos``, ``vel``,
    ``omega``, ``active``: the spheres' (solver frame), ``q``: (B, 4) the clumps'."""
    q = np.asarray(q, dtype=np.float64)
    first = static["first"]
    a = np.asarray(active, dtype=bool)
    on = a[first]
    xs, vs, ws = (np.asarray(z, dtype=np.float64)[first] for z in (pos, vel, omega))
    x = xs - rotate(q, static["first_offset"])
    v = vs - np.cross(ws, xs - x)
    qo = ovito_order(q)
    bodies = {"velo": v[on] + dv, "omega": ws[on], "orientation": qo[on],
              "aspherical_shape": static["half_extents"][on], "radius": static["bound_radius"][on],
              "mass": static["body_mass"][on], "material": static["body_material"][on], "id": np.flatnonzero(on).astype(np.int32)}
    body_of = static["body"][a]
    spheres = {"body": body_of.astype(np.int32), "orientation": qo[body_of]}
    return x[on] + off, bodies, spheres

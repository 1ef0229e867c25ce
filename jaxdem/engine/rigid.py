"""Rigid bodies: unit quaternions and the NO_SQUISH rotation step, and the map between a
clump (a rigid union of spheres) and its component spheres.

Conventions
-----------
* A quaternion is ``q = (q0, q1, q2, q3)``, scalar first, of unit norm; it maps the body
  frame to the space frame, ``x_space = R(q) x_body``.
* A body's frame is its principal frame: its centre of mass at the origin and its inertia
  tensor diagonal, ``I = diag(I1, I2, I3)`` (:mod:`jaxdem.scene.clumps` puts a template
  there).  A body's rotational state is ``(q, L)`` with ``L`` its angular momentum in the
  body frame; the angular velocity in space is ``omega = R(q) (L / I)``.

The rotation step (NO_SQUISH)
-----------------------------
T. F. Miller III et al., J. Chem. Phys. 116, 8649 (2002), eqs. 2.11-2.17 and 2.23: the
free-rotor Hamiltonian ``H = sum_k L_k^2 / (2 I_k)`` is split into its three terms, and the
flow of each is exact: ``H_k`` turns the body about its own axis k by the angle
``L_k dt / I_k`` (``q <- q (cos a/2, sin a/2 e_k)``) and turns ``L`` the other way about the
same axis, so that the space angular momentum does not change.  One free step of ``dt`` is
the symmetric sequence ``R3(dt/2) R2(dt/2) R1(dt) R2(dt/2) R3(dt/2)``; the torque enters as
two half kicks of the space angular momentum around it, as the force enters velocity
Verlet.  Miller et al. write the same map for the conjugate momentum ``p = 2 q (0, L)``;
here it is written for ``L`` directly, which is what a contact law needs.

Why this scheme: each sub-step is an exact rotation, so ``|q| = 1`` and the space angular
momentum of a free body hold to round-off, not to a tolerance; the map is symplectic and
time-reversible, so a free body's energy error stays bounded, O(dt^2), with no drift over
long runs (tests/test_rigid.py measures both); and it is explicit, a fixed cost per step
under ``jit`` and ``vmap``, where the Richardson-iterated quaternion scheme of
Walton and Braun iterates to a tolerance and conserves neither quantity exactly.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float


def qmul(a: Float[Array, "... 4"], b: Float[Array, "... 4"]) -> Float[Array, "... 4"]:
    """The Hamilton product a b."""
    a0, av = a[..., :1], a[..., 1:]
    b0, bv = b[..., :1], b[..., 1:]
    s = a0 * b0 - jnp.sum(av * bv, axis=-1, keepdims=True)
    v = a0 * bv + b0 * av + jnp.cross(av, bv)
    return jnp.concatenate([s, v], axis=-1)


def qconj(q: Float[Array, "... 4"]) -> Float[Array, "... 4"]:
    """The conjugate (the inverse of a unit quaternion)."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def rotate(q: Float[Array, "... 4"], v: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
    """R(q) v: a body-frame vector in the space frame (q of unit norm)."""
    q0, u = q[..., :1], q[..., 1:]
    t = 2.0 * jnp.cross(u, v)
    return v + q0 * t + jnp.cross(u, t)


def unrotate(q: Float[Array, "... 4"], v: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
    """R(q)^T v: a space-frame vector in the body frame."""
    return rotate(qconj(q), v)


def rotation_matrix(q: Float[Array, "... 4"]) -> Float[Array, "... 3 3"]:
    """R(q) as a matrix, its columns the body axes in space."""
    eye = jnp.eye(3, dtype=q.dtype)
    return jnp.stack([rotate(q, eye[k]) for k in range(3)], axis=-1)


# q (0, e_k) for a unit axis e_k, as (sign, component of q) per component of the product
_TIMES_AXIS = (((-1, 1), (1, 0), (1, 3), (-1, 2)),
               ((-1, 2), (-1, 3), (1, 0), (1, 1)),
               ((-1, 3), (1, 2), (-1, 1), (1, 0)))


def _taylor_cos_sin(y):
    y2 = y * y
    s = y * (1 - y2 / 6 * (1 - y2 / 20 * (1 - y2 / 42 * (1 - y2 / 72 * (1 - y2 / 110 * (1 - y2 / 156 * (1 - y2 / 210)))))))
    c = 1 - y2 / 2 * (1 - y2 / 12 * (1 - y2 / 30 * (1 - y2 / 56 * (1 - y2 / 90 * (1 - y2 / 132 * (1 - y2 / 182 * (
        1 - y2 / 240)))))))
    return c, s


def cos_sin(x):
    """(cos x, sin x) by polynomials: the Taylor series to x^15 and x^16 for |x| <= 1/2, and
    beyond that of x/4 followed by two double-angle steps.  Within 3 ulp of
    ``jnp.cos``/``jnp.sin`` for |x| <= 2 (relative; 1 ulp for |x| <= 1/2,
    tests/test_rigid.py); each sub-step of :func:`free_rotation` turns a body by ``2x``,
    and a clump turning 4 rad in one step is far outside a resolved DEM time step.
    XLA:CPU evaluates float64 ``sin`` and ``cos`` at ~17 ns each, and its loop fusion
    recomputed them once per component and later sub-step: with them the rotation was
    the costliest part of a clump scene's step."""
    c1, s1 = _taylor_cos_sin(x)
    c, s = _taylor_cos_sin(0.25 * x)
    for _ in range(2):
        c, s = c * c - s * s, 2.0 * s * c
    small = jnp.abs(x) <= 0.5
    return jnp.where(small, c1, c), jnp.where(small, s1, s)


#: the largest half angle (rad) the short series of :func:`small_cos_sin` takes
SMALL_HALF_ANGLE = 0.04


def small_cos_sin(x):
    """(cos x, sin x) by the Taylor series to x^8 and x^7: for |x| <= :data:`SMALL_HALF_ANGLE`
    the first term left out is below 1 ulp of each (x^10 / 10! and x^9 / 9! relative to
    cos and sin; tests/test_rigid.py), at a fifth of :func:`cos_sin`'s operations."""
    y2 = x * x
    return 1 - y2 / 2 * (1 - y2 / 12 * (1 - y2 / 30 * (1 - y2 / 56))), x * (1 - y2 / 6 * (1 - y2 / 20 * (1 - y2 / 42)))


def _axis_rotation(q, L, I_k, k: int, h, cs=cos_sin):
    """The exact flow of H_k = L_k^2 / (2 I_k) for a time h (Miller et al., eq. 2.15), on
    the components: ``q`` a list of 4 arrays, ``L`` of 3.  The body turns by ``a = L_k h /
    I_k`` about its axis k (``q <- q (cos a/2, sin a/2 e_k)``) and L by -a about it;
    ``cs`` gives (cos, sin) of the half angle."""
    a = L[k] * h / I_k
    c, s = cs(0.5 * a)
    q = [c * q[m] + s * (sg * q[n]) for m, (sg, n) in enumerate(_TIMES_AXIS[k])]
    i, j = (k + 1) % 3, (k + 2) % 3
    ca, sa = c * c - s * s, 2.0 * c * s
    L = list(L)
    L[i], L[j] = ca * L[i] + sa * L[j], -sa * L[i] + ca * L[j]
    return q, L


def _free_rotation(q, L, I, dt, cs):
    qc = [q[..., m] for m in range(4)]
    Lc = [L[..., m] for m in range(3)]
    for k, h in ((2, 0.5), (1, 0.5), (0, 1.0), (1, 0.5), (2, 0.5)):
        qc, Lc = _axis_rotation(qc, Lc, I[..., k], k, h * dt, cs)
    norm = jnp.sqrt(qc[0] * qc[0] + qc[1] * qc[1] + qc[2] * qc[2] + qc[3] * qc[3])
    return jnp.stack([c / norm for c in qc], axis=-1), jnp.stack(Lc, axis=-1)


def free_rotation(q: Float[Array, "... 4"], L: Float[Array, "... 3"], I: Float[Array, "... 3"], dt):
    """One torque-free NO_SQUISH step: ``R3(dt/2) R2(dt/2) R1(dt) R2(dt/2) R3(dt/2)``.

    ``q``: orientations; ``L``: body-frame angular momenta; ``I``: principal moments.
    Returns the new ``(q, L)``; ``q`` is renormalised, which changes it only by round-off.
    The sub-steps run on the components, one array each, stacked once at the end.

    Every sub-step's half angle is at most ``|L| dt / (2 min_k I_k)`` (a sub-step turns L
    about a body axis, which keeps |L|).  When that bound is at most
    :data:`SMALL_HALF_ANGLE` for every body, as in any resolved DEM step, one ``lax.cond``
    takes the short series (:func:`small_cos_sin`); else :func:`cos_sin`.  Both are within
    an ulp or so of the library's cos and sin, so the branch changes round-off only.
    (Under ``vmap`` with a batched bound the cond becomes a select that runs both.)"""
    return jax.lax.cond(small_angles(L, I, dt), lambda a: _free_rotation(a[0], a[1], a[2], a[3], small_cos_sin),
                        lambda a: _free_rotation(a[0], a[1], a[2], a[3], cos_sin), (q, L, I, dt))


def small_angles(L, I, dt):
    """Whether every sub-step of :func:`free_rotation` turns every body by a half angle of
    at most :data:`SMALL_HALF_ANGLE`: ``max |L| dt / (2 min_k I_k)`` over the bodies."""
    return 0.5 * dt * jnp.max(jnp.sqrt(jnp.sum(L * L, axis=-1)) / jnp.min(I, axis=-1)) <= SMALL_HALF_ANGLE


def torque_kick(q: Float[Array, "... 4"], L: Float[Array, "... 3"], torque: Float[Array, "... 3"], h):
    """``L_space += h torque`` for a space-frame torque, written in the body frame."""
    return L + h * unrotate(q, torque)


def angular_velocity(q: Float[Array, "... 4"], L: Float[Array, "... 3"], I: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
    """omega in the space frame, R(q) (L / I)."""
    return rotate(q, L / I)


def rotational_energy(L: Float[Array, "... 3"], I: Float[Array, "... 3"]) -> Float[Array, ...]:
    """sum_k L_k^2 / (2 I_k)."""
    return 0.5 * jnp.sum(L * L / I, axis=-1)


def rotation_step(q, L, I, torque_fn, dt):
    """One rotation step with torques: half kick, free rotation, half kick (a velocity-Verlet
    splitting; Miller et al., eq. 2.23).  ``torque_fn(q)`` gives the space-frame torques at
    the orientations q.  Returns ``(q, L)``."""
    L = torque_kick(q, L, torque_fn(q), 0.5 * dt)
    q, L = free_rotation(q, L, I, dt)
    return q, torque_kick(q, L, torque_fn(q), 0.5 * dt)


# --- clump <-> component spheres ------------------------------------------------------------


def component_positions(pos: Float[Array, "B 3"], q: Float[Array, "B 4"], offsets: Float[Array, "S 3"],
                        body: Float[Array, " S"]) -> Float[Array, "S 3"]:
    """Each component sphere's centre: its body's centre plus its body-frame offset, rotated.

    ``body[s]`` is the index of sphere s's body (an int array); ``offsets[s]`` its centre in
    that body's principal frame."""
    return pos[body] + rotate(q[body], offsets)


def component_velocities(vel: Float[Array, "B 3"], omega: Float[Array, "B 3"], q: Float[Array, "B 4"],
                         offsets: Float[Array, "S 3"], body, r=None) -> tuple[Float[Array, "S 3"], Float[Array, "S 3"]]:
    """Each component sphere's velocity ``v + omega x r`` and angular velocity (its body's);
    ``r`` (S, 3): the spheres' space-frame offsets R(q) s where the caller has them."""
    r = rotate(q[body], offsets) if r is None else r
    return vel[body] + jnp.cross(omega[body], r), omega[body]


def clump_wrench(force, torque, pos_s, active, mass_s, pos, mass, body, first, a):
    """:func:`body_wrench` of a clump scene's spheres: the contact forces ``force - m_s a``
    of the active spheres (``force`` includes the uniform body force ``m_s a``), and the
    body force ``M a`` once per body whose first sphere (``first``) is active, at its
    centre of mass.  ``torque`` None: no torques."""
    Fc = jnp.where(active[:, None], force - mass_s[:, None] * a[None, :], 0.0)
    Fb, Tb = body_wrench(Fc, jnp.zeros_like(force) if torque is None else torque, pos_s, pos, body, mass.shape[0])
    return Fb + jnp.where(active[first][:, None], mass[:, None] * a[None, :], 0.0), Tb


def body_wrench(force: Float[Array, "S 3"], torque: Float[Array, "S 3"], pos_s: Float[Array, "S 3"],
                pos: Float[Array, "B 3"], body, n_bodies: int) -> tuple[Float[Array, "B 3"], Float[Array, "B 3"]]:
    """The force and the space-frame torque on each body from its spheres' forces and torques
    (about the spheres' centres): ``F = sum f_s``, ``T = sum (r_s x f_s + t_s)``, with
    ``r_s`` the sphere's centre from its body's centre of mass (one ``segment_sum`` of
    both)."""
    r = pos_s - pos[body]
    FT = jax.ops.segment_sum(jnp.concatenate([force, jnp.cross(r, force) + torque], axis=1), body,
                             num_segments=n_bodies)
    return FT[:, :3], FT[:, 3:]

"""The step of a scene of rigid clumps (``spec.n_bodies`` > 0).

The State's N grains are the clumps' component spheres; ``State.bodies``
(:class:`jaxdem.engine.state.Bodies`) holds the bodies.  The contact passes run on the
spheres unchanged, except that two spheres of one clump never touch
(:class:`jaxdem.engine.pairs.Grains` masks them); the bodies integrate:

1. half kick and drift: ``v' = v + dt/2 F/M``, ``L_space += dt/2 T``, ``x += dt v'``, and
   the free rotation of NO_SQUISH (:func:`jaxdem.engine.rigid.free_rotation`);
2. the spheres follow: ``x_s = x + R(q) s``, ``v_s = v + omega x R(q) s``, ``omega_s = omega``;
3. forces on the spheres at the predicted velocities (as for spheres,
   :mod:`jaxdem.engine.step`), summed onto the bodies: ``F = sum f_s``,
   ``T = sum (r_s x f_s + t_s)`` (:func:`jaxdem.engine.rigid.body_wrench`), with the uniform
   body force (gravity, the drive's pseudo-force) applied once per body, at its centre of
   mass;
4. second half kick of v and L.

Each sphere carries its body's mass (``State.mass``), so a contact's effective mass is the
two bodies' m_a m_b / (m_a + m_b), as for a multi-sphere particle in LIGGGHTS or EDEM; the
forces do not depend on how many spheres the clump has, only on the spheres that touch.

With ``spec.kernel == "fused"`` on the CPU the bodies' work (the torque kick and the rotation,
the spheres from the bodies, the sums onto them with the second kick) runs as the kernels of
:mod:`jaxdem.engine.kernels.body_kernel`, the same arithmetic in one loop each.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
from numpy.typing import ArrayLike

from jaxdem.engine import guard, rigid
from jaxdem.engine.frame import body_acceleration
from jaxdem.engine.kernels import body_kernel
from jaxdem.engine.kernels import build as kernel_build
from jaxdem.engine.state import Bodies, State, make_state, replace


def make_clump_state(spec, templates, kind, pos, q=None, vel=None, omega=None, density: ArrayLike = 6.0 / np.pi,
                     material: ArrayLike = 0, seed: int = 0) -> State:
    """The State of B clumps: clump b is ``templates[kind[b]]``
    (:class:`jaxdem.scene.clumps.Template`) at centre of mass ``pos[b]``, orientation
    ``q[b]`` (default: the template's frame), velocity ``vel[b]`` and angular velocity
    ``omega[b]`` (space frame), of ``density`` (per body or one) and ``material`` (per body
    or one).  ``spec.n`` must be the total number of spheres and ``spec.n_bodies`` B."""
    kind = np.asarray(kind, int).reshape(-1)
    B = len(kind)
    if spec.n_bodies != B:
        raise ValueError(f"spec.n_bodies = {spec.n_bodies} but {B} clumps were given")
    pos = np.asarray(pos, float).reshape(B, 3)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (B, 1)) if q is None else np.asarray(q, float).reshape(B, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    vel = np.zeros((B, 3)) if vel is None else np.broadcast_to(np.asarray(vel, float), (B, 3))
    omega = np.zeros((B, 3)) if omega is None else np.broadcast_to(np.asarray(omega, float), (B, 3))
    rho = np.broadcast_to(np.asarray(density, float), (B,))
    mat = np.broadcast_to(np.asarray(material, int), (B,))
    off = np.concatenate([np.asarray(templates[k].offsets, float).reshape(-1, 3) for k in kind])
    radius = np.concatenate([np.asarray(templates[k].radii, float) for k in kind])
    of = np.concatenate([np.full(len(templates[k].radii), b) for b, k in enumerate(kind)])
    if len(of) != spec.n:
        raise ValueError(f"the clumps have {len(of)} spheres in all but spec.n = {spec.n}")
    mass = rho * np.array([templates[k].volume for k in kind])
    moments = rho[:, None] * np.array([templates[k].moments for k in kind])
    R = np.asarray(rigid.rotation_matrix(jnp.asarray(q)))
    r = np.einsum("sij,sj->si", R[of], off)
    L = moments * np.einsum("bji,bj->bi", R, omega)  # I (R^T omega)
    st = make_state(spec, pos[of] + r, vel=vel[of] + np.cross(omega[of], r), omega=omega[of], radius=radius,
                    mass=mass[of], material=mat[of], seed=seed)
    f = lambda a: jnp.asarray(a, spec.float_dtype)  # noqa: E731
    M = max(len(templates[k].radii) for k in kind)
    members = np.full((B, M), spec.n, np.int32)
    for b in range(B):
        idx = np.flatnonzero(of == b)
        members[b, :len(idx)] = idx
    bodies = Bodies(pos=f(pos), vel=f(vel), q=f(q), L=f(L), force=f(np.zeros((B, 3))), torque=f(np.zeros((B, 3))),
                    mass=f(mass), moments=f(moments), of=jnp.asarray(of, jnp.int32), offset=f(off),
                    members=jnp.asarray(members))
    return replace(st, bodies=bodies)


def _velocities(b: Bodies, vel, L, r):
    """The spheres' velocities and angular velocities for bodies ``b`` moving with ``vel``
    and body-frame angular momentum ``L``; ``r`` (N, 3): the spheres' offsets in space."""
    return rigid.component_velocities(vel, rigid.angular_velocity(b.q, L, b.moments), b.q, b.offset, b.of, r)


def _offsets(st: State):
    """The spheres' space-frame offsets from their bodies' centres, x_s - x (the
    orientation changes only in :func:`predict`, which places the spheres at x + R(q) s)."""
    assert st.bodies is not None
    return st.pos - st.bodies.pos[st.bodies.of]


def predict(spec, params, st: State) -> State:
    """Half kick and drift of the bodies, the spheres following."""
    b, dt = st.bodies, params.dt
    assert b is not None
    v_half = b.vel + 0.5 * dt * b.force / b.mass[:, None]
    if kernel_build.as_kernel(spec, "bodies"):
        q, L = body_kernel.rotation(b.q, b.L, b.torque, b.moments, dt)
        b = dataclasses.replace(b, pos=b.pos + dt * v_half, vel=v_half, q=q, L=L)
        pos, vs, ws = body_kernel.spheres(b, v_half, L, st.pos, 0.0, place=True)
        return replace(st, pos=pos, vel=vs, omega=ws, bodies=b, t=st.t + dt)
    L_half = rigid.torque_kick(b.q, b.L, b.torque, 0.5 * dt)
    q, L = rigid.free_rotation(b.q, L_half, b.moments, dt)
    b = dataclasses.replace(b, pos=b.pos + dt * v_half, vel=v_half, q=q, L=L)
    r = rigid.rotate(q[b.of], b.offset)
    vs, ws = _velocities(b, v_half, L, r)
    return replace(st, pos=b.pos[b.of] + r, vel=vs, omega=ws, bodies=b, t=st.t + dt)


def predicted_velocities(spec, params, st: State):
    """The spheres' velocities at the predicted body velocities v' + dt/2 F/M and
    L' + dt/2 T (see :func:`jaxdem.engine.step.predicted_velocities`)."""
    b, dt = st.bodies, params.dt
    assert b is not None
    if kernel_build.as_kernel(spec, "bodies"):
        _, vs, ws = body_kernel.spheres(b, b.vel, b.L, st.pos, 0.5 * dt, place=False)
        return vs, ws
    v = b.vel + 0.5 * dt * b.force / b.mass[:, None]
    L = rigid.torque_kick(b.q, b.L, b.torque, 0.5 * dt)
    return _velocities(b, v, L, _offsets(st))


def wrench(spec, params, st: State, F, T):
    """The bodies' force and torque from the spheres' (F, T: (N, 3); T None without
    friction): the uniform body force counted once per body, at its centre of mass."""
    b = st.bodies
    assert b is not None
    return rigid.clump_wrench(F, T, st.pos, st.active, st.mass, b.pos, b.mass, b.of, b.members[:, 0],
                              body_acceleration(spec, params, st.t))


def body_active(st: State):
    """(B,) which bodies are in the scene (an exited clump waits, masked out, for
    re-insertion: it feels no body force and stays where it left)."""
    assert st.bodies is not None
    return st.active[st.bodies.members[:, 0]]


def correct(spec, params, st: State, forces, pair_out=None) -> State:
    """Forces at t + dt on the spheres (``forces``: :func:`jaxdem.engine.step.forces`), summed
    onto the bodies, and the second half kick."""
    b, dt = st.bodies, params.dt
    assert b is not None
    vs, ws = predicted_velocities(spec, params, st)
    F, T, hist, whist, wforce, rel = forces(spec, params, st, st.pos, vs, ws, st.t, pair_out)
    if kernel_build.as_kernel(spec, "bodies"):
        Fb, Tb, vel, L = body_kernel.wrench(st, F, T, body_acceleration(spec, params, st.t), dt)
        b = dataclasses.replace(b, vel=vel, L=L, force=Fb, torque=Tb)
        _, vs, ws = body_kernel.spheres(b, vel, L, st.pos, 0.0, place=False)
    else:
        Fb, Tb = wrench(spec, params, st, F, T)
        vel = b.vel + 0.5 * dt * Fb / b.mass[:, None]
        L = rigid.torque_kick(b.q, b.L, Tb, 0.5 * dt)
        b = dataclasses.replace(b, vel=vel, L=L, force=Fb, torque=Tb)
        vs, ws = _velocities(b, vel, L, _offsets(st))
    st = replace(st, vel=vs, omega=ws, force=F, history=hist, wall_history=whist, wall_force=wforce, bodies=b,
                 step=st.step + 1)
    if spec.rotation:
        st = replace(st, torque=T)
    return replace(st, guard=guard.update(spec, st, rel))


def init_forces(spec, params, st: State, forces) -> State:
    """The spheres' and the bodies' forces at the current state (``forces``:
    :func:`jaxdem.engine.step.forces`)."""
    F, T, _, _, wforce, _ = forces(spec, params, st, st.pos, st.vel, st.omega, st.t)
    Fb, Tb = wrench(spec, params, st, F, T)
    assert st.bodies is not None
    st = replace(st, force=F, wall_force=wforce, bodies=dataclasses.replace(st.bodies, force=Fb, torque=Tb))
    return replace(st, torque=T) if spec.rotation else st


def grain_view(st: State):
    """(vel, active, material, mass) per grain: the State's arrays for spheres, the bodies'
    (centre-of-mass velocity, one row per clump) for clumps."""
    b = st.bodies
    if b is None:
        return st.vel, st.active, st.material, st.mass
    first = b.members[:, 0]
    return b.vel, st.active[first], st.material[first], b.mass


def energy(spec, params, st: State):
    """The bodies' kinetic, rotational and gravitational energy (scalars)."""
    b = st.bodies
    assert b is not None
    ke = 0.5 * jnp.sum(b.mass[:, None] * b.vel**2)
    rot = jnp.sum(rigid.rotational_energy(b.L, b.moments))
    on = body_active(st)[:, None]
    pe_g = -jnp.sum(jnp.where(on, b.mass[:, None] * params.gravity[None, :] * b.pos, 0.0))
    return ke, rot, pe_g


def momentum(st: State):
    """The total linear momentum and the angular momentum about the origin (space frame)."""
    b = st.bodies
    assert b is not None
    p = b.mass[:, None] * b.vel
    return p.sum(0), (jnp.cross(b.pos, p) + rigid.rotate(b.q, b.L)).sum(0)

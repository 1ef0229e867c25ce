"""The rigid clumps' per-step work by the fused kernels (bodies.cc), for
:mod:`jaxdem.engine.clump_step` when ``spec.kernel == "fused"``.

Each function has an XLA reference built from :mod:`jaxdem.engine.rigid`, the arithmetic
the XLA path runs; a ``jax.custom_jvp`` takes the reference's ``jvp`` as its rule, so
forward and reverse derivatives are the reference's (its tangents are linear).  Under
``vmap`` every argument carries the batch axis (``vmap_method="broadcast_all"``) and the
kernel runs all copies in one call, each with its own body indices, time step and, in the
rotation, its own choice of the short cos/sin series.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxdem.engine import rigid
from jaxdem.engine.kernels import build


def _call(name, like, outs, *args, **attrs):
    build.load()
    target = f"jaxdem_body_{name}_{'f64' if like.dtype == jnp.float64 else 'f32'}"
    shapes = tuple(jax.ShapeDtypeStruct(s, like.dtype) for s in outs)
    return jax.ffi.ffi_call(target, shapes, vmap_method="broadcast_all")(*args, **{k: np.int64(v) for k, v in attrs.items()})


def _one(x, like):
    """A scalar as the (1,) array the kernels take."""
    return jnp.reshape(jnp.asarray(x, like.dtype), (1,))


def _fused(reference):
    """``fn(static, args)`` by the kernel, differentiated as ``reference(static, args)``."""

    def wrap(kernel):
        f = jax.custom_jvp(kernel, nondiff_argnums=(0,))

        @f.defjvp
        def _jvp(static, primals, tangents):
            _, t_out = jax.jvp(functools.partial(reference, static), primals, tangents)
            return f(static, *primals), t_out

        return f

    return wrap


# --- the torque half kick and the free rotation ------------------------------------------


def _rotation_reference(static, args):
    q, L, torque, I, dt = args
    return rigid.free_rotation(q, rigid.torque_kick(q, L, torque, 0.5 * dt), I, dt)


@_fused(_rotation_reference)
def _rotation(static, args):
    q, L, torque, I, dt = args
    return _call("rotation", q, (q.shape, L.shape), q, L, torque, I, _one(dt, q))


def rotation(q, L, torque, I, dt):
    """``L += dt/2 R(q)^T torque``, then one free NO_SQUISH step of ``dt``
    (:func:`jaxdem.engine.rigid.free_rotation`).  Returns ``(q', L')``."""
    return _rotation(None, (q, L, torque, I, dt))


# --- the spheres from the bodies ---------------------------------------------------------


def _spheres_reference(place, args):
    pos, vel, q, L, I, force, torque, mass, of, offset, pos_s, h = args
    v = vel + h * force / mass[:, None]
    omega = rigid.angular_velocity(q, rigid.torque_kick(q, L, torque, h), I)
    if place:
        r = rigid.rotate(q[of], offset)
        pos_s = pos[of] + r
    else:
        r = pos_s - pos[of]
    return pos_s, v[of] + jnp.cross(omega[of], r), omega[of]


@_fused(_spheres_reference)
def _spheres(place, args):
    pos, vel, q, L, I, force, torque, mass, of, offset, pos_s, h = args
    S = (of.shape[0], 3)
    out = _call("spheres", pos, (S, S, S, pos.shape), pos, vel, q, L, I, force, torque, mass, of.astype(jnp.int32),
                offset, pos_s, _one(h, pos), place=int(place))
    return out[:3]


def spheres(b, vel, L, pos_s, h, place: bool):
    """The spheres' (pos, vel, omega) of bodies ``b`` (:class:`jaxdem.engine.state.Bodies`)
    moving with ``vel + h F/M`` and body-frame angular momentum ``L + h R(q)^T T`` (F, T:
    ``b.force``, ``b.torque``): ``omega = R(q) L / I``, ``v_s = v + omega x r``.  ``place``:
    the spheres are put at ``x + R(q) s`` (r = R(q) s); else they stay at ``pos_s`` and
    ``r = pos_s - x``."""
    return _spheres(bool(place), (b.pos, vel, b.q, L, b.moments, b.force, b.torque, b.mass, b.of, b.offset, pos_s, h))


# --- the wrench on the bodies and the second half kick -----------------------------------


def _wrench_reference(has_torque, args):
    F, T, pos_s, active, mass_s, pos, vel, q, L, mass, of, first, a, dt = args
    Fb, Tb = rigid.clump_wrench(F, T if has_torque else None, pos_s, active, mass_s, pos, mass, of, first, a)
    return Fb, Tb, vel + 0.5 * dt * Fb / mass[:, None], rigid.torque_kick(q, L, Tb, 0.5 * dt)


@_fused(_wrench_reference)
def _wrench(has_torque, args):
    F, T, pos_s, active, mass_s, pos, vel, q, L, mass, of, first, a, dt = args
    return _call("wrench", F, (pos.shape,) * 3 + (L.shape,), F, T if has_torque else jnp.zeros((1, 3), F.dtype), pos_s,
                 active.astype(jnp.bool_), mass_s, pos, vel, q, L, mass, of.astype(jnp.int32), first.astype(jnp.int32),
                 a, _one(dt, F), has_torque=int(has_torque))


def wrench(st, F, T, a, dt):
    """The bodies' force and torque from the spheres' ``F``, ``T`` (T None without
    friction), the uniform acceleration ``a`` counted once per body at its centre of mass
    (:func:`jaxdem.engine.clump_step.wrench`), and the second half kick: returns
    ``(F_b, T_b, v + dt/2 F_b/M, L + dt/2 R(q)^T T_b)``."""
    b = st.bodies
    return _wrench(T is not None, (F, T, st.pos, st.active, st.mass, b.pos, b.vel, b.q, b.L, b.mass, b.of,
                                   b.members[:, 0], a, dt))

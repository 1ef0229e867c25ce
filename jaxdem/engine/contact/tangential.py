"""Tangential forces (thesis Sec. 3.4.2).

Each law has the signature ``law(v_t, Fn, n, k, mask, hist, dt, v_inc=None, onset=None)
-> (F_t, hist)`` where v_t is the tangential relative velocity at the contact point (eq.
3.16), Fn the normal force magnitude, n the contact normal, hist the contact's history
(None for history-free laws), v_inc, if given, the velocity a history spring grows with
(v_t by default), and onset, if given, the :class:`jaxdem.engine.contact.table.Onset` of the contacts
(``spec.onset = "touch"``): the share w of the step in contact weights the friction, and
the spring grows by the part of the step in contact.  A law with ``requires_history`` in
the table carries one.

Vectors are component-first: v_t, n, F_t and hist have shape (3, *S) for a batch of
contacts of shape S, and scalars have shape S (so a scalar broadcasts against a vector
with no added axis).  The contact passes lay their arrays out this way because the
innermost axis is then the contact axis, which the CPU vectorises; with (S, 3) it would be
the axis of length 3.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from jaxdem.engine.contact.geometry import Constants

Onset = Any  # jaxdem.engine.contact.table.Onset (table imports this module: no import back)

_TINY = 1e-30


def safe_norm(v: Array, axis: int = 0) -> Array:
    """|v| with a finite gradient at v = 0 (double where, cf. jax-md util.safe_mask)."""
    sq = jnp.sum(v * v, axis=axis)
    nz = sq > 0
    return jnp.where(nz, jnp.sqrt(jnp.where(nz, sq, 1.0)), 0.0)


def none(v_t: Float[Array, " 3 *S"], Fn: Float[Array, " *S"], n: Float[Array, " 3 *S"], k: Constants,
         mask: Bool[Array, " *S"], hist: Float[Array, " 3 *S"] | None,
         dt: Float[Array, " *S"] | Float[Array, ""], v_inc: Float[Array, " 3 *S"] | None = None, onset: Onset | None = None
         ) -> tuple[Float[Array, " 3 *S"], Float[Array, " 3 *S"] | None]:
    """No tangential force."""
    return jnp.zeros_like(v_t), hist


def viscous(v_t: Float[Array, " 3 *S"], Fn: Float[Array, " *S"], n: Float[Array, " 3 *S"], k: Constants,
            mask: Bool[Array, " *S"], hist: Float[Array, " 3 *S"] | None,
            dt: Float[Array, " *S"] | Float[Array, ""], v_inc: Float[Array, " 3 *S"] | None = None, onset: Onset | None = None
            ) -> tuple[Float[Array, " 3 *S"], Float[Array, " 3 *S"] | None]:
    """Viscous friction capped by Coulomb: F_t = -min(mu |F_n|, gamma_t |v_t|) v_t/|v_t|
    (eq. 3.17, the thesis's law).  Written as -min(mu|F_n|/|v_t|, gamma_t) v_t so that it
    is smooth at v_t = 0."""
    vt = safe_norm(v_t)
    cap = jnp.abs(Fn) * k.mu
    g_t = k.gamma_t if onset is None else onset.w * k.gamma_t
    coef = jnp.where(vt > 0, jnp.minimum(cap / jnp.where(vt > 0, vt, 1.0), g_t), g_t)
    return jnp.where(mask, -coef * v_t, 0.0), hist


def history(v_t: Float[Array, " 3 *S"], Fn: Float[Array, " *S"], n: Float[Array, " 3 *S"], k: Constants,
            mask: Bool[Array, " *S"], hist: Float[Array, " 3 *S"] | None,
            dt: Float[Array, " *S"] | Float[Array, ""], v_inc: Float[Array, " 3 *S"] | None = None, onset: Onset | None = None
            ) -> tuple[Float[Array, " 3 *S"], Float[Array, " 3 *S"] | None]:
    """Cundall-Strack history spring capped by Coulomb (eqs. 3.18-3.19).

    The spring zeta = int v_t dt (3.18) is carried per contact, kept in the tangent plane
    (rotated with the contact, magnitude preserved) and reset when the contact opens; it
    grows by ``v_inc dt`` (``v_inc``: the tangential velocity the increment is taken at;
    None: v_t, the right end of the step).
    F_t = -k_t zeta - gamma_t v_t; where |F_t| > mu |F_n| the force is scaled back onto
    the Coulomb cone and zeta is reset to match it (Cundall & Strack 1979; as LAMMPS
    ``tangential linear_history``).  Eq. 3.19 writes the capped force along -v_t; we keep
    the spring's direction, which lets the spring reverse the tangential velocity - the
    reason the model exists (Sec. 3.4.2).
    """
    # rotate the old spring into the current tangent plane, keeping its length
    assert hist is not None  # a history law carries one (TANGENTIAL[...].requires_history)
    z_old = jnp.where(mask, hist, 0.0)
    zn = jnp.sum(z_old * n, axis=0)
    z_proj = z_old - zn * n
    l_old = safe_norm(z_old)
    l_proj = safe_norm(z_proj)
    scale = jnp.where(l_proj > 0, l_old / jnp.where(l_proj > 0, l_proj, 1.0), 1.0)
    v_in = v_t if v_inc is None else v_inc
    if onset is None:
        z = z_proj * scale + v_in * dt
        f_trial = -k.k_t * z - k.gamma_t * v_t
    else:  # the step in which the contact closes (contact.table.onset_weights)
        w = onset.w
        z = z_proj * scale + v_in * (dt * onset.f_s)
        z_f = jnp.where(onset.fresh, v_in * (0.5 * dt) * w, z)
        f_trial = -w * (k.k_t * z_f + k.gamma_t * v_t)
    f_mag = safe_norm(f_trial)
    cap = k.mu * jnp.abs(Fn)
    slip = f_mag > cap
    ratio = jnp.where(slip, cap / jnp.where(slip, f_mag, 1.0), 1.0)
    f_t = f_trial * ratio
    k_t_safe = jnp.where(k.k_t > 0, k.k_t, 1.0)
    if onset is None:
        z_slip = jnp.where(k.k_t > 0, -(f_t + k.gamma_t * v_t) / k_t_safe, 0.0)
        z = jnp.where(slip, z_slip, z)
    else:  # back onto the cone; the fresh contact's spring is that of its time in contact
        w_safe = jnp.where(w > 0, w, 1.0)
        z_slip = jnp.where(k.k_t > 0, -(f_t / w_safe + k.gamma_t * v_t) / k_t_safe, 0.0)
        z = jnp.where(slip & ~onset.fresh, z_slip, z)
    f_t = jnp.where(mask, f_t, 0.0)
    z = jnp.where(mask, z, 0.0)
    return f_t, z

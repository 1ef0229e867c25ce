"""Normal dissipative forces (thesis Sec. 3.4.1.2).  Each returns the force along n
(positive = repulsive); with xi_dot = -vn it opposes the relative normal motion."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxdem.engine.contact.geometry import Constants, Contact
from jaxdem.engine.contact.normal import sqrt_pos


def none(c: Contact, k: Constants) -> Float[Array, " *S"]:
    """No normal dissipation."""
    return jnp.zeros_like(c.vn)


def dashpot(c: Contact, k: Constants) -> Float[Array, " *S"]:
    """Linear dashpot: F = -gamma_n m_eff (v_ij . n) (eq. 3.11)."""
    return jnp.where(c.mask, -k.gamma_n * c.m_eff * c.vn, 0.0)


def _xp(a):
    """The array namespace of ``a``: jax.numpy for jax arrays and tracers (the engine),
    numpy otherwise (the reference solutions of :mod:`jaxdem.verify.analytic`)."""
    return jnp if isinstance(a, jax.Array) else np


def linear_beta(e: ArrayLike) -> Array | np.ndarray:
    """Damping ratio of the linear spring-dashpot for a restitution e (thesis eq. 3.13,
    Ristow 1994):

        beta = -ln e / sqrt(pi^2 + ln^2 e)

    beta is the damping ratio gamma_n / (2 sqrt(k_n / m_eff)) of m_eff xi'' = -k_n xi -
    gamma_n m_eff xi', whose restitution is exp(-beta pi / sqrt(1 - beta^2)) = e.
    Elementwise; numpy in, numpy out (jax in, jax out)."""
    xp = _xp(e)
    le = xp.log(e if xp is jnp else np.asarray(e, dtype=float))
    return -le / xp.sqrt(xp.pi**2 + le * le)


def dashpot_e(c: Contact, k: Constants) -> Float[Array, " *S"]:
    """Dashpot calibrated from a restitution coefficient e for the linear spring (3.6):
    F = -gamma_n m_eff v_n with gamma_n = 2 beta sqrt(k_n / m_eff) and beta from eq. 3.13.
    This is exact for the unclamped linear spring-dashpot: e_out = e for every pair,
    whatever its m_eff."""
    gamma_n = 2.0 * linear_beta(k.e) * jnp.sqrt(k.k_n / c.m_eff)
    return jnp.where(c.mask, -gamma_n * c.m_eff * c.vn, 0.0)


def tsuji_alpha(e: ArrayLike) -> Array | np.ndarray:
    """Tsuji damping factor alpha(e), the polynomial fit of Tsuji, Tanaka & Ishida, Powder
    Technol. 71, 239 (1992), as LAMMPS ``damping tsuji`` writes it:

        alpha = 1.2728 - 4.2783 e + 11.087 e^2 - 22.348 e^3 + 27.467 e^4
                - 18.022 e^5 + 4.8218 e^6

    It multiplies sqrt(2 m_eff K) in the damping force of :func:`tsuji`,
    F = -alpha sqrt(2 m_eff K) xi^{1/4} v_n (with sqrt(m_eff K), as in LAMMPS, the
    restitution comes out higher than e; tests/test_analytic.py).  Elementwise; numpy in,
    numpy out (jax in, jax out)."""
    if not isinstance(e, jax.Array):
        e = np.asarray(e, dtype=float)
    return 1.2728 + e * (-4.2783 + e * (11.087 + e * (-22.348 + e * (27.467 + e * (-18.022 + e * 4.8218)))))


def tsuji(c: Contact, k: Constants) -> Float[Array, " *S"]:
    """Hertz damping of Tsuji type: F = -alpha(e) sqrt(2 m_eff K) xi^{1/4} v_n.

    With F_el = K xi^{3/2} the contact equation is scale-free, so the restitution does
    not depend on the impact velocity (Tsuji, Tanaka & Ishida 1992).  The polynomial
    alpha(e) fits this equation with the factor sqrt(2 m_eff K) (the mass of one of two
    equal spheres, 2 m_eff): integrated unclamped it returns the target e to 1.1e-3 for
    e in [0.1, 0.99] (5.6e-5 at e = 0.7).  LAMMPS writes sqrt(m_eff K), which returns a
    higher e (0.778 for a target of 0.7).  Both from a scipy integral of the contact
    equation in tests/test_analytic.py."""
    xi = jnp.where(c.mask, jnp.maximum(c.xi, 0.0), 0.0)
    eta = tsuji_alpha(k.e) * jnp.sqrt(2.0 * c.m_eff * k.K) * jnp.sqrt(sqrt_pos(xi))
    return jnp.where(c.mask, -eta * c.vn, 0.0)


def brilliantov(c: Contact, k: Constants) -> Float[Array, " *S"]:
    """Brilliantov viscoelastic damping: F = K A sqrt(xi) xi_dot (eqs. 3.14/3.15), K the
    Hertz prefactor of eq. 3.7/3.9 and A the dissipative constant (A = (A_i + A_j)/2 for
    unlike materials: give the pair matrix A_visc)."""
    xi = jnp.where(c.mask, jnp.maximum(c.xi, 0.0), 0.0)
    return jnp.where(c.mask, -k.K * k.A_visc * sqrt_pos(xi) * c.vn, 0.0)

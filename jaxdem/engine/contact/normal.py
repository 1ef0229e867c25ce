"""Normal elastic forces (thesis Sec. 3.4.1.1).  Each returns the force magnitude along
the normal n (positive = repulsive) and is zero outside the contact mask."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxdem.engine.contact.geometry import Constants, Contact

WCA_CUT = 2.0 ** (1.0 / 6.0)


def _pos(xi, mask):
    return jnp.where(mask, jnp.maximum(xi, 0.0), 0.0)


def sqrt_pos(xi: Float[Array, " *S"]) -> Float[Array, " *S"]:
    """sqrt(xi) of an overlap xi >= 0 (see _pos) with a finite derivative at xi = 0 (double
    where): a contact of ``onset = "touch"`` may have xi = 0, where d sqrt / d xi is inf
    and inf * 0 would make the gradient NaN."""
    nz = xi > 0
    return jnp.where(nz, jnp.sqrt(jnp.where(nz, xi, 1.0)), 0.0)


def hertz(c: Contact, k: Constants) -> Float[Array, " *S"]:
    """Hertz: F = K xi^{3/2}, K = 2 Y sqrt(R_eff) / (3 (1 - nu^2)) (eq. 3.7; eq. 3.9 for
    unlike materials)."""
    xi = _pos(c.xi, c.mask)
    return k.K * xi * sqrt_pos(xi)


def linear(c: Contact, k: Constants) -> Float[Array, " *S"]:
    """Linear spring: F = k_n xi (eq. 3.6)."""
    return k.k_n * _pos(c.xi, c.mask)


def wca(c: Contact, k: Constants) -> Float[Array, " *S"]:
    """Repulsive truncated Lennard-Jones (WCA), eq. 3.10:
    F = 48 eps / r [(sigma/r)^12 - 0.5 (sigma/r)^6] for r < 2^{1/6} sigma, with
    sigma = sigma_ij = (sigma_i + sigma_j)/2 (diameters), i.e. R_i + R_j here; for a wall
    sigma = R and r is the distance to the wall.  ``epsilon`` scales the energy (1 in the
    thesis)."""
    r = jnp.where(c.mask, c.r, c.sigma)
    s6 = (c.sigma / r) ** 6
    f = 48.0 * k.epsilon / r * (s6 * s6 - 0.5 * s6)
    return jnp.where(c.mask, f, 0.0)


def hertz_energy(c: Contact, k: Constants) -> Float[Array, " *S"]:
    """Elastic energy of eq. 3.7: U = (2/5) K xi^{5/2}."""
    xi = _pos(c.xi, c.mask)
    return 0.4 * k.K * xi * xi * sqrt_pos(xi)


def linear_energy(c: Contact, k: Constants) -> Float[Array, " *S"]:
    """Elastic energy of eq. 3.6: U = k_n xi^2 / 2."""
    xi = _pos(c.xi, c.mask)
    return 0.5 * k.k_n * xi * xi


def wca_energy(c: Contact, k: Constants) -> Float[Array, " *S"]:
    """WCA energy consistent with eq. 3.10: U = 4 eps [(s/r)^12 - (s/r)^6] + eps."""
    r = jnp.where(c.mask, c.r, c.sigma)
    s6 = (c.sigma / r) ** 6
    u = 4.0 * k.epsilon * (s6 * s6 - s6) + k.epsilon
    return jnp.where(c.mask, u, 0.0)

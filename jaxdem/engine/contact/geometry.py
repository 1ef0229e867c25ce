"""What a contact law sees: the contact geometry and the pair constants."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float


def dot(a: Float[Array, " 3 *S"], b: Float[Array, " 3 *S"]) -> Float[Array, " *S"]:
    """a . b for component-first vectors (3, *S) -> S."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: Float[Array, " 3 *S"], b: Float[Array, " 3 *S"]) -> Float[Array, " 3 *S"]:
    """a x b for component-first vectors (3, *S), either may broadcast."""
    return jnp.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def take(a: Float[Array, "3 N"], idx: Array) -> Float[Array, " 3 *K"]:
    """Columns idx of a component-first (3, N) array, as one 1-D gather per component."""
    return jnp.stack([a[k][idx] for k in range(a.shape[0])])


class Contact(NamedTuple):
    """Geometry and kinematics of a batch of contacts (any leading shape S).

    xi: overlap (3.4), R_i + R_j - r for pairs, R - distance for walls.
    r: centre distance (for walls: the distance to the foot point, flat; to the virtual
      grain's centre, d + R, virtual_grain).
    sigma: contact distance R_i + R_j (for walls R, flat; 2R, virtual_grain); WCA uses it
      as sigma_ij.
    R_eff: 1/R_eff = 1/R_i + 1/R_j (3.8); for walls R (flat), R/2 (virtual_grain).
    m_eff: m_i m_j / (m_i + m_j); for walls m (flat), m/2 (virtual_grain).
    n: (3, *S) unit normal from j (or the wall's foot point) to i (component-first).
    vn: v_ij . n (negative while approaching); xi_dot = -vn.
    mask: the pair is in contact (inside the law's range, both grains active).
    """

    xi: Float[Array, " *S"]
    r: Float[Array, " *S"]
    sigma: Float[Array, " *S"]
    R_eff: Float[Array, " *S"]
    m_eff: Float[Array, " *S"]
    n: Float[Array, " 3 *S"]
    vn: Float[Array, " *S"]
    mask: Bool[Array, " *S"]


def _pair_value(a, mi, mj):
    """A pair constant: scalar, or a symmetric (M, M) matrix indexed by material."""
    if a.ndim == 0:
        return a
    if a.shape[-1] == 1:  # one material: a constant, no per-pair gather
        return a[0, 0]
    return a[mi, mj]


class Constants:
    """Lazily gathered pair constants.

    Only the constants a law reads are computed, so an unused material property adds
    nothing to the traced step.  ``elastic_j``: the material whose Y and poisson the
    Hertz prefactor K takes for side j, if not ``mat_j`` (a wall's virtual grain has the
    colliding grain's own elastic constants; its damping and friction stay the
    grain-wall pair's).
    """

    def __init__(self, params, mat_i, mat_j, R_eff, sqrt_R_eff=None, elastic_j=None):
        self._p = params
        self._mi = mat_i
        self._mj = mat_j
        self._ej = mat_j if elastic_j is None else elastic_j
        self._R_eff = R_eff
        self._sqrt_R_eff = sqrt_R_eff
        self._cache = {}

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        cache = self.__dict__["_cache"]
        if name not in cache:
            if name == "K":
                cache[name] = hertz_prefactor(self._p, self._mi, self._ej, self._R_eff, self._material, self._sqrt_R_eff)
            else:
                cache[name] = self._pair(getattr(self._p, name))
        return cache[name]

    def _material(self, a, m):
        """A per-material property (M,) at material indices m (a scalar for M = 1)."""
        return a[0] if a.shape[-1] == 1 else a[m]

    def _pair(self, a):
        return _pair_value(a, self._mi, self._mj)


class BatchConstants(Constants):
    """Pair constants for the contacts of a whole batch flattened into one list: pair c
    belongs to copy ``copy[c]``, and every params leaf has a leading batch axis."""

    def __init__(self, params, mat_i, mat_j, R_eff, copy, sqrt_R_eff=None):
        super().__init__(params, mat_i, mat_j, R_eff, sqrt_R_eff)
        self._b = copy

    def _material(self, a, m):
        return a[self._b, 0] if a.shape[-1] == 1 else a[self._b, m]

    def _pair(self, a):
        if a.ndim == 1:
            return a[self._b]
        return a[self._b, 0, 0] if a.shape[-1] == 1 else a[self._b, self._mi, self._mj]


def hertz_prefactor(params, mi, mj, R_eff, material=lambda a, m: a[m], sqrt_R_eff=None):
    """K in F = K xi^{3/2}: K = (4/3) sqrt(R_eff) [(1-nu_i^2)/Y_i + (1-nu_j^2)/Y_j]^{-1}.

    Eq. 3.9; for like materials it reduces to 2 Y sqrt(R_eff) / (3 (1 - nu^2)), eq. 3.7.
    ``material(a, m)`` reads a per-material property at indices m (a batch reads its copy's);
    ``sqrt_R_eff``, if given, is sqrt(R_eff) computed beforehand (the half list carries it).
    """
    Y, nu = params.Y, params.poisson
    Yi, Yj, ni, nj = material(Y, mi), material(Y, mj), material(nu, mi), material(nu, mj)
    inv = (1.0 - ni**2) / Yi + (1.0 - nj**2) / Yj
    return (4.0 / 3.0) * (jnp.sqrt(R_eff) if sqrt_R_eff is None else sqrt_R_eff) / inv

"""Clump templates: rigid unions of overlapping spheres, their mass properties and their
principal frame (host-side, once per template; :mod:`jaxdem.engine.rigid` moves them).

The mass, centre of mass and inertia tensor are those of the union of the spheres at a
uniform density, not the sum over spheres (which counts each overlap twice).

* **Collinear centres** (:func:`line_template`, an elongated grain): the union's section at a
  distance x along the line is one disc, of radius ``max_i sqrt(R_i^2 - (x - c_i)^2)``, so
  the volume and the moments are 1-D integrals of pieces that are polynomials of degree
  <= 4 between known breakpoints (the spheres' ends and the points where two sections are
  equal).  4-point Gauss-Legendre per piece integrates them exactly: round-off only.
* **Any other template**: rays along z through a square grid in (x, y).  Along each ray the
  union of the spheres' chords is found exactly and its length, first and second moments
  integrated in closed form; the grid sums the rays (midpoint rule).  The grid is refined
  (doubled) until the volume and the principal moments change by less than ``rtol``; the
  error at the final grid is reported (``accuracy``), taken as the last change.  Its order is
  about h^1.5 (the chords' square-root edge at each silhouette), so ``rtol = 1e-4`` is the
  practical default; tests/test_clumps.py checks it against the exact collinear result.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

_GL_X, _GL_W = np.polynomial.legendre.leggauss(4)


@dataclass(frozen=True)
class MassProperties:
    """The union's volume, mass, centre of mass, inertia tensor about it (template frame),
    principal moments (ascending) and axes (columns), and the relative accuracy of the
    quadrature (0 for the exact collinear case)."""

    volume: float
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    principal_moments: np.ndarray
    principal_axes: np.ndarray
    accuracy: float
    method: str


def _collinear_axis(c: np.ndarray) -> np.ndarray | None:
    """The unit direction of the line through all centres, or None if they are not collinear."""
    d = c - c[0]
    far = d[np.argmax(np.linalg.norm(d, axis=1))]
    n = np.linalg.norm(far)
    if n == 0.0:
        return np.array([1.0, 0.0, 0.0])
    u = far / n
    off = d - np.outer(d @ u, u)
    scale = max(1.0, float(np.abs(c).max()))
    return u if np.abs(off).max() <= 1e-12 * scale else None


def _collinear(c: np.ndarray, R: np.ndarray, u: np.ndarray):
    """Exact volume and moments of a union of spheres centred on the line c0 + s u."""
    s = (c - c[0]) @ u
    cuts = list(np.concatenate([s - R, s + R]))
    for i in range(len(s)):
        for j in range(i + 1, len(s)):
            if s[i] != s[j]:  # R_i^2 - (x - s_i)^2 = R_j^2 - (x - s_j)^2 is linear in x
                cuts.append((R[i] ** 2 - R[j] ** 2 - s[i] ** 2 + s[j] ** 2) / (2.0 * (s[j] - s[i])))
    lo, hi = float((s - R).min()), float((s + R).max())
    cuts = np.unique(np.clip(np.asarray(cuts), lo, hi))
    m = np.zeros(5)  # integrals of pi r^2, pi r^2 x, pi r^2 x^2, pi r^4 / 2 (about the line), pi r^4 / 4
    for a, b in zip(cuts[:-1], cuts[1:]):
        if b <= a:
            continue
        mid = 0.5 * (a + b)
        k = int(np.argmax(R**2 - (mid - s) ** 2))  # the widest section on this piece
        if R[k] ** 2 - (mid - s[k]) ** 2 <= 0.0:
            continue  # a gap between spheres
        x = mid + 0.5 * (b - a) * _GL_X
        w = 0.5 * (b - a) * _GL_W
        r2 = np.maximum(R[k] ** 2 - (x - s[k]) ** 2, 0.0)
        m += np.array([w @ (np.pi * r2), w @ (np.pi * r2 * x), w @ (np.pi * r2 * x * x),
                       w @ (np.pi * r2 * r2 / 2.0), w @ (np.pi * r2 * r2 / 4.0)])
    V, xc = m[0], m[1] / m[0]
    # moments about the centroid: along the line I_par = int pi r^4 / 2; across it
    # I_perp = int (pi r^4 / 4 + pi r^2 (x - xc)^2)
    I_par = m[3]
    I_perp = m[4] + m[2] - V * xc * xc
    e = np.eye(3)
    inertia = I_perp * e + (I_par - I_perp) * np.outer(u, u)
    return V, c[0] + xc * u, inertia


def _rays(c: np.ndarray, R: np.ndarray, n: int):
    """Volume, centroid and inertia (unit density) of the union on an n x n ray grid along z."""
    lo, hi = (c - R[:, None]).min(0), (c + R[:, None]).max(0)
    hx, hy = (hi[0] - lo[0]) / n, (hi[1] - lo[1]) / n
    xs = lo[0] + hx * (np.arange(n) + 0.5)
    ys = lo[1] + hy * (np.arange(n) + 0.5)
    acc = np.zeros(10)  # int 1, x, y, z, xx, yy, zz, xy, xz, yz
    for x in xs:  # one column of rays at a time keeps the arrays at n x spheres
        y = ys[:, None]
        h2 = R[None, :] ** 2 - (x - c[None, :, 0]) ** 2 - (y - c[None, :, 1]) ** 2
        hit = h2 > 0.0
        h = np.sqrt(np.where(hit, h2, 0.0))
        a = np.where(hit, c[None, :, 2] - h, np.inf)
        b = np.where(hit, c[None, :, 2] + h, -np.inf)
        order = np.argsort(a, axis=1)
        a, b = np.take_along_axis(a, order, 1), np.take_along_axis(b, order, 1)
        run = np.maximum.accumulate(b, axis=1)
        prev = np.concatenate([np.full((len(ys), 1), -np.inf), run[:, :-1]], axis=1)
        lo_z = np.maximum(a, prev)
        hi_z = np.where(b > lo_z, b, lo_z)  # the new coverage of each chord, [lo_z, hi_z]
        ok = np.isfinite(lo_z) & (hi_z > lo_z)
        lo_z, hi_z = np.where(ok, lo_z, 0.0), np.where(ok, hi_z, 0.0)
        z0 = (hi_z - lo_z).sum(1)
        z1 = 0.5 * (hi_z**2 - lo_z**2).sum(1)
        z2 = (hi_z**3 - lo_z**3).sum(1) / 3.0
        yv = ys
        acc += np.array([z0.sum(), x * z0.sum(), (yv * z0).sum(), z1.sum(), x * x * z0.sum(), (yv * yv * z0).sum(),
                         z2.sum(), x * (yv * z0).sum(), x * z1.sum(), (yv * z1).sum()])
    acc *= hx * hy
    V = acc[0]
    com = acc[1:4] / V
    S = np.array([[acc[4], acc[7], acc[8]], [acc[7], acc[5], acc[9]], [acc[8], acc[9], acc[6]]]) - V * np.outer(com, com)
    inertia = np.trace(S) * np.eye(3) - S  # I = int (|r|^2 1 - r r^T)
    return V, com, inertia


def mass_properties(centres, radii, density: float = 1.0, rtol: float = 1e-4, max_grid: int = 1024) -> MassProperties:
    """The mass properties of the union of spheres ``centres`` (S, 3), ``radii`` (S,)."""
    c = np.asarray(centres, float).reshape(-1, 3)
    R = np.asarray(radii, float).reshape(-1)
    if len(c) != len(R) or len(R) == 0 or not np.all(R > 0):
        raise ValueError("a clump needs one positive radius per centre, and at least one sphere")
    u = _collinear_axis(c)
    if u is not None:
        V, com, inertia = _collinear(c, R, u)
        accuracy, method = 0.0, "collinear (exact)"
    else:
        n, prev, accuracy = 64, None, math.inf
        while True:
            V, com, inertia = _rays(c, R, n)
            cur = np.concatenate([[V], np.linalg.eigvalsh(inertia)])
            if prev is not None:
                accuracy = float(np.max(np.abs(cur - prev) / np.abs(cur)))
                if accuracy < rtol or 2 * n > max_grid:
                    break
            prev, n = cur, 2 * n
        method = f"rays ({n} x {n})"
    inertia = density * 0.5 * (inertia + inertia.T)
    w, ax = np.linalg.eigh(inertia)
    if np.linalg.det(ax) < 0:
        ax[:, 2] = -ax[:, 2]  # a right-handed principal frame
    return MassProperties(float(V), float(density * V), com, inertia, w, ax, accuracy, method)


@dataclass(frozen=True)
class Template:
    """A clump in its principal frame: sphere centres ``offsets`` (S, 3) about the centre of
    mass along the principal axes, ``radii`` (S,), the mass, the principal moments (the
    inertia is diagonal in this frame) and the volume, per unit density."""

    offsets: tuple
    radii: tuple
    volume: float
    moments: tuple
    accuracy: float

    @staticmethod
    def from_spheres(centres, radii, rtol: float = 1e-4) -> Template:
        """Any union of spheres, moved to its principal frame."""
        mp = mass_properties(centres, radii, rtol=rtol)
        off = (np.asarray(centres, float).reshape(-1, 3) - mp.com) @ mp.principal_axes
        off = np.where(np.abs(off) < 1e-15, 0.0, off)
        return Template(tuple(map(tuple, off)), tuple(float(r) for r in np.asarray(radii).ravel()),
                        mp.volume, tuple(float(m) for m in mp.principal_moments), mp.accuracy)


def _scaled(centres, radii, diameter, rtol=1e-4) -> Template:
    """The template of spheres ``centres``, ``radii`` (any scale) scaled to the volume of a
    sphere of ``diameter``: the union's volume scales as the cube of the length."""
    c, r = np.asarray(centres, float), np.asarray(radii, float)
    V1 = mass_properties(c, r, rtol=rtol).volume
    s = (math.pi / 6.0 * diameter**3 / V1) ** (1.0 / 3.0)
    return Template.from_spheres(s * c, s * r, rtol=rtol)


def line_template(aspect: float, n: int = 3, diameter: float = 1.0) -> Template:
    """n equal spheres on a line, of total length ``aspect`` times their width and of the
    volume of a sphere of ``diameter`` (the grain it stands for).  aspect = 1 is the sphere.
    The long axis is the principal frame's x (the smallest moment)."""
    if not aspect >= 1.0:
        raise ValueError(f"aspect must be >= 1 (length over width), got {aspect}")
    if aspect == 1.0 or n == 1:
        return Template.from_spheres([[0.0, 0.0, 0.0]], [0.5 * diameter])
    if n < 2:
        raise ValueError(f"a line of spheres needs n >= 2, got {n}")
    cx = np.linspace(-(aspect - 1.0), aspect - 1.0, n)  # spheres of radius 1: span 2 (aspect - 1)
    return _scaled(np.stack([cx, 0 * cx, 0 * cx], 1), np.ones(n), diameter)


def disc_template(flat: float, diameter: float = 1.0, rtol: float = 1e-4) -> Template:
    """A flat grain: equal spheres with centres on a triangular lattice of spacing one
    radius in a plane, within a circle, so that the disc is ``flat`` times as wide as it is
    thick (its thickness is the spheres' diameter), of the volume of a sphere of
    ``diameter``.  flat = 1 is the sphere.  The disc's plane is the principal frame's x-y
    (its normal, z, has the largest moment)."""
    if not flat >= 1.0:
        raise ValueError(f"flat must be >= 1 (width over thickness), got {flat}")
    if flat == 1.0:
        return Template.from_spheres([[0.0, 0.0, 0.0]], [0.5 * diameter])
    rho = flat - 1.0  # the centres' circle, for spheres of radius 1: width 2 (rho + 1) = flat x thickness 2
    k = int(math.ceil(rho)) + 1
    ij = np.array([(i, j) for i in range(-2 * k, 2 * k + 1) for j in range(-2 * k, 2 * k + 1)], float)
    xy = np.stack([ij[:, 0] + 0.5 * ij[:, 1], ij[:, 1] * math.sqrt(3.0) / 2.0], 1)
    xy = xy[np.linalg.norm(xy, axis=1) <= rho + 1e-9]
    ring = max(6, int(math.ceil(2.0 * math.pi * rho)))  # the rim, one radius apart, so the edge is round
    ang = 2.0 * math.pi * np.arange(ring) / ring
    rim = rho * np.stack([np.cos(ang), np.sin(ang)], 1)
    xy = np.concatenate([xy[np.linalg.norm(xy, axis=1) < rho - 0.5], rim])
    c = np.concatenate([xy, np.zeros((len(xy), 1))], 1)
    return _scaled(c, np.ones(len(c)), diameter, rtol)


def species_template(diameter: float, spheres=None, aspect=None, flat=None, n: int = 3) -> Template:
    """The template of a ``[[species]]`` clump of the volume of a sphere of ``diameter``:
    ``spheres`` ([[x, y, z, r], ...], any scale), or a line of ``n`` spheres of ``aspect``,
    or a disc of ``flat`` (computed once per distinct species)."""
    key = None if spheres is None else tuple(tuple(float(v) for v in r) for r in spheres)
    return _species_template(float(diameter), key, aspect, flat, int(n))


@functools.lru_cache(maxsize=64)
def _species_template(diameter, spheres, aspect, flat, n):
    if spheres is not None:
        a = np.asarray(spheres, float)
        return _scaled(a[:, :3], a[:, 3], diameter)
    if aspect is not None:
        return line_template(float(aspect), n=n, diameter=diameter)
    return disc_template(float(flat), diameter=diameter)

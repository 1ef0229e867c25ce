"""A channel scene's ``[[species]]``: the grain kinds of a mixture, spheres or rigid clumps.

Each species has a name, a number fraction, a diameter (for a clump, that of the sphere of
its volume), a density (mass = density * diameter^3) and optional friction and stiffness.
A clump (``shape = "clump"``) is a union of overlapping spheres (:mod:`jaxdem.scene.clumps`)
given by its ``spheres`` or by a shortcut, ``aspect`` (an elongated grain) or ``flat`` (a
flat one), scaled to the species' volume.
"""

from __future__ import annotations

import math

import numpy as np

from jaxdem.scene.reader import ConfigError, Table
from jaxdem.scene.schema import MASS_HINT, MASS_RANGE


def resolve_species(lst):
    """[[species]] -> a list of resolved species (name, fraction, diameter, density, mass,
    mu, mu_wall, hertz_k); one unit species when the file has none."""
    if lst is None:
        return None
    if not isinstance(lst, list) or not all(isinstance(m, dict) for m in lst) or not lst:
        raise ConfigError("species must be an array of tables: write one [[species]] header per species "
                          "(name, fraction, diameter, density), or leave it out for one unit species")
    out, names = [], {}
    for i, m in enumerate(lst):
        t = Table(m, f"species[{i}]", "species")
        nm = t.str("name", None)
        if nm is None:
            raise ConfigError(f"species[{i}].name is required (e.g. name = \"wheat\"): outputs are labelled by it")
        if nm in names:
            raise ConfigError(
                f"species[{i}].name = {nm!r} is already used by species[{names[nm]}]; give each species its own name"
            )
        names[nm] = i
        t.num("fraction", None, gt=0, le=1)
        d = t.num("diameter", 1.0, gt=0)
        rho = t.num("density", 1.0, gt=0)
        t.num("mu", None, ge=0)
        t.num("mu_wall", None, ge=0)
        t.num("hertz_k", None, gt=0)
        _shape(t, i, d)
        try:
            mass = rho * d**3
        except OverflowError:
            mass = math.inf
        if not math.isfinite(mass):
            raise ConfigError(f"species[{i}].diameter = {d:g} with species[{i}].density = {rho:g} gives a mass "
                              "density * diameter^3 beyond floating point: give values near 1 (the unit grain)")
        if not MASS_RANGE[0] <= mass <= MASS_RANGE[1]:
            raise ConfigError(f"species[{i}].density = {rho:g} with species[{i}].diameter = {d:g} gives a mass {mass:g}, "
                              f"outside {MASS_RANGE[0]:g}..{MASS_RANGE[1]:g}: {MASS_HINT}")
        t.out["mass"] = mass
        out.append(t.out)
    missing = [i for i, s in enumerate(out) if s["fraction"] is None]
    given = sum(s["fraction"] for s in out if s["fraction"] is not None)
    if len(missing) > 1:
        raise ConfigError(f"species[{missing[1]}].fraction is missing: give every species its number fraction "
                          "(one species may leave it out and take the rest)")
    if missing:
        rest = 1.0 - given
        if not rest > 1e-9:
            raise ConfigError(f"species[{missing[0]}].fraction is left to take the rest, but the others already sum to {given:g}")
        out[missing[0]]["fraction"] = rest
    elif abs(given - 1.0) > 1e-6:
        raise ConfigError(f"the species fractions sum to {given:g}, not 1: fix species[*].fraction "
                          "(or leave one out to take the rest)")
    dmax, dmin = max(s["diameter"] for s in out), min(s["diameter"] for s in out)
    if dmax / dmin > 2.0 + 1e-9:
        raise ConfigError(f"species[*].diameter spans a ratio of {dmax / dmin:g}: at most 2 is supported (the neighbour "
                          "cells follow the largest grain, so a wider ratio wastes most of each cell); narrow the sizes")
    radii = [r[3] for s in out for r in (s["template"] or [[0, 0, 0, 0.5 * s["diameter"]]])]
    if max(radii) / min(radii) > 4.0 + 1e-9:
        raise ConfigError(f"the species' spheres (clumps' components included) span a radius ratio of "
                          f"{max(radii) / min(radii):g}: at most 4 is supported (the neighbour cells follow the largest "
                          "sphere); use fewer, larger spheres in the clumps")
    return out


#: species.shape: a sphere, or a rigid clump of spheres (:mod:`jaxdem.scene.clumps`)
SHAPES = ("sphere", "clump")
_CLUMP_KEYS = ("spheres", "aspect", "flat")


def _shape(t: Table, i, d):
    """species.shape and the clump's template: ``spheres`` ([[x, y, z, r], ...]), or the
    shortcuts ``aspect`` (a line of ``n_spheres`` equal spheres) or ``flat`` (a disc),
    scaled to the volume of a sphere of the species' diameter.  Adds the template's
    resolved spheres (``template``: [[x, y, z, r]] in its principal frame), its bounding
    radius and smallest sphere radius."""
    from jaxdem.scene.clumps import species_template

    given = [k for k in _CLUMP_KEYS if t.has(k)]
    shape = t.choice("shape", SHAPES, "clump" if given else "sphere")
    where = f"species[{i}]"
    if shape == "sphere":
        if given or t.has("n_spheres"):
            k = given[0] if given else "n_spheres"
            raise ConfigError(f"{where}.{k} is for shape = 'clump': set {where}.shape = 'clump' or remove {k}")
        t.out.update(template=None, bound_radius=0.5 * d, min_radius=0.5 * d)
        return
    if len(given) != 1:
        raise ConfigError(f"{where}.shape = 'clump' needs exactly one of spheres (a list of [x, y, z, r]), aspect "
                          f"(length over width, a line of spheres) or flat (width over thickness, a disc); "
                          f"{'got ' + ' and '.join(given) if given else 'none is given'}")
    n = t.int("n_spheres", 3, ge=2)
    if t.has("n_spheres") and given[0] != "aspect":
        raise ConfigError(f"{where}.n_spheres is for aspect (the line's spheres); remove it")
    spheres = None
    if given[0] == "spheres":
        spheres = t.raw("spheres")
        ok = isinstance(spheres, list) and spheres and all(
            isinstance(r, list) and len(r) == 4 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                       and math.isfinite(v) for v in r) for r in spheres)
        if not ok:
            raise ConfigError(f"{where}.spheres must be a non-empty list of [x, y, z, r] numbers, e.g. "
                              "[[-0.25, 0, 0, 0.4], [0.25, 0, 0, 0.4]]")
        bad = [k for k, r in enumerate(spheres) if not r[3] > 0]
        if bad:
            raise ConfigError(f"{where}.spheres[{bad[0]}] has radius {spheres[bad[0]][3]:g}: every sphere's r must be > 0")
        spheres = [[float(v) for v in r] for r in spheres]
    elif given[0] == "aspect":
        t.num("aspect", gt=0)
        if not t.out["aspect"] >= 1:
            raise ConfigError(f"{where}.aspect = {t.out['aspect']:g} must be >= 1 (length over width; 1 is the sphere)")
    else:
        t.num("flat", gt=0)
        if not 1 <= t.out["flat"] <= 10:
            raise ConfigError(f"{where}.flat = {t.out['flat']:g} must be in 1..10 (width over thickness; 1 is the sphere)")
    if given[0] == "aspect" and not t.out["aspect"] <= 10:
        raise ConfigError(f"{where}.aspect = {t.out['aspect']:g} must be <= 10: a longer grain needs more than "
                          "n_spheres along it to stay smooth")
    try:
        tpl = species_template(d, spheres=spheres, aspect=t.out.get("aspect"), flat=t.out.get("flat"), n=n)
    except ValueError as e:
        raise ConfigError(f"{where}: {e}") from None
    if tpl.accuracy > 1e-3:
        raise ConfigError(f"{where}.spheres: the mass properties of this union came out only to {tpl.accuracy:.1e}: "
                          "the spheres are too many or too thin for the quadrature; use fewer, larger spheres")
    off = np.asarray(tpl.offsets)
    r = np.asarray(tpl.radii)
    t.out.update(template=[[*map(float, o), float(rr)] for o, rr in zip(off, r)],
                 bound_radius=float(np.max(np.linalg.norm(off, axis=1) + r)), min_radius=float(r.min()))


def species_counts(species, N):
    """Grains per species: round(fraction N), the largest fraction taking the remainder;
    every species gets at least one grain (else an error naming channel.N)."""
    n = [int(round(s["fraction"] * N)) for s in species]
    big = max(range(len(species)), key=lambda i: species[i]["fraction"])
    n[big] += N - sum(n)
    for s, k in zip(species, n):
        if k < 1:
            raise ConfigError(f"species {s['name']!r} (fraction {s['fraction']:g}) gets no grain of channel.N = {N}; "
                              "raise channel.N or its fraction")
    return n


def dmax_of(species):
    """The largest grain diameter (1 without [[species]])."""
    return max(s["diameter"] for s in species) if species else 1.0

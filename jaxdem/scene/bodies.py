"""The bodies of a scene file: walls (planes, polygons, rectangles, boxes) and particles
(explicit lists or a lattice generator)."""

from __future__ import annotations

import difflib
from typing import TypedDict

import numpy as np

from jaxdem.scene.reader import ConfigError, Table, per_grain, show_value, vec3_list, vec3_per_grain
from jaxdem.scene.schema import BOX_FACES, DEFAULT_DENSITY, MASS_HINT, MASS_RANGE, WALL_COMMON, WALL_KIND_KEYS
from jaxdem.scene.sections import material_index, motion_section


def in_mass_range(vals, path):
    """Each mass (or density) of ``vals`` (a number or a list) inside :data:`MASS_RANGE`."""
    for i, x in enumerate(vals if isinstance(vals, list) else [vals]):
        if not MASS_RANGE[0] <= x <= MASS_RANGE[1]:
            where = f"{path}[{i}]" if isinstance(vals, list) else path
            raise ConfigError(f"{where} = {x:g} is outside {MASS_RANGE[0]:g}..{MASS_RANGE[1]:g}: {MASS_HINT}")
    return vals


def walls_section(lst, M, names, tu):
    from jaxdem.engine import walls as wl

    if lst is None:
        return [], []
    if not isinstance(lst, list) or not all(isinstance(w, dict) for w in lst):
        raise ConfigError("walls must be an array of tables: write one [[walls]] header per wall")
    built, resolved = [], []
    for i, w in enumerate(lst):
        path = f"walls[{i}]"
        kinds = tuple(WALL_KIND_KEYS)
        if "kind" not in w:
            raise ConfigError(f"{path}.kind is required: one of {', '.join(map(repr, kinds))}")
        kind = w["kind"]
        if not isinstance(kind, str) or kind not in kinds:
            close = difflib.get_close_matches(str(kind), kinds, n=1)
            raise ConfigError(f"{path}.kind = {kind!r} is not one of {', '.join(map(repr, kinds))}"
                              + (f"; did you mean {close[0]!r}?" if close else ""))
        t = Table(w, path, "walls", allowed=WALL_COMMON + WALL_KIND_KEYS[kind])
        t.out["kind"] = kind
        name = t.str("name", "box" if kind == "box" else f"wall{i}")
        mat = material_index(w.get("material", 0), f"{path}.material", M, names)
        t.out["material"] = mat
        move = None
        if t.has("motion"):
            mt = t.table("motion", "walls.motion", {})
            move = motion_section(mt, tu)
            t.out["motion"] = mt.out
        try:
            if kind == "plane":
                o = t.vec3("origin", hint=": a point of the plane, e.g. origin = [0, 0, 0]")
                n = t.vec3("normal", hint=": the unit normal pointing into the domain, e.g. normal = [0, 0, 1]")
                if not any(n):
                    raise ConfigError(f"{path}.normal must be non-zero")
                built.append(wl.plane(o, n, move=move, material=mat, name=name))
            elif kind == "polygon":
                v = vec3_list(t.raw("vertices", hint=": the polygon's vertices in order, [[x, y, z], ...] (>= 3)"),
                              f"{path}.vertices", 3)
                t.out["vertices"] = v
                built.append(wl.polygon(v, move=move, material=mat, name=name))
            elif kind == "rectangle":
                c, u, v = t.vec3("center"), t.vec3("u"), t.vec3("v")
                hu, hv = t.num("half_u", gt=0), t.num("half_v", gt=0)
                nu_, nv_ = np.linalg.norm(u), np.linalg.norm(v)
                if not (nu_ > 0 and nv_ > 0) or abs(np.dot(u, v)) > 1e-9 * nu_ * nv_:
                    raise ConfigError(f"{path}.u and {path}.v must be non-zero and orthogonal")
                built.append(wl.rectangle(c, u, v, hu, hv, move=move, material=mat, name=name))
            else:  # box
                lo, hi = t.vec3("lo"), t.vec3("hi")
                if any(h <= l for l, h in zip(lo, hi)):
                    raise ConfigError(f"{path}.hi {hi} must exceed {path}.lo {lo} in every coordinate")
                omit = t.raw("omit", [])
                if not isinstance(omit, list) or any(f not in BOX_FACES for f in omit):
                    raise ConfigError(f"{path}.omit must be a list of faces from {list(BOX_FACES)}, got {omit!r}")
                t.out["omit"] = list(omit)
                for ax in range(3):
                    nrm = [0.0, 0.0, 0.0]
                    nrm[ax] = 1.0
                    for face, o, n in ((BOX_FACES[2 * ax], lo, nrm), (BOX_FACES[2 * ax + 1], hi, [-x for x in nrm])):
                        if face not in omit:
                            built.append(wl.plane(o, n, move=move, material=mat, name=f"{name}.{face}"))
                if len(omit) == 6:
                    raise ConfigError(f"{path}.omit leaves no face of the box")
        except ConfigError:
            raise
        except ValueError as err:
            raise ConfigError(f"{path}: {err}") from None
        resolved.append(t.out)
    return built, resolved


def _lattice(g: Table, domain, seed):
    g.choice("kind", ("lattice",), "lattice")
    n = g.int("n", ge=1)
    lo = g.vec3("lo", domain[0])
    hi = g.vec3("hi", domain[1])
    if lo is None or hi is None:
        raise ConfigError(f"{g.p('lo')} and {g.p('hi')} are required (the box to fill), unless scene.domain_lo/hi are given")
    R = g.num("radius", 0.5, gt=0)
    a_rel = g.num("spacing", 1.05, ge=1)
    a = a_rel * 2 * R
    jit = g.num("jitter", 0.0, ge=0)
    if jit > (a - 2 * R) / 2 + 1e-12:
        raise ConfigError(f"{g.p('jitter')} = {jit:g} can make grains overlap: at spacing {a_rel:g} it must be "
                          f"<= (spacing - 1) * diameter / 2 = {(a - 2 * R) / 2:.4g}")
    s = g.int("seed", seed, ge=0)
    vstd = g.num("velocity_std", 0.0, ge=0)
    ext = np.asarray(hi) - np.asarray(lo)
    if np.any(ext <= 0):
        raise ConfigError(f"{g.p('hi')} {hi} must exceed {g.p('lo')} {lo} in every coordinate")
    counts = np.floor(ext / a + 1e-9).astype(int)
    cap = int(np.prod(counts))
    if n > cap:
        raise ConfigError(
            f"{g.p('n')} = {n} grains do not fit in the box {lo}..{hi} at spacing {a_rel:g} diameters "
            f"({counts[0]} x {counts[1]} x {counts[2]} = {cap} sites); enlarge the box, reduce spacing or n"
        )
    k = np.arange(n)
    ix = k % counts[0]
    iy = (k // counts[0]) % counts[1]
    iz = k // (counts[0] * counts[1])
    pos = np.asarray(lo) + (np.stack([ix, iy, iz], axis=1) + 0.5) * a
    rng = np.random.default_rng(s)
    if jit > 0:
        pos = pos + rng.uniform(-jit, jit, size=pos.shape)
    vel = np.zeros_like(pos)
    if vstd > 0:
        vel = rng.normal(0.0, vstd, size=pos.shape)
        if n > 1:
            vel -= vel.mean(axis=0)
    g.out["sites"] = counts.tolist()
    return pos, vel, R


class Grains(TypedDict):
    """The grains of [particles], as :func:`jaxdem.make_state` takes them (one of density
    and mass is None)."""

    pos: np.ndarray
    vel: np.ndarray
    omega: np.ndarray
    radius: np.ndarray
    density: np.ndarray | None
    mass: np.ndarray | None
    material: np.ndarray
    active: np.ndarray


def particles_section(t: Table | None, scene, M, names) -> tuple[Grains, dict]:
    if t is None:
        raise ConfigError("the [particles] section is missing: give particles.pos = [[x, y, z], ...] or "
                          "particles.generate = {kind = \"lattice\", n = .., lo = [..], hi = [..]}")
    if t.has("generate"):
        clash = [k for k in ("pos", "vel", "omega", "radius", "active") if t.has(k)]
        if clash:
            raise ConfigError(
                f"particles.generate and particles.{clash[0]} are exclusive: the generator sets the grains"
                + (" (use particles.generate.radius)" if clash[0] == "radius" else "")
                + (" (use particles.generate.velocity_std)" if clash[0] == "vel" else "")
            )
        g = t.table("generate", "particles.generate", {})
        pos, vel, R = _lattice(g, (scene["domain_lo"], scene["domain_hi"]), scene["seed"])
        t.out["generate"] = g.out
        N = len(pos)
        omega = np.zeros_like(pos)
        radius = np.full(N, R)
        active = np.ones(N, bool)
    else:
        if not t.has("pos"):
            raise ConfigError(
                "particles.pos is required (a list of 3-vectors, one per grain), or give particles.generate = {...}"
            )
        pos = np.asarray(vec3_list(t.d["pos"], "particles.pos"))
        t.out["pos"] = pos.tolist()
        N = len(pos)
        vel = np.broadcast_to(vec3_per_grain(t.d["vel"], "particles.vel", N), (N, 3)) if t.has("vel") else np.zeros((N, 3))
        omega = (np.broadcast_to(vec3_per_grain(t.d["omega"], "particles.omega", N), (N, 3)) if t.has("omega")
                 else np.zeros((N, 3)))
        t.out["vel"] = np.asarray(vel).tolist()
        t.out["omega"] = np.asarray(omega).tolist()
        r = per_grain(t.d.get("radius", 0.5), "particles.radius", N)
        t.out["radius"] = r
        radius = np.broadcast_to(np.asarray(r, float), (N,))
        a = t.d.get("active", True)
        if isinstance(a, bool):
            active = np.full(N, a)
        elif isinstance(a, list) and len(a) == N and all(isinstance(x, bool) for x in a):
            active = np.asarray(a)
        else:
            raise ConfigError(f"particles.active must be true/false or a list of {N} bools, got {show_value(a)}")
        t.out["active"] = a
    if t.has("density") and t.has("mass"):
        raise ConfigError("give either particles.density or particles.mass, not both")
    density = mass = None
    if t.has("mass"):
        m = in_mass_range(per_grain(t.d["mass"], "particles.mass", N), "particles.mass")
        mass = np.broadcast_to(np.asarray(m, float), (N,))
        t.out["mass"] = t.d["mass"]
    else:
        d = in_mass_range(per_grain(t.d.get("density", DEFAULT_DENSITY), "particles.density", N), "particles.density")
        density = np.broadcast_to(np.asarray(d, float), (N,))
        t.out["density"] = d
    mv = t.d.get("material", 0)
    if isinstance(mv, list):
        if len(mv) != N:
            raise ConfigError(
                f"particles.material has {len(mv)} entries but there are {N} grains; give one per grain or a single value"
            )
        material = np.asarray([material_index(x, f"particles.material[{i}]", M, names) for i, x in enumerate(mv)], np.int32)
    else:
        material = np.full(N, material_index(mv, "particles.material", M, names), np.int32)
    t.out["material"] = material.tolist() if isinstance(mv, list) else int(material[0])
    t.out["n"] = N
    grains = Grains(pos=np.asarray(pos, float), vel=np.asarray(vel, float), omega=np.asarray(omega, float),
                    radius=np.asarray(radius, float), density=density, mass=mass, material=material, active=active)
    return grains, t.out

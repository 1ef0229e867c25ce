"""A resolved channel scene -> the engine's spec and params (and the chamber geometry)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from jaxdem.engine.spec import Motion, SceneSpec, make_params
from jaxdem.engine.state import make_state
from jaxdem.scene.channel import PARALLEL_H
from jaxdem.scene.reader import ConfigError
from jaxdem.scene.sections import with_kernel


def pour_seed(cfg) -> int:
    """``run.pour_seed``, or ``scene.seed`` when it is not given."""
    ps = cfg["run"].get("pour_seed")
    return int(cfg["scene"]["seed"] if ps is None else ps)


def mixture(cfg):
    """The [[species]] of a mixture (two or more: exits, flows and R̂ are then counted per
    species), or None (one species, or none given)."""
    sp = cfg.get("species")
    return sp if sp and len(sp) > 1 else None


def max_radius(cfg) -> float:
    """The largest sphere radius of the scene, clumps' components included (the neighbour
    cells and the insertion clearance follow it)."""
    sp = cfg.get("species")
    if not sp:
        return 0.5
    return max(max(r[3] for r in s["template"]) if s.get("template") else 0.5 * s["diameter"] for s in sp)


def bound_radius(cfg) -> float:
    """The radius of the sphere about its centre of mass that holds the largest grain (a
    clump's spheres included): the pour's lattice spacing follows it."""
    sp = cfg.get("species")
    return max(s.get("bound_radius", 0.5 * s["diameter"]) for s in sp) if sp else 0.5


def clumps(cfg) -> bool:
    """Some [[species]] is a rigid clump: the scene's grains are bodies, and the State's
    grains their spheres (:mod:`jaxdem.engine.clump_step`)."""
    return any(s.get("template") for s in cfg.get("species") or ())


def templates(cfg):
    """One :class:`jaxdem.scene.clumps.Template` per species (a sphere species: the
    one-sphere template)."""
    from jaxdem.scene.clumps import Template

    out = []
    for s in cfg["species"]:
        tpl = s.get("template") or [[0.0, 0.0, 0.0, 0.5 * s["diameter"]]]
        a = np.asarray(tpl, float)
        out.append(Template.from_spheres(a[:, :3], a[:, 3]))
    return out


def n_spheres(cfg, N) -> int:
    """The State's grain count: N, or for clumps the spheres of all N bodies."""
    if not clumps(cfg):
        return N
    return int(sum(k * len(s["template"] or [0]) for k, s in zip(cfg["channel"]["N_species"], cfg["species"])))


def species_of_grains(cfg):
    """Each grain's species index, dealt in a random order drawn from the pour seed."""
    mat = np.repeat(np.arange(len(cfg["species"]), dtype=np.int32), cfg["channel"]["N_species"])
    np.random.default_rng(10_007 + pour_seed(cfg)).shuffle(mat)
    return mat


def grains(cfg, N=None):
    """Per-grain radius, mass and material (= species index) of a channel scene, as
    :func:`jaxdem.make_state` takes them.  Species are dealt to the grain slots in a
    random order drawn from the pour seed, so re-insertion (lowest waiting slot first)
    feeds the mixture in its fractions.  One species: the unit grain (scalars)."""
    sp = cfg.get("species")
    if not sp:  # make_state's defaults (the unit grain's mass is (6/pi)(4/3)pi/8 in floating point:
        return {}  # runs without [[species]] keep their numbers bit for bit)
    mat = species_of_grains(cfg)
    d = np.array([s["diameter"] for s in sp])[mat]
    m = np.array([s["mass"] for s in sp])[mat]
    return {"radius": 0.5 * d, "mass": m, "material": mat}


def channel_state(cfg, spec, pos, vel=None, omega=None, active=None, q=None, seed=0):
    """The State of the scene's grains at ``pos`` (N, 3) etc.: :func:`jaxdem.make_state`
    with the scene's grains (:func:`grains`), or for clumps
    :func:`jaxdem.engine.clump_step.make_clump_state` with the bodies' centres, velocities,
    space-frame angular velocities, orientations ``q`` (N, 4; default: a random one per
    body, drawn from the pour seed) and ``active`` per body."""
    if not spec.n_bodies:
        return make_state(spec, pos=pos, vel=vel, omega=omega, active=active, **grains(cfg), seed=seed)
    import jax.numpy as jnp

    from jaxdem.engine.clump_step import make_clump_state
    from jaxdem.engine.state import replace

    kind = species_of_grains(cfg)
    if q is None:
        g = np.random.default_rng(20_011 + pour_seed(cfg)).normal(size=(len(kind), 4))
        q = g / np.linalg.norm(g, axis=1, keepdims=True)
    rho = np.array([6.0 / math.pi * s["density"] for s in cfg["species"]])[kind]  # mass = density d^3
    st = make_clump_state(spec, templates(cfg), kind, pos, q=q, vel=vel, omega=omega, density=rho, material=kind,
                          seed=seed)
    if active is not None:
        assert st.bodies is not None
        st = replace(st, active=jnp.asarray(np.asarray(active, bool)[np.asarray(st.bodies.of)]))
    return st


def grain_arrays(st) -> dict:
    """The state's grains as numpy arrays (pos, vel, omega, active; for clumps the
    bodies': centre of mass, space-frame angular velocity, and their orientations q),
    what :func:`channel_state` takes back."""
    b = st.bodies
    if b is None:
        return {"pos": np.asarray(st.pos), "vel": np.asarray(st.vel), "omega": np.asarray(st.omega),
                "active": np.asarray(st.active)}
    from jaxdem.engine import rigid

    first = np.asarray(b.members[:, 0])
    w = np.asarray(rigid.angular_velocity(b.q, b.L, b.moments))
    return {"pos": np.asarray(b.pos), "vel": np.asarray(b.vel), "omega": w, "active": np.asarray(st.active)[first],
            "q": np.asarray(b.q)}


def _mu_matrix(sp, mu_walls):
    """(S+1, S+1) Coulomb coefficients: like pairs mu_s, unlike pairs the mean, grain-wall
    mu_wall_s (the last row and column; wall-wall unused)."""
    S = len(sp)
    mu = np.full((S + 1, S + 1), float(mu_walls))
    for a in range(S):
        for b in range(S):
            mu[a, b] = 0.5 * (sp[a]["mu"] + sp[b]["mu"])
        mu[a, S] = mu[S, a] = sp[a]["mu_wall"]
    return mu


def _chamber(geo, ch, R=0.5):
    kw: dict[str, Any] = dict(wall_height=ch["wall_height"], lid=ch["lid"], insert_lo=ch["insert_lo"],
                              insert_hi=ch["insert_hi"], n_candidates=ch["n_candidates"], max_insert=ch["max_insert"],
                              A=ch["A"], R=R)
    if ch["kind"] != "zigzag":
        kw["side_walls"] = ch["side_walls"]
    if ch["kind"] == "micro_sorter" and ch.get("shoulders"):
        kw["shoulders"] = True
    if ch["kind"] == "zigzag":
        from jaxdem.scene.zigzag import zigzag_channel

        return zigzag_channel(k=ch["k"], variant=ch["variant"], U=ch["U"], L=ch["L"], phi_deg=ch["phi_deg"],
                              theta_deg=ch["theta_deg"], H=ch["H"], **kw)
    if ch["kind"] == "micro_sorter":
        return geo.micro_sorter(U=ch["U"], L=ch["L"], phi_deg=ch["phi_deg"], theta_deg=ch["theta_deg"], H=ch["H"], **kw)
    if ch["kind"] == "parallel":
        return geo.parallel_channel(L=ch["L"], H=ch["H"] or PARALLEL_H, theta_deg=ch["theta_deg"], **kw)
    # vibrated along the incline: the block need not clear the side walls by A
    return geo.inclined_channel(L=ch["L"], H=ch["H"] or PARALLEL_H, theta_deg=ch["theta_deg"], **{**kw, "A": 0.0})


def build(cfg: dict):
    """(spec, params, channel, N, nu) from a resolved channel config
    (:func:`jaxdem.scene.resolve_channel`)."""
    from jaxdem.engine import walls as wl
    from jaxdem.scene import geometry as geo

    ch, sc, co, gd = cfg["channel"], cfg["scene"], cfg["contact"], cfg["guard"]
    sp = cfg.get("species")
    R = max_radius(cfg)
    try:
        channel = _chamber(geo, ch, R)
    except ValueError as err:
        raise ConfigError(str(err) if str(err).startswith("channel") else f"channel: {err}") from None
    if ch.get("feed_rate") is not None:  # the feed caps the insertions (ExitSpec.feed_rate)
        assert channel.exits is not None  # every channel builder gives its exits
        channel.exits = dataclasses.replace(channel.exits, feed_rate=float(ch["feed_rate"]))
    N = int(ch["N_resolved"])
    nu = ch["nu_resolved"]
    walls = tuple(w[0] for w in channel.walls)
    mix: dict[str, Any] = {}
    mu = co["mu"]
    if sp:  # materials: one per species, the walls' last
        S = len(sp)
        walls = tuple(dataclasses.replace(w, material=S) for w in walls)
        mix = dict(n_materials=S + 1, n_species=S, max_radius=R)
        mu = _mu_matrix(sp, co["mu"])
    if clumps(cfg):
        mix["n_bodies"] = N
    spec = SceneSpec(
        n=n_spheres(cfg, N), normal=co["normal"], damping=co["damping"], tangential=co["tangential"],
        clamp_normal=co["clamp_normal"],
        onset=co["onset"], wall_model=co["wall_model"], wall_lever=co["wall_lever"], walls=walls, frame=sc["frame"],
        neighbor=sc["neighbor"],
        domain_lo=channel.domain_lo, domain_hi=channel.domain_hi, skin=sc["skin"], dtype=sc["dtype"],
        capacity_multiplier=sc["capacity_multiplier"], check_every=sc["check_every"], reorder=sc["reorder"],
        exits=channel.exits, max_overlap=gd["max_overlap"], check_domain=gd["check_domain"], **mix,
    )
    spec = with_kernel(spec, co["kernel"])
    drive = Motion(A=ch["A"], nu=nu,
                   phase=0.0, direction=channel.vib_direction)  # pyright: ignore[reportArgumentType]  # make_params casts them
    wparams = [w[1] for w in channel.walls]
    if sc["frame"] == "lab":  # the walls move instead of the frame
        spec = spec.replace(walls=tuple(dataclasses.replace(s, moving=True) for s in spec.walls))
        wparams = [p.replace(motion=wl.motion(ch["A"], nu, channel.vib_direction)) for p in wparams]
    params = make_params(
        spec, dt=sc["dt"], gravity=channel.gravity, hertz_k=co["hertz_k"], poisson=co["poisson"], k_n=co["k_n"],
        gamma_n=co["gamma_n"], e=co["e"], A_visc=co["A_visc"], epsilon=co["epsilon"], gamma_t=co["gamma_t"],
        mu=mu, k_t=co["k_t"], walls=tuple(wparams), drive=drive, seed=sc["seed"],
    )
    return spec, params, channel, N, nu


def area_fraction(channel, N, d2=1.0):
    """eta of N grains on the channel's base (eq. 5.4; a zigzag's base is k chambers);
    ``d2``: the fraction-weighted squared diameter of a mixture."""
    from jaxdem.scene import geometry as geo

    k = getattr(channel, "k", 1) or 1
    Hc = channel.chamber_H if getattr(channel, "chamber_H", None) else channel.H
    return geo.area_fraction(N, channel.U, channel.L, channel.phi, H=Hc) * d2 / k


def check_time_step(cfg: dict, built=None):
    """The time-step check ``jaxdem run`` makes (:func:`jaxdem.engine.timestep.check_dt`), on the
    scene's own grains: a state holding every species (masses, radii and materials as the
    run deals them, at rest), so every pair of grain kinds and each kind against every wall
    is checked.  ``built``: :func:`build`'s result, when it is at hand.  Returns (t_c,
    steps per contact), or None with ``guard.check_dt = false``; raises
    :class:`jaxdem.engine.timestep.TimeStepError`."""
    from jaxdem.engine.timestep import TimeStepError, check_dt

    gd = cfg["guard"]
    if not gd["check_dt"]:
        return None
    spec, params, _, N, _ = built or build(cfg)
    st = channel_state(cfg, spec, np.zeros((N, 3)))  # the check needs masses and radii, not positions
    try:
        return check_dt(spec, params, st, v_impact=gd["impact_velocity"], min_steps=gd["min_steps_per_contact"])
    except TimeStepError as err:
        raise TimeStepError(f"scene.dt: {err}") from None

"""A general scene file -> :class:`Scene`: the engine's spec, params and initial state,
plus the run settings and the resolved configuration (:func:`load_scene`)."""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jaxdem.scene.bodies import particles_section, walls_section
from jaxdem.scene.reader import ConfigError, Table, apply_overrides, read_toml, warner
from jaxdem.scene.schema import DEFAULT_TIME_UNIT_S
from jaxdem.scene.sections import (
    contact_section,
    default_every,
    exits_section,
    gravity_section,
    guard_section,
    materials_section,
    motion_section,
    output_section,
    scene_section,
    with_kernel,
)


@dataclass
class Scene:
    """A loaded scene: what :func:`jaxdem.engine.run.simulate` needs, plus the run settings.

    spec, params, state: the engine's static spec, parameters and initial state.
    n_steps, record_every, observables: the run; outputs: {"trajectory": path or None}.
    guard: {"check_dt", "impact_velocity", "min_steps_per_contact", "max_overlap",
    "check_domain"}.  config: the resolved configuration (JSON-serialisable, every
    default filled in, frequencies in both nu and Hz).  warnings: the ConfigWarnings.
    """

    name: str
    spec: Any
    params: Any
    state: Any
    n_steps: int
    record_every: int
    observables: tuple
    outputs: dict
    guard: dict
    config: dict
    time_unit_s: float = DEFAULT_TIME_UNIT_S
    chunk_steps: int = 2000
    warnings: list = field(default_factory=list)
    source: str | None = None

    @property
    def dt(self) -> float:
        return float(self.params.dt)

    @property
    def duration(self) -> float:
        return self.n_steps * self.dt

    @property
    def n(self) -> int:
        return self.spec.n

    def check_dt(self):
        """The time-step check (raises jaxdem.engine.timestep.TimeStepError); returns (t_c, steps
        per contact).  Runs whatever guard.check_dt says."""
        from jaxdem.engine.timestep import check_dt

        return check_dt(
            self.spec, self.params, self.state, v_impact=self.guard["impact_velocity"],
            min_steps=self.guard["min_steps_per_contact"],
        )

    def contact_time(self):
        """(t_c, v_impact) at the guard's expected impact velocity."""
        from jaxdem.engine.timestep import contact_time, expected_impact_speed

        v = self.guard["impact_velocity"]
        if v is None:
            v = expected_impact_speed(self.spec, self.params, self.state)
        return contact_time(self.spec, self.params, self.state, v), v

    def run(self, n_steps: int | None = None, *, record_every: int | None = None, callback=None,
            observables=None, **kw):
        """Run the scene with :func:`jaxdem.engine.run.simulate`; returns (final state, records).

        ``n_steps`` overrides the scene's (the record interval then falls back to a
        divisor of it).  Extra keywords go to simulate."""
        from jaxdem.engine.run import simulate

        n = self.n_steps if n_steps is None else int(n_steps)
        every = record_every
        if every is None:
            every = self.record_every if n % self.record_every == 0 else default_every(n)
        if self.guard["check_dt"]:
            self.check_dt()
        return simulate(
            self.spec, self.params, self.state, n, record_every=every,
            observables=tuple(observables or self.observables), chunk_steps=kw.pop("chunk_steps", self.chunk_steps),
            callback=callback, check_dt_first=False, **kw,
        )


def _initial_checks(spec, params, st, max_overlap, domain):
    pos = np.asarray(st.pos, float)
    R = np.asarray(st.radius, float)
    act = np.asarray(st.active, bool)
    idx = np.nonzero(act)[0]
    if domain[0] is not None:
        lo, hi = np.asarray(domain[0]), np.asarray(domain[1])
        out = np.any((pos[idx] < lo) | (pos[idx] > hi), axis=1)
        if out.any():
            k = int(idx[np.argmax(out)])
            raise ConfigError(f"particle {k} at {pos[k].tolist()} is outside the domain scene.domain_lo {lo.tolist()} .. "
                              f"scene.domain_hi {hi.tolist()}; move it or enlarge the domain")
    if max_overlap is None:
        return
    if len(idx) > 1 and len(idx) <= 20000:
        p, r = pos[idx], R[idx]
        B = 1024
        for s in range(0, len(idx), B):
            d = np.linalg.norm(p[s:s + B, None, :] - p[None, :, :], axis=-1)
            xi = r[s:s + B, None] + r[None, :] - d
            rel = xi / (2 * np.minimum(r[s:s + B, None], r[None, :]))
            ii = np.arange(s, min(s + B, len(idx)))
            rel[ii - s, ii] = -np.inf
            if rel.max() > max_overlap:
                a, b = np.unravel_index(np.argmax(rel), rel.shape)
                i, j = sorted((int(idx[a + s]), int(idx[b])))
                raise ConfigError(
                    f"particles {i} and {j} overlap by {rel.max():.3g} of the diameter at t = 0 "
                    f"(more than guard.max_overlap = {max_overlap:g}); move them apart in particles.pos"
                )
    if spec.walls:
        import jax.numpy as jnp

        from jaxdem.engine import walls as wl

        for ws, wp in zip(spec.walls, params.walls):
            shift, _ = wl.offset(ws, wp, st.t)
            _, _, d = wl.foot_point(ws, wp, jnp.asarray(pos), shift)
            rel = (R - np.asarray(d)) / (2 * R)
            rel[~act] = -np.inf
            if rel.max() > max_overlap:
                i = int(np.argmax(rel))
                where = "behind" if np.asarray(d)[i] < 0 else "overlapping"
                raise ConfigError(
                    f"particle {i} at {pos[i].tolist()} is {where} wall {ws.name!r} by {rel[i]:.3g} of the diameter at t = 0 "
                    f"(more than guard.max_overlap = {max_overlap:g}); move it or the wall"
                )


def load_scene(source, *, overrides=None, strict: bool = False, check_dt: bool | None = None) -> Scene:
    """Load a scene from a TOML file path or a parsed dict.

    overrides: ``["scene.dt=1e-5", ...]`` applied before validation.
    strict: turn ConfigWarnings (keys with no effect) into ConfigErrors.
    check_dt: run the time-step check now (default: guard.check_dt); raises
    :class:`jaxdem.engine.timestep.TimeStepError`.
    Raises :class:`ConfigError` for every invalid input.
    """
    from jaxdem.engine.spec import SceneSpec, make_params
    from jaxdem.engine.state import make_state

    if isinstance(source, dict):
        cfg, default_name, src = copy.deepcopy(source), "scene", None
    elif isinstance(source, (str, os.PathLike)):
        cfg, default_name, src = read_toml(source), Path(source).stem, str(source)
    else:
        raise TypeError(f"load_scene takes a path or a dict, got {type(source).__name__}")
    cfg = apply_overrides(cfg, overrides)

    warn, msgs = warner(strict, stacklevel=3)

    top = Table(cfg, "", "")
    if "sweep" in cfg:
        raise ConfigError("sweep: a [sweep] varies a channel scene file (one with [channel]), not a general scene; "
                          "remove [sweep], or write the scene as a channel scene file for jaxdem sweep")
    if "scene" not in cfg:
        raise ConfigError(
            "the [scene] section is missing: it needs at least dt and duration, e.g.\n[scene]\ndt = 1e-4\nduration = 1.0"
        )
    sc = scene_section(top.table("scene", "scene", {}), default_name)
    tu = sc["time_unit_s"]
    mats, names = materials_section(cfg.get("materials"))
    M = max(1, len(mats))
    ct = contact_section(top.table("contact", "contact", {}), mats, M, warn)
    g, gres = gravity_section(top.table("gravity", "gravity"))
    built, wres = walls_section(cfg.get("walls"), M, names, tu)
    drive = None
    dres = None
    if "drive" in cfg:
        dt_ = top.table("drive", "drive", {})
        drive = motion_section(dt_, tu)
        dres = dt_.out
        if sc["frame"] != "drive":
            warn("[drive] has no effect with scene.frame = 'lab'; set scene.frame = 'drive' or remove [drive]")
    elif sc["frame"] == "drive":
        raise ConfigError("scene.frame = 'drive' needs a [drive] section: A, nu (or frequency_hz), direction")
    parts, pres = particles_section(top.table("particles", "particles"), sc, M, names)
    N = pres["n"]
    exits, eres = exits_section(top.table("exits", "exits"))
    out = output_section(top.table("output", "output"), sc["n_steps"], sc["dt"], warn)
    has_domain = sc["domain_lo"] is not None
    gd = guard_section(top.table("guard", "guard"), has_domain, warn)

    rmax = float(np.max(parts["radius"]))
    if sc["max_radius"] is not None and sc["max_radius"] < rmax:
        raise ConfigError(f"scene.max_radius = {sc['max_radius']:g} is smaller than the largest particle radius {rmax:g}; "
                          "raise it or leave it out")
    max_radius = sc["max_radius"] or rmax
    sc["max_radius"] = max_radius

    try:
        spec = SceneSpec(
            n=N, normal=ct["normal"], damping=ct["damping"], tangential=ct["tangential"], clamp_normal=ct["clamp_normal"],
            onset=ct["onset"], wall_model=ct["wall_model"], wall_lever=ct["wall_lever"],
            walls=tuple(w[0] for w in built), frame=sc["frame"], neighbor=sc["neighbor"],
            domain_lo=None if not has_domain else tuple(sc["domain_lo"]),
            domain_hi=None if not has_domain else tuple(sc["domain_hi"]),
            max_radius=max_radius, skin=sc["skin"], capacity_multiplier=sc["capacity_multiplier"], check_every=sc["check_every"],
            reorder=sc["reorder"], n_materials=M, dtype=sc["dtype"], max_overlap=gd["max_overlap"],
            check_domain=gd["check_domain"], exits=exits,
        )
    except ValueError as err:
        raise ConfigError(f"invalid scene: {err}") from None
    spec = with_kernel(spec, ct["kernel"])
    sc["neighbor_resolved"] = spec.resolved_neighbor
    if spec.resolved_neighbor == "all_pairs" and N > 1 and any(
        k in cfg["scene"] for k in ("skin", "capacity_multiplier", "check_every", "reorder")
    ):
        warn("scene.skin / scene.capacity_multiplier / scene.check_every / scene.reorder have no effect "
             "with the all-pairs neighbour search")

    as_arr = lambda v: np.asarray(v, float)
    try:
        params = make_params(
            spec, dt=sc["dt"], gravity=g,
            Y=as_arr(ct["Y"]), poisson=as_arr(ct["poisson"]),
            k_n=as_arr(ct["k_n"]), gamma_n=as_arr(ct["gamma_n"]), e=as_arr(ct["e"]), A_visc=as_arr(ct["A_visc"]),
            epsilon=as_arr(ct["epsilon"]), gamma_t=as_arr(ct["gamma_t"]), mu=as_arr(ct["mu"]), k_t=as_arr(ct["k_t"]),
            walls=tuple(w[1] for w in built), drive=drive, seed=sc["seed"],
        )
        state = make_state(
            spec, parts["pos"], vel=parts["vel"], omega=parts["omega"], radius=parts["radius"],
            density=parts["density"], mass=parts["mass"], material=parts["material"], active=parts["active"],
            seed=sc["seed"],
        )
    except ValueError as err:
        raise ConfigError(f"invalid scene: {err}") from None
    _initial_checks(spec, params, state, gd["max_overlap"], (sc["domain_lo"], sc["domain_hi"]))

    resolved: dict[str, Any] = {"scene": sc, "contact": ct}
    if mats:
        resolved["materials"] = mats
    resolved["gravity"] = gres
    resolved["walls"] = wres
    if dres is not None:
        resolved["drive"] = dres
    resolved["particles"] = pres
    if eres is not None:
        resolved["exits"] = eres
    resolved.update(output=out, guard=gd)

    scene = Scene(
        name=sc["name"], spec=spec, params=params, state=state, n_steps=sc["n_steps"], record_every=out["every"],
        observables=tuple(out["observables"]),
        outputs={"trajectory": out["trajectory"] or None}, guard=dict(gd), config=resolved,
        time_unit_s=tu, chunk_steps=sc["chunk_steps"], warnings=msgs, source=src,
    )
    if check_dt if check_dt is not None else gd["check_dt"]:
        tc, steps = scene.check_dt()
        gd["t_c"], gd["steps_per_contact"] = tc, steps
    return scene

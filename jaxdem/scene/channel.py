"""A channel scene file (one with ``[channel]``) -> its resolved configuration.

The same schema, readers and errors as a general scene: unknown keys get their closest
match, out-of-range values name the field and the fix, keys with no effect warn
(:class:`~.reader.ConfigWarning`; errors with ``strict=True``).  Sections: ``[channel]``
(the builder: geometry, grains, drive), ``[scene]``, ``[contact]`` and ``[guard]`` (as for
general scenes, with a channel scene's defaults: the thesis's constants) and ``[run]``
(the flow measurement).  :func:`jaxdem.scene.build.build` turns the result into the engine's
spec and params.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from jaxdem.scene.reader import ConfigError, Table, hz_to_nu, nu_to_hz, warner
from jaxdem.scene.schema import CHANNEL_SCENE_KEYS, ETA_MAX_2D, default, default_num
from jaxdem.scene.sections import contact_section, guard_section, solver_keys
from jaxdem.scene.species import dmax_of, resolve_species, species_counts

CHANNEL_KINDS = ("micro_sorter", "parallel", "inclined", "zigzag")
#: channel.start: the pour (every grain in the chamber) or an empty channel the feed fills
STARTS = ("poured", "empty")
#: the side walls end at the chamber's ends, or go on past them as planes
SIDE_WALLS = ("finite", "planes")
#: Length of the parallel and inclined channels when channel.H is not given (Sec. 4.3).
PARALLEL_H = 19.05
#: the largest chamber size (U, L, H) in grain diameters: beyond it the geometry overflows a float
MAX_SIZE = 1e6
#: fewest steps of scene.dt in one drive period: a coarser step cannot follow the sine
MIN_STEPS_PER_PERIOD = 20
#: run.trajectory: no frames, extended XYZ (OVITO, ASE) or VTK (ParaView)
TRAJECTORY_FORMATS = ("none", "xyz", "vtk")


def _scene(t: Table):
    from jaxdem.engine.spec import DTYPES, FRAMES

    d = lambda k: default("scene", k, True)
    dn = lambda k: default_num("scene", k, True)
    t.str("name", d("name"))
    t.choice("dtype", DTYPES, "float64")
    dt = t.num("dt", dn("dt"), gt=0)
    dur = t.num("duration", dn("duration"), gt=0)
    if dur < dt:
        raise ConfigError(f"scene.duration = {dur:g} is shorter than one step (scene.dt = {dt:g})")
    solver_keys(t)
    t.choice("frame", FRAMES, d("frame"))
    t.int("seed", 0, ge=0)
    return t.out


def _short_chamber(t: Table, nmax, phi_deg, H, dmax):
    """The chamber is too short or too narrow for the grains: the error blames the key that
    makes it so (a taper angle near 90 degrees gives H = (U - L) / (2 tan phi) near 0, so
    the chamber holds no grain; the fix is phi, not N)."""
    if H < 2 * dmax:
        if t.has("H"):
            raise ConfigError(f"channel.H = {H:.3g} makes the chamber shorter than two grain diameters (it holds at most "
                              f"N = {nmax} grains): give a longer channel.H")
        raise ConfigError(f"channel.phi_deg = {phi_deg:g} makes the chamber H = (U - L) / (2 tan phi) = {H:.3g} long, "
                          f"shorter than two grain diameters (it holds at most N = {nmax} grains): give a smaller "
                          f"channel.phi_deg (the thesis's chambers have 0 to 60 degrees) or give channel.H")
    if nmax < 1:
        raise ConfigError(f"the chamber (channel.L = {t.out['L']:g}, H = {H:.3g}) holds no grain: enlarge channel.L or channel.H")


def _too_many(N, eta, nmax):
    return (f"channel.N = {N} gives an area fraction eta = {eta:.3g} (eq. 5.4), more than the {ETA_MAX_2D:.3f} of the "
            f"densest packing on the base: the chamber holds at most N = {nmax}; lower channel.N or enlarge the chamber "
            f"(channel.U, channel.L, channel.H, or a smaller channel.phi_deg)")


def _channel(t: Table, tu, warn, species=None):
    from jaxdem.scene import geometry as geo

    d = lambda k: default("channel", k, True)
    dn = lambda k: default_num("channel", k, True)
    kind = t.choice("kind", CHANNEL_KINDS, d("kind"))
    taper = kind in ("micro_sorter", "zigzag")
    n_ch = 1
    if kind == "zigzag":
        from jaxdem.scene.zigzag import VARIANTS

        n_ch = t.int("k", 10, ge=1)
        t.choice("variant", VARIANTS, "tree")
        if t.num("phi_deg", dn("phi_deg"), ge=0, lt=90) == 0:
            raise ConfigError("channel.phi_deg = 0 gives a zigzag with no teeth: give phi_deg > 0, or use kind = 'parallel'")
    else:
        for key in ("k", "variant"):
            if t.has(key):
                raise ConfigError(f"channel.{key} is for channel.kind = 'zigzag' (the full channel of Fig. 1.1); "
                                  f"remove it or set kind = 'zigzag'")
    fr = t.num("feed_rate", None, gt=0)
    st = t.choice("start", STARTS, "empty" if kind == "zigzag" else "poured")
    L = t.num("L", dn("L"), gt=0, le=MAX_SIZE)
    U = t.num("U", dn("U"), gt=0, le=MAX_SIZE)
    phi_deg = t.num("phi_deg", dn("phi_deg"), ge=0, lt=90)
    t.num("theta_deg", dn("theta_deg"), gt=-90, lt=90)
    H = t.num("H", None, gt=0, le=MAX_SIZE)
    if not taper:
        for k in ("U", "phi_deg"):
            if t.has(k):
                warn(f"channel.{k} has no effect with channel.kind = {kind!r} (a parallel channel of width channel.L); remove it")
        H = H if H is not None else PARALLEL_H
        U, phi_deg = L, 0.0
    elif H is not None and phi_deg > 0:
        if t.has("U"):
            warn("channel.U has no effect when channel.H is given: U follows from H, L and phi_deg (Table 5.2); remove one")
        U = geo.upper_width_for_length(H, L, math.radians(phi_deg))
    elif H is None:
        if phi_deg == 0:
            raise ConfigError("channel.phi_deg = 0 makes a parallel chamber whose length does not follow from U and L: "
                              "give channel.H, or use channel.kind = 'parallel'")
        if not U > L:
            raise ConfigError(f"channel.U ({U:g}) must exceed channel.L ({L:g}): the chamber widens from L to U")
        H = geo.sorter_length(U, L, math.radians(phi_deg))
    else:  # H given, phi = 0
        U = L
    t.out.update(U_resolved=U, H_resolved=H)
    t.num("A", dn("A"), ge=0)
    if t.has("frequency_hz") and t.has("nu"):
        raise ConfigError("give either channel.frequency_hz or channel.nu (cycles per time unit), not both")
    if t.has("frequency_hz"):
        t.out["nu_resolved"] = hz_to_nu(t.num("frequency_hz", ge=0), tu)
        t.out["nu"] = None
    elif t.has("nu"):
        t.out["frequency_hz"] = None
        t.out["nu_resolved"] = t.num("nu", ge=0)
    else:
        raise ConfigError("channel.frequency_hz (Hz) or channel.nu (cycles per time unit) is required, e.g. frequency_hz = 5")
    t.out["frequency_hz_resolved"] = nu_to_hz(t.out["nu_resolved"], tu)
    if t.has("N") and t.has("eta"):
        raise ConfigError("give either channel.N (number of grains) or channel.eta (area fraction, eq. 5.4), not both")
    phi = math.radians(phi_deg)
    # the base area one grain covers, in unit-grain areas: the fraction-weighted d^2
    d2 = sum(s["fraction"] * s["diameter"] ** 2 for s in species) if species else 1.0
    one = geo.area_fraction(1, U, L, phi, H=H) * d2 / n_ch  # (a zigzag's base is k chambers)
    nmax = int(ETA_MAX_2D / one)
    _short_chamber(t, nmax, phi_deg, H, dmax_of(species))
    if t.has("N"):
        N = t.int("N", ge=1)
        t.out["eta"] = None
    elif t.has("eta"):
        eta = t.num("eta", gt=0, le=round(ETA_MAX_2D, 3))
        N = int(round(eta / one))
        if N < 1:
            raise ConfigError(f"channel.eta = {eta:g} is less than one grain in this chamber (one grain is eta = {one:.3g})")
        t.out["N"] = None
    else:
        raise ConfigError("channel.N (number of grains) or channel.eta (base area fraction, eq. 5.4) is required, e.g. N = 250")
    if N > nmax:
        raise ConfigError(_too_many(N, N * one, nmax))
    t.out.update(N_resolved=N, eta_resolved=N * one)
    h = t.num("wall_height", dn("wall_height"), gt=0)
    t.bool("lid", d("lid"))
    sides = t.choice("side_walls", SIDE_WALLS, d("side_walls"))
    if sides != "finite" and kind == "zigzag":
        raise ConfigError(f"channel.side_walls = {sides!r} is for one chamber; a zigzag's walls meet at its "
                          f"shoulders: leave side_walls out")
    if t.bool("shoulders", d("shoulders")) and kind != "micro_sorter":
        why = "zigzag has its own shoulders between its chambers" if kind == "zigzag" else f"{kind} channel has no wide end"
        raise ConfigError(f"channel.shoulders is for one tapered chamber (kind = 'micro_sorter'); a {why}: remove it")
    lo, hi = t.vec3("insert_lo", None), t.vec3("insert_hi", None)
    if lo is not None and hi is not None and any(b <= a for a, b in zip(lo, hi)):
        raise ConfigError(f"channel.insert_hi {hi} must exceed channel.insert_lo {lo} in every coordinate")
    if st == "empty" and fr is None:
        warn("channel.start = 'empty' without channel.feed_rate: the channel fills as fast as channel.max_insert "
             "allows (grains per step); give feed_rate (grains per time unit) for a steady feed")
    t.int("n_candidates", d("n_candidates"), ge=1)
    t.int("max_insert", d("max_insert"), ge=1)
    dmax = dmax_of(species)
    if h < dmax:
        raise ConfigError(f"channel.wall_height = {h:g} is lower than one grain diameter ({dmax:g}): raise it (default 6)")
    if species:
        t.out["N_species"] = species_counts(species, N)
    return t.out


def _run(t: Table, duration, warn, dt=None):
    d = lambda k: default("run", k, True)
    dn = lambda k: default_num("run", k, True)
    w = t.num("warmup", dn("warmup"), ge=0)
    if not w < duration:
        raise ConfigError(f"run.warmup ({w:g}) must be shorter than scene.duration ({duration:g}): no data would be "
                          "left to measure the flow; lengthen scene.duration or shorten run.warmup")
    ri = t.num("record_interval", dn("record_interval"), gt=0)
    if ri > duration - w:
        raise ConfigError(f"run.record_interval = {ri:g} is longer than the measured window ({duration - w:g}); shorten it")
    k = ri / dt if dt else 1.0
    if dt and abs(k - round(k)) > 1e-6 * max(k, 1.0):  # (without dt, k = 1)
        kk = max(1, round(k))
        warn(f"run.record_interval = {ri:g} is {k:g} steps of scene.dt = {dt:g}: records come every {kk} steps "
             f"({kk * dt:g} time units); give a whole number of steps (e.g. {kk * dt:g}) for exact record times")
    nb = t.int("n_blocks", None, ge=2)
    if nb is not None and nb * ri > duration - w:
        raise ConfigError(f"run.n_blocks = {nb} blocks of the measured window ({duration - w:g} = scene.duration - "
                          f"run.warmup) would be shorter than one record (run.record_interval = {ri:g}); give fewer blocks")
    t.num("chunk_time", dn("chunk_time"), gt=0)
    t.num("pour_ke", dn("pour_ke"), gt=0)
    t.num("pour_max_time", dn("pour_max_time"), gt=0)
    t.int("pour_seed", None, ge=0)
    sw = t.num("segregation_window", 50.0, gt=0)
    if t.has("segregation_window") and sw > duration:
        raise ConfigError(f"run.segregation_window = {sw:g} is longer than the run (scene.duration = {duration:g}); "
                          "shorten it")
    t.bool("progress", d("progress"))
    t.choice("trajectory", TRAJECTORY_FORMATS, d("trajectory"))
    ti = t.num("trajectory_interval", dn("trajectory_interval"), gt=0)
    if t.has("trajectory_interval") and ti > duration:
        raise ConfigError(f"run.trajectory_interval = {ti:g} is longer than the run (scene.duration = {duration:g}): "
                          "no frame but the first would be written; shorten it")
    if t.out["trajectory"] == "none" and t.has("trajectory_interval"):
        warn("run.trajectory_interval has no effect with run.trajectory = 'none'; set run.trajectory = 'xyz' or 'vtk' "
             "(or jaxdem run --trajectory FORMAT)")
    return t.out


def check_drive_period(nu, dt, what):
    """A ConfigError when scene.dt is longer than 1/MIN_STEPS_PER_PERIOD of a drive period
    (``nu`` in cycles per time unit; ``what``: the key and value that set it)."""
    if nu > 0 and nu * dt * MIN_STEPS_PER_PERIOD > 1:
        raise ConfigError(f"{what} has a drive period of {1 / nu:.3g} time units, only {1 / (nu * dt):.3g} steps of "
                          f"scene.dt = {dt:g} (at least {MIN_STEPS_PER_PERIOD} are needed to follow the drive): "
                          f"lower the frequency or give scene.dt <= {1 / (nu * MIN_STEPS_PER_PERIOD):.3g}")


def drive_key(ch: dict) -> str:
    """The key and value that set a resolved [channel]'s frequency, as a message names them."""
    if ch.get("frequency_hz") is not None:
        return f"channel.frequency_hz = {ch['frequency_hz']:g} Hz"
    return f"channel.nu = {ch['nu_resolved']:g}"


def resolve(cfg: dict, strict: bool = False) -> dict:
    """Validate a channel scene file (parsed TOML) and fill every default.

    Returns {"channel", "scene", "contact", "guard", "run"} with the keys as given or
    defaulted, plus the derived ``*_resolved`` values of [channel] (U, H, N, eta, nu,
    frequency_hz) and a ``warnings`` list.  Raises :class:`ConfigError` on invalid input.
    """
    if not isinstance(cfg, dict):
        raise ConfigError(f"a channel scene must be a table, got {type(cfg).__name__}")
    cfg = {k: v for k, v in copy.deepcopy(cfg).items() if k not in ("sweep", "critical", "design")}
    species_in = cfg.pop("species", None)
    warn, msgs = warner(strict)
    top = Table(cfg, "", "channel file")
    if "channel" not in cfg:
        raise ConfigError("a channel scene file needs a [channel] section (e.g. [channel] N = 250, frequency_hz = 5)")
    sc = _scene(Table(cfg.get("scene", {}), "scene", "scene", allowed=CHANNEL_SCENE_KEYS))
    sp = resolve_species(species_in)
    ch = _channel(top.table("channel", "channel", {}), sc["time_unit_s"], warn, sp)
    check_drive_period(ch["nu_resolved"], sc["dt"], drive_key(ch))
    # materials: one per species, then the walls' (the contact's constants)
    mats = [{"hertz_k": s["hertz_k"]} for s in sp] + [{}] if sp else []
    ct = contact_section(top.table("contact", "contact", {}), mats, len(mats) or 1, warn, channel=True)
    if sp is not None:
        if np.ndim(ct["mu"]) != 0:
            raise ConfigError("contact.mu as a matrix does not go with [[species]]: give species[*].mu and species[*].mu_wall")
        for s in sp:  # the contact's mu where a species gives none
            s["mu"] = float(ct["mu"]) if s["mu"] is None else s["mu"]
            s["mu_wall"] = float(ct["mu"]) if s["mu_wall"] is None else s["mu_wall"]
    gd = guard_section(top.table("guard", "guard", {}), True, warn, channel=True)
    ru = _run(top.table("run", "run", {}), sc["duration"], warn, sc["dt"])
    out = {"channel": ch, "scene": sc, "contact": ct, "guard": gd, "run": ru, "warnings": msgs}
    if sp is not None:
        out["species"] = sp
    return out


def frames_unused(rcfg: dict, command: str) -> list:
    """The :class:`ConfigWarning` messages for ``run.trajectory`` in a command that writes
    no frames (``jaxdem sweep``, ``jaxdem critical``): the key is valid, but it would
    otherwise be ignored without a word.  ``rcfg``: a resolved config."""
    fmt = rcfg["run"]["trajectory"]
    if fmt == "none":
        return []
    return [f"run.trajectory = {fmt!r} has no effect in {command}: it writes flows and statistics, no frames; "
            f"run the point you want to see with `jaxdem run FILE --trajectory {fmt} --set ...` "
            f"(or drop run.trajectory from this file)"]

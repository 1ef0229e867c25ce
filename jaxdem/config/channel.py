"""A channel scene file (one with ``[channel]``) -> its resolved configuration.

The same schema, readers and errors as a general scene: unknown keys get their closest
match, out-of-range values name the field and the fix, keys with no effect warn
(:class:`~.reader.ConfigWarning`; errors with ``strict=True``).  Sections: ``[channel]``
(the builder: geometry, grains, drive), ``[scene]``, ``[contact]`` and ``[guard]`` (as for
general scenes, with a channel scene's defaults: the thesis's constants) and ``[run]``
(the flow measurement).  :func:`jaxdem.sorter.build` turns the result into the engine's
spec and params.
"""

from __future__ import annotations

import copy
import math

from .reader import ConfigError, _T, hz_to_nu, nu_to_hz, warner
from .schema import CHANNEL_SCENE_KEYS, DEFAULT_TIME_UNIT_S, ETA_MAX_2D, default
from .sections import _contact, _guard

CHANNEL_KINDS = ("micro_sorter", "parallel", "inclined")
#: Length of the parallel and inclined channels when channel.H is not given (Sec. 4.3).
PARALLEL_H = 19.05
#: run.trajectory: no frames, extended XYZ (OVITO, ASE) or VTK (ParaView)
TRAJECTORY_FORMATS = ("none", "xyz", "vtk")


def _scene(t: _T):
    from ..spec import DTYPES, FRAMES, NEIGHBOR_MODES

    d = lambda k: default("scene", k, True)
    t.str("name", d("name"))
    t.choice("dtype", DTYPES, "float64")
    dt = t.num("dt", d("dt"), gt=0)
    dur = t.num("duration", d("duration"), gt=0)
    if dur < dt:
        raise ConfigError(f"scene.duration = {dur:g} is shorter than one step (scene.dt = {dt:g})")
    t.num("time_unit_s", DEFAULT_TIME_UNIT_S, gt=0)
    t.choice("neighbor", NEIGHBOR_MODES, "auto")
    t.num("skin", 0.3, gt=0)
    t.num("capacity_multiplier", 1.5, ge=1)
    t.choice("frame", FRAMES, d("frame"))
    t.int("seed", 0, ge=0)
    return t.out


def _channel(t: _T, tu, warn):
    from .. import geometry as geo

    d = lambda k: default("channel", k, True)
    kind = t.choice("kind", CHANNEL_KINDS, d("kind"))
    taper = kind == "micro_sorter"
    L = t.num("L", d("L"), gt=0)
    U = t.num("U", d("U"), gt=0)
    phi_deg = t.num("phi_deg", d("phi_deg"), ge=0, lt=90)
    t.num("theta_deg", d("theta_deg"), gt=-90, lt=90)
    H = t.num("H", None, gt=0)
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
    t.num("A", d("A"), ge=0)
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
    one = geo.area_fraction(1, U, L, phi, H=H)
    nmax = int(ETA_MAX_2D / one)
    if t.has("N"):
        N = t.int("N", ge=1)
        t.out["eta"] = None
    elif t.has("eta"):
        eta = t.num("eta", gt=0, le=round(ETA_MAX_2D, 3))
        N = geo.n_for_area_fraction(eta, U, L, phi, H=H)
        if N < 1:
            raise ConfigError(f"channel.eta = {eta:g} is less than one grain in this chamber (one grain is eta = {one:.3g})")
        t.out["N"] = None
    else:
        raise ConfigError("channel.N (number of grains) or channel.eta (base area fraction, eq. 5.4) is required, e.g. N = 250")
    if N > nmax:
        raise ConfigError(
            f"channel.N = {N} gives an area fraction eta = {N * one:.3g} (eq. 5.4), more than the {ETA_MAX_2D:.3f} of the "
            f"densest packing on the base: the chamber holds at most N = {nmax}; lower channel.N or enlarge the chamber")
    t.out.update(N_resolved=N, eta_resolved=N * one)
    h = t.num("wall_height", d("wall_height"), gt=0)
    t.bool("lid", d("lid"))
    lo, hi = t.vec3("insert_lo", None), t.vec3("insert_hi", None)
    if lo is not None and hi is not None and any(b <= a for a, b in zip(lo, hi)):
        raise ConfigError(f"channel.insert_hi {hi} must exceed channel.insert_lo {lo} in every coordinate")
    t.int("n_candidates", d("n_candidates"), ge=1)
    t.int("max_insert", d("max_insert"), ge=1)
    if h < 1.0:
        raise ConfigError(f"channel.wall_height = {h:g} is lower than one grain diameter: raise it (default 6)")
    return t.out


def _run(t: _T, duration, warn):
    d = lambda k: default("run", k, True)
    w = t.num("warmup", d("warmup"), ge=0)
    if not w < duration:
        raise ConfigError(f"run.warmup ({w:g}) must be shorter than scene.duration ({duration:g}): no data would be "
                          "left to measure the flow; lengthen scene.duration or shorten run.warmup")
    ri = t.num("record_interval", d("record_interval"), gt=0)
    if ri > duration - w:
        raise ConfigError(f"run.record_interval = {ri:g} is longer than the measured window ({duration - w:g}); shorten it")
    t.int("n_blocks", None, ge=2)
    t.num("chunk_time", d("chunk_time"), gt=0)
    t.num("pour_ke", d("pour_ke"), gt=0)
    t.num("pour_max_time", d("pour_max_time"), gt=0)
    t.int("pour_seed", None, ge=0)
    t.bool("progress", d("progress"))
    t.choice("trajectory", TRAJECTORY_FORMATS, d("trajectory"))
    t.num("trajectory_interval", d("trajectory_interval"), gt=0)
    if t.out["trajectory"] == "none" and t.has("trajectory_interval"):
        warn("run.trajectory_interval has no effect with run.trajectory = 'none'; set run.trajectory = 'xyz' or 'vtk' "
             "(or jaxdem run --trajectory FORMAT)")
    return t.out


def resolve(cfg: dict, strict: bool = False) -> dict:
    """Validate a channel scene file (parsed TOML) and fill every default.

    Returns {"channel", "scene", "contact", "guard", "run"} with the keys as given or
    defaulted, plus the derived ``*_resolved`` values of [channel] (U, H, N, eta, nu,
    frequency_hz) and a ``warnings`` list.  Raises :class:`ConfigError` on invalid input.
    """
    if not isinstance(cfg, dict):
        raise ConfigError(f"a channel scene must be a table, got {type(cfg).__name__}")
    cfg = {k: v for k, v in copy.deepcopy(cfg).items() if k not in ("sweep", "critical")}
    warn, msgs = warner(strict)
    top = _T(cfg, "", "channel file")
    if "channel" not in cfg:
        raise ConfigError("a channel scene file needs a [channel] section (e.g. [channel] N = 250, frequency_hz = 5)")
    sc = _scene(_T(cfg.get("scene", {}), "scene", "scene", allowed=CHANNEL_SCENE_KEYS))
    ch = _channel(top.table("channel", "channel"), sc["time_unit_s"], warn)
    ct = _contact(top.table("contact", "contact", {}), [], 1, warn, channel=True)
    gd = _guard(top.table("guard", "guard", {}), True, warn)
    ru = _run(top.table("run", "run", {}), sc["duration"], warn)
    return {"channel": ch, "scene": sc, "contact": ct, "guard": gd, "run": ru, "warnings": msgs}

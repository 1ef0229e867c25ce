"""The sections of a scene file other than the bodies: scene, materials, contact,
gravity, motions, exits, output and guard.  Each takes a :class:`~.reader.Table` table and
returns the resolved values (every default filled in)."""

from __future__ import annotations

import difflib
import math
from typing import Any

import numpy as np

from jaxdem.scene.reader import ConfigError, Table, hz_to_nu, nu_to_hz, pair_matrix, show_value
from jaxdem.scene.schema import DEFAULT_HERTZ_K, DEFAULT_OBSERVABLES, DEFAULT_TIME_UNIT_S, USED_BY, default, default_num


def solver_keys(t: Table) -> None:
    """The [scene] keys of the solver that general and channel scenes share: the time
    unit, the neighbour search, its skin and capacity, the check cadence and the reorder."""
    from jaxdem.engine.spec import NEIGHBOR_MODES

    t.num("time_unit_s", DEFAULT_TIME_UNIT_S, gt=0)
    t.choice("neighbor", NEIGHBOR_MODES, "auto")
    t.num("skin", 0.3, gt=0)
    t.num("capacity_multiplier", 1.5, ge=1)
    t.int_or_auto("check_every", 1, ge=1)
    t.bool("reorder", False)


def scene_section(t: Table, default_name):
    from jaxdem.engine.spec import DTYPES, FRAMES

    t.str("name", default_name)
    t.choice("dtype", DTYPES, "float64")
    dt = t.num("dt", hint=": the time step in time units, e.g. dt = 1e-4", gt=0)
    if t.has("duration") and t.has("n_steps"):
        raise ConfigError(f"give either {t.p('duration')} or {t.p('n_steps')}, not both")
    if t.has("n_steps"):
        n = t.int("n_steps", ge=1)
        t.out["duration"] = n * dt
    else:
        dur = t.num("duration", hint=": the simulated time in time units (or give scene.n_steps)", gt=0)
        n = int(round(dur / dt))
        if n < 1:
            raise ConfigError(f"{t.p('duration')} = {dur:g} is shorter than one step (dt = {dt:g})")
        t.out["n_steps"] = n
    solver_keys(t)
    t.num("max_radius", None, gt=0)
    lo, hi = t.vec3("domain_lo", None), t.vec3("domain_hi", None)
    if (lo is None) != (hi is None):
        raise ConfigError("give both scene.domain_lo and scene.domain_hi (the domain box), or neither")
    if lo is not None and hi is not None and any(h <= l for l, h in zip(lo, hi)):
        raise ConfigError(f"scene.domain_hi {hi} must exceed scene.domain_lo {lo} in every coordinate")
    t.choice("frame", FRAMES, "lab")
    t.int("seed", 0, ge=0)
    t.int("chunk_steps", 2000, ge=1)
    if t.out["neighbor"] == "cell" and lo is None:
        raise ConfigError("scene.neighbor = 'cell' needs scene.domain_lo and scene.domain_hi (the box the cell list covers); "
                          "give them, or use neighbor = 'all_pairs'")
    return t.out


def materials_section(lst):
    if lst is None:
        return [], {}
    if not isinstance(lst, list) or not all(isinstance(m, dict) for m in lst):
        raise ConfigError("materials must be an array of tables: write one [[materials]] header per material")
    if not lst:
        raise ConfigError("materials is empty: give at least one [[materials]] table, or leave it out")
    out, names = [], {}
    for i, m in enumerate(lst):
        t = Table(m, f"materials[{i}]", "materials")
        nm = t.str("name", None)
        if nm is not None:
            if nm in names:
                raise ConfigError(f"materials[{i}].name = {nm!r} is already used by materials[{names[nm]}]")
            names[nm] = i
        if t.has("Y") and t.has("hertz_k"):
            raise ConfigError(f"give either materials[{i}].Y or materials[{i}].hertz_k, not both")
        t.num("Y", None, gt=0)
        t.num("hertz_k", None, gt=0)
        t.num("poisson", None, gt=-1, le=0.5)
        out.append(t.out)
    return out, names


def material_index(v, path, M, names):
    if isinstance(v, str):
        if v not in names:
            close = difflib.get_close_matches(v, list(names), n=1)
            sugg = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"{path} = {v!r} is not a material name (names: {', '.join(names) or 'none: give [[materials]] a name'}){sugg}"
            )
        return names[v]
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(f"{path} must be a material index (integer) or name, got {show_value(v)}")
    if not 0 <= v < M:
        raise ConfigError(f"{path} = {v} is out of range: there are {M} material(s) (indices 0..{M - 1}); "
                          "add [[materials]] or fix the index")
    return v


def contact_section(t: Table, mats, M, warn, channel=False):
    """[contact]: the laws and their constants, with the defaults of :mod:`.schema`
    (a channel scene's are the thesis's constants)."""
    from jaxdem.engine.spec import DAMPING_LAWS, NORMAL_LAWS, TANGENTIAL_LAWS

    dflt = lambda k: default("contact", k, channel)
    normal = t.choice("normal", NORMAL_LAWS, dflt("normal"))
    damping = t.choice("damping", DAMPING_LAWS, dflt("damping"))
    tang = t.choice("tangential", TANGENTIAL_LAWS, dflt("tangential"))
    t.bool("clamp_normal", dflt("clamp_normal"))
    from jaxdem.engine.spec import ONSETS, WALL_LEVERS, WALL_MODELS

    t.choice("onset", ONSETS, dflt("onset"))
    from jaxdem.engine.kernels.build import KERNEL_CHOICES

    t.choice("kernel", KERNEL_CHOICES, dflt("kernel"))
    t.choice("wall_model", WALL_MODELS, dflt("wall_model"))
    t.choice("wall_lever", WALL_LEVERS, dflt("wall_lever"))
    if normal == "wca" and damping in ("tsuji", "brilliantov", "dashpot_e"):
        raise ConfigError(f"contact.damping = {damping!r} needs an overlap-based elastic law; "
                          "with contact.normal = 'wca' use damping = 'none' or 'dashpot'")
    if damping == "dashpot_e" and normal != "linear":
        raise ConfigError("contact.damping = 'dashpot_e' (gamma_n from e) is exact only for contact.normal = 'linear'; "
                          "for Hertz use damping = 'tsuji'")
    if t.has("Y") and t.has("hertz_k"):
        raise ConfigError("give either contact.Y or contact.hertz_k, not both")
    Y0 = t.num("Y", None, gt=0)
    K0 = t.num("hertz_k", None, gt=0)
    nu0 = t.num("poisson", default_num("contact", "poisson", channel), gt=-1, le=0.5)
    Ys, nus, Ks = [], [], []
    for i in range(M):
        m = mats[i] if mats else {}
        nu = m["poisson"] if m.get("poisson") is not None else nu0
        K = None  # the Hertz prefactor as given, when it is given (not recomputed from Y)
        if m.get("Y") is not None:
            Y = m["Y"]
        elif m.get("hertz_k") is not None:
            K = m["hertz_k"]
            Y = 3.0 * K * (1 - nu * nu)
        elif Y0 is not None:
            Y = Y0
        else:
            K = K0 if K0 is not None else DEFAULT_HERTZ_K
            Y = 3.0 * K * (1 - nu * nu)
        Ys.append(Y)
        nus.append(nu)
        Ks.append(K if K is not None else Y / (3.0 * (1 - nu * nu)))
    t.out.update(Y=Ys if M > 1 else Ys[0], poisson=nus if M > 1 else nus[0], hertz_k=Ks if M > 1 else Ks[0])
    bounds = dict(k_n=dict(gt=0), gamma_n=dict(ge=0), e=dict(gt=0, le=1), A_visc=dict(ge=0), epsilon=dict(gt=0),
                  gamma_t=dict(ge=0), mu=dict(ge=0), k_t=dict(ge=0))
    for k, b in bounds.items():
        t.out[k] = pair_matrix(t.d[k], t.p(k), M, what=t._hint(k), **b) if t.has(k) else dflt(k)
    for k in list(bounds) + ["hertz_k", "Y", "poisson"]:
        if t.has(k) and not USED_BY[k](normal, damping, tang):
            warn(f"contact.{k} has no effect with normal = {normal!r}, damping = {damping!r}, tangential = {tang!r}; "
                 "remove it or choose a law that uses it")
    if mats and (K0 is not None or Y0 is not None) and all(m.get("Y") is not None or m.get("hertz_k") is not None for m in mats):
        warn("contact.Y / contact.hertz_k has no effect: every [[materials]] entry sets its own Y or hertz_k")
    return t.out


def gravity_section(t: Table | None):
    if t is None:
        return [0.0, 0.0, -1.0], {"g": [0.0, 0.0, -1.0]}
    if t.has("g") and (t.has("theta_deg") or t.has("g0")):
        raise ConfigError("give either gravity.g (a vector) or gravity.theta_deg (+ gravity.g0), not both")
    if t.has("g0") and not t.has("theta_deg"):
        raise ConfigError("gravity.g0 (the magnitude) goes with gravity.theta_deg; for a vector use gravity.g = [gx, gy, gz]")
    if t.has("theta_deg"):
        from jaxdem.engine.spec import gravity_incline

        th = t.num("theta_deg")
        g0 = t.num("g0", 1.0, ge=0)
        g = [float(x) for x in np.asarray(gravity_incline(math.radians(th), g0))]
        t.out["g"] = g
        return g, t.out
    g = t.vec3("g", [0.0, 0.0, -1.0])
    return g, t.out


def motion_section(t: Table, tu):
    from jaxdem.engine import walls as wl

    A = t.num("A", hint=": the amplitude, e.g. A = 0.5")
    if t.has("nu") and t.has("frequency_hz"):
        raise ConfigError(f"give either {t.p('nu')} (cycles per time unit) or {t.p('frequency_hz')}, not both")
    if t.has("frequency_hz"):
        hz = t.num("frequency_hz", ge=0)
        nu = hz_to_nu(hz, tu)
        t.out["nu"] = nu
    else:
        nu = t.num("nu", hint=f": the frequency in cycles per time unit (or {t.p('frequency_hz')} in Hz)", ge=0)
        t.out["frequency_hz"] = nu_to_hz(nu, tu)
    d = t.vec3("direction", hint=": the direction of the oscillation, e.g. direction = [0, 0, 1]")
    if not any(d):
        raise ConfigError(f"{t.p('direction')} must be non-zero")
    ph = t.num("phase", 0.0)
    return wl.motion(A=A, nu=nu, direction=d, phase=ph)


def exits_section(t: Table | None):
    if t is None:
        return None, None
    try:
        from jaxdem.engine.spec import ExitSpec
    except ImportError:
        raise ConfigError("[exits] is not supported by this version of jaxdem (no jaxdem.engine.spec.ExitSpec)") from None
    ax = t.raw("axis", "x")
    axes = {"x": 0, "y": 1, "z": 2}
    if isinstance(ax, str) and ax in axes:
        ax = axes[ax]
    if isinstance(ax, bool) or ax not in (0, 1, 2):
        raise ConfigError(f"exits.axis must be \"x\", \"y\", \"z\" (or 0, 1, 2), got {show_value(ax)}")
    t.out["axis"] = "xyz"[ax]
    lo = t.num("lo", hint=": the lower end along exits.axis")
    hi = t.num("hi", hint=": the upper end along exits.axis")
    if not hi > lo:
        raise ConfigError(f"exits.hi ({hi:g}) must exceed exits.lo ({lo:g})")
    ilo, ihi = t.vec3("insert_lo"), t.vec3("insert_hi")
    if any(h <= l for l, h in zip(ilo, ihi)):
        raise ConfigError(f"exits.insert_hi {ihi} must exceed exits.insert_lo {ilo} in every coordinate")
    nc = t.int("n_candidates", 16, ge=1)
    mi = t.int("max_insert", 4, ge=1)
    spec = ExitSpec(axis=ax, lo=lo, hi=hi, insert_lo=tuple(ilo), insert_hi=tuple(ihi), n_candidates=nc, max_insert=mi)
    return spec, t.out


def default_every(n, target=100):
    """A divisor of n giving about ``target`` records (between 10 and 1000 if possible)."""
    if n <= target:
        return 1
    ideal = n / target
    divs = set()
    for d in range(1, int(math.isqrt(n)) + 1):
        if n % d == 0:
            divs.update((d, n // d))
    return min(divs, key=lambda d: (abs(math.log(d / ideal)), d))


def output_section(t: Table | None, n_steps, dt, warn):
    from jaxdem.engine.run import OBSERVABLES

    t = t or Table({}, "output", "output")
    tr = t.raw("trajectory", "traj.npz")
    if tr is True or not (tr is False or isinstance(tr, str)):
        raise ConfigError(f"output.trajectory must be a file name (e.g. \"traj.npz\") or false, got {show_value(tr)}")
    if isinstance(tr, str) and not tr:
        raise ConfigError('output.trajectory is empty: give a file name such as "traj.npz", or false for none')
    t.out["trajectory"] = tr
    if t.has("every") and t.has("interval"):
        raise ConfigError("give either output.every (steps) or output.interval (time), not both")
    if t.has("interval"):
        iv = t.num("interval", gt=0)
        every = int(round(iv / dt))
        if every < 1:
            raise ConfigError(f"output.interval = {iv:g} is shorter than one step (dt = {dt:g})")
        t.out["every"] = every
    elif t.has("every"):
        every = t.int("every", ge=1)
    else:
        every = default_every(n_steps)
        t.out["every"] = every
    t.out["interval"] = every * dt
    if n_steps % every:
        lo, hi = (n_steps // every) * every, (n_steps // every + 1) * every
        raise ConfigError(
            f"output.every = {every} steps does not divide scene n_steps = {n_steps}; "
            f"choose a divisor of n_steps, or set scene.duration to {lo * dt:g} or {hi * dt:g} ({lo} or {hi} steps)"
        )
    obs = t.raw("observables", list(DEFAULT_OBSERVABLES))
    if not isinstance(obs, list) or not all(isinstance(o, str) for o in obs):
        raise ConfigError(f"output.observables must be a list of names, got {show_value(obs)}")
    for i, o in enumerate(obs):
        if o not in OBSERVABLES:
            close = difflib.get_close_matches(o, OBSERVABLES, n=1)
            raise ConfigError(f"output.observables[{i}] = {o!r} is not an observable; choose from {', '.join(OBSERVABLES)}"
                              + (f"; did you mean {close[0]!r}?" if close else ""))
    obs = list(dict.fromkeys(["t"] + obs))
    t.out["observables"] = obs
    t.out["n_records"] = n_steps // every
    if tr is False and t.has("observables"):
        warn("output.observables are recorded but output.trajectory = false writes none of them; remove one of the two")
    return t.out


def guard_section(t: Table | None, has_domain, warn, channel=False):
    t = t or Table({}, "guard", "guard")
    mo = t.raw("max_overlap", default("guard", "max_overlap", channel))
    if mo is False:
        t.out["max_overlap"] = None
    elif mo is True:
        raise ConfigError("guard.max_overlap must be a fraction of the diameter (e.g. 0.05) or false, got true")
    else:
        t.num("max_overlap", default_num("guard", "max_overlap", channel), gt=0)
    t.bool("check_dt", True)
    t.num("impact_velocity", None, gt=0)
    t.int("min_steps_per_contact", 20, ge=1)
    t.bool("check_domain", True)
    if t.has("check_domain") and t.out["check_domain"] and not has_domain:
        warn("guard.check_domain = true has no effect without scene.domain_lo / scene.domain_hi")
    if not t.out["check_dt"] and (t.has("impact_velocity") or t.has("min_steps_per_contact")):
        warn("guard.impact_velocity / guard.min_steps_per_contact have no effect with guard.check_dt = false")
    return t.out


def with_kernel(spec: Any, choice: str) -> Any:
    """``spec`` with the grain-grain pass ``[contact] kernel`` resolves to (kernels.build.resolve)."""
    from jaxdem.engine.kernels.build import resolve

    try:
        return spec.replace(kernel=resolve(choice, spec))
    except ValueError as err:
        raise ConfigError(str(err)) from None

"""Scene files: a TOML description of a whole scene, validated with clear errors.

:func:`load_scene` reads a TOML file (or an already parsed dict) and returns a
:class:`Scene`: the static :class:`~jaxdem.spec.SceneSpec`, the :class:`~jaxdem.spec.Params`
pytree, the initial :class:`~jaxdem.state.State`, the run settings (steps, records,
outputs, guard) and the fully resolved configuration (every default filled in).

Every key of every section is listed in :data:`SCHEMA` with its meaning, units and
default; ``configs/README.md`` is generated from it (:func:`key_reference`).  The rules:

* an unknown key, at any level, is an error naming its full path (``contact.gama_n``)
  and the closest valid key;
* a wrong type, an out-of-range value or a missing required field is an error
  (:class:`ConfigError`, a ``ValueError``) naming the field and the fix;
* a key that is valid but has no effect with the chosen options (``contact.k_n`` with
  ``normal = "hertz"``) is a :class:`ConfigWarning` (an error with ``strict=True``);
  nothing is silently ignored.

Units are the engine's: grain diameter d = 1, grain mass m = 1 (density 6/pi), g = 1,
so one time unit is sqrt(d/g); ``scene.time_unit_s`` (default 0.018 s, the thesis's
3.2 mm grains) converts frequencies given in Hz: nu = frequency_hz * time_unit_s.
"""

from __future__ import annotations

import copy
import difflib
import math
import os
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

DEFAULT_TIME_UNIT_S = 0.018
DEFAULT_HERTZ_K = 1e5
DEFAULT_DENSITY = 6.0 / math.pi  # a unit-diameter grain has m = 1
DEFAULT_OBSERVABLES = ("t", "pos", "vel", "omega", "energy")
BOX_FACES = ("x-", "x+", "y-", "y+", "z-", "z+")


class ConfigError(ValueError):
    """The scene file is invalid; the message names the key path and the fix."""


class ConfigWarning(UserWarning):
    """A valid key that has no effect with the chosen options."""


def hz_to_nu(frequency_hz, time_unit_s=DEFAULT_TIME_UNIT_S):
    """Frequency in Hz -> cycles per time unit: nu = frequency_hz * time_unit_s."""
    return frequency_hz * time_unit_s


def nu_to_hz(nu, time_unit_s=DEFAULT_TIME_UNIT_S):
    """Cycles per time unit -> Hz: frequency_hz = nu / time_unit_s."""
    return nu / time_unit_s


# ----------------------------------------------------------------------------------
# the schema: every key, its type, default, units and meaning
# ----------------------------------------------------------------------------------


class Key(NamedTuple):
    type: str
    default: str  # as shown in the docs ("required", "none", a value, ...)
    units: str
    doc: str


_FREQ_DOC = "frequency in cycles per time unit (give either nu or frequency_hz)"
_HZ_DOC = "frequency in Hz; converted with nu = frequency_hz * scene.time_unit_s"
_MOTION = {
    "A": Key("number", "required", "length", "amplitude of x(t) = x0 + A sin(2 pi nu t + phase) direction"),
    "nu": Key("number >= 0", "required (or frequency_hz)", "1/time", _FREQ_DOC),
    "frequency_hz": Key("number >= 0", "none", "Hz", _HZ_DOC),
    "direction": Key("3-vector, non-zero", "required", "-", "direction of the oscillation (normalised)"),
    "phase": Key("number", "0", "rad", "phase of the sine at t = 0"),
}
_PAIR = "number, or (M, M) symmetric matrix for M materials"

SCHEMA: dict[str, dict[str, Key]] = {
    "": {
        "scene": Key("table", "required", "", "time step, duration, dtype, units, neighbour search, domain"),
        "contact": Key("table", "defaults", "", "contact laws and their constants"),
        "materials": Key("array of tables", "one material", "", "per-material elastic constants"),
        "gravity": Key("table", "g = [0, 0, -1]", "", "uniform gravity"),
        "walls": Key("array of tables", "no walls", "", "planes, polygons, rectangles and boxes"),
        "drive": Key("table", "required if scene.frame = 'drive'", "", "motion of the driven frame"),
        "particles": Key("table", "required", "", "the grains: explicit lists or a generator"),
        "exits": Key("table", "closed (no exits)", "", "open ends along one axis with masked re-insertion"),
        "output": Key("table", "defaults", "", "what is recorded and written"),
        "guard": Key("table", "defaults", "", "time-step check and runtime guard"),
    },
    "scene": {
        "name": Key("string", "file name without .toml ('scene' for a dict)", "-", "name of the scene (summary, default output dir)"),
        "dtype": Key('"float64" | "float32"', '"float64"', "-", "floating-point precision of the whole simulation"),
        "dt": Key("number > 0", "required", "time", "time step"),
        "duration": Key("number > 0", "required (or n_steps)", "time", "simulated time; n_steps = round(duration / dt)"),
        "n_steps": Key("integer >= 1", "none", "steps", "number of steps, instead of duration"),
        "time_unit_s": Key("number > 0", "0.018", "s", "seconds per time unit sqrt(d/g) (0.018 s: 3.2 mm grains); converts every frequency_hz"),
        "neighbor": Key('"auto" | "cell" | "all_pairs"', '"auto"', "-", "neighbour search; auto: all pairs up to 48 grains or without a domain, else the cell list"),
        "skin": Key("number > 0", "0.3", "length", "Verlet skin of the cell list (rebuild after a move of skin/2)"),
        "capacity_multiplier": Key("number >= 1", "1.5", "-", "spare room of the cell/neighbour list buffers"),
        "max_radius": Key("number > 0", "largest particle radius", "length", "largest radius the scene will hold (sets the cutoff)"),
        "domain_lo": Key("3-vector", "none", "length", "lower corner of the domain box (cell list, domain guard); give with domain_hi"),
        "domain_hi": Key("3-vector", "none", "length", "upper corner of the domain box"),
        "frame": Key('"lab" | "drive"', '"lab"', "-", "lab frame, or the frame moving with [drive] (grains feel -m x_drive''(t))"),
        "seed": Key("integer >= 0", "0", "-", "PRNG seed (engine key, default for particles.generate.seed)"),
        "chunk_steps": Key("integer >= 1", "2000", "steps", "steps per jitted chunk: checks, progress and records happen between chunks"),
    },
    "contact": {
        "normal": Key('"hertz" | "linear" | "wca"', '"hertz"', "-", "normal elastic law: Hertz K xi^1.5, linear k_n xi, or WCA (repulsive Lennard-Jones)"),
        "damping": Key('"none" | "dashpot" | "dashpot_e" | "tsuji" | "brilliantov"', '"dashpot"', "-",
                       "normal dissipation: -gamma_n m_eff v_n; dashpot calibrated from e (linear only); Tsuji (Hertz, from e); Brilliantov K A_visc sqrt(xi) xi_dot"),
        "tangential": Key('"none" | "viscous" | "history"', '"viscous"', "-",
                          "tangential force: none (no rotation), viscous -min(mu|Fn|, gamma_t|v_t|), Cundall-Strack spring k_t with Coulomb cap"),
        "clamp_normal": Key("bool", "true", "-", "clamp the total normal force at >= 0 (no attraction from the dashpot)"),
        "hertz_k": Key("number > 0", "1e5 (if neither hertz_k nor Y is given)", "m g / d^1.5",
                       "Hertz prefactor K of F = K xi^1.5 for a pair of unit-diameter grains (R_eff = 1/4); sets Y = 3 K (1 - poisson^2)"),
        "Y": Key("number > 0", "from hertz_k", "m g / d^2", "Young's modulus of every material (instead of hertz_k)"),
        "poisson": Key("number in (-1, 0.5]", "0.3", "-", "Poisson ratio of every material"),
        "k_n": Key(_PAIR + ", > 0", "1e5", "m g / d", "linear normal spring constant (normal = linear, damping = dashpot_e)"),
        "gamma_n": Key(_PAIR + ", >= 0", "0", "1/time", "normal dashpot rate: F = -gamma_n m_eff v_n (damping = dashpot)"),
        "e": Key(_PAIR + ", in (0, 1]", "1", "-", "coefficient of normal restitution (damping = dashpot_e, tsuji)"),
        "A_visc": Key(_PAIR + ", >= 0", "0", "time", "Brilliantov dissipative constant A (damping = brilliantov)"),
        "epsilon": Key(_PAIR + ", > 0", "1", "m g d", "WCA energy scale (normal = wca)"),
        "gamma_t": Key(_PAIR + ", >= 0", "0", "m / time", "tangential damping (tangential = viscous, history)"),
        "mu": Key(_PAIR + ", >= 0", "0", "-", "Coulomb friction coefficient (tangential = viscous, history)"),
        "k_t": Key(_PAIR + ", >= 0", "0", "m g / d", "Cundall-Strack tangential spring (tangential = history)"),
    },
    "materials": {
        "name": Key("string", "none", "-", "name, usable as particles.material / walls.material instead of the index"),
        "Y": Key("number > 0", "contact.Y / contact.hertz_k", "m g / d^2", "Young's modulus of this material"),
        "hertz_k": Key("number > 0", "contact.hertz_k", "m g / d^1.5", "Hertz prefactor of two unit-diameter grains of this material (instead of Y)"),
        "poisson": Key("number in (-1, 0.5]", "contact.poisson", "-", "Poisson ratio of this material"),
    },
    "gravity": {
        "g": Key("3-vector", "[0, 0, -1]", "d / time^2", "gravity vector (instead of theta_deg)"),
        "theta_deg": Key("number", "none", "deg", "incline angle: g = g0 (-sin theta, 0, -cos theta), downhill is -x (jaxdem.gravity_incline)"),
        "g0": Key("number >= 0", "1", "d / time^2", "magnitude of gravity with theta_deg"),
    },
    "walls": {
        "kind": Key('"plane" | "polygon" | "rectangle" | "box"', "required", "-", "wall type"),
        "name": Key("string", '"wall<k>" ("box" for a box)', "-", "name (a box names its faces <name>.x- ... <name>.z+)"),
        "material": Key("integer or material name", "0", "-", "material of the wall"),
        "motion": Key("table", "static", "", "sinusoidal translation of the wall (see walls.motion)"),
        "origin": Key("3-vector", "required (plane)", "length", "plane: a point of the plane"),
        "normal": Key("3-vector, non-zero", "required (plane)", "-", "plane: normal pointing into the domain (one-sided contact)"),
        "vertices": Key("list of >= 3 3-vectors", "required (polygon)", "length", "polygon: vertices in order, coplanar, convex (two-sided contact)"),
        "center": Key("3-vector", "required (rectangle)", "length", "rectangle: centre"),
        "u": Key("3-vector", "required (rectangle)", "-", "rectangle: first in-plane axis"),
        "v": Key("3-vector", "required (rectangle)", "-", "rectangle: second in-plane axis (orthogonal to u)"),
        "half_u": Key("number > 0", "required (rectangle)", "length", "rectangle: half length along u"),
        "half_v": Key("number > 0", "required (rectangle)", "length", "rectangle: half length along v"),
        "lo": Key("3-vector", "required (box)", "length", "box: lower corner (six inward planes)"),
        "hi": Key("3-vector", "required (box)", "length", "box: upper corner"),
        "omit": Key('list of "x-" "x+" "y-" "y+" "z-" "z+"', "[]", "-", 'box: faces left out (e.g. ["z+"] for an open top)'),
    },
    "walls.motion": dict(_MOTION),
    "drive": dict(_MOTION),
    "particles": {
        "pos": Key("list of 3-vectors", "required (or generate)", "length", "initial centres; N = their number"),
        "vel": Key("3-vector or list of N 3-vectors", "0", "d / time", "initial velocities"),
        "omega": Key("3-vector or list of N 3-vectors", "0", "rad / time", "initial angular velocities"),
        "radius": Key("number > 0 or list of N", "0.5", "length", "radii"),
        "density": Key("number > 0 or list of N", "6/pi (m = 1 for d = 1)", "m / d^3", "mass density; m = density 4/3 pi R^3"),
        "mass": Key("number > 0 or list of N", "from density", "m", "masses (instead of density)"),
        "material": Key("integer, material name, or list of N", "0", "-", "material of each grain"),
        "active": Key("bool or list of N bools", "true", "-", "inactive grains keep a slot but take no part"),
        "generate": Key("table", "none", "", "generate the grains instead of pos (see particles.generate)"),
    },
    "particles.generate": {
        "kind": Key('"lattice"', '"lattice"', "-", "simple cubic lattice filling the box lo..hi, x fastest, then y, then z"),
        "n": Key("integer >= 1", "required", "-", "number of grains"),
        "lo": Key("3-vector", "scene.domain_lo", "length", "lower corner of the box to fill"),
        "hi": Key("3-vector", "scene.domain_hi", "length", "upper corner of the box to fill"),
        "spacing": Key("number >= 1", "1.05", "diameters", "lattice constant as a multiple of the grain diameter"),
        "jitter": Key("number >= 0", "0", "length", "uniform random displacement in [-jitter, jitter] per coordinate; at most (spacing - 1) d / 2"),
        "radius": Key("number > 0", "0.5", "length", "radius of every generated grain"),
        "seed": Key("integer >= 0", "scene.seed", "-", "seed for jitter and velocities"),
        "velocity_std": Key("number >= 0", "0", "d / time", "Gaussian velocities, this std per component, mean removed (zero momentum) when n > 1"),
    },
    "exits": {
        "axis": Key('"x" | "y" | "z" (or 0, 1, 2)', '"x"', "-", "axis of the open ends"),
        "lo": Key("number", "required", "length", 'a grain whose centre crosses below lo (along axis) exits "down"'),
        "hi": Key("number > lo", "required", "length", 'a grain whose centre crosses above hi exits "up"'),
        "insert_lo": Key("3-vector", "required", "length", "lower corner of the lab-frame block where exited grains are re-inserted (at rest in the lab)"),
        "insert_hi": Key("3-vector", "required", "length", "upper corner of the insertion block"),
        "n_candidates": Key("integer >= 1", "16", "-", "random candidate spots drawn per re-insertion"),
        "max_insert": Key("integer >= 1", "4", "grains / step", "most grains re-inserted per step (the rest wait, masked out)"),
    },
    "output": {
        "trajectory": Key("string or false", '"traj.npz"', "-", "trajectory file (.npz) relative to the output directory; false: none"),
        "every": Key("integer >= 1", "a divisor of n_steps giving about 100 records", "steps", "record every this many steps; must divide n_steps"),
        "interval": Key("number > 0", "none", "time", "record interval instead of every (rounded to a whole number of steps)"),
        "observables": Key("list of strings", '["t", "pos", "vel", "omega", "energy"]', "-",
                           "what is recorded: names from jaxdem.run.OBSERVABLES (t, pos, vel, omega, force, torque, active, wall_force, energy, energies, momentum, ...); t is always added"),
    },
    "guard": {
        "max_overlap": Key("number > 0 or false", "0.05", "diameters", "stop when an overlap exceeds this fraction of the smaller diameter (also checked at t = 0); false: off"),
        "check_dt": Key("bool", "true", "-", "refuse a dt that resolves the fastest expected contact with fewer than min_steps_per_contact steps"),
        "impact_velocity": Key("number > 0", "estimated", "d / time", "fastest expected impact for the dt check (default: 2 max|v|, free fall across the domain, walls, + 1)"),
        "min_steps_per_contact": Key("integer >= 1", "20", "steps", "steps per contact the dt check asks for"),
        "check_domain": Key("bool", "true", "-", "stop when a grain leaves the domain box (needs scene.domain_lo/hi)"),
    },
}

_WALL_KIND_KEYS = {
    "plane": ("origin", "normal"),
    "polygon": ("vertices",),
    "rectangle": ("center", "u", "v", "half_u", "half_v"),
    "box": ("lo", "hi", "omit"),
}
_WALL_COMMON = ("kind", "name", "material", "motion")

# which laws read which contact constant (for "has no effect" warnings)
_USED_BY = {
    "hertz_k": lambda n, d, t: n == "hertz" or d in ("tsuji", "brilliantov"),
    "Y": lambda n, d, t: n == "hertz" or d in ("tsuji", "brilliantov"),
    "poisson": lambda n, d, t: n == "hertz" or d in ("tsuji", "brilliantov"),
    "k_n": lambda n, d, t: n == "linear" or d == "dashpot_e",
    "gamma_n": lambda n, d, t: d == "dashpot",
    "e": lambda n, d, t: d in ("dashpot_e", "tsuji"),
    "A_visc": lambda n, d, t: d == "brilliantov",
    "epsilon": lambda n, d, t: n == "wca",
    "gamma_t": lambda n, d, t: t in ("viscous", "history"),
    "mu": lambda n, d, t: t in ("viscous", "history"),
    "k_t": lambda n, d, t: t == "history",
}


def key_reference() -> str:
    """The key reference (markdown tables) generated from :data:`SCHEMA`."""
    out = []
    titles = {
        "": "Top-level sections",
        "materials": "`[[materials]]` (array of tables; n_materials = its length)",
        "walls": "`[[walls]]` (array of tables)",
        "walls.motion": "`walls.motion` (inline table: `motion = {A = .., nu = .., direction = [..]}`)",
        "drive": "`[drive]` (needed when `scene.frame = \"drive\"`)",
        "particles.generate": "`particles.generate` (inline table or `[particles.generate]`)",
    }
    for sec, keys in SCHEMA.items():
        out.append(f"### {titles.get(sec, f'`[{sec}]`')}\n")
        out.append("| key | type | default | units | meaning |")
        out.append("|---|---|---|---|---|")
        for k, v in keys.items():
            kp = f"{sec}.{k}" if sec else k
            cells = [f"`{kp}`", v.type, v.default, v.units or "-", v.doc]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        out.append("")
    return "\n".join(out)


# ----------------------------------------------------------------------------------
# the Scene
# ----------------------------------------------------------------------------------


@dataclass
class Scene:
    """A loaded scene: what :func:`jaxdem.run.simulate` needs, plus the run settings.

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
        """The time-step check (raises jaxdem.run.TimeStepError); returns (t_c, steps
        per contact).  Runs whatever guard.check_dt says."""
        from .run import check_dt

        return check_dt(
            self.spec, self.params, self.state, v_impact=self.guard["impact_velocity"],
            min_steps=self.guard["min_steps_per_contact"],
        )

    def contact_time(self):
        """(t_c, v_impact) at the guard's expected impact velocity."""
        from .run import contact_time, expected_impact_speed

        v = self.guard["impact_velocity"]
        if v is None:
            v = expected_impact_speed(self.spec, self.params, self.state)
        return contact_time(self.spec, self.params, self.state, v), v

    def run(self, n_steps: int | None = None, *, record_every: int | None = None, callback=None,
            observables=None, **kw):
        """Run the scene with :func:`jaxdem.run.simulate`; returns (final state, records).

        ``n_steps`` overrides the scene's (the record interval then falls back to a
        divisor of it).  Extra keywords go to simulate."""
        from .run import simulate

        n = self.n_steps if n_steps is None else int(n_steps)
        every = record_every
        if every is None:
            every = self.record_every if n % self.record_every == 0 else _default_every(n)
        if self.guard["check_dt"]:
            self.check_dt()
        return simulate(
            self.spec, self.params, self.state, n, record_every=every,
            observables=tuple(observables or self.observables), chunk_steps=kw.pop("chunk_steps", self.chunk_steps),
            callback=callback, check_dt_first=False, **kw,
        )


# ----------------------------------------------------------------------------------
# value readers
# ----------------------------------------------------------------------------------

_REQ = object()


def _show(v):
    if isinstance(v, str):
        return f"the string {v!r}"
    if isinstance(v, bool):
        return f"the bool {str(v).lower()}"
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return f"a list of {len(v)}"
    return repr(v)


def _is_num(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _num(v, path, hint=""):
    if not _is_num(v):
        fix = ""
        if isinstance(v, str):
            try:
                float(v)
                fix = "; remove the quotes"
            except ValueError:
                pass
        raise ConfigError(f"{path} must be a number, got {_show(v)}{fix}{hint}")
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(f"{path} must be finite, got {v}")
    return v


def _bounds(v, path, gt=None, ge=None, le=None, lt=None, what=""):
    bad = None
    if gt is not None and not v > gt:
        bad = f"> {gt:g}"
    elif ge is not None and not v >= ge:
        bad = f">= {ge:g}"
    elif le is not None and not v <= le:
        bad = f"<= {le:g}"
    elif lt is not None and not v < lt:
        bad = f"< {lt:g}"
    if bad:
        raise ConfigError(f"{path} must be {bad}, got {v:g}{what}")
    return v


def _vec3(v, path):
    if not isinstance(v, list) or len(v) != 3:
        raise ConfigError(f"{path} must be a 3-vector [x, y, z], got {_show(v)}")
    return [_num(x, f"{path}[{i}]") for i, x in enumerate(v)]


def _vec3_list(v, path, min_len=1):
    if not isinstance(v, list) or len(v) < min_len:
        raise ConfigError(f"{path} must be a list of (at least {min_len}) 3-vectors [[x, y, z], ...], got {_show(v)}")
    return [_vec3(x, f"{path}[{i}]") for i, x in enumerate(v)]


class _T:
    """One table of the file: unknown-key check, typed getters, resolved output."""

    def __init__(self, d, path, schema, allowed=None, warn=None):
        if not isinstance(d, dict):
            raise ConfigError(f"{path or 'the scene'} must be a table, got {_show(d)}")
        self.d, self.path, self.schema = d, path, schema
        self.keys = SCHEMA[schema]
        self.out: dict = {}
        valid = list(self.keys) if allowed is None else list(allowed)
        for k in d:
            if k not in valid:
                raise ConfigError(_unknown(path, k, valid, self.keys, schema))

    def p(self, k):
        return f"{self.path}.{k}" if self.path else k

    def has(self, k):
        return k in self.d

    def _hint(self, k):
        return f" ({self.keys[k].doc})" if k in self.keys else ""

    def raw(self, k, default=_REQ, hint=""):
        if k in self.d:
            return self.d[k]
        if default is _REQ:
            raise ConfigError(f"{self.p(k)} is required{hint or ': ' + self.keys[k].doc}")
        return default

    def num(self, k, default=_REQ, hint="", **b):
        v = self.raw(k, default, hint)
        if v is None:
            self.out[k] = None
            return None
        v = _bounds(_num(v, self.p(k)), self.p(k), **b, what=self._hint(k))
        self.out[k] = v
        return v

    def int(self, k, default=_REQ, ge=None, hint=""):
        v = self.raw(k, default, hint)
        if v is None:
            self.out[k] = None
            return None
        if isinstance(v, bool) or not isinstance(v, int):
            if _is_num(v) and float(v).is_integer():
                v = int(v)
            else:
                raise ConfigError(f"{self.p(k)} must be an integer, got {_show(v)}")
        if ge is not None and v < ge:
            raise ConfigError(f"{self.p(k)} must be >= {ge}, got {v}{self._hint(k)}")
        self.out[k] = v
        return v

    def bool(self, k, default=_REQ):
        v = self.raw(k, default)
        if not isinstance(v, bool):
            raise ConfigError(f"{self.p(k)} must be true or false, got {_show(v)}")
        self.out[k] = v
        return v

    def str(self, k, default=_REQ):
        v = self.raw(k, default)
        if v is not None and not isinstance(v, str):
            raise ConfigError(f"{self.p(k)} must be a string, got {_show(v)}")
        self.out[k] = v
        return v

    def choice(self, k, choices, default=_REQ):
        v = self.raw(k, default)
        if not isinstance(v, str) or v not in choices:
            close = difflib.get_close_matches(str(v), choices, n=1) if isinstance(v, str) else []
            sugg = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(f"{self.p(k)} = {v!r} is not one of {', '.join(map(repr, choices))}{sugg}")
        self.out[k] = v
        return v

    def vec3(self, k, default=_REQ, hint=""):
        v = self.raw(k, default, hint)
        if v is None:
            self.out[k] = None
            return None
        v = _vec3(v, self.p(k))
        self.out[k] = v
        return v

    def table(self, k, schema, default=None):
        v = self.raw(k, default)
        if v is None:
            return None
        return _T(v, self.p(k), schema)


def _unknown(path, key, valid, keys, schema):
    where = f"{path}.{key}" if path else key
    close = difflib.get_close_matches(key, valid, n=1, cutoff=0.6)
    msg = f"unknown key '{where}'"
    if close:
        cp = f"{path}.{close[0]}" if path else close[0]
        msg += f"; did you mean '{cp}'?"
    elsewhere = [s for s, ks in SCHEMA.items() if s and s != schema and key in ks]
    if elsewhere:
        msg += f" ('{key}' is a key of {', '.join(f'[{s}]' for s in elsewhere)})"
    if not close:
        msg += f"  Valid keys{' of ' + path if path else ' (sections)'}: {', '.join(valid)}"
    if schema == "walls" and key in SCHEMA["walls"]:
        msg = f"'{where}' is not a key of this kind of wall; its keys are {', '.join(valid)}"
    return msg


def _pair(v, path, M, what="", **b):
    """A pair constant: a number, or a symmetric (M, M) matrix."""
    if _is_num(v):
        return _bounds(_num(v, path), path, **b, what=what)
    if isinstance(v, list) and all(isinstance(r, list) for r in v):
        if len(v) != M or any(len(r) != M for r in v):
            raise ConfigError(
                f"{path} must be a number or a {M}x{M} matrix (one row and column per material, "
                f"n_materials = {M} from [[materials]]), got a {len(v)}x{len(v[0]) if v else 0} matrix"
            )
        a = np.array([[_bounds(_num(x, f"{path}[{i}][{j}]"), f"{path}[{i}][{j}]", **b, what=what) for j, x in enumerate(r)]
                      for i, r in enumerate(v)])
        if not np.allclose(a, a.T):
            raise ConfigError(f"{path} must be a symmetric matrix ({path}[i][j] = {path}[j][i])")
        return a.tolist()
    raise ConfigError(f"{path} must be a number or a {M}x{M} matrix (list of lists), got {_show(v)}")


def _per_grain(v, path, N, positive=True):
    """A number (broadcast) or a list of N numbers."""
    key = path.split(".")[-1]
    what = f" ({SCHEMA['particles'][key].doc})" if key in SCHEMA["particles"] else ""
    if isinstance(v, list):
        if len(v) != N:
            raise ConfigError(f"{path} has {len(v)} entries but there are {N} grains; give one per grain or a single value")
        vals = [_num(x, f"{path}[{i}]") for i, x in enumerate(v)]
        if positive:
            for i, x in enumerate(vals):
                _bounds(x, f"{path}[{i}]", gt=0, what=what)
        return vals
    x = _num(v, path)
    if positive:
        _bounds(x, path, gt=0, what=what)
    return x


def _vec3_per_grain(v, path, N):
    if isinstance(v, list) and v and all(isinstance(r, list) for r in v):
        if len(v) != N:
            raise ConfigError(f"{path} has {len(v)} rows but there are {N} grains; give one 3-vector per grain or a single 3-vector")
        return _vec3_list(v, path)
    return _vec3(v, path)


# ----------------------------------------------------------------------------------
# sections
# ----------------------------------------------------------------------------------


def _scene(t: _T, default_name):
    from .spec import DTYPES, FRAMES, NEIGHBOR_MODES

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
    t.num("time_unit_s", DEFAULT_TIME_UNIT_S, gt=0)
    t.choice("neighbor", NEIGHBOR_MODES, "auto")
    t.num("skin", 0.3, gt=0)
    t.num("capacity_multiplier", 1.5, ge=1)
    t.num("max_radius", None, gt=0)
    lo, hi = t.vec3("domain_lo", None), t.vec3("domain_hi", None)
    if (lo is None) != (hi is None):
        raise ConfigError("give both scene.domain_lo and scene.domain_hi (the domain box), or neither")
    if lo is not None and any(h <= l for l, h in zip(lo, hi)):
        raise ConfigError(f"scene.domain_hi {hi} must exceed scene.domain_lo {lo} in every coordinate")
    t.choice("frame", FRAMES, "lab")
    t.int("seed", 0, ge=0)
    t.int("chunk_steps", 2000, ge=1)
    if t.out["neighbor"] == "cell" and lo is None:
        raise ConfigError("scene.neighbor = 'cell' needs scene.domain_lo and scene.domain_hi (the box the cell list covers); give them, or use neighbor = 'all_pairs'")
    return t.out


def _materials(lst):
    if lst is None:
        return [], {}
    if not isinstance(lst, list) or not all(isinstance(m, dict) for m in lst):
        raise ConfigError("materials must be an array of tables: write one [[materials]] header per material")
    if not lst:
        raise ConfigError("materials is empty: give at least one [[materials]] table, or leave it out")
    out, names = [], {}
    for i, m in enumerate(lst):
        t = _T(m, f"materials[{i}]", "materials")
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


def _material_index(v, path, M, names):
    if isinstance(v, str):
        if v not in names:
            close = difflib.get_close_matches(v, list(names), n=1)
            sugg = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(f"{path} = {v!r} is not a material name (names: {', '.join(names) or 'none: give [[materials]] a name'}){sugg}")
        return names[v]
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(f"{path} must be a material index (integer) or name, got {_show(v)}")
    if not 0 <= v < M:
        raise ConfigError(f"{path} = {v} is out of range: there are {M} material(s) (indices 0..{M - 1}); add [[materials]] or fix the index")
    return v


def _contact(t: _T, mats, M, warn):
    from .spec import DAMPING_LAWS, NORMAL_LAWS, TANGENTIAL_LAWS

    normal = t.choice("normal", NORMAL_LAWS, "hertz")
    damping = t.choice("damping", DAMPING_LAWS, "dashpot")
    tang = t.choice("tangential", TANGENTIAL_LAWS, "viscous")
    t.bool("clamp_normal", True)
    if normal == "wca" and damping in ("tsuji", "brilliantov", "dashpot_e"):
        raise ConfigError(f"contact.damping = {damping!r} needs an overlap-based elastic law; with contact.normal = 'wca' use damping = 'none' or 'dashpot'")
    if damping == "dashpot_e" and normal != "linear":
        raise ConfigError("contact.damping = 'dashpot_e' (gamma_n from e) is exact only for contact.normal = 'linear'; for Hertz use damping = 'tsuji'")
    if t.has("Y") and t.has("hertz_k"):
        raise ConfigError("give either contact.Y or contact.hertz_k, not both")
    Y0 = t.num("Y", None, gt=0)
    K0 = t.num("hertz_k", None, gt=0)
    nu0 = t.num("poisson", 0.3, gt=-1, le=0.5)
    Ys, nus, Ks = [], [], []
    for i in range(M):
        m = mats[i] if mats else {}
        nu = m.get("poisson") if m.get("poisson") is not None else nu0
        if m.get("Y") is not None:
            Y = m["Y"]
        elif m.get("hertz_k") is not None:
            Y = 3.0 * m["hertz_k"] * (1 - nu * nu)
        elif Y0 is not None:
            Y = Y0
        else:
            Y = 3.0 * (K0 if K0 is not None else DEFAULT_HERTZ_K) * (1 - nu * nu)
        Ys.append(Y)
        nus.append(nu)
        Ks.append(Y / (3.0 * (1 - nu * nu)))
    t.out.update(Y=Ys if M > 1 else Ys[0], poisson=nus if M > 1 else nus[0], hertz_k=Ks if M > 1 else Ks[0])
    bounds = dict(k_n=dict(gt=0), gamma_n=dict(ge=0), e=dict(gt=0, le=1), A_visc=dict(ge=0), epsilon=dict(gt=0),
                  gamma_t=dict(ge=0), mu=dict(ge=0), k_t=dict(ge=0))
    defaults = dict(k_n=1e5, gamma_n=0.0, e=1.0, A_visc=0.0, epsilon=1.0, gamma_t=0.0, mu=0.0, k_t=0.0)
    for k, b in bounds.items():
        t.out[k] = _pair(t.d[k], t.p(k), M, what=t._hint(k), **b) if t.has(k) else defaults[k]
    for k in list(bounds) + ["hertz_k", "Y", "poisson"]:
        if t.has(k) and not _USED_BY[k](normal, damping, tang):
            warn(f"contact.{k} has no effect with normal = {normal!r}, damping = {damping!r}, tangential = {tang!r}; remove it or choose a law that uses it")
    if mats and (K0 is not None or Y0 is not None) and all(m.get("Y") is not None or m.get("hertz_k") is not None for m in mats):
        warn("contact.Y / contact.hertz_k has no effect: every [[materials]] entry sets its own Y or hertz_k")
    return t.out


def _gravity(t: _T | None):
    if t is None:
        return [0.0, 0.0, -1.0], {"g": [0.0, 0.0, -1.0]}
    if t.has("g") and (t.has("theta_deg") or t.has("g0")):
        raise ConfigError("give either gravity.g (a vector) or gravity.theta_deg (+ gravity.g0), not both")
    if t.has("g0") and not t.has("theta_deg"):
        raise ConfigError("gravity.g0 (the magnitude) goes with gravity.theta_deg; for a vector use gravity.g = [gx, gy, gz]")
    if t.has("theta_deg"):
        from .spec import gravity_incline

        th = t.num("theta_deg")
        g0 = t.num("g0", 1.0, ge=0)
        g = [float(x) for x in np.asarray(gravity_incline(math.radians(th), g0))]
        t.out["g"] = g
        return g, t.out
    g = t.vec3("g", [0.0, 0.0, -1.0])
    return g, t.out


def _motion(t: _T, tu):
    from . import walls as wl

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


def _walls(lst, M, names, tu):
    from . import walls as wl

    if lst is None:
        return [], []
    if not isinstance(lst, list) or not all(isinstance(w, dict) for w in lst):
        raise ConfigError("walls must be an array of tables: write one [[walls]] header per wall")
    built, resolved = [], []
    for i, w in enumerate(lst):
        path = f"walls[{i}]"
        kinds = tuple(_WALL_KIND_KEYS)
        if "kind" not in w:
            raise ConfigError(f"{path}.kind is required: one of {', '.join(map(repr, kinds))}")
        kind = w["kind"]
        if not isinstance(kind, str) or kind not in kinds:
            close = difflib.get_close_matches(str(kind), kinds, n=1)
            raise ConfigError(f"{path}.kind = {kind!r} is not one of {', '.join(map(repr, kinds))}" + (f"; did you mean {close[0]!r}?" if close else ""))
        t = _T(w, path, "walls", allowed=_WALL_COMMON + _WALL_KIND_KEYS[kind])
        t.out["kind"] = kind
        name = t.str("name", "box" if kind == "box" else f"wall{i}")
        mat = _material_index(w.get("material", 0), f"{path}.material", M, names)
        t.out["material"] = mat
        move = None
        if t.has("motion"):
            mt = t.table("motion", "walls.motion")
            move = _motion(mt, tu)
            t.out["motion"] = mt.out
        try:
            if kind == "plane":
                o = t.vec3("origin", hint=": a point of the plane, e.g. origin = [0, 0, 0]")
                n = t.vec3("normal", hint=": the unit normal pointing into the domain, e.g. normal = [0, 0, 1]")
                if not any(n):
                    raise ConfigError(f"{path}.normal must be non-zero")
                built.append(wl.plane(o, n, move=move, material=mat, name=name))
            elif kind == "polygon":
                v = _vec3_list(t.raw("vertices", hint=": the polygon's vertices in order, [[x, y, z], ...] (>= 3)"), f"{path}.vertices", 3)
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


def _lattice(g: _T, domain, seed):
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
        raise ConfigError(f"{g.p('jitter')} = {jit:g} can make grains overlap: at spacing {a_rel:g} it must be <= (spacing - 1) * diameter / 2 = {(a - 2 * R) / 2:.4g}")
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


def _particles(t: _T | None, scene, M, names):
    if t is None:
        raise ConfigError("the [particles] section is missing: give particles.pos = [[x, y, z], ...] or particles.generate = {kind = \"lattice\", n = .., lo = [..], hi = [..]}")
    if t.has("generate"):
        clash = [k for k in ("pos", "vel", "omega", "radius", "active") if t.has(k)]
        if clash:
            raise ConfigError(
                f"particles.generate and particles.{clash[0]} are exclusive: the generator sets the grains"
                + (" (use particles.generate.radius)" if clash[0] == "radius" else "")
                + (" (use particles.generate.velocity_std)" if clash[0] == "vel" else "")
            )
        g = t.table("generate", "particles.generate")
        pos, vel, R = _lattice(g, (scene["domain_lo"], scene["domain_hi"]), scene["seed"])
        t.out["generate"] = g.out
        N = len(pos)
        omega = np.zeros_like(pos)
        radius = np.full(N, R)
        active = np.ones(N, bool)
    else:
        if not t.has("pos"):
            raise ConfigError("particles.pos is required (a list of 3-vectors, one per grain), or give particles.generate = {...}")
        pos = np.asarray(_vec3_list(t.d["pos"], "particles.pos"))
        t.out["pos"] = pos.tolist()
        N = len(pos)
        vel = np.broadcast_to(_vec3_per_grain(t.d["vel"], "particles.vel", N), (N, 3)) if t.has("vel") else np.zeros((N, 3))
        omega = np.broadcast_to(_vec3_per_grain(t.d["omega"], "particles.omega", N), (N, 3)) if t.has("omega") else np.zeros((N, 3))
        t.out["vel"] = np.asarray(vel).tolist()
        t.out["omega"] = np.asarray(omega).tolist()
        r = _per_grain(t.d.get("radius", 0.5), "particles.radius", N)
        t.out["radius"] = r
        radius = np.broadcast_to(np.asarray(r, float), (N,))
        a = t.d.get("active", True)
        if isinstance(a, bool):
            active = np.full(N, a)
        elif isinstance(a, list) and len(a) == N and all(isinstance(x, bool) for x in a):
            active = np.asarray(a)
        else:
            raise ConfigError(f"particles.active must be true/false or a list of {N} bools, got {_show(a)}")
        t.out["active"] = a
    if t.has("density") and t.has("mass"):
        raise ConfigError("give either particles.density or particles.mass, not both")
    density = mass = None
    if t.has("mass"):
        mass = np.broadcast_to(np.asarray(_per_grain(t.d["mass"], "particles.mass", N), float), (N,))
        t.out["mass"] = t.d["mass"]
    else:
        d = _per_grain(t.d.get("density", DEFAULT_DENSITY), "particles.density", N)
        density = np.broadcast_to(np.asarray(d, float), (N,))
        t.out["density"] = d
    mv = t.d.get("material", 0)
    if isinstance(mv, list):
        if len(mv) != N:
            raise ConfigError(f"particles.material has {len(mv)} entries but there are {N} grains; give one per grain or a single value")
        material = np.asarray([_material_index(x, f"particles.material[{i}]", M, names) for i, x in enumerate(mv)], np.int32)
    else:
        material = np.full(N, _material_index(mv, "particles.material", M, names), np.int32)
    t.out["material"] = material.tolist() if isinstance(mv, list) else int(material[0])
    t.out["n"] = N
    return dict(pos=np.asarray(pos, float), vel=np.asarray(vel, float), omega=np.asarray(omega, float), radius=np.asarray(radius, float),
                density=density, mass=mass, material=material, active=active), t.out


def _exits(t: _T | None):
    if t is None:
        return None, None
    try:
        from .spec import ExitSpec
    except ImportError:
        raise ConfigError("[exits] is not supported by this version of jaxdem (no jaxdem.spec.ExitSpec)") from None
    ax = t.raw("axis", "x")
    axes = {"x": 0, "y": 1, "z": 2}
    if isinstance(ax, str) and ax in axes:
        ax = axes[ax]
    if isinstance(ax, bool) or ax not in (0, 1, 2):
        raise ConfigError(f"exits.axis must be \"x\", \"y\", \"z\" (or 0, 1, 2), got {_show(ax)}")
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


def _default_every(n, target=100):
    """A divisor of n giving about ``target`` records (between 10 and 1000 if possible)."""
    if n <= target:
        return 1
    ideal = n / target
    divs = set()
    for d in range(1, int(math.isqrt(n)) + 1):
        if n % d == 0:
            divs.update((d, n // d))
    return min(divs, key=lambda d: (abs(math.log(d / ideal)), d))


def _output(t: _T | None, n_steps, dt, warn):
    from .run import OBSERVABLES

    t = t or _T({}, "output", "output")
    tr = t.raw("trajectory", "traj.npz")
    if tr is True or not (tr is False or isinstance(tr, str)):
        raise ConfigError(f"output.trajectory must be a file name (e.g. \"traj.npz\") or false, got {_show(tr)}")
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
        every = _default_every(n_steps)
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
        raise ConfigError(f"output.observables must be a list of names, got {_show(obs)}")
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


def _guard(t: _T | None, has_domain, warn):
    t = t or _T({}, "guard", "guard")
    mo = t.raw("max_overlap", 0.05)
    if mo is False:
        t.out["max_overlap"] = None
    elif mo is True:
        raise ConfigError("guard.max_overlap must be a fraction of the diameter (e.g. 0.05) or false, got true")
    else:
        t.num("max_overlap", 0.05, gt=0)
    t.bool("check_dt", True)
    t.num("impact_velocity", None, gt=0)
    t.int("min_steps_per_contact", 20, ge=1)
    t.bool("check_domain", True)
    if t.has("check_domain") and t.out["check_domain"] and not has_domain:
        warn("guard.check_domain = true has no effect without scene.domain_lo / scene.domain_hi")
    if not t.out["check_dt"] and (t.has("impact_velocity") or t.has("min_steps_per_contact")):
        warn("guard.impact_velocity / guard.min_steps_per_contact have no effect with guard.check_dt = false")
    return t.out


# ----------------------------------------------------------------------------------
# initial checks
# ----------------------------------------------------------------------------------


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
            raise ConfigError(f"particle {k} at {pos[k].tolist()} is outside the domain scene.domain_lo {lo.tolist()} .. scene.domain_hi {hi.tolist()}; move it or enlarge the domain")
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
        from . import walls as wl
        import jax.numpy as jnp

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


# ----------------------------------------------------------------------------------
# load_scene
# ----------------------------------------------------------------------------------


def read_toml(path) -> dict:
    """Parse a TOML file, with a ConfigError naming the file on failure."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"scene file not found: {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None


_ALTERNATIVES = {
    "duration": ("n_steps",), "n_steps": ("duration",),
    "every": ("interval",), "interval": ("every",),
    "nu": ("frequency_hz",), "frequency_hz": ("nu",),
    "Y": ("hertz_k",), "hertz_k": ("Y",),
    "density": ("mass",), "mass": ("density",),
    "g": ("theta_deg", "g0"), "theta_deg": ("g",),
}


def apply_overrides(cfg: dict, overrides) -> dict:
    """Apply ``key.path=value`` overrides (value parsed as TOML, else a string);
    ``walls.0.origin=[0,0,1]`` indexes arrays of tables.  Setting one of two
    alternatives (duration / n_steps, every / interval, nu / frequency_hz, Y / hertz_k,
    density / mass, g / theta_deg) removes the file's other one.  Returns a new dict."""
    cfg = copy.deepcopy(cfg)
    set_keys: set = set()
    for ov in overrides or ():
        if "=" not in ov:
            raise ConfigError(f"override {ov!r} must look like section.key=value")
        key, val = ov.split("=", 1)
        key = key.strip()
        try:
            value = tomllib.loads(f"v = {val}")["v"]
        except tomllib.TOMLDecodeError:
            value = val.strip()
        parts = key.split(".")
        node = cfg
        for i, p in enumerate(parts[:-1]):
            if isinstance(node, list):
                if not p.isdigit() or int(p) >= len(node):
                    raise ConfigError(f"override {key!r}: {'.'.join(parts[:i])} has {len(node)} entries; index with 0..{len(node) - 1}")
                node = node[int(p)]
            else:
                node = node.setdefault(p, {})
            if not isinstance(node, (dict, list)):
                raise ConfigError(f"override {key!r}: {'.'.join(parts[:i + 1])} is not a table")
        last = parts[-1]
        if isinstance(node, list):
            if not last.isdigit() or int(last) >= len(node):
                raise ConfigError(f"override {key!r}: bad index {last!r}")
            node[int(last)] = value
        else:
            node[last] = value
            # an override replaces the file's alternative to it (every <-> interval, ...)
            for other in _ALTERNATIVES.get(last, ()):
                if other in node and f"{'.'.join(parts[:-1])}.{other}" not in set_keys:
                    del node[other]
        set_keys.add(key)
    return cfg


def load_scene(source, *, overrides=None, strict: bool = False, check_dt: bool | None = None) -> Scene:
    """Load a scene from a TOML file path or a parsed dict.

    overrides: ``["scene.dt=1e-5", ...]`` applied before validation.
    strict: turn ConfigWarnings (keys with no effect) into ConfigErrors.
    check_dt: run the time-step check now (default: guard.check_dt); raises
    :class:`jaxdem.run.TimeStepError`.
    Raises :class:`ConfigError` for every invalid input.
    """
    from . import make_params, make_state
    from .spec import SceneSpec

    if isinstance(source, dict):
        cfg, default_name, src = copy.deepcopy(source), "scene", None
    elif isinstance(source, (str, os.PathLike)):
        cfg, default_name, src = read_toml(source), Path(source).stem, str(source)
    else:
        raise TypeError(f"load_scene takes a path or a dict, got {type(source).__name__}")
    cfg = apply_overrides(cfg, overrides)

    msgs: list[str] = []

    def warn(msg):
        if strict:
            raise ConfigError(msg + " (strict mode)")
        msgs.append(msg)
        warnings.warn(msg, ConfigWarning, stacklevel=3)

    top = _T(cfg, "", "")
    if "scene" not in cfg:
        raise ConfigError("the [scene] section is missing: it needs at least dt and duration, e.g.\n[scene]\ndt = 1e-4\nduration = 1.0")
    sc = _scene(top.table("scene", "scene"), default_name)
    tu = sc["time_unit_s"]
    mats, names = _materials(cfg.get("materials"))
    M = max(1, len(mats))
    ct = _contact(top.table("contact", "contact", {}), mats, M, warn)
    g, gres = _gravity(top.table("gravity", "gravity"))
    built, wres = _walls(cfg.get("walls"), M, names, tu)
    drive = None
    dres = None
    if "drive" in cfg:
        dt_ = top.table("drive", "drive")
        drive = _motion(dt_, tu)
        dres = dt_.out
        if sc["frame"] != "drive":
            warn("[drive] has no effect with scene.frame = 'lab'; set scene.frame = 'drive' or remove [drive]")
    elif sc["frame"] == "drive":
        raise ConfigError("scene.frame = 'drive' needs a [drive] section: A, nu (or frequency_hz), direction")
    parts, pres = _particles(top.table("particles", "particles"), sc, M, names)
    N = pres["n"]
    exits, eres = _exits(top.table("exits", "exits"))
    out = _output(top.table("output", "output"), sc["n_steps"], sc["dt"], warn)
    has_domain = sc["domain_lo"] is not None
    gd = _guard(top.table("guard", "guard"), has_domain, warn)

    rmax = float(np.max(parts["radius"]))
    if sc["max_radius"] is not None and sc["max_radius"] < rmax:
        raise ConfigError(f"scene.max_radius = {sc['max_radius']:g} is smaller than the largest particle radius {rmax:g}; raise it or leave it out")
    max_radius = sc["max_radius"] or rmax
    sc["max_radius"] = max_radius

    try:
        spec = SceneSpec(
            n=N, normal=ct["normal"], damping=ct["damping"], tangential=ct["tangential"], clamp_normal=ct["clamp_normal"],
            walls=tuple(w[0] for w in built), frame=sc["frame"], neighbor=sc["neighbor"],
            domain_lo=None if not has_domain else tuple(sc["domain_lo"]),
            domain_hi=None if not has_domain else tuple(sc["domain_hi"]),
            max_radius=max_radius, skin=sc["skin"], capacity_multiplier=sc["capacity_multiplier"], n_materials=M,
            dtype=sc["dtype"], max_overlap=gd["max_overlap"], check_domain=gd["check_domain"],
            **({"exits": exits} if exits is not None else {}),
        )
    except ValueError as err:
        raise ConfigError(f"invalid scene: {err}") from None
    sc["neighbor_resolved"] = spec.resolved_neighbor
    if spec.resolved_neighbor == "all_pairs" and N > 1 and any(k in cfg["scene"] for k in ("skin", "capacity_multiplier")):
        warn("scene.skin / scene.capacity_multiplier have no effect with the all-pairs neighbour search")

    as_arr = lambda v: np.asarray(v, float)
    try:
        params = make_params(
            spec, dt=sc["dt"], gravity=g,
            Y=as_arr(ct["Y"]), poisson=as_arr(ct["poisson"]),
            **{k: as_arr(ct[k]) for k in ("k_n", "gamma_n", "e", "A_visc", "epsilon", "gamma_t", "mu", "k_t")},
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

    resolved = {"scene": sc, "contact": ct}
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


__all__ = [
    "ConfigError", "ConfigWarning", "Key", "SCHEMA", "Scene", "apply_overrides", "hz_to_nu", "key_reference",
    "load_scene", "nu_to_hz", "read_toml",
]

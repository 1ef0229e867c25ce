"""The scene schema: every key of every section of every file, in one place.

General scenes, channel scenes (a ``[channel]`` builder section that expands into walls,
exits and a pour, plus ``[run]``), and sweeps (``[sweep]``) are read with these tables:
each key's type, range, default, units and meaning.  ``configs/README.md``'s key reference
is generated from them (:func:`jaxdem.scene.reference.key_reference`; a test keeps the two
equal).  The default *values* that the readers use live in :data:`DEFAULTS` (every scene)
and :data:`CHANNEL_DEFAULTS` (what a channel scene uses instead: the thesis's constants), and
the reference shows them from there, so the docs cannot disagree with the code.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from jaxdem.scene.defaults import CHANNEL_DEFAULTS, DEFAULTS, default, default_num  # noqa: F401  (re-exported)

DEFAULT_TIME_UNIT_S = 0.018
DEFAULT_HERTZ_K = 1e5
DEFAULT_DENSITY = 6.0 / math.pi  # a unit-diameter grain has m = 1
DEFAULT_OBSERVABLES = ("t", "pos", "vel", "omega", "energy")
BOX_FACES = ("x-", "x+", "y-", "y+", "z-", "z+")
#: masses in reduced units (unit grain d = 1, m ~ 1); far outside, m_a m_b or m v^2 overflow
MASS_RANGE = (1e-12, 1e12)
MASS_HINT = "jaxdem works in reduced units (the unit grain has d = 1 and m ~ 1); rescale the masses or densities"
#: Densest packing of equal discs on the base (hexagonal, pi / (2 sqrt 3)): the largest
#: area fraction eta (eq. 5.4) a channel's base can hold in one layer.
ETA_MAX_2D = math.pi / (2.0 * math.sqrt(3.0))

class Key(NamedTuple):
    """One key: its type and range (as documented and as checked), the default as shown
    in the docs (a key listed in :data:`DEFAULTS` shows its value from there), units and
    meaning."""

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
        "name": Key("string", "file name without .toml ('scene' for a dict)", "-",
                    "name of the scene (summary, default output dir)"),
        "dtype": Key('"float64" | "float32"', '"float64"', "-", "floating-point precision of the whole simulation"),
        "dt": Key("number > 0", "required", "time", "time step"),
        "duration": Key("number > 0", "required (or n_steps)", "time", "simulated time; n_steps = round(duration / dt)"),
        "n_steps": Key("integer >= 1", "none", "steps", "number of steps, instead of duration"),
        "time_unit_s": Key("number > 0", "0.018", "s",
                           "seconds per time unit sqrt(d/g) (0.018 s: 3.2 mm grains); converts every frequency_hz"),
        "neighbor": Key('"auto" | "cell" | "all_pairs"', '"auto"', "-",
                        "neighbour search; auto: all pairs up to 48 grains or without a domain, else the cell list"),
        "skin": Key("number > 0", "0.3", "length", "Verlet skin of the cell list (rebuild after a move of skin/2)"),
        "capacity_multiplier": Key("number >= 1", "1.5", "-", "spare room of the cell/neighbour list buffers"),
        "check_every": Key('integer >= 1 | "auto"', "1", "steps",
                           "the rebuild check and the re-insertion once per this many steps (a bound rebuilds early; "
                           "a broken bound reruns the chunk); exits are counted every step; auto: "
                           "the steps the fastest expected grain takes to cross skin/2, cut to a divisor of the record interval"),
        "reorder": Key("true | false", "false", "-",
                       "grains in cell order through each chunk (locality of the pair pass; outputs keep the grains' own order)"),
        "max_radius": Key("number > 0", "largest particle radius", "length",
                          "largest radius the scene will hold (sets the cutoff)"),
        "domain_lo": Key("3-vector", "none", "length",
                         "lower corner of the domain box (cell list, domain guard); give with domain_hi"),
        "domain_hi": Key("3-vector", "none", "length", "upper corner of the domain box"),
        "frame": Key('"lab" | "drive"', '"lab"', "-",
                     "lab frame, or the frame moving with [drive] (grains feel -m x_drive''(t))"),
        "seed": Key("integer >= 0", "0", "-", "PRNG seed (engine key, default for particles.generate.seed)"),
        "chunk_steps": Key("integer >= 1", "2000", "steps",
                           "steps per jitted chunk: checks, progress and records happen between chunks"),
    },
    "contact": {
        "normal": Key('"hertz" | "linear" | "wca"', '"hertz"', "-",
                      "normal elastic law: Hertz K xi^1.5, linear k_n xi, or WCA (repulsive Lennard-Jones)"),
        "damping": Key('"none" | "dashpot" | "dashpot_e" | "tsuji" | "brilliantov"', '"dashpot"', "-",
                       "normal dissipation: -gamma_n m_eff v_n; dashpot calibrated from e (linear "
                       "only); Tsuji (Hertz, from e); Brilliantov K A_visc sqrt(xi) xi_dot"),
        "tangential": Key('"none" | "viscous" | "history"', '"viscous"', "-",
                          "tangential force: none (no rotation), viscous -min(mu|Fn|, "
                          "gamma_t|v_t|), Cundall-Strack spring k_t with Coulomb cap"),
        "clamp_normal": Key("bool", "true", "-", "clamp the total normal force at >= 0 (no attraction from the dashpot)"),
        "onset": Key('"touch" | "step"', '"touch"', "-",
                     "where a step puts the impulse of a force that jumps at first touch (dashpot, friction): "
                     "at the touch time, second order in dt; or over whole steps as LAMMPS, first order"),
        "kernel": Key('"auto" | "xla" | "fused"', '"auto"', "-",
                      "the grain-grain pass, the neighbour-list rebuild, the planes' and rectangles' pass (without a "
                      "history spring) and a clump scene's body work as XLA ops (the reference) or as fused C++ "
                      "kernels (CPU, built at first use with the system's g++); auto: fused where its laws are covered "
                      "and it builds, summary.json says which"),
        "wall_model": Key('"flat" | "virtual_grain"', '"flat" ("virtual_grain" in a channel scene)', "-",
                          "how a wall meets a grain: a flat contact (R_eff = R, m_eff = m; LAMMPS wall/gran), or the "
                          "thesis's virtual grain, a copy of the grain touching the wall (R_eff = R/2, m_eff = m/2)"),
        "wall_lever": Key('"contact" | "radius"', '"contact"', "-",
                          "a wall friction's lever arm: to the contact point (R - xi flat, R - xi/2 virtual grain), "
                          "or R, as LAMMPS's wall/gran takes it"),
        "hertz_k": Key("number > 0", "1e5 (if neither hertz_k nor Y is given)", "m g / d^1.5",
                       "Hertz prefactor K of F = K xi^1.5 for a pair of unit-diameter "
                       "grains (R_eff = 1/4); sets Y = 3 K (1 - poisson^2)"),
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
        "hertz_k": Key("number > 0", "contact.hertz_k", "m g / d^1.5",
                       "Hertz prefactor of two unit-diameter grains of this material (instead of Y)"),
        "poisson": Key("number in (-1, 0.5]", "contact.poisson", "-", "Poisson ratio of this material"),
    },
    "gravity": {
        "g": Key("3-vector", "[0, 0, -1]", "d / time^2", "gravity vector (instead of theta_deg)"),
        "theta_deg": Key("number", "none", "deg",
                         "incline angle: g = g0 (-sin theta, 0, -cos theta), downhill is -x (jaxdem.gravity_incline)"),
        "g0": Key("number >= 0", "1", "d / time^2", "magnitude of gravity with theta_deg"),
    },
    "walls": {
        "kind": Key('"plane" | "polygon" | "rectangle" | "box"', "required", "-", "wall type"),
        "name": Key("string", '"wall<k>" ("box" for a box)', "-", "name (a box names its faces <name>.x- ... <name>.z+)"),
        "material": Key("integer or material name", "0", "-", "material of the wall"),
        "motion": Key("table", "static", "", "sinusoidal translation of the wall (see walls.motion)"),
        "origin": Key("3-vector", "required (plane)", "length", "plane: a point of the plane"),
        "normal": Key("3-vector, non-zero", "required (plane)", "-",
                      "plane: normal pointing into the domain (one-sided contact)"),
        "vertices": Key("list of >= 3 3-vectors", "required (polygon)", "length",
                        "polygon: vertices in order, coplanar, convex (two-sided contact)"),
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
        "density": Key("number (1e-12..1e12) or list of N", "6/pi (m = 1 for d = 1)", "m / d^3",
                       "mass density; m = density 4/3 pi R^3"),
        "mass": Key("number (1e-12..1e12) or list of N", "from density", "m", "masses (instead of density)"),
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
        "jitter": Key("number >= 0", "0", "length",
                      "uniform random displacement in [-jitter, jitter] per coordinate; at most (spacing - 1) d / 2"),
        "radius": Key("number > 0", "0.5", "length", "radius of every generated grain"),
        "seed": Key("integer >= 0", "scene.seed", "-", "seed for jitter and velocities"),
        "velocity_std": Key("number >= 0", "0", "d / time",
                            "Gaussian velocities, this std per component, mean removed (zero momentum) when n > 1"),
    },
    "exits": {
        "axis": Key('"x" | "y" | "z" (or 0, 1, 2)', '"x"', "-", "axis of the open ends"),
        "lo": Key("number", "required", "length", 'a grain whose centre crosses below lo (along axis) exits "down"'),
        "hi": Key("number > lo", "required", "length", 'a grain whose centre crosses above hi exits "up"'),
        "insert_lo": Key("3-vector", "required", "length",
                         "lower corner of the lab-frame block where exited grains are re-inserted (at rest in the lab)"),
        "insert_hi": Key("3-vector", "required", "length", "upper corner of the insertion block"),
        "n_candidates": Key("integer >= 1", "16", "-", "random candidate spots drawn per re-insertion"),
        "max_insert": Key("integer >= 1", "4", "grains / step", "most grains re-inserted per step (the rest wait, masked out)"),
    },
    "output": {
        "trajectory": Key("string or false", '"traj.npz"', "-",
                          "trajectory file (.npz) relative to the output directory; false: none"),
        "every": Key("integer >= 1", "a divisor of n_steps giving about 100 records", "steps",
                     "record every this many steps; must divide n_steps"),
        "interval": Key("number > 0", "none", "time", "record interval instead of every (rounded to a whole number of steps)"),
        "observables": Key("list of strings", '["t", "pos", "vel", "omega", "energy"]', "-",
                           "what is recorded: names from jaxdem.engine.run.OBSERVABLES (t, pos, vel, omega, force, "
                           "torque, active, wall_force, energy, energies, momentum, ...); t is always added"),
    },
    "guard": {
        "max_overlap": Key("number > 0 or false", "0.05", "diameters",
                           "stop when an overlap exceeds this fraction of the smaller "
                           "diameter (also checked at t = 0); false: off"),
        "check_dt": Key("bool", "true", "-",
                        "refuse a dt that resolves the fastest expected contact with fewer than min_steps_per_contact steps"),
        "impact_velocity": Key("number > 0", "estimated", "d / time",
                               "fastest expected impact for the dt check (default: "
                               "2 max|v|, free fall across the domain, walls, + 1)"),
        "min_steps_per_contact": Key("integer >= 1", "20", "steps", "steps per contact the dt check asks for"),
        "check_domain": Key("bool", "true", "-", "stop when a grain leaves the domain box (needs scene.domain_lo/hi)"),
    },
}

WALL_KIND_KEYS = {
    "plane": ("origin", "normal"),
    "polygon": ("vertices",),
    "rectangle": ("center", "u", "v", "half_u", "half_v"),
    "box": ("lo", "hi", "omit"),
}
WALL_COMMON = ("kind", "name", "material", "motion")

# which laws read which contact constant (for "has no effect" warnings)
USED_BY = {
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


SCHEMA[""]["sweep"] = Key("table", "none", "", "a sweep file: axes and their values (channel scene files only)")

# ----------------------------------------------------------------------------------
# channel scene files: [channel] builds the chamber; [run] measures the flow
# ----------------------------------------------------------------------------------

SCHEMA["channel file"] = {
    "channel": Key("table", "required", "",
                   "the vibrated chamber: geometry, grains, drive (expands into walls, exits and a pour)"),
    "scene": Key("table", "defaults", "", "time step, duration, dtype, units, neighbour search (no domain: the builder sets it)"),
    "contact": Key("table", "the thesis's constants", "", "contact laws and their constants (as for general scenes)"),
    "guard": Key("table", "defaults", "", "time-step check and runtime guard (as for general scenes)"),
    "run": Key("table", "defaults", "", "flow measurement: warm-up, records, chunks, pouring"),
    "sweep": Key("table", "none", "", "a sweep file: axes and their values (jaxdem sweep)"),
    "critical": Key("table", "defaults", "", "the critical-frequency search (jaxdem critical)"),
    "design": Key("table", "none", "", "the design search: variables, objective, budget (jaxdem design)"),
    "species": Key("array of tables", "one species: unit diameter and mass, contact.mu", "",
                   "grain species of a mixture ([[species]], one table each): size, density, friction, stiffness"),
}
SCHEMA["channel"] = {
    "kind": Key('"micro_sorter" | "parallel" | "inclined" | "zigzag"', "", "-",
                "trapezoidal chamber (Fig. 5.1), parallel channel vibrated across (Sec. 4.3) or along the incline (Sec. 4.4), "
                "or the full zigzag channel of k chambers (Fig. 1.1; jaxdem.scene.zigzag)"),
    "k": Key("integer >= 1", "10", "-", "zigzag: number of chambers in a row (outlets at x = 0, the low end, and x = k H)"),
    "variant": Key('"tree" | "shifted"', '"tree"', "-",
                   "zigzag: both sides' teeth in phase (the Christmas tree) or the right side's shifted by half a chamber"),
    "feed_rate": Key("number > 0", "none: as fast as max_insert allows", "grains / time",
                     "at most floor(feed_rate t) grains inserted by time t (the zigzag's feed at its centre)"),
    "start": Key('"poured" | "empty"', '"poured"; zigzag: "empty"', "-",
                 "start from the cached pour, or empty with every grain waiting for the feed"),
    "U": Key("number > 0, <= 1e6", "", "length", "wide-end width (micro_sorter; follows from H when H is given)"),
    "L": Key("number > 0, <= 1e6", "", "length", "narrow-end width (the width of a parallel channel)"),
    "phi_deg": Key("number in [0, 90)", "", "deg", "taper angle of the side walls (micro_sorter)"),
    "theta_deg": Key("number in (-90, 90)", "", "deg", "inclination, narrow end lower: g = (-sin theta, 0, -cos theta)"),
    "H": Key("number > 0, <= 1e6", "(U - L) / (2 tan phi); 19.05 for parallel and inclined", "length",
             "chamber length along x (a zigzag's: one chamber's); given for a micro_sorter, U follows from it (Table 5.2)"),
    "N": Key("integer >= 1", "required (or eta)", "-",
             "number of grains (at most an area fraction of pi/(2 sqrt 3) on the base)"),
    "eta": Key("number in (0, 0.907]", "none", "-", "base area fraction, eq. 5.4, instead of N"),
    "A": Key("number >= 0", "", "length", "vibration amplitude: y_w = A sin(2 pi nu t) (along x for inclined)"),
    "frequency_hz": Key("number >= 0", "required (or nu)", "Hz", _HZ_DOC), "nu": Key("number >= 0", "none", "1/time", _FREQ_DOC),
    "wall_height": Key("number > 0", "", "length", "side-wall height; the lid sits at it"),
    "lid": Key("bool", "", "-", "a lid plane at the wall height (the thesis does not say; it keeps thrown grains in; "
               "without it a grain thrown a wall height above the walls stops the run)"),
    "side_walls": Key('"finite" | "planes"', "", "-",
                      "the slanted side walls end at the chamber's ends (finite, the thesis's chamber) or go on past "
                      "them as planes (LAMMPS's wall/gran/region plane); not for a zigzag"),
    "shoulders": Key("bool", "", "-", "walls across the wide end from |y| = L/2 to U/2: grains leave up only through "
                     "a neck of width L, as from a tree chain's chamber (micro_sorter)"),
    "insert_lo": Key("3-vector", "x in H/2 +- 3.5, y in +-4, z in 1.5..4.5 (clear of the walls by A)", "length",
                     "lower corner of the lab-frame re-insertion block"),
    "insert_hi": Key("3-vector", "see insert_lo", "length", "upper corner of the re-insertion block"),
    "n_candidates": Key("integer >= 1", "", "-", "random candidate spots drawn per re-insertion"),
    "max_insert": Key("integer >= 1", "", "grains / step", "most grains re-inserted per step (the rest wait, masked out)"),
}
SCHEMA["species"] = {
    "name": Key("string", "required", "-", "name of the species (per-species flows, critical.species, colours)"),
    "fraction": Key("number in (0, 1]", "required (may be left out for one species: the rest)", "-",
                    "number fraction of the grains; the fractions sum to 1 (counts rounded, the largest takes the remainder)"),
    "diameter": Key("number > 0", "1", "length", "grain diameter d (a size ratio up to 2 is tested)"),
    "density": Key("number > 0 (mass 1e-12..1e12)", "1", "m / d^3",
                   "density relative to the unit grain: mass = density * diameter^3"),
    "mu": Key("number >= 0", "contact.mu", "-", "Coulomb coefficient of a like pair; an unlike pair takes the mean of the two"),
    "mu_wall": Key("number >= 0", "contact.mu", "-", "Coulomb coefficient against the walls and the base"),
    "hertz_k": Key("number > 0", "contact.hertz_k", "m g / d^1.5",
                   "Hertz prefactor of two unit grains of this species' material (eq. 3.7; unlike pairs by eq. 3.9)"),
    "shape": Key('"sphere" or "clump"', '"sphere" ("clump" when spheres, aspect or flat is given)', "-",
                 "a sphere, or a rigid clump of overlapping spheres with the volume of a sphere of the diameter"),
    "spheres": Key("list of [x, y, z, r]", "none", "any (scaled)",
                   "the clump's spheres, scaled so that their union has the volume of a sphere of the diameter"),
    "aspect": Key("number in 1..10", "none", "-", "an elongated clump: n_spheres equal spheres on a line, length / width"),
    "n_spheres": Key("integer >= 2", "3", "-", "spheres along an aspect clump"),
    "flat": Key("number in 1..10", "none", "-", "a flat clump: a disc of spheres, width / thickness"),
}
SCHEMA["run"] = {
    "warmup": Key("number >= 0, < scene.duration", "", "time",
                  "time discarded before the flow is measured (compared with the transient found from the data)"),
    "record_interval": Key("number > 0", "", "time", "time between records of the exit counts"),
    "n_blocks": Key("integer >= 2", "none: blocks of whole drive periods, their length chosen from the data", "-",
                    "a fixed number of equal blocks for the flow-rate error instead "
                    "(equal-block error bars, not calibrated against the scatter over seeds)"),
    "chunk_time": Key("number > 0", "", "time", "simulated time per jitted chunk (flush of flow.csv, checkpoint, progress)"),
    "pour_ke": Key("number > 0", "", "m (d/time)^2", "pouring stops when the kinetic energy per grain falls below this"),
    "pour_max_time": Key("number > 0", "", "time", "pouring stops at this time at the latest"),
    "pour_seed": Key("integer >= 0", "none: scene.seed", "-",
                     "the seed of the pour's lattice jitter: "
                     "runs that differ only in scene.seed (their insertion streams) can share one pour"),
    "segregation_window": Key("number > 0", "50", "time",
                              "mixtures: the window of the outlet purities against time (segregation.json)"),
    "progress": Key("bool", "", "-", "progress bar on stderr (--no-progress turns it off)"),
    "trajectory": Key('"none" | "xyz" | "vtk"', "", "-",
                      "frames of the grains (lab frame) and walls as the run goes: extended XYZ traj.xyz (OVITO, ASE) or "
                      "VTK traj.pvd (ParaView); walls in walls.pvd (jaxdem run --trajectory FORMAT)"),
    "trajectory_interval": Key("number > 0", "", "time",
                               "time between trajectory frames (rounded to a whole number of record_interval)"),
}

#: Sweep axes: each names the section of the channel scene file it sets.
SWEEP_AXES = {
    "frequency_hz": "channel", "nu": "channel", "A": "channel", "theta_deg": "channel", "phi_deg": "channel",
    "N": "channel", "eta": "channel", "U": "channel", "L": "channel", "H": "channel",
    "mu": "contact", "gamma_n": "contact", "gamma_t": "contact", "hertz_k": "contact", "k_t": "contact",
    "seed": "scene",
}
SCHEMA["sweep"] = {k: Key("non-empty list", "none", SCHEMA[s][k].units, f"values of {s}.{k}; the grid is the product of the axes")
                   for k, s in SWEEP_AXES.items()}

SCHEMA["critical"] = {
    "bracket_hz": Key("[lo, hi], 0 < lo < hi", "", "Hz", "the frequencies between which R_net(nu) changes sign"),
    "tol_hz": Key("number > 0", "", "Hz", "stop when nu_c is known to +- this (the interval's larger half-width)"),
    "level": Key("number in (0, 1)", "", "-", "confidence level of the interval on nu_c (Fieller, t with n - 2 dof)"),
    "strategy": Key('"adaptive" | "grid"', "", "-",
                    "adaptive: a safeguarded stochastic secant that puts its samples near the root; grid: "
                    "a dense sweep, every grid point each round, fitted around the sign change"),
    "walkers": Key("integer >= 2", "", "-", "simulations run side by side, one stencil point each per iteration (adaptive)"),
    "grid_points": Key("integer >= 3", "", "-", "points of the grid over bracket_hz (strategy = grid)"),
    "window": Key("number > 0", "", "time", "simulated time of one sample (whole drive periods of it are measured)"),
    "warm": Key("number >= 0", "", "time", "re-equilibration after a walker moves to a new frequency (not measured)"),
    "trust_hz": Key("number > 0", "", "Hz", "smallest half-width of the region fitted around the root (adaptive)"),
    "observable": Key('"rhat" | "counts"', "", "-",
                      "the flow estimate whose root is found: R̂ = 2 <v_x> / H, or the counted R_net"),
    "max_time": Key("number > 0", "", "time",
                    "the budget: simulated time summed over walkers; the search stops there, unconverged"),
    "min_samples": Key("integer >= 4", "", "-", "samples in the fitted region before the search may stop"),
    "mode": Key('"auto" | "serial" | "batch" | "workers"', "", "-",
                "one vmapped batch, one by one, or worker processes; auto = workers on a CPU, batch on a GPU"),
    "workers": Key("integer >= 0", "", "-", "worker processes (mode workers); 0 = one per available core"),
    "species": Key("string", "none: all grains", "-",
                   "a [[species]] name: find that species' nu_c in the mixture (its R̂_s = 2 sum_s v_x / (N_s H))"),
}

#: The keys a channel scene file's [scene] takes (the builder sets the domain and radius).
CHANNEL_SCENE_KEYS = ("name", "dtype", "dt", "duration", "time_unit_s", "neighbor", "skin", "capacity_multiplier",
                      "check_every", "reorder", "frame", "seed")

SCHEMA["design"] = {
    "variables": Key("table of name = [lo, hi]", "required", "-",
                     "the design variables and their bounds: A, theta_deg, phi_deg, U_over_L (U = U_over_L * L), "
                     "mu_wall (every species' grain-wall mu), frequency_hz"),
    "objective": Key('"contrast" | "window"', "", "-", "contrast: maximise R_net(species[0]) - R_net(species[1]) at the "
                     "design's frequency; window: maximise nu_c(species[0]) - nu_c(species[1]) (one critical search of "
                     "species[0] per design, the scene's [critical] settings; no frequency_hz variable)"),
    "species": Key("[a, b] species names", "the first two [[species]]", "-", "the species whose contrast is maximised"),
    "seeds": Key("integer >= 2", "", "-", "runs per design (the error is the scatter of the paired contrast over them)"),
    "budget": Key("number > 0", "", "time", "simulated time over all designs and seeds; the search stops there"),
    "n_init": Key("integer >= 2", "2 d + 1 (d variables), at least 5", "-", "designs of the space-filling start"),
    "min_throughput": Key("number >= 0", "", "1 / time",
                          "least R_up + R_down of the mixture; a design below it scores contrast - shortfall"),
    "level": Key("number in (0, 1)", "", "-", "level of the region that may hold the optimum"),
}

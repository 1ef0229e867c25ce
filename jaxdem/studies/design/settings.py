"""The ``[design]`` section of a channel scene file, checked (keys: configs/README.md)."""

from __future__ import annotations

import difflib
import math

from jaxdem.scene.reader import ConfigError, Table, show_value
from jaxdem.scene.schema import DEFAULTS

D = DEFAULTS["design"]
#: the design variables: (where the value goes, the range a bound must lie in, as text)
VARIABLES = {
    "A": ("channel.A", lambda v: v > 0, "> 0 (the drive amplitude, grain diameters)"),
    "theta_deg": ("channel.theta_deg", lambda v: 0 <= v < 45, "in [0, 45) degrees (the incline)"),
    "phi_deg": ("channel.phi_deg", lambda v: 0 < v < 90, "in (0, 90) degrees (the taper)"),
    "U_over_L": ("channel.U = U_over_L * channel.L", lambda v: v > 1, "> 1 (the chamber widens from L to U)"),
    "mu_wall": ("species[*].mu_wall", lambda v: v >= 0, ">= 0 (grain-wall friction)"),
    "frequency_hz": ("channel.frequency_hz", lambda v: v > 0, "> 0 Hz"),
}


def read(cfg: dict) -> dict:
    """The resolved ``[design]`` section (every default filled), with ``variables`` a list of
    (name, lo, hi) and ``species`` the two names; raises :class:`ConfigError` naming the key."""
    sec = cfg.get("design")
    if not isinstance(sec, dict):
        raise ConfigError("jaxdem design needs a [design] section with design.variables, e.g. "
                          "[design.variables] A = [1.0, 3.0] (configs/README.md)" if sec is None else
                          f"design must be a table ([design] with its keys), got {show_value(sec)}")
    t = Table(dict(sec), "design", "design")
    var = t.raw("variables", None)
    if not isinstance(var, dict) or not var:
        raise ConfigError("design.variables must be a table of name = [lo, hi], e.g. [design.variables] A = [1.0, 3.0]; "
                          f"the names: {', '.join(VARIABLES)}")
    out_vars = []
    for name, b in var.items():
        if name not in VARIABLES:
            close = difflib.get_close_matches(name, list(VARIABLES), n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise ConfigError(f"unknown design variable 'design.variables.{name}'{hint} (the names: {', '.join(VARIABLES)})")
        ok = VARIABLES[name][1]
        if (not isinstance(b, (list, tuple)) or len(b) != 2
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in b)):
            raise ConfigError(f"design.variables.{name} must be two bounds [lo, hi], got {show_value(b)}")
        lo, hi = float(b[0]), float(b[1])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ConfigError(f"design.variables.{name} = [{lo:g}, {hi:g}] must be finite with lo < hi")
        if not (ok(lo) and ok(hi)):
            raise ConfigError(f"design.variables.{name} = [{lo:g}, {hi:g}]: both bounds must be {VARIABLES[name][2]}")
        out_vars.append((name, lo, hi))
    t.out["variables"] = out_vars
    t.choice("objective", ("contrast", "window"), D["objective"])
    if t.out["objective"] == "window" and any(n == "frequency_hz" for n, _, _ in out_vars):
        raise ConfigError("design.objective = 'window' solves for the frequencies (each species' nu_c): remove "
                          "design.variables.frequency_hz, or use design.objective = 'contrast'")
    t.int("seeds", D["seeds"], ge=2)
    t.num("budget", D["budget"], gt=0)
    t.num("min_throughput", D["min_throughput"], ge=0)
    t.num("level", D["level"], gt=0, lt=1)
    t.int("n_init", None, ge=2)
    names = [s["name"] for s in cfg.get("species") or [] if isinstance(s, dict)]
    if len(names) < 2:
        raise ConfigError(f"design.objective = '{t.out['objective']}' needs a mixture: give two or more [[species]] "
                          f"(the scene has {len(names)})")
    sp = t.raw("species", names[:2])
    if (not isinstance(sp, (list, tuple)) or len(sp) != 2 or not all(isinstance(x, str) for x in sp) or sp[0] == sp[1]):
        raise ConfigError(f"design.species must name two different [[species]], e.g. {names[:2]!r}; got {show_value(sp)}")
    for x in sp:
        if x not in names:
            raise ConfigError(f"design.species: '{x}' is not one of the scene's [[species]] ({', '.join(names)})")
    t.out["species"] = list(sp)
    if t.out["objective"] == "window":  # each design is a critical search of species[0]: its settings must hold
        from jaxdem.studies.critical import settings as cs

        cs.read({**cfg, "critical": {**(cfg.get("critical") or {}), "species": sp[0]}})
    return t.out


def check_box(st: dict, cfg: dict):
    """Every corner of the design box makes a valid scene that passes the time-step check
    ``jaxdem run`` makes, and for the window objective the critical search's checks up to
    the top of its bracket (``st``: the resolved [design]); raises ConfigError naming the
    corner."""
    import itertools

    from jaxdem.engine.timestep import TimeStepError
    from jaxdem.scene.build import check_time_step
    from jaxdem.scene.channel import resolve
    from jaxdem.studies.design.objective import design_config

    base = {k: v for k, v in cfg.items() if k != "design"}
    names = [n for n, _, _ in st["variables"]]
    crit = None
    if st["objective"] == "window":  # each design's critical search must hold at every corner, up its bracket
        from jaxdem.studies.critical import settings as cs

        crit = cs.read({**base, "critical": {**(base.get("critical") or {}), "species": st["species"][0]}})
    for corner in itertools.product(*[(lo, hi) for _, lo, hi in st["variables"]]):
        d = dict(zip(names, corner))
        try:
            rcfg = resolve(design_config(base, d))
            check_time_step(rcfg)
            if crit is not None:
                cs.check_scene(crit, rcfg)
        except (ConfigError, TimeStepError) as e:
            where = ", ".join(f"{k} = {v:g}" for k, v in d.items())
            raise ConfigError(f"the design box's corner {where} (design.variables) makes an invalid scene: {e}") from None

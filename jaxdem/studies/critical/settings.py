"""The ``[critical]`` section of a channel scene file, checked (keys: configs/README.md)."""

from __future__ import annotations

from jaxdem.scene.reader import ConfigError, Table, show_value
from jaxdem.scene.schema import DEFAULTS

D = DEFAULTS["critical"]


def read(cfg: dict, overrides: dict | None = None) -> dict:
    """The resolved ``[critical]`` section of a parsed channel scene file (every default
    filled).  ``overrides``: values given on the command line (they win)."""
    sec = cfg.get("critical", {})
    if not isinstance(sec, dict):
        raise ConfigError(f"critical must be a table ([critical] with its keys), got {show_value(sec)}")
    sec = dict(sec)
    sec.update({k: v for k, v in (overrides or {}).items() if v is not None})
    t = Table(sec, "critical", "critical")
    br = t.raw("bracket_hz", D["bracket_hz"])
    if (not isinstance(br, (list, tuple)) or len(br) != 2 or any(isinstance(v, bool) or not isinstance(v, (int, float))
                                                                 for v in br)):
        raise ConfigError(f"critical.bracket_hz must be two frequencies [lo, hi] in Hz, got {br!r}")
    lo, hi = float(br[0]), float(br[1])
    if not 0 < lo < hi:
        raise ConfigError(f"critical.bracket_hz = [{lo:g}, {hi:g}] must satisfy 0 < lo < hi")
    t.out["bracket_hz"] = [lo, hi]
    t.num("tol_hz", D["tol_hz"], gt=0)
    t.num("level", D["level"], gt=0, lt=1)
    t.choice("strategy", ("adaptive", "grid"), D["strategy"])
    t.int("walkers", D["walkers"], ge=2)
    t.int("grid_points", D["grid_points"], ge=3)
    t.num("window", D["window"], gt=0)
    t.num("warm", D["warm"], ge=0)
    t.num("trust_hz", D["trust_hz"], gt=0)
    t.choice("observable", ("rhat", "counts"), D["observable"])
    t.num("max_time", D["max_time"], gt=0)
    t.int("min_samples", D["min_samples"], ge=4)
    t.choice("mode", ("auto", "serial", "batch", "workers"), D["mode"])
    t.int("workers", D["workers"], ge=0)
    t.str("species", None)
    out = t.out
    if out["tol_hz"] >= (hi - lo) / 2:
        raise ConfigError(f"critical.tol_hz = {out['tol_hz']:g} is not smaller than half the bracket "
                          f"[{lo:g}, {hi:g}]: nothing to search; give a smaller tol_hz")
    return out


def check_species(c: dict, rcfg: dict):
    """critical.species must name one of the scene's [[species]]."""
    sp = c.get("species")
    if sp is None:
        return
    names = [s["name"] for s in rcfg.get("species") or []]
    if len(names) < 2:
        raise ConfigError(f"critical.species = {sp!r}, but the scene is no mixture (it has {len(names)} [[species]]): "
                          "remove it (the search then follows all grains) or give two or more [[species]]")
    if sp not in names:
        import difflib

        close = difflib.get_close_matches(sp, names, n=1)
        raise ConfigError(f"critical.species = {sp!r} is not a species of the scene ({', '.join(names)})"
                          + (f"; did you mean {close[0]!r}?" if close else ""))


def pick_mode(c: dict) -> tuple[str, int]:
    """(mode, workers) for ``mode = "auto"``: worker processes on a CPU-only host with more
    than one core (a vmapped batch costs no less per copy there), a vmapped batch on an
    accelerator; the choice is logged by the caller."""
    import os

    import jax

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    workers = c["workers"] or cores
    if c["mode"] != "auto":
        return c["mode"], workers
    if jax.default_backend() == "cpu":
        return ("workers", workers) if cores > 1 else ("serial", 1)
    return "batch", workers


def check_scene(c: dict, rcfg: dict):
    """The ``[critical]`` settings ``c`` (:func:`read`) against the resolved scene ``rcfg``:
    critical.species names one of its species; scene.dt follows the drive at the top of
    critical.bracket_hz and passes the time-step check ``jaxdem run`` makes there (the
    fastest drive of the search); critical.max_time holds at least one iteration."""
    import copy

    from jaxdem.engine.timestep import TimeStepError
    from jaxdem.scene.build import check_time_step
    from jaxdem.scene.channel import check_drive_period
    from jaxdem.scene.reader import hz_to_nu

    check_species(c, rcfg)
    lo, hi = c["bracket_hz"]
    sc = rcfg["scene"]
    check_drive_period(hz_to_nu(hi, sc["time_unit_s"]), sc["dt"], f"critical.bracket_hz = [{lo:g}, {hi:g}] (at {hi:g} Hz)")
    top = copy.deepcopy(rcfg)  # the scene at the top of the bracket (the frequency sets nu alone)
    top["channel"].update(frequency_hz=hi, nu=None, nu_resolved=hz_to_nu(hi, sc["time_unit_s"]), frequency_hz_resolved=hi)
    try:
        check_time_step(top)
    except TimeStepError as err:
        raise ConfigError(f"critical.bracket_hz = [{lo:g}, {hi:g}]: at {hi:g} Hz, {err}") from None
    n_walk = c["grid_points"] if c["strategy"] == "grid" else c["walkers"]
    one = n_walk * (rcfg["run"]["warmup"] + c["window"])
    if c["max_time"] < one:
        raise ConfigError(f"critical.max_time = {c['max_time']:g} is less than one iteration of the search ({n_walk} walkers "
                          f"x (run.warmup + critical.window) = {one:g} simulated time): raise critical.max_time")

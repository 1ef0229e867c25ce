"""The grid of a sweep file: its axes, its points, and each point's scene config."""

from __future__ import annotations

import copy
import itertools

#: sweep axis -> the config section it sets
AXES = {
    "frequency_hz": "channel", "nu": "channel", "A": "channel", "theta_deg": "channel", "phi_deg": "channel",
    "N": "channel", "eta": "channel", "U": "channel", "L": "channel", "H": "channel",
    "mu": "contact", "gamma_n": "contact", "gamma_t": "contact", "hertz_k": "contact", "k_t": "contact",
    "seed": "scene",
}
#: axes that give the same quantity another way: a point sets one, never both
ALTERNATIVES = {"frequency_hz": "nu", "nu": "frequency_hz", "N": "eta", "eta": "N"}


class SweepError(ValueError):
    pass


def split_config(cfg: dict):
    """(base channel config, axes dict) from a parsed sweep file."""
    import difflib

    if "sweep" not in cfg:
        raise SweepError("a sweep file needs a [sweep] section naming axes, e.g. frequency_hz = [1, 2, 5]")
    axes = dict(cfg["sweep"])
    for k, v in axes.items():
        if k not in AXES:
            close = difflib.get_close_matches(k, AXES, n=1)
            hint = f"; did you mean sweep.{close[0]}?" if close else ""
            raise SweepError(f"unknown sweep axis sweep.{k}{hint} (axes: {sorted(AXES)})")
        if not isinstance(v, list) or not v:
            raise SweepError(f"sweep.{k} must be a non-empty list of values, got {v!r}")
    for a, b in ALTERNATIVES.items():
        if a in axes and b in axes:
            raise SweepError(f"sweep.{a} and sweep.{b} are alternatives; sweep one of them")
    base = {k: v for k, v in cfg.items() if k != "sweep"}
    return base, axes


def grid(axes: dict):
    """The Cartesian product of the axes, as a list of {axis: value} (first axis slowest)."""
    names = list(axes)
    return [dict(zip(names, vals)) for vals in itertools.product(*(axes[n] for n in names))]


def point_config(base: dict, point: dict) -> dict:
    """The channel scene config of one grid point (unresolved)."""
    cfg = copy.deepcopy(base)
    for k, v in point.items():
        sec = cfg.setdefault(AXES[k], {})
        sec[k] = v
        alt = ALTERNATIVES.get(k)
        if alt:
            sec.pop(alt, None)
    return cfg


def _checked_points(cfg):
    """(base, axes, grid points, their resolved configs) of a sweep file, checked."""
    from .. import sorter

    base, axes = split_config(cfg)
    if "dt" in axes:
        raise SweepError("sweep.dt is not supported (it changes the step count); run one sweep per dt")
    points = grid(axes)
    cfgs = [sorter.resolve(point_config(base, p)) for p in points]
    sc, ru = cfgs[0]["scene"], cfgs[0]["run"]
    for c in cfgs:
        if c["scene"]["dt"] != sc["dt"] or c["scene"]["duration"] != sc["duration"] or c["run"] != ru:
            raise SweepError("every grid point must share scene.dt, scene.duration and [run]")
    return base, axes, points, cfgs

"""The grid of a sweep file: its axes, its points, and each point's scene config."""

from __future__ import annotations

import copy
import itertools
import json

from jaxdem.scene.reader import ConfigError, ConfigWarning, Table
from jaxdem.scene.schema import SWEEP_AXES as AXES

#: axes that give the same quantity another way: a point sets one, never both
ALTERNATIVES = {"frequency_hz": "nu", "nu": "frequency_hz", "N": "eta", "eta": "N"}


class SweepError(ConfigError):
    """An invalid sweep file (a :class:`~jaxdem.scene.ConfigError`): the message names
    the axis or the point and the fix."""


def split_config(cfg: dict):
    """(base channel config, axes dict) from a parsed sweep file.  The axes are keys of
    the schema's ``[sweep]`` section (unknown ones get their closest match)."""
    if "sweep" not in cfg:
        raise SweepError("a sweep file needs a [sweep] section naming axes, e.g. frequency_hz = [1, 2, 5]")
    try:
        Table(cfg["sweep"], "sweep", "sweep")
    except ConfigError as err:
        raise SweepError(str(err)) from None
    axes = dict(cfg["sweep"])
    for k, v in axes.items():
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


def checked_points(cfg):
    """(base, axes, grid points, their resolved configs) of a sweep file, checked: every
    point resolves, and passes the time-step check ``jaxdem run`` makes on it.  The last
    file's answer is kept (a copy each call): ``jaxdem sweep`` checks a file before it
    looks at the output folder, and its run checks it again."""
    key = json.dumps(cfg, sort_keys=True, default=str)
    if key not in _CHECKED:
        _CHECKED.clear()
        _CHECKED[key] = _check_points(cfg)
    return copy.deepcopy(_CHECKED[key])


_CHECKED: dict = {}


def _check_points(cfg):
    import warnings

    from jaxdem.engine.timestep import TimeStepError
    from jaxdem.scene.build import check_time_step
    from jaxdem.scene.channel import frames_unused, resolve

    base, axes = split_config(cfg)
    points = grid(axes)
    cfgs, said = [], []
    for i, p in enumerate(points):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConfigWarning)
                cfgs.append(resolve(point_config(base, p)))
            check_time_step(cfgs[-1])
        except (ConfigError, TimeStepError) as err:
            where = ", ".join(f"sweep.{k} = {v!r}" for k, v in p.items())
            raise SweepError(f"sweep point {i} ({where}): {err}") from None
        said += [w for w in cfgs[-1]["warnings"] if w not in said]
    said += [w for w in frames_unused(cfgs[0], "a sweep") if w not in said]
    for w in said:  # once, not once per point
        warnings.warn(w, ConfigWarning, stacklevel=2)
    sc, ru = cfgs[0]["scene"], cfgs[0]["run"]
    for c in cfgs:
        if c["scene"]["dt"] != sc["dt"] or c["scene"]["duration"] != sc["duration"] or c["run"] != ru:
            raise SweepError("every grid point must share scene.dt, scene.duration and [run]")
    return base, axes, points, cfgs

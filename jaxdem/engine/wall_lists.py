"""Near-wall lists: the grains near each static wall, rebuilt with the neighbour list,
so the wall pass (:mod:`jaxdem.engine.wall_pass`) skips the grains far from a wall exactly.

Host side (between chunks): :func:`wall_counts`, :func:`wall_capacity`,
:func:`allocate_wall_lists`, :func:`overflowed_walls`; in the step:
:func:`build_wall_lists` at each rebuild."""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxdem.engine import walls as wl
from jaxdem.engine.contact.table import NORMAL
from jaxdem.engine.neighbors import uses_cell_list
from jaxdem.engine.pytree import put


class WallLists(NamedTuple):
    """The grains near each static wall, rebuilt with the neighbour list.

    idx: one entry per wall: (K,) grain indices padded with N, for a wall that does not
    move and a law without history; None otherwise (that wall always sees every grain).
    A wall with K = N is handled as if it had no list (every grain is near it).
    overflow: sticky flag, set when a rebuild found more grains near a wall than its K.

    A grain farther than its reach + skin from a static wall at the build cannot reach
    it before it has moved skin/2, which triggers the next rebuild (the same argument as
    for the pair list), so the wall pass skips it exactly.  The reach is R range_factor
    for a flat wall and R (2 range_factor - 1) for a virtual grain (centre distance
    d + R < 2R range_factor); the two agree for the laws that end at touch."""

    idx: Any
    overflow: Any


def _listable(spec, kw):
    return uses_cell_list(spec) and not spec.walls[kw].moving and not spec.history


def _near_wall(spec, params, kw, pos, radius, active):
    """Grains within reach of static wall kw for as long as the current lists hold."""
    wspec, wp = spec.walls[kw], params.walls[kw]
    _, _, d = wl.foot_point_t(wspec, wp, pos.T, jnp.zeros(3, pos.dtype))
    rf = NORMAL[spec.normal].range_factor
    return active & (d < radius * (2.0 * rf - 1.0 if spec.virtual_grain else rf) + spec.skin)


@functools.partial(jax.jit, static_argnums=0)
def build_wall_lists(spec, params, pos, radius, active, old):
    """New wall lists with the capacities of ``old`` (jittable)."""
    N = pos.shape[0]
    idx, ovf = [], old.overflow
    for kw, o in enumerate(old.idx):
        if o is None or o.shape[0] >= N:
            idx.append(o)
            continue
        sel = _near_wall(spec, params, kw, pos, radius, active)
        idx.append(jnp.nonzero(sel, size=o.shape[0], fill_value=N)[0].astype(jnp.int32))
        ovf = ovf | (jnp.sum(sel) > o.shape[0])
    return WallLists(tuple(idx), jnp.asarray(ovf))


_WALL_SLACK = 8  # list slots every wall list gets on top of count x multiplier
_WALL_SLACK_PER_UNIT = 2  # and per unit of extra capacity (a grain count near a wall is a bulk
# quantity that the multiplier covers; every slot costs the wall pass each step)


def wall_capacity(count: int, multiplier: float, extra_capacity: int, n: int) -> int:
    """Slots of one wall's list: the count times the multiplier plus slack; a list of
    more than N/2 slots is not worth its gathers, so the wall takes every grain (K = N)."""
    k = int(count * multiplier) + _WALL_SLACK + _WALL_SLACK_PER_UNIT * extra_capacity
    return n if k > n // 2 else k


def allocate_wall_lists(spec, params, pos, radius, active, extra_capacity=0, counts=None):
    """Host side: wall lists sized for these positions (``counts``: per-wall counts to size
    from instead, e.g. the largest over a batch)."""
    if not spec.walls or not uses_cell_list(spec):
        return None
    N = spec.n
    if counts is None:
        counts = wall_counts(spec, params, pos, radius, active)
    caps = [None if c is None else wall_capacity(c, spec.capacity_multiplier, extra_capacity, N) for c in counts]
    template = WallLists(tuple(None if k is None else put(np.full((k,), N, np.int32)) for k in caps), put(np.asarray(False)))
    return build_wall_lists(spec, params, pos, radius, active, template)


def wall_counts(spec, params, pos, radius, active):
    """Host side: how many grains are near each listable wall (None for the others)."""
    return [None if c is None else int(c) for c in _wall_counts(spec, params, pos, radius, active)]


@functools.partial(jax.jit, static_argnums=0)
def _wall_counts(spec, params, pos, radius, active):
    return tuple(jnp.sum(_near_wall(spec, params, kw, pos, radius, active)) if _listable(spec, kw) else None
                 for kw in range(len(spec.walls)))


def overflowed_walls(wall_lists) -> bool:
    """Host-side check of the wall lists' sticky overflow flag (any copy of a batch)."""
    return wall_lists is not None and bool(np.any(np.asarray(wall_lists.overflow)))

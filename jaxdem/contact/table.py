"""Name -> law tables, and the normal force they make together.  Add a law by writing one
function and one entry here."""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax.numpy as jnp

from . import damping, normal, tangential


class NormalLaw(NamedTuple):
    force: Callable
    energy: Callable
    range_factor: float  # contact when r < range_factor * sigma


class TangentialLaw(NamedTuple):
    force: Callable
    requires_history: bool


NORMAL = {
    "hertz": NormalLaw(normal.hertz, normal.hertz_energy, 1.0),
    "linear": NormalLaw(normal.linear, normal.linear_energy, 1.0),
    "wca": NormalLaw(normal.wca, normal.wca_energy, normal.WCA_CUT),
}

DAMPING = {
    "none": damping.none,
    "dashpot": damping.dashpot,
    "dashpot_e": damping.dashpot_e,
    "tsuji": damping.tsuji,
    "brilliantov": damping.brilliantov,
}

TANGENTIAL = {
    "none": TangentialLaw(tangential.none, False),
    "viscous": TangentialLaw(tangential.viscous, False),
    "history": TangentialLaw(tangential.history, True),
}


def normal_force(spec, c, k):
    """The normal force along n of contacts c: the elastic law plus the dissipative one
    (Sec. 3.4.1), clamped at >= 0 if ``spec.clamp_normal`` (Sec. 3.4), zero off contact."""
    fn = NORMAL[spec.normal].force(c, k) + DAMPING[spec.damping](c, k)
    if spec.clamp_normal:
        fn = jnp.maximum(fn, 0.0)
    return jnp.where(c.mask, fn, 0.0)

"""Name -> law tables.  Add a law by writing one function and one entry here."""

from __future__ import annotations

from typing import Callable, NamedTuple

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

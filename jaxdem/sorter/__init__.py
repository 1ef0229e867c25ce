"""The vibrated micro-sorter and its channels: build, pour, run, measure.

A channel scene file (one with ``[channel]``; keys in ``configs/README.md``) is read by
:func:`jaxdem.config.resolve_channel` (here :func:`resolve`), built into the engine's
spec and params by :func:`build`, poured (:func:`pour`, cached on disk) and run with
exits and re-insertion by :func:`run_sorter`, which writes ``summary.json``, ``flow.csv``,
``flow.png`` and ``state.npz``, and can resume after a kill.

Contact defaults, for soft, rubber-like 3.2 mm grains (units of d, m, g):
Hertz F_n = k xi^{3/2} with k = 1e5 for a grain pair (a grain-wall contact, R_eff = R,
has k sqrt(2)); linear dashpot gamma_n = 15 (eq. 3.11); viscous Coulomb friction
gamma_t = 7.5, mu = 0.5 (eq. 3.17); dt = 8e-4 (5e-4 before the second-order contact onset).
A head-on grain pair at v = 2.3 (the wall speed A omega at 10 Hz, A = 2) has a Hertz
contact time of 0.020, so dt resolves it with 25 steps; at 1 d/time unit the restitution
is ~0.6.
"""

from ..config.channel import resolve
from ..config.reader import ConfigError
from .build import area_fraction, build
from .job import modelling_choices, run_sorter
from ..cache import cache_dir
from .pour import pour, pour_key

__all__ = ["ConfigError", "area_fraction", "build", "cache_dir", "modelling_choices", "pour", "pour_key", "resolve", "run_sorter"]

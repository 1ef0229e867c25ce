"""The critical frequency nu_c, where the long-time net flow R_net(nu) changes sign
(Sec. 5.1, Fig. 5.4): a differentiable flow objective (:mod:`.objective`), walkers that
sample it (:mod:`.walkers`), slope estimators (:mod:`.estimators`) and the search
(:func:`find`, ``jaxdem critical``)."""

from jaxdem.studies.critical.objective import PARAMS, rhat, values_of, window_rhat, with_values

__all__ = ["PARAMS", "rhat", "values_of", "window_rhat", "with_values"]
from jaxdem.studies.critical.search import CriticalError, find  # noqa: E402

__all__ += ["CriticalError", "find"]

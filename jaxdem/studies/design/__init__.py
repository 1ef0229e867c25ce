"""Design of the sorter: the search for the chamber and the drive that separate a mixture.

:mod:`~jaxdem.studies.design.optimize` (Bayesian optimisation of a noisy objective within a
budget) on :mod:`~jaxdem.studies.design.surrogate` (a Gaussian process with expected
improvement)."""

"""Whole studies built on the engine and the scenes: the micro-sorter job
(:mod:`jaxdem.studies.sorter`), parameter sweeps (:mod:`jaxdem.studies.sweep`) and the
critical-frequency search (:mod:`jaxdem.studies.critical`)."""

"""How nu_c moves with a parameter: the implicit function theorem on R(nu_c(p), p) = 0,

    d nu_c / dp = -(dR/dp) / (dR/dnu),

with dR/dnu the slope of the search's fit at the root and dR/dp from walkers held at
nu_c while p takes two values p0 +- delta (the same local-regression estimator the search
uses, :func:`slope`).  The error follows from both slopes' standard errors (delta method).
"""

from __future__ import annotations

import math

import numpy as np

from jaxdem.studies.critical import stats


def slope(cfg, param, at: dict, delta: float, rounds: int, window=None, warm=None, mode=None, workers=None,
          log=print, walkers_class=None):
    """dR̂/dparam at ``at`` (a dict of values, frequency_hz included) by 2 walkers held at
    ``at`` with param = at[param] -+ delta, ``rounds`` samples each: the slope of the line
    through the samples (weighted by window) and its standard error.  Returns a dict with
    the slope, its error, the samples and the simulated time.  ``walkers_class``: a
    stand-in for :class:`~jaxdem.studies.critical.walkers.Walkers` (tests)."""
    from jaxdem.scene.channel import resolve
    from jaxdem.studies.critical import settings
    from jaxdem.studies.critical.walkers import Walkers

    rcfg = resolve(cfg)
    c = settings.read(cfg)
    window = c["window"] if window is None else window
    warm = c["warm"] if warm is None else warm
    if mode is None:
        mode, workers = settings.pick_mode(c)
    W = (walkers_class or Walkers)(rcfg, 2, mode=mode, workers=workers or 2, log=log)
    pts = [{**at, param: at[param] - delta}, {**at, param: at[param] + delta}]
    samples, sim = [], 0.0
    try:
        for r in range(rounds):
            w = rcfg["run"]["warmup"] if r == 0 else 0.0  # held in place: only the first window warms up
            new = W.run(pts, w, window)
            for s, p in zip(new, pts):
                s[param] = float(p[param])
            samples += new
            sim += 2 * W.scene.chunks(w + window) * W.scene.chunk * W.scene.dt
    finally:
        W.close()
    x = np.array([s[param] for s in samples])
    y = np.array([s["rhat"] for s in samples])
    T = np.array([s["T"] for s in samples])
    fit = stats.fit_line(x, y, T)
    return {"param": param, "at": at, "delta": delta, "slope": fit["b"], "se": math.sqrt(fit["var_b"]),
            "samples": samples, "simulated_time": sim}


def ift(dR_dp, se_p, dR_dnu, se_nu):
    """d nu_c / dp and its delta-method standard error."""
    v = -dR_dp / dR_dnu
    se = abs(v) * math.sqrt((se_p / dR_dp) ** 2 + (se_nu / dR_dnu) ** 2) if dR_dp else abs(se_p / dR_dnu)
    return v, se

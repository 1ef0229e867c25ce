"""Bayesian optimisation of a noisy, costly objective over bounded design variables.

:func:`optimize` maximises ``objective(design) -> (value, se, cost)`` within a budget of
cost (for a DEM objective: simulated time): a space-filling start (a Latin hypercube of
``n_init`` designs), then one design at a time where the expected improvement of the
Gaussian-process surrogate is largest (:mod:`jaxdem.studies.design.surrogate`).  Every
evaluation goes to ``history`` as it comes, so a run stopped at any point carries on from
it (``history=`` the list it returned or saved).

What it reports, from the surrogate fitted to every evaluation:

* ``best``: the evaluated design of largest posterior mean (not the largest noisy
  value, which favours lucky draws), with that mean and its standard deviation;
* ``region``: per variable, the range of the designs that may still be the optimum at
  ``level``: those whose upper bound ``mu + z sigma`` reaches the largest lower bound
  ``mu - z sigma`` over the box (from ``n_region`` points spread over it);
* ``relevance``: each variable's fitted length scale in its own units (a long one marks
  a variable the objective hardly depends on);
* ``slope_at_best``: the surrogate mean's derivative with respect to each variable at
  the best design, in objective units per unit of the variable (central differences of
  1e-4 of each range): which way, and how steeply, the objective moves there.

A design the objective cannot evaluate (it raises :class:`DesignFailed`: for a DEM
objective, the runtime guard stopped a run) is kept in the history with its reason and
cost, left out of the surrogate, and avoided: the expected improvement is weighted by the
probability that a design runs, from a second surrogate fitted to every design's outcome
(1 ran, 0 failed; constrained Bayesian optimisation, Gelbart, Snoek & Adams 2014), and
damped to zero within a unit-cube distance of about ``AVOID`` of every failed design.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jaxdem.studies.design.surrogate import fit, next_design


class DesignFailed(Exception):
    """The objective could not be evaluated at a design (``cost``: what it spent)."""

    def __init__(self, msg, cost):
        super().__init__(msg)
        self.cost = float(cost)


#: the unit-cube radius about a failed design within which no design is proposed again
AVOID = 0.1


def ran(history):
    """The evaluations that gave a value (not the failed ones)."""
    return [h for h in history if not h.get("failed")]


@dataclass(frozen=True)
class Variable:
    """One design variable, ``lo <= x <= hi``."""

    name: str
    lo: float
    hi: float

    def __post_init__(self):
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo < self.hi):
            raise ValueError(f"design variable {self.name}: bounds [{self.lo}, {self.hi}] must be finite with lo < hi")


def _to_unit(variables, x):
    return np.array([(x[v.name] - v.lo) / (v.hi - v.lo) for v in variables])


def _from_unit(variables, u):
    return {v.name: float(v.lo + ui * (v.hi - v.lo)) for v, ui in zip(variables, u)}


def latin_hypercube(n, d, rng):
    """n points in [0, 1]^d, one in each of n equal slices of every axis."""
    return (np.stack([rng.permutation(n) for _ in range(d)], axis=1) + rng.uniform(size=(n, d))) / n


def _z(level):
    from statistics import NormalDist

    return NormalDist().inv_cdf(0.5 + 0.5 * level)


def summarise(variables, history, level=0.95, n_region=4000, seed=0):
    """The surrogate's ``best``, ``region`` and ``relevance`` (module docstring) from the
    evaluations in ``history`` that ran (failed ones are listed in ``failed``)."""
    failed = [{"design": dict(h["design"]), "reason": h["failed"]} for h in history if h.get("failed")]
    history = ran(history)
    if len(history) < 2:
        raise ValueError(f"{len(history)} design(s) ran ({len(failed)} failed); the surrogate needs at least 2")
    u = np.array([_to_unit(variables, h["design"]) for h in history])
    y = np.array([h["value"] for h in history])
    se = np.array([h["se"] for h in history])
    gp = fit(u, y, se)
    mu, sd = gp.predict(u)
    k = int(np.argmax(mu))
    z = _z(level)
    rng = np.random.default_rng(seed)
    grid = np.concatenate([rng.uniform(size=(n_region, len(variables))), u])
    mg, sg = gp.predict(grid)
    floor = float(np.max(mg - z * sg))
    keep = grid[mg + z * sg >= floor]
    region = {v.name: [float(v.lo + keep[:, i].min() * (v.hi - v.lo)), float(v.lo + keep[:, i].max() * (v.hi - v.lo))]
              for i, v in enumerate(variables)}
    h = 1e-4
    slope = {}
    for i, v in enumerate(variables):
        up, dn = u[k].copy(), u[k].copy()
        up[i], dn[i] = min(u[k, i] + h, 1.0), max(u[k, i] - h, 0.0)
        m = gp.predict(np.stack([up, dn]))[0]
        slope[v.name] = float((m[0] - m[1]) / ((up[i] - dn[i]) * (v.hi - v.lo)))
    return {"best": {"design": dict(history[k]["design"]), "value": float(mu[k]), "sd": float(sd[k]),
                     "observed": float(y[k]), "observed_se": float(se[k])},
            "region": region, "level": level, "region_fraction": float(len(keep) / len(grid)),
            "relevance": {v.name: float(gp.ell[i] * (v.hi - v.lo)) for i, v in enumerate(variables)},
            "slope_at_best": slope, "failed": failed}


def optimize(objective, variables, budget, *, n_init=None, seed=0, history=None, level=0.95, log=None,
             on_evaluation=None):
    """Maximise ``objective(design: dict) -> (value, se, cost)`` over ``variables`` until
    the costs add up to ``budget``.  ``history``: evaluations to carry on from (each
    ``{"design", "value", "se", "cost", "how"}``).  ``on_evaluation(history)`` is called
    after each one (to save it).  Returns ``{"history", **summarise(...)}``."""
    variables = list(variables)
    if not variables:
        raise ValueError("optimize needs at least one design variable")
    d = len(variables)
    n_init = max(2 * d + 1, 5) if n_init is None else int(n_init)
    if n_init < 2:
        raise ValueError(f"n_init = {n_init} must be at least 2 (the surrogate needs two points)")
    hist = [dict(h) for h in (history or [])]
    rng = np.random.default_rng(seed)
    start = latin_hypercube(n_init, d, rng)
    spent = sum(h["cost"] for h in hist)
    while spent < budget:
        k = len(hist)
        ok = ran(hist)
        avoid = np.array([_to_unit(variables, h["design"]) for h in hist if h.get("failed")]).reshape(-1, d)
        if k < n_init:
            u, how = start[k], "latin hypercube"
        elif len(ok) < 2:  # too few designs ran for a surrogate: keep filling the box, away from the failures
            u, how = _away(np.random.default_rng([seed, k]), avoid, d), "random (fewer than 2 designs ran)"
        else:
            gp = fit(np.array([_to_unit(variables, h["design"]) for h in ok]), np.array([h["value"] for h in ok]),
                     np.array([h["se"] for h in ok]))
            u, ei = next_design(gp, np.random.default_rng([seed, k]), avoid=avoid, radius=AVOID,
                                feasible=_feasibility(variables, hist) if len(avoid) else None)
            how = f"expected improvement {ei:.3g}"
        x = _from_unit(variables, u)
        try:
            value, se, cost = objective(x)
        except DesignFailed as e:
            hist.append({"design": x, "failed": str(e), "cost": e.cost, "how": how})
            spent += e.cost
            if on_evaluation is not None:
                on_evaluation(hist)
            if log is not None:
                log(f"design {k + 1}: {x} failed ({e}); spent {spent:g} of {budget:g}")
            continue
        if not (math.isfinite(value) and math.isfinite(se) and se >= 0 and cost > 0):
            raise ValueError(f"the objective returned value {value}, se {se}, cost {cost} at {x}: it must give a finite "
                             "value, a finite se >= 0 and a cost > 0")
        hist.append({"design": x, "value": float(value), "se": float(se), "cost": float(cost), "how": how})
        spent += cost
        if on_evaluation is not None:
            on_evaluation(hist)
        if log is not None:
            log(f"design {k + 1}: {x} -> {value:.4g} +- {se:.2g} ({how}); spent {spent:g} of {budget:g}")
    if len(ran(hist)) < 2:
        raise ValueError(f"the budget {budget:g} bought {len(ran(hist))} evaluation(s) that ran "
                         f"({len(hist) - len(ran(hist))} failed); the surrogate needs at least 2")
    return {"history": hist, **summarise(variables, hist, level=level, seed=seed)}


def _away(rng, avoid, d, tries=1000):
    """A uniform point of the unit cube at least AVOID from every point of ``avoid``."""
    for _ in range(tries):
        u = rng.uniform(size=d)
        if not len(avoid) or np.min(np.linalg.norm(avoid - u, axis=1)) >= AVOID:
            return u
    return u


def _feasibility(variables, history):
    """The probability that a design runs, at unit-cube points: a surrogate through every
    design's outcome (1 ran, 0 failed, noise 0.25), its mean clipped to [0.02, 1]."""
    u = np.array([_to_unit(variables, h["design"]) for h in history])
    y = np.array([0.0 if h.get("failed") else 1.0 for h in history])
    gp = fit(u, y, np.full(len(y), 0.25))
    return lambda p: np.clip(gp.predict(p)[0], 0.02, 1.0)

"""The root of a noisy line: weighted least squares and Fieller's interval.

Each sample i is a window average of length T_i at nu_i, so its variance is
sigma^2 / T_i with one sigma^2 for the samples near the root; sigma^2 is estimated from
the residuals (the scatter between independent windows and walkers, so the interval is
calibrated by that scatter, not by a model of one run's correlations).  The model is
R = a + b (nu - nu_bar) with nu_bar the T-weighted mean.  The root is
nu_c = nu_bar - a / b, and its interval is Fieller's (Fieller 1954): the set of nu for which
a + b (nu - nu_bar) = 0 is not rejected at the level, which allows for the error of the
slope, is asymmetric, and is unbounded when the slope is not significant.
"""

from __future__ import annotations

import math

import numpy as np


def t_quantile(level: float, dof: int) -> float:
    """Two-sided Student t quantile (scipy when present; else a Cornish-Fisher series)."""
    p = 0.5 + level / 2.0
    try:
        from scipy.stats import t as _t

        return float(_t.ppf(p, dof))
    except ImportError:  # pragma: no cover - scipy is a test dependency
        from statistics import NormalDist

        z = NormalDist().inv_cdf(p)
        g1 = (z**3 + z) / 4
        g2 = (5 * z**5 + 16 * z**3 + 3 * z) / 96
        g3 = (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / 384
        return z + g1 / dof + g2 / dof**2 + g3 / dof**3


def fit_line(nu, y, T):
    """Weighted least squares of y on nu with weights T.  Returns a dict: a (value at
    nu_bar), b (slope), nu_bar, var_a, var_b (independent: nu is centred), sigma2 (per unit
    weight), dof."""
    nu, y, T = (np.asarray(v, float) for v in (nu, y, T))
    n = len(nu)
    if n < 3:
        raise ValueError(f"a line through {n} samples has no error estimate: need >= 3")
    W = T.sum()
    nu_bar = float((T * nu).sum() / W)
    x = nu - nu_bar
    Sxx = float((T * x * x).sum())
    if Sxx <= 0:
        raise ValueError("all samples are at one frequency: the slope is undetermined")
    a = float((T * y).sum() / W)
    b = float((T * x * y).sum() / Sxx)
    res = y - a - b * x
    dof = n - 2
    sigma2 = float((T * res * res).sum() / dof)
    return {"a": a, "b": b, "nu_bar": nu_bar, "var_a": sigma2 / W, "var_b": sigma2 / Sxx, "sigma2": sigma2,
            "dof": dof, "n": n, "Sxx": Sxx, "W": W}


def fieller_root(fit, level=0.95):
    """(root, lo, hi) of the fitted line; lo/hi are -inf/+inf where the interval is
    unbounded (the slope is not significant at the level)."""
    a, b, va, vb = fit["a"], fit["b"], fit["var_a"], fit["var_b"]
    q = t_quantile(level, fit["dof"]) ** 2
    root = fit["nu_bar"] - a / b if b != 0 else math.nan
    # (a + b x)^2 <= q (va + x^2 vb), x = nu - nu_bar  ->  A x^2 + B x + C <= 0
    A = b * b - q * vb
    B = 2 * a * b
    C = a * a - q * va
    if A <= 0:
        return root, -math.inf, math.inf
    disc = B * B - 4 * A * C
    if disc < 0:  # pragma: no cover - cannot happen for A > 0 (C < 0 at the root)
        return root, -math.inf, math.inf
    r = math.sqrt(disc)
    lo, hi = (-B - r) / (2 * A), (-B + r) / (2 * A)
    return root, fit["nu_bar"] + lo, fit["nu_bar"] + hi


def delta_se(fit):
    """The delta-method standard error of the root (symmetric; Fieller's is the one used)."""
    a, b = fit["a"], fit["b"]
    return math.sqrt(fit["var_a"] / b**2 + a * a * fit["var_b"] / b**4)


def fit_quadratic(nu, y, T, center):
    """Weighted least squares of y on 1, x, x^2 (x = nu - center), sigma^2 from the
    residuals.  Returns a dict: beta (3,), cov (3, 3), dof, center, n."""
    nu, y, T = (np.asarray(v, float) for v in (nu, y, T))
    n = len(nu)
    if n < 4 or len(np.unique(nu)) < 3:
        raise ValueError(f"a parabola needs >= 4 samples at >= 3 frequencies, got {n} at {len(np.unique(nu))}")
    x = nu - center
    X = np.vstack([np.ones_like(x), x, x * x]).T
    A = X.T @ (T[:, None] * X)
    beta = np.linalg.solve(A, X.T @ (T * y))
    res = y - X @ beta
    dof = n - 3
    cov = float((T * res * res).sum() / dof) * np.linalg.inv(A)
    return {"beta": beta, "cov": cov, "dof": dof, "center": float(center), "n": n}


def quadratic_root(fit, lo, hi, level=0.95, n_grid=4001):
    """(root, interval lo, interval hi) of the fitted parabola within [lo, hi]: the root
    nearest the centre, and the set of nu where q(nu) = 0 is not rejected at the level
    (|q(nu)| <= t se(q(nu)), Fieller's construction for a parabola); an end at lo or hi
    means the interval reaches the region's edge (returned as -inf / +inf)."""
    c = fit["center"]
    x = np.linspace(lo - c, hi - c, n_grid)
    X = np.vstack([np.ones_like(x), x, x * x]).T
    q = X @ fit["beta"]
    se2 = np.einsum("ij,jk,ik->i", X, fit["cov"], X)
    tq = t_quantile(level, fit["dof"])
    sign = np.nonzero(np.diff(np.sign(q)))[0]
    if not len(sign):
        return math.nan, -math.inf, math.inf
    k = sign[np.argmin(np.abs(x[sign]))]
    root = c + x[k] - q[k] * (x[k + 1] - x[k]) / (q[k + 1] - q[k])
    ok = q * q <= tq * tq * se2
    # the connected run of accepted nu around the root
    i = int(np.argmin(np.abs(x - (root - c))))
    a = b = i
    while a > 0 and ok[a - 1]:
        a -= 1
    while b < n_grid - 1 and ok[b + 1]:
        b += 1
    L = -math.inf if a == 0 else c + x[a]
    U = math.inf if b == n_grid - 1 else c + x[b]
    return float(root), L, U

"""Where R changes sign on a grid of fixed walkers, without a model of R's shape.

The search's line and parabola assume R is smooth over their region.  Near a grain's
ν_c the measured R̂ can instead be flat and slightly negative and then rise steeply (an
elongated grain that stops walking down; docs/results/shape.md), and then the fits miss.
What holds either way is that R rises through zero: the grain walks to the narrow end
below ν_c and to the wide end above it.  So here:

* **the estimate**: the weighted isotonic (non-decreasing) regression of the per-frequency
  mean R̂ (weights: the number of windows), and ν_c where it crosses zero, by linear
  interpolation between the two grid points that straddle it;
* **the interval**: a parametric bootstrap of the per-frequency means, each drawn as its
  mean plus its standard error times a Student-t variate with (windows - 1) degrees of
  freedom (the windows of one walker taken as independent draws of R̂ at its
  frequency; with 5 to 7 windows a point, resampling the windows themselves gave
  intervals that covered a known ν_c 84 % of the time at 95 %, the t draws 93-98 %);
  the fit and its zero per replicate, and the percentile interval at ``level``.  A
  replicate whose fit has one sign over the whole grid puts ν_c outside it: where more
  than (1 - level)/2 of them do on one side, that end of the interval is None (not
  bounded inside the grid).
* **a mixture**: the species' means drawn together, as a multivariate t with their
  windows' covariance (the species share the windows: in one window a faster drive moves
  them alike), so the window W = ν_c(a) - ν_c(b) comes with the interval of a paired
  bootstrap.

tests/test_critical_crossing.py checks the coverage of the interval on synthetic step-like
R with known ν_c.
"""

from __future__ import annotations

import numpy as np

from jaxdem.studies.critical.sampling import target


def isotonic(y, w):
    """The weighted non-decreasing least-squares fit to y along its last axis (G points,
    weights w (G,)), for a batch (..., G): the min-max formula
    fit_k = max_{i<=k} min_{j>=k} mean_w(y[i..j]), exact, vectorised over the batch."""
    y = np.asarray(y, float)
    w = np.asarray(w, float)
    G = y.shape[-1]
    cw = np.concatenate([[0.0], np.cumsum(w)])
    cy = np.concatenate([np.zeros(y.shape[:-1] + (1,)), np.cumsum(y * w, axis=-1)], axis=-1)
    out = np.empty_like(y)
    for k in range(G):
        best = None
        for i in range(k + 1):
            # min over j >= k of the block mean y[i..j]
            m = None
            for j in range(k, G):
                v = (cy[..., j + 1] - cy[..., i]) / (cw[j + 1] - cw[i])
                m = v if m is None else np.minimum(m, v)
            best = m if best is None else np.maximum(best, m)
        out[..., k] = best
    return out


def zero_of(f, fit):
    """Where the non-decreasing ``fit`` (..., G) at the grid ``f`` (G,) crosses zero, by
    linear interpolation; -inf where it is >= 0 everywhere, +inf where < 0 everywhere."""
    fit = np.asarray(fit, float)
    above = fit >= 0
    k = np.argmax(above, axis=-1)  # the first point at or above zero
    lo_v = np.take_along_axis(fit, np.maximum(k - 1, 0)[..., None], -1)[..., 0]
    hi_v = np.take_along_axis(fit, k[..., None], -1)[..., 0]
    f = np.asarray(f, float)
    fl, fh = f[np.maximum(k - 1, 0)], f[k]
    frac = np.where(hi_v > lo_v, -lo_v / np.where(hi_v > lo_v, hi_v - lo_v, 1.0), 0.0)
    nu = fl + frac * (fh - fl)
    nu = np.where(k == 0, -np.inf, nu)
    return np.where(~np.any(above, axis=-1), np.inf, nu)


def _interval(x, level, grid):
    """Percentile interval of the replicates x; an end is None where more than
    (1 - level)/2 of them lie beyond the grid on that side."""
    a = 0.5 * (1 - level)
    lo = None if np.mean(x == -np.inf) > a else float(np.quantile(x, a, method="lower"))
    hi = None if np.mean(x == np.inf) > a else float(np.quantile(x, 1 - a, method="higher"))
    clip = lambda v: None if v is None or not np.isfinite(v) else float(np.clip(v, grid[0], grid[-1]))  # noqa: E731
    return [clip(lo), clip(hi)]


def crossing(samples, c, species=None, level=0.95, n_boot=2000, seed=0, step=0.02):
    """ν_c on a grid of fixed walkers from its windows (module docstring).

    ``samples``: critical.json's samples; ``c``: its critical settings (the observable,
    and the searched species of a mixture).  ``species``: the species to estimate (default
    the searched one, or the totals); for a mixture, every species in the samples is
    estimated and each pair's window given.  Returns None with fewer than 2 grid points or
    a point with fewer than 2 windows; else {"nu_c_hz", "interval_hz", "beyond_grid":
    {"below", "above"} (the replicates' shares), "grid_hz", "windows", "level", "method"},
    and for a mixture {"species": {name: the same}, "windows_between": {"a-b": {...}}}."""
    key = "rhat" if c.get("observable", "rhat") == "rhat" else "R_net"
    names = list(samples[0].get("species", {})) if samples and "species" in samples[0] else []
    groups: dict[float, list[int]] = {}
    for n, s in enumerate(samples):
        groups.setdefault(round(round(s["frequency_hz"] / step) * step, 6), []).append(n)
    idx = [groups[f] for f in sorted(groups)]
    grid = np.array([np.mean([samples[n]["frequency_hz"] for n in i]) for i in idx])  # each walker's own frequency
    if len(grid) < 2 or min(len(i) for i in idx) < 2:
        return None

    def values(name):
        if name is None:
            return np.array([float(target(s, c)[key]) for s in samples])
        return np.array([float(s["species"][name][key]) for s in samples])

    which = names if (names and species is None) else [species if species is not None else (c.get("species") if names else None)]
    Y = np.stack([values(n) for n in which], axis=-1)  # (samples, S)
    w = np.array([len(i) for i in idx], float)
    rng = np.random.default_rng(seed)
    means = np.stack([Y[i].mean(axis=0) for i in idx])  # (G, S)
    # per frequency, a multivariate Student-t draw of the species' means: their windows'
    # covariance over the windows, (windows - 1) degrees of freedom
    draws = []
    for i in idx:
        n = len(i)
        cov = np.atleast_2d(np.cov(Y[i].T, ddof=1)) / n
        ev, vec = np.linalg.eigh(cov)  # a square root that holds for a singular covariance too
        L = vec * np.sqrt(np.clip(ev, 0.0, None))
        z = rng.standard_normal((n_boot, len(which))) @ L.T
        draws.append(z * np.sqrt((n - 1) / rng.chisquare(n - 1, size=(n_boot, 1))))
    D = np.stack(draws, axis=1)  # (n_boot, G, S)
    per = {}
    for k, n in enumerate(which):
        est = float(zero_of(grid, isotonic(means[:, k], w)))
        per[n] = (est, zero_of(grid, isotonic(means[None, :, k] + D[..., k], w)))

    def row(est, boot):
        return {"nu_c_hz": est if np.isfinite(est) else None, "interval_hz": _interval(boot, level, grid),
                "beyond_grid": {"below": float(np.mean(boot == -np.inf)), "above": float(np.mean(boot == np.inf))}}

    out = {"grid_hz": [float(f) for f in grid], "windows": [len(i) for i in idx], "level": level, "n_boot": n_boot,
           "method": "zero of the isotonic fit of the per-frequency means; parametric bootstrap (mean + se t_{n-1})"}
    if len(which) == 1:
        return {**row(*per[which[0]]), **out}
    out["species"] = {n: row(*per[n]) for n in names}
    between = {}
    for a in names:
        for b in names:
            if a < b:
                with np.errstate(invalid="ignore"):  # +-inf where a zero lies beyond the grid, nan where both do alike
                    d = per[a][1] - per[b][1]
                est = per[a][0] - per[b][0]
                lo = float(np.quantile(np.where(np.isnan(d), -np.inf, d), 0.5 * (1 - level), method="lower"))
                hi = float(np.quantile(np.where(np.isnan(d), np.inf, d), 0.5 * (1 + level), method="higher"))
                between[f"{a}-{b}"] = {
                    "window_hz": float(est) if np.isfinite(est) else None,
                    "interval_hz": [lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None],
                    "replicates_inside_grid": float(np.isfinite(d).mean()),
                    "note": f"nu_c({a}) - nu_c({b}), paired bootstrap (the species' means drawn together)"}
    out["windows_between"] = between
    tgt = c.get("species")
    if tgt in per:
        out.update(row(*per[tgt]))
    return out

"""Statistics of a time series of exit counts: batch means, autocorrelation, Poisson
intervals, Student-t factors and the MSER-5 warm-up rule.

These are the building blocks of :func:`jaxdem.observe.flows.flow_rates` (the thesis's flow
rates, eqs. 5.1-5.3) and :func:`jaxdem.observe.flows.combine_seeds`; they work on plain
numpy arrays and know nothing about grains.  Every error here is the half-width of a
central interval of probability ``level`` (default 68.27 %, "1 sigma"), not a bare
standard error, so that "value +- err" covers the truth 68 % of the time even when the
error is estimated from a handful of blocks or seeds.

Methods and references
----------------------
- Batch means with doubling block length (the blocking method):
  H. Flyvbjerg and H. G. Petersen, J. Chem. Phys. 91, 461 (1989).  The plateau of the
  standard error against block length is found with the optimal-block rule of
  U. Wolff, Comput. Phys. Commun. 156, 143 (2004) in the form of R. M. Lee,
  G. J. Conduit, N. Nemec, P. Lopez Rios and N. D. Drummond, Phys. Rev. E 83, 066706
  (2011): see :func:`blocking`.
- Integrated autocorrelation time with Sokal's automatic window (c = 5):
  A. D. Sokal, "Monte Carlo methods in statistical mechanics: foundations and new
  algorithms", in Functional Integration (Plenum, 1997), Sec. 3; also
  C. J. Geyer, Statist. Sci. 7, 473 (1992).  Reported as a cross-check of the
  blocking (n_eff = M / (2 tau_int)).
- Batch-means intervals with few batches use Student's t with n_blocks - 1 degrees of
  freedom: B. Schmeiser, Oper. Res. 30, 556 (1982).
- Poisson intervals: F. Garwood, Biometrika 28, 437 (1936), via the chi-square
  quantiles (as scipy.special.gammaincinv, equal to scipy.stats.chi2.ppf / 2).
- Warm-up truncation: MSER-5, K. P. White Jr., Simulation 69, 323 (1997);
  K. P. White, M. J. Cobb and S. C. Spratt, Proc. Winter Simulation Conf. (2000).
"""

from __future__ import annotations

import numpy as np
from scipy import special

ONE_SIGMA = 0.6826894921370859  # P(|Z| < 1) for a standard normal Z


def t_factor(dof, level=ONE_SIGMA):
    """Student-t quantile t_{(1+level)/2, dof}: mean +- t * se is a ``level`` interval for
    the mean of dof + 1 normal values (t -> 1 for dof -> inf at the default level)."""
    if not np.isfinite(dof):
        return float(special.ndtri(0.5 + level / 2))
    if dof < 1:
        raise ValueError(f"t_factor: dof must be >= 1, got {dof}")
    return float(special.stdtrit(dof, 0.5 + level / 2))  # = scipy.stats.t.ppf(0.5 + level/2, dof)


def garwood(n, level=ONE_SIGMA):
    """Central Poisson interval (Garwood 1936) for an observed count ``n`` (array ok).

    lo = chi2.ppf(a/2, 2n)/2 (0 at n = 0), hi = chi2.ppf(1 - a/2, 2n + 2)/2, a = 1 - level:
    the means mu for which P(X >= n | mu) and P(X <= n | mu) are both >= a/2.  Computed
    as the inverse regularised gamma function, chi2.ppf(q, 2k)/2 = gammaincinv(k, q)
    (the same numbers, 100x faster than scipy.stats)."""
    n = np.asarray(n, dtype=float)
    if np.any(n < 0):
        raise ValueError("garwood: counts must be >= 0")
    a = 1.0 - level
    lo = np.where(n > 0, special.gammaincinv(np.maximum(n, 1e-300), a / 2), 0.0)
    hi = special.gammaincinv(n + 1, 1 - a / 2)
    return lo, hi


def block_se(x, b):
    """Batch-means standard error of mean(x) with blocks of ``b`` consecutive values.

    The leading len(x) % b values are dropped (the latest data are kept); the standard
    error of the mean of all of x is std(block means) * sqrt(b / len(x)).  Returns
    (se, se_err, n_blocks) with se_err = se / sqrt(2 (n_blocks - 1)) (Flyvbjerg &
    Petersen 1989, eq. 28); nan where there are fewer than 2 blocks."""
    x = np.asarray(x, dtype=float)
    M = len(x)
    nb = M // b
    if nb < 2:
        return np.nan, np.nan, nb
    m = x[M - nb * b:].reshape(nb, b).mean(axis=1)
    se = float(np.std(m, ddof=1) * np.sqrt(b / M))
    return se, se / np.sqrt(2.0 * (nb - 1)), nb


def blocking(x, weight=None, min_blocks=4, min_count=5.0, fallback_blocks=2):
    """Flyvbjerg-Petersen blocking: the standard error of mean(x) at block lengths
    b = 1, 2, 4, ..., and the block length where it has reached its plateau.

    The plateau is taken at the shortest block length b with b^3 > 2 M (se_b / se_1)^4
    (M = len(x)), the block length that minimises the mean squared error of the variance
    estimate when the correlation time is tau ~ (se_b / se_1)^2 / 2 (Wolff 2004; Lee
    et al. 2011, the rule of the pyblock package).  It
    grows as M^(1/3) even for uncorrelated data, so it errs towards long blocks: the
    safe side for coverage, since with Student-t intervals over n_blocks - 1 degrees of
    freedom a longer block costs width, not calibration.

    Candidate levels have at least ``min_blocks`` blocks and, when ``weight`` (the exit
    count behind each value, e.g. up + down for the net series) is given, at least
    ``min_count`` exits per block on average.  When no candidate meets the rule
    (``plateau`` False: the window is short for the correlation time), the longest
    block length with at least ``fallback_blocks`` blocks is used: with the t factor
    over n_blocks - 1 degrees of freedom that is the least biased choice for coverage
    (for the net rate of AR(1)-correlated synthetic counts, phi = 0.5 and 0.7, in 16-64
    period windows, 600 realisations each, it covered 0.51-0.65 of the time against
    0.43-0.66 with 4 blocks), at the price of a noisy error bar; fallback_blocks=4 gives
    steadier but smaller errors.  Returns a dict: levels
    [[b, n_blocks, se, se_err]], b, n_blocks, se, se_err, plateau; b is None when no
    level is a candidate (too few data or counts: use a Poisson interval instead)."""
    x = np.asarray(x, dtype=float)
    M = len(x)
    levels = []
    b = 1
    while M // b >= 2:
        se, de, nb = block_se(x, b)
        levels.append((b, nb, se, de))
        b *= 2
    w_per = None if weight is None else float(np.sum(weight)) / max(M, 1)
    # a standard error of exactly 0 where shorter blocks differ is a tie of integer counts
    # between a few blocks (two blocks with the same net count), not a precise mean: such a
    # level is skipped.  Counts equal in every unit (a strictly periodic flow) keep their 0.
    varies = any(lv[2] > 0 for lv in levels)
    cand = [lv for lv in levels if lv[1] >= min_blocks and (w_per is None or w_per * lv[0] >= min_count)
            and (lv[2] > 0 or not varies)]
    out = {"levels": [list(lv) for lv in levels], "b": None, "n_blocks": 0, "se": np.nan, "se_err": np.nan,
           "plateau": False}
    if not cand:
        return out
    s1 = levels[0][2]
    pick, plateau = None, False
    for lv in cand:
        ratio = lv[2] / s1 if s1 > 0 else 1.0
        if lv[0] ** 3 > 2 * M * ratio ** 4:
            pick, plateau = lv, True
            break
    if pick is None:
        longer = [lv for lv in levels if lv[1] >= fallback_blocks and (w_per is None or w_per * lv[0] >= min_count)
                  and (lv[2] > 0 or not varies)]
        if not longer:
            return out
        pick = longer[-1]
    out.update(b=pick[0], n_blocks=pick[1], se=pick[2], se_err=pick[3], plateau=plateau)
    return out


def tau_int(x, c=5.0):
    """Integrated autocorrelation time tau = 1/2 + sum_{t=1}^{W} rho(t) with Sokal's
    automatic window (the smallest W with W >= c tau(W)); var(mean) = 2 tau var(x) / M.

    Returns (tau, W, converged); converged is False when no window up to M/2 met the
    condition (the series is too short for its correlation time)."""
    x = np.asarray(x, dtype=float)
    M = len(x)
    if M < 4 or np.var(x) == 0:
        return 0.5, 0, False
    y = x - x.mean()
    f = np.fft.rfft(y, n=2 * M)
    acf = np.fft.irfft(f * np.conj(f))[:M] / M
    rho = acf / acf[0]
    taus = 0.5 + np.cumsum(rho[1:])
    for W in range(1, M // 2 + 1):
        if W >= c * taus[W - 1]:
            return float(taus[W - 1]), W, True
    return float(taus[M // 2 - 1]), M // 2, False


def mser(x, batch=5, max_frac=0.5):
    """MSER-m truncation (White 1997; m = ``batch``, MSER-5 by default).

    The series is averaged in batches of ``batch`` values z_1..z_n; the truncation d
    (in batches) minimises MSER(d) = sum_{j>d} (z_j - mean(z_{>d}))^2 / (n - d)^2, the
    squared standard error of the truncated mean.  Only d <= max_frac * n is searched
    (White et al. 2000): a minimum at that bound means no end of the transient was
    found.  Returns {"n_drop": values to drop, "d": d, "n_batches": n, "found": bool}."""
    x = np.asarray(x, dtype=float)
    n = len(x) // batch
    if n < 4:
        return {"n_drop": 0, "d": 0, "n_batches": n, "found": False}
    z = x[:n * batch].reshape(n, batch).mean(axis=1)
    s1 = np.cumsum(z[::-1])[::-1]  # sum_{j>=d} z_j
    s2 = np.cumsum((z * z)[::-1])[::-1]
    k = np.arange(n, 0, -1, dtype=float)  # n - d
    ss = s2 - s1 * s1 / k
    dmax = int(max_frac * n)
    stat = ss[:dmax + 1] / k[:dmax + 1] ** 2
    d = int(np.argmin(stat))
    return {"n_drop": d * batch, "d": d, "n_batches": n, "found": d < dmax}


def equal_block_rates(t, up, down, N, warmup=100.0, n_blocks=10):
    """The equal-block estimator, kept for comparison (experiments/flow_error_calibration.py):
    the window after ``warmup`` cut into ``n_blocks`` equal runs of records, errors
    std(block rates) / sqrt(n_blocks), no period alignment, no t factor."""
    t = np.asarray(t, dtype=float)
    up = np.asarray(up, dtype=float)
    down = np.asarray(down, dtype=float)
    sel = t >= warmup - 1e-9
    if sel.sum() < 2:
        raise ValueError(f"equal_block_rates: no data after the warm-up ({warmup})")
    tw, uw, dw = t[sel], up[sel], down[sel]
    T = tw[-1] - tw[0]
    out = {"R_up": (uw[-1] - uw[0]) / (N * T), "R_down": (dw[-1] - dw[0]) / (N * T), "window": T}
    out["R_net"] = out["R_up"] - out["R_down"]
    nb = int(min(n_blocks, len(tw) - 1))
    edges = np.linspace(0, len(tw) - 1, nb + 1).round().astype(int)
    nan = float("nan")
    out.update(R_up_err=nan, R_down_err=nan, R_net_err=nan, n_blocks=nb)
    if nb >= 2:
        dt = tw[edges[1:]] - tw[edges[:-1]]
        ru = (uw[edges[1:]] - uw[edges[:-1]]) / (N * dt)
        rd = (dw[edges[1:]] - dw[edges[:-1]]) / (N * dt)
        se = lambda r: float(np.std(r, ddof=1) / np.sqrt(len(r)))
        out.update(R_up_err=se(ru), R_down_err=se(rd), R_net_err=se(ru - rd))
    return out

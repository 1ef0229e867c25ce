"""Observables computed from recorded time series: flow rates with errors, profiles.

Fractional flow rates (thesis eqs. 5.1-5.3):
R_up = exits at the top / (N t), R_down = exits at the bottom / (N t),
R_net = R_up - R_down, measured after a warm-up.  The statistical error is the standard
error of block averages over time (and, across seeds, of the per-seed means).
"""

from __future__ import annotations

import numpy as np


def flow_rates(t, up, down, N, warmup=100.0, n_blocks=10):
    """R_up, R_down, R_net (5.1-5.3) after ``warmup`` with block-average errors.

    t, up, down: recorded times and cumulative counts (1-D).  Returns a dict with the
    rates, their standard errors (std of the block rates / sqrt(n_blocks)), the counts
    in the window and the window length.
    """
    t = np.asarray(t, dtype=float)
    up = np.asarray(up, dtype=float)
    down = np.asarray(down, dtype=float)
    sel = t >= warmup - 1e-9
    if sel.sum() < 2:
        raise ValueError(
            f"flow_rates: no data after the warm-up ({warmup} time units; the run ends at "
            f"t = {t[-1] if len(t) else 0:.4g}); lengthen the run or shorten run.warmup"
        )
    tw, uw, dw = t[sel], up[sel], down[sel]
    T = tw[-1] - tw[0]
    out = {
        "R_up": (uw[-1] - uw[0]) / (N * T),
        "R_down": (dw[-1] - dw[0]) / (N * T),
        "window": T,
        "n_up": int(uw[-1] - uw[0]),
        "n_down": int(dw[-1] - dw[0]),
    }
    out["R_net"] = out["R_up"] - out["R_down"]
    nb = int(min(n_blocks, len(tw) - 1))
    edges = np.linspace(0, len(tw) - 1, nb + 1).round().astype(int)
    if nb >= 2:
        dt = tw[edges[1:]] - tw[edges[:-1]]
        ru = (uw[edges[1:]] - uw[edges[:-1]]) / (N * dt)
        rd = (dw[edges[1:]] - dw[edges[:-1]]) / (N * dt)
        se = lambda r: float(np.std(r, ddof=1) / np.sqrt(len(r)))
        out.update(R_up_err=se(ru), R_down_err=se(rd), R_net_err=se(ru - rd), n_blocks=nb)
    else:
        out.update(R_up_err=np.nan, R_down_err=np.nan, R_net_err=np.nan, n_blocks=nb)
    return out


def combine_seeds(results):
    """Mean over seeds, with the standard error across seeds (falls back to the
    block errors for a single seed)."""
    if len(results) == 1:
        return dict(results[0], n_seeds=1)
    out = {"n_seeds": len(results)}
    for k in ("R_up", "R_down", "R_net"):
        v = np.array([r[k] for r in results])
        out[k] = float(v.mean())
        out[k + "_err"] = float(v.std(ddof=1) / np.sqrt(len(v)))
    for k in ("n_up", "n_down"):
        out[k] = int(sum(r[k] for r in results))
    out["window"] = float(sum(r["window"] for r in results))
    return out


def density_profile(pos, active, axis, bins, range_):
    """Time-averaged number density along one axis (Figs. 4.10-4.13).

    pos: (T, N, 3) recorded positions; active: (T, N).  Returns (bin centres, density
    normalised to integrate to 1)."""
    pos = np.asarray(pos)
    act = np.asarray(active, bool)
    x = pos[..., axis][act]
    h, e = np.histogram(x, bins=bins, range=range_, density=True)
    return 0.5 * (e[1:] + e[:-1]), h

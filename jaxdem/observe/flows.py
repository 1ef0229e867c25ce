"""Observables computed from recorded time series: flow rates with errors, profiles.

Fractional flow rates (thesis eqs. 5.1-5.3): R_up = exits at the top / (N T),
R_down = exits at the bottom / (N T), R_net = R_up - R_down, over a window T after a
warm-up.  The window is a whole number of drive periods and the errors are batch means
over blocks of whole periods, the block length found by the blocking method, with a
Poisson (Garwood) interval where the counts are too few; the start-up transient is
checked with MSER-5.  The statistics themselves are in :mod:`jaxdem.observe.flowstats`, with
their references.  Every error is the half-width of a 68.27 % interval.
"""

from __future__ import annotations

import numpy as np

from jaxdem.observe.flowstats import ONE_SIGMA, block_se, blocking, garwood, mser, t_factor, tau_int


def flow_rates(t, up, down, N, warmup=100.0, period=None, n_blocks=None, unit=None, min_blocks=4,
               min_count=5.0, level=ONE_SIGMA):
    """R_up, R_down, R_net (eqs. 5.1-5.3) after ``warmup``, with calibrated errors.

    t: record times (time units), up, down: cumulative exit counts at those times (1-D).
    ``period``: the drive period 1/nu in time units, or None for a scene without a drive.

    Window: the last whole number M of base units (drive periods; with period=None,
    ``unit`` time units, by default one record interval) that fit after the warm-up;
    the excess at the start is dropped.  Unit boundaries fall on the nearest record, so
    with records every 0.5 the window is M periods to within one record.  If the period
    is shorter than the record interval, the base unit is the fewest whole periods that
    span one record.

    Errors, per stream (up, down and net separately):
    - ``batch_means``: the counts per base unit x_1..x_M are blocked (Flyvbjerg &
      Petersen 1989) with block lengths of 1, 2, 4, ... units; the block length is the
      optimal-block rule of Wolff (2004) / Lee et al. (2011), see
      :func:`jaxdem.observe.flowstats.blocking`, among lengths giving >= ``min_blocks`` blocks
      and >= ``min_count`` exits per block (up + down for the net); err = t factor
      (n_blocks - 1 degrees of freedom, Schmeiser 1982) * the batch-means standard error.
      Batch means, not the autocorrelation sum, set the error: they need no window
      choice and give the degrees of freedom for the t factor directly; the integrated
      autocorrelation time (Sokal's window) of x is reported as a cross-check.
      ``n_blocks`` given: blocks of M // n_blocks units instead (``batch_means_fixed``).
    - ``poisson``: where no block length qualifies (few exits or few periods), the
      central Garwood interval of the total count, err = its half-width / (N T); the
      net then takes the two in quadrature (Skellam).  This assumes independent exits,
      so it can be too small for bunched exits: the output says which was used.

    Warm-up: MSER-5 (White 1997) on the per-record up, down and net counts of the whole
    run finds the end of the start-up transient; ``warning`` is a sentence when the
    given warm-up is shorter than that and the rate in between differs from the rate
    after it by more than 4 standard errors (MSER-5 drops the most deviant start, so a
    smaller gap is expected by chance), or when MSER-5 finds no end in the first half of
    the run; and when a least-squares line through the counts per period has a slope
    over 3.5 standard errors (a slow drift that MSER-5 misses); else None.

    Returns a dict with the rates, their errors and intervals: R_up, R_down, R_net,
    R_*_err, window (T), n_up, n_down, n_blocks, block_periods and method (of the net),
    window_periods (T / period, or None), unit, n_units (M), R_up_lo/hi and R_down_lo/hi
    (Garwood intervals as rates), streams (per stream: method, block_units, n_blocks,
    se, t_factor, plateau, tau_int, n_eff, levels, trend_rate_change and trend_z: the
    least-squares change of the rate over the window and its z score), warmup,
    warmup_detected, mser and warning.
    """
    t = np.asarray(t, dtype=float)
    up = np.asarray(up, dtype=float)
    down = np.asarray(down, dtype=float)
    if t.ndim != 1 or up.shape != t.shape or down.shape != t.shape:
        raise ValueError(f"flow_rates: t, up and down must be 1-D of one length, got {t.shape}, {up.shape}, {down.shape}")
    sel = np.flatnonzero(t >= warmup - 1e-9)
    if len(sel) < 2:
        raise ValueError(
            f"flow_rates: no data after the warm-up ({warmup} time units; the run ends at "
            f"t = {t[-1] if len(t) else 0:.4g}); lengthen the run or shorten run.warmup"
        )
    dt_rec = float(np.median(np.diff(t)))
    if period is not None:
        if not period > 0:
            raise ValueError(f"flow_rates: period must be > 0 (1/nu in time units), got {period}")
        k = max(1, int(np.ceil(dt_rec / period - 1e-9)))
        base = k * float(period)
    else:
        base = float(unit) if unit is not None else dt_rec
        if not base > 0:
            raise ValueError(f"flow_rates: unit must be > 0 (time units), got {unit}")
    idx = _unit_edges(t, sel[0], base)
    M = len(idx) - 1
    if M < 1:  # shorter than one unit: the whole window, Poisson only
        idx = np.array([sel[0], len(t) - 1])
    i0, i1 = int(idx[0]), int(idx[-1])
    T = t[i1] - t[i0]
    n_up, n_down = up[i1] - up[i0], down[i1] - down[i0]
    out = {"R_up": float(n_up / (N * T)), "R_down": float(n_down / (N * T)), "window": float(T), "n_up": int(round(n_up)),
           "n_down": int(round(n_down))}
    out["R_net"] = out["R_up"] - out["R_down"]
    xu, xd = np.diff(up[idx]), np.diff(down[idx])
    lo_u, hi_u = garwood(max(n_up, 0), level)
    lo_d, hi_d = garwood(max(n_down, 0), level)
    streams = {}
    for name, x, w in (("up", xu, xu), ("down", xd, xd), ("net", xu - xd, xu + xd)):
        streams[name] = _stream(x, w, M, n_blocks, min_blocks, min_count, level) if M >= 1 else _poisson_only()
    pois = {"up": (hi_u - lo_u) / 2, "down": (hi_d - lo_d) / 2}
    pois["net"] = np.hypot(pois["up"], pois["down"])
    for name, s in streams.items():
        if s["method"] == "poisson":
            s["t_factor"] = 1.0
            err = pois[name] / (N * T)
        else:
            err = s["t_factor"] * s["se"] * M / (N * T)
        out[f"R_{name}_err"] = float(err)
    out.update(R_up_lo=float(lo_u / (N * T)), R_up_hi=float(hi_u / (N * T)), R_down_lo=float(lo_d / (N * T)),
               R_down_hi=float(hi_d / (N * T)))
    net = streams["net"]
    out.update(n_blocks=int(net["n_blocks"]), method=net["method"],
               block_periods=None if period is None or net["block_units"] is None else net["block_units"] * base / period,
               block_time=None if net["block_units"] is None else net["block_units"] * base,
               window_periods=None if period is None else float(T / period), unit=base, n_units=M,
               level=level, streams=streams)
    out.update(_warmup_check(t, up, down, warmup))
    drift = []
    for name, s in streams.items():
        if M >= 4:
            x = {"up": xu, "down": xd, "net": xu - xd}[name]
            ch, z = _trend(x)
            s.update(trend_rate_change=float(ch * M / (N * T)), trend_z=float(z))
            if abs(z) > 3.5:
                drift.append(f"{name} by {s['trend_rate_change']:+.3g} ({z:+.1f} sigma)")
    msgs = [out["warning"]] if out["warning"] else []
    if drift:
        msgs.append(f"the exit rate drifts over the window ({', '.join(drift)}, least squares on the counts per "
                    "period): the run may still be in its start-up transient; lengthen run.warmup")
    if M < 1:
        msgs.append(f"the window after the warm-up ({T:.4g}) is shorter than one base unit ({base:.4g}): "
                    "Poisson errors on the whole window; lengthen the run")
    out["warning"] = "; ".join(msgs) or None
    return out


def _trend(x):
    """Least-squares change of x over its length and the slope's z score (white residuals)."""
    M = len(x)
    k = np.arange(M) - (M - 1) / 2
    kk = np.sum(k * k)
    slope = np.sum(k * (x - x.mean())) / kk
    s2 = np.sum((x - x.mean() - slope * k) ** 2) / (M - 2)
    z = slope / np.sqrt(s2 / kk) if s2 > 0 else (0.0 if slope == 0 else np.inf * np.sign(slope))
    return slope * (M - 1), z


def _unit_edges(t, i0, base):
    """Record indices nearest the boundaries of the last whole base units after t[i0]."""
    M = int(np.floor((t[-1] - t[i0]) / base + 1e-9))
    if M < 1:
        return np.array([i0])
    b = t[-1] - base * np.arange(M, -1, -1)
    j = np.clip(np.searchsorted(t, b), 1, len(t) - 1)
    j = np.where(np.abs(t[j - 1] - b) <= np.abs(t[j] - b), j - 1, j)
    j = np.clip(j, i0, len(t) - 1)
    j[-1] = len(t) - 1
    if np.any(np.diff(j) <= 0):  # a unit shorter than a record: cannot happen for base >= dt_rec
        raise ValueError("flow_rates: the base unit is shorter than the record interval")
    return j


def _poisson_only():
    return {"method": "poisson", "block_units": None, "n_blocks": 0, "se": None, "t_factor": 1.0, "plateau": False,
            "tau_int": None, "n_eff": None, "levels": []}


def _stream(x, w, M, n_blocks, min_blocks, min_count, level):
    tau, W, conv = tau_int(x)
    bl = blocking(x, weight=w, min_blocks=min_blocks, min_count=min_count)
    s = {"levels": [[int(b), int(n), float(se), float(de)] for b, n, se, de in bl["levels"]], "tau_int": tau,
         "tau_window": W, "tau_converged": conv, "n_eff": M / (2 * tau) if tau > 0 else None}
    method = "batch_means"
    if n_blocks is not None:
        b = max(1, M // int(n_blocks))
        se, _, nb = block_se(x, b)
        tie = not se > 0 and bool(np.any(x != x[0]))  # equal blocks of unequal units (see blocking)
        bl = {"b": b if nb >= 2 and not tie and float(np.sum(w)) / M * b >= min_count else None, "n_blocks": nb, "se": se,
              "plateau": False}
        method = "batch_means_fixed"
    if bl["b"] is None:
        return {**_poisson_only(), **s}
    s.update(method=method, block_units=int(bl["b"]), n_blocks=int(bl["n_blocks"]), se=float(bl["se"]),
             t_factor=t_factor(bl["n_blocks"] - 1, level), plateau=bool(bl["plateau"]))
    return s


def _warmup_check(t, up, down, warmup, batch=5):
    """MSER-5 on the per-record counts of the whole run (White 1997): where the start-up
    transient ends, and a warning when the given warm-up is shorter."""
    res = {"warmup": float(warmup), "warmup_detected": None, "mser": {}, "warning": None}
    if len(t) < 4 * batch + 1:
        return res
    xs = {"up": np.diff(up), "down": np.diff(down)}
    xs["net"] = xs["up"] - xs["down"]
    found, ends = True, {}
    for name, x in xs.items():
        m = mser(x, batch)
        ends[name] = float(t[m["n_drop"]])
        res["mser"][name] = {"t_end": ends[name], "found": m["found"]}
        found &= m["found"]
    res["warmup_detected"] = max(ends.values())
    if not found:
        bad = [k for k in xs if not res["mser"][k]["found"]]
        res["warning"] = (f"MSER-5 found no end of the start-up transient in the first half of the run "
                          f"(in the {', '.join(bad)} exits): the run may still be in its transient; lengthen scene.duration")
        return res
    notes = []
    for name, x in xs.items():
        te = ends[name]
        a = (t[1:] > warmup + 1e-9) & (t[1:] <= te + 1e-9)
        b = t[1:] > te + 1e-9
        if a.sum() < 1 or b.sum() < 2:
            continue
        var = np.var(x[b], ddof=1)
        z = (x[a].mean() - x[b].mean()) / np.sqrt(var * (1 / a.sum() + 1 / b.sum())) if var > 0 else np.inf
        if abs(z) > 4:  # MSER picks the most deviant start, so the z of what it drops is biased up
            notes.append(f"{name} (transient to t = {te:.4g}, {z:+.1f} standard errors)")
    if notes:
        res["warning"] = (f"run.warmup = {warmup:g} is shorter than the start-up transient found by MSER-5 in the "
                          f"{'; '.join(notes)} exits: lengthen run.warmup to at least {res['warmup_detected']:.4g}")
    return res


def combine_seeds(results, level=ONE_SIGMA):
    """Mean over independent seeds; err = t factor * standard error across seeds.

    With n seeds, ``mean +- err`` is a ``level`` (68.27 %) interval: err = t_{n-1} *
    std(ddof=1) / sqrt(n), t_{n-1} the Student-t quantile (1.84 for 2 seeds, 1.32 for 3).
    Also R_*_sd (the scatter across seeds) and, when the seeds carry errors,
    R_*_err_within = sqrt(sum err_i^2) / n, the error the per-seed errors predict: much
    smaller than R_*_err means the per-seed errors are too small.  A single seed keeps
    its own (already 68 %) errors.  n_up, n_down and window are summed."""
    if len(results) == 0:
        raise ValueError("combine_seeds: no results to combine")
    if len(results) == 1:
        return dict(results[0], n_seeds=1, t_factor=1.0)
    n = len(results)
    tf = t_factor(n - 1, level)
    out = {"n_seeds": n, "t_factor": tf, "level": level}
    for k in ("R_up", "R_down", "R_net"):
        v = np.array([r[k] for r in results], dtype=float)
        out[k] = float(v.mean())
        out[k + "_sd"] = float(v.std(ddof=1))
        out[k + "_err"] = float(tf * v.std(ddof=1) / np.sqrt(n))
        e = [r.get(k + "_err") for r in results]
        if all(x is not None and np.isfinite(x) for x in e):
            out[k + "_err_within"] = float(np.sqrt(np.sum(np.square(e))) / n)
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

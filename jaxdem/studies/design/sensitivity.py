"""Which design variables move each species' critical frequency, and the window between
them: the implicit function theorem at a design, per species of a mixture.

For species s, R_s(nu_c,s(p), p) = 0 gives d nu_c,s / dp = -(dR_s/dp) / (dR_s/dnu)
(:func:`jaxdem.studies.critical.sensitivity.ift`).  dR_s/dnu is the slope of a line
through species s's windows in the region of a finished critical search of the mixture;
dR_s/dp comes from two walkers held at that search's nu_c with p at p0 -+ delta
(:func:`jaxdem.studies.critical.sensitivity.slope`), whose windows hold every species'
R̂.  The window W = nu_c(a) - nu_c(b): with R_s = b_s (nu - nu_s) near the roots,
nu_s = nu - R_s / b_s at any nu, so W = R_b / b_b - R_a / b_a and dW/dp is the slope
against p of that combination of the two species' R̂ in each window (the noise the
species share cancels in it as far as their slopes agree), its error from that line and
the slopes' errors.
Cheap parameters are those a walker changes without a new scene
(:data:`jaxdem.studies.critical.objective.PARAMS`): the drive amplitude and the incline.
Each species' slope is read at the searched species' nu_c, not its own: a first-order
error of W times the curvature of R, small while W is a fraction of a hertz.
"""

from __future__ import annotations

import math

import numpy as np

from jaxdem.studies.critical import stats
from jaxdem.studies.critical.sensitivity import ift, slope

#: the design variables a walker can change in place (and their names in the channel section)
CHEAP = ("A", "theta_deg")


def _line(x, y, T):
    f = stats.fit_line(x, y, T)
    return f["b"], math.sqrt(f["var_b"])


def species_ift(cfg: dict, crit: dict, params=CHEAP, deltas=None, rounds=6, log=print, walkers_class=None):
    """dnu_c/dp per species and dW/dp at a design.  ``cfg``: the design's scene file (with
    its [critical] settings); ``crit``: the critical.json of a search of a mixture species
    there (``critical.species`` = a).  ``deltas``: per parameter (default 10 % of its value,
    0.25 deg for the incline).  Returns {"at", "species", "window": "a-b", "params": {p:
    {"species": {s: {dnu_c_dp, se, dR_dp, dR_dp_se, dR_dnu, dR_dnu_se}}, "dW_dp", "dW_dp_se"}},
    "simulated_time"}."""
    from jaxdem.scene.channel import resolve

    c = crit["critical"]
    a = c.get("species")
    samples = crit["samples"]
    if not a or "species" not in samples[0]:
        raise ValueError("species_ift needs the critical search of one species of a mixture (critical.species)")
    if crit.get("nu_c_hz") is None:
        raise ValueError("the critical search gives no nu_c (its interval is not bounded): nothing to hold the walkers at")
    key = "rhat" if c["observable"] == "rhat" else "R_net"
    names = list(samples[0]["species"])
    others = [n for n in names if n != a]
    lo, hi = crit["region_hz"]
    nu = np.array([s["frequency_hz"] for s in samples])
    T = np.array([s["T"] for s in samples])
    sel = (nu >= lo - 1e-9) & (nu <= hi + 1e-9)
    dR_dnu = {n: _line(nu[sel], np.array([s["species"][n][key] for s in samples])[sel], T[sel]) for n in names}
    ch = resolve(cfg)["channel"]  # every default filled
    at = {"frequency_hz": float(crit["nu_c_hz"]), **{p: float(ch[p]) for p in params}}
    deltas = dict(deltas or {})
    out = {"at": at, "species": names, "window": f"{a}-{others[0]}" if others else None, "params": {},
           "simulated_time": 0.0, "rounds": rounds,
           "note": "dnu_c/dp = -(dR/dp)/(dR/dnu) per species at the searched species' nu_c; dW/dp = the slope of "
                   "R_b/b_b - R_a/b_a against p in the same windows"}
    for p in params:
        d = float(deltas.get(p, 0.25 if p == "theta_deg" else 0.1 * abs(at[p]) or 0.1))
        r = slope(cfg, p, at, d, rounds, log=log, walkers_class=walkers_class)
        x = np.array([s[p] for s in r["samples"]])
        Tw = np.array([s["T"] for s in r["samples"]])
        ys = {n: np.array([s["species"][n][key] for s in r["samples"]]) for n in names}
        row = {"delta": d, "species": {}}
        for n in names:
            b, se = _line(x, ys[n], Tw)
            v, vse = ift(b, se, *dR_dnu[n])
            row["species"][n] = {"dnu_c_dp": v, "se": vse, "dR_dp": b, "dR_dp_se": se, "dR_dnu": dR_dnu[n][0],
                                 "dR_dnu_se": dR_dnu[n][1]}
        if others:
            o = others[0]
            (ba, ba_se), (bo, bo_se) = dR_dnu[a], dR_dnu[o]
            dW, dW_se = _line(x, ys[o] / bo - ys[a] / ba, Tw)
            ra, ro = row["species"][a]["dR_dp"], row["species"][o]["dR_dp"]
            row["dW_dp"] = dW
            row["dW_dp_se"] = math.sqrt(dW_se**2 + (ra * ba_se / ba**2) ** 2 + (ro * bo_se / bo**2) ** 2)
        out["params"][p] = row
        out["simulated_time"] += r["simulated_time"]
    return out

"""What ``jaxdem critical`` writes: critical.json's result and critical.png."""

from __future__ import annotations

import math

import numpy as np

from jaxdem.studies.critical.sampling import values_y


def _finite(v):
    return float(v) if v is not None and math.isfinite(v) else None


def result_of(rcfg, c, state, an, status, scene, mode, workers):
    """The result dict (critical.json) from the search state and its last analysis."""
    from jaxdem.output.io import versions
    from jaxdem.studies.critical import stats
    from jaxdem.studies.sorter import modelling_choices

    samples = state["samples"]
    roots = [i["root"] for i in state["iterates"] if i.get("bounded")]
    half = roots[len(roots) // 2:]
    res = {"status": status, "converged": status == "converged", "strategy": c["strategy"],
           "observable": c["observable"], "level": c["level"], "tol_hz": c["tol_hz"],
           "nu_c_hz": None, "interval_hz": None, "halfwidth_hz": None,
           "polyak_average_hz": float(np.mean(half)) if half else None,
           "iterations": state["iteration"], "n_samples": len(samples),
           "simulated_time": state["simulated_time"], "grain_time": state["simulated_time"] * scene.N,
           "wall_time_s": state["wall_time_s"], "mode": mode, "workers": workers if mode == "workers" else None,
           "time_unit_s": scene.time_unit_s, "N": scene.N, "H": scene.H,
           "modelling": modelling_choices(rcfg, scene.channel), "critical": c, "config": rcfg,
           "versions": versions()}
    if an is not None:
        fit = an["fit"]
        # an interval that is not bounded inside the bracket gives no nu_c: only a root estimate
        res.update(nu_c_hz=_finite(an["root"]) if an["bounded"] else None, root_estimate_hz=_finite(an["root"]),
                   interval_hz=[_finite(an["lo"]), _finite(an["hi"])],
                   halfwidth_hz=_finite(an["halfwidth"]), n_fit=an["n_fit"],
                   region_hz=[an["center"] - an["D"], an["center"] + an["D"]], model_halfwidth_hz=an.get("model_halfwidth_hz"),
                   slope_per_hz=fit["b"], slope_se_per_hz=math.sqrt(fit["var_b"]),
                   fit={k: fit[k] for k in ("a", "b", "nu_bar", "var_a", "var_b", "sigma2", "dof", "n")},
                   root_se_delta_hz=stats.delta_se(fit) if fit["b"] else None, model=an.get("model", "line"),
                   quadratic=an.get("quadratic"))
        res["curvature_check"] = _curvature(samples, c, an)
        res["sign_check"] = sign_check(samples, c, res["interval_hz"])
        if c["strategy"] == "grid":  # where R jumps, the model-free zero of the windows (critical.crossing)
            from jaxdem.studies.critical.crossing import crossing

            res["crossing"] = crossing(samples, c, level=c["level"])
        if c.get("species") and samples and "species" in samples[0]:
            res["species_contrast"] = species_contrast(samples, c, an, fit)
        # the same region fitted with the other observable: the two roots must agree
        other = "R_net" if c["observable"] == "rhat" else "rhat"
        nu = np.array([s["frequency_hz"] for s in samples])
        sel = np.abs(nu - an["center"]) <= an["D"] + 1e-9
        if sel.sum() >= 3 and len(np.unique(nu[sel])) >= 2:
            f2 = stats.fit_line(nu[sel], values_y(samples, c, other)[sel], np.array([s["T"] for s in samples])[sel])
            r2, l2, h2 = stats.fieller_root(f2, c["level"])
            res["cross_check"] = {"observable": "counts" if other == "R_net" else "rhat", "nu_c_hz": _finite(r2),
                                  "interval_hz": [_finite(l2), _finite(h2)]}
    res["iterates"] = [{k: (_finite(v) if isinstance(v, float) else v) for k, v in i.items()} for i in state["iterates"]]
    res["samples"] = samples
    return res


def sign_check(samples, c, interval=None, step=0.02):
    """Where the windows change sign, from the samples alone, against the fitted interval.

    Per frequency (grouped to ``step`` Hz) the mean of the windows' observable (the
    searched species' in a mixture).  Returns ``bracket_hz``: [the highest frequency of
    negative mean, the lowest of positive mean]; ``one_sign_change``: every negative
    group lies below every positive one; ``interval_misses``: the fitted interval lies
    wholly outside the bracket, i.e. where the windows have one sign.  That happens when R
    is flat and then rises steeply (a grain that stops walking down below a frequency):
    the line or parabola over the search region does not follow R there.  None with
    samples of one sign only."""
    y = values_y(samples, c)
    groups: dict[float, list[float]] = {}
    for s, v in zip(samples, y, strict=True):
        groups.setdefault(round(s["frequency_hz"] / step) * step, []).append(float(v))
    means = sorted((f, float(np.mean(v)), len(v)) for f, v in groups.items())
    neg = [f for f, m, _ in means if m < 0]
    pos = [f for f, m, _ in means if m > 0]
    if not neg or not pos:
        return None
    lo, hi = max(neg), min(pos)
    iv = interval or [None, None]
    misses = bool(lo < hi and None not in iv and (iv[1] < lo or iv[0] > hi))
    return {"bracket_hz": [round(lo, 4), round(hi, 4)], "one_sign_change": lo < hi, "interval_misses": misses,
            "means": [{"frequency_hz": round(f, 4), "value": m, "windows": n} for f, m, n in means]}


def species_contrast(samples, c, an, fit):
    """For a mixture: how far each other species' nu_c lies from the target's, from the
    difference of the two R̂ in the same windows (paired: the noise the species share
    cancels, so this is tighter than the difference of two searches' roots).

    Near the roots each R is a line, R_s = b_s (nu - nu_s), so at the target's root nu*
    (R_target = 0) D = R̂_o - R̂_target = b_o (nu* - nu_o).  D is fitted by a line over the
    region's samples and read at the root, b_o is the slope of a line through the other
    species' R̂ over the same samples: nu_target - nu_o = D(nu*) / b_o, its SE by the delta
    method, with the root's own error times (1 - b_target / b_o).  (The species' slopes
    differ, by 0.6 to 1.7 times in the mixtures measured, so the target's slope would not
    do.)  Returns {species: {D, D_se, slope, slope_se,
    delta_nu_hz (target minus that species), delta_nu_se_hz, z, n}}."""
    from jaxdem.studies.critical import stats

    key = "rhat" if c["observable"] == "rhat" else "R_net"
    nu = np.array([s["frequency_hz"] for s in samples])
    T = np.array([s["T"] for s in samples])
    sel = np.abs(nu - an["center"]) <= an["D"] + 1e-9
    tgt = np.array([s["species"][c["species"]][key] for s in samples])
    out = {}
    for name in samples[0]["species"]:
        if name == c["species"]:
            continue
        d = np.array([s["species"][name][key] for s in samples]) - tgt
        try:
            f = stats.fit_line(nu[sel], d[sel], T[sel])
        except ValueError:
            continue
        x = an["root"] - f["nu_bar"]
        D = f["a"] + f["b"] * x
        D_se = math.sqrt(f["var_a"] + x * x * f["var_b"])
        fo = stats.fit_line(nu[sel], (d + tgt)[sel], T[sel])  # the other species' own R̂
        b, b_se = fo["b"], math.sqrt(fo["var_b"])
        dn = D / b
        # where the slopes differ, D read at a root that is off by e is off by (b_o - b_target) e
        root_se = stats.delta_se(fit) if fit["b"] else 0.0
        dn_se = math.sqrt((D_se / b) ** 2 + (D * b_se / b**2) ** 2 + ((1.0 - fit["b"] / b) * root_se) ** 2)
        out[name] = {"D": D, "D_se": D_se, "slope": b, "slope_se": b_se, "delta_nu_hz": dn, "delta_nu_se_hz": dn_se,
                     "z": dn / dn_se if dn_se else None,
                     "n": int(sel.sum()), "note": f"nu_c({c['species']}) - nu_c({name}) from R̂_{name} - R̂_{c['species']} "
                     "in the same windows"}
    return out


def _curvature(samples, c, an):
    """How much the line's root may be off because R bends: a parabola through the
    samples within twice the region, its curvature, and the shift of a line's root that
    curvature gives for the region's spread of samples (-c <x^2> / b)."""
    from jaxdem.studies.critical import stats

    nu = np.array([s["frequency_hz"] for s in samples])
    y = values_y(samples, c)
    T = np.array([s["T"] for s in samples])
    sel = np.abs(nu - an["center"]) <= 2 * an["D"] + 1e-9
    try:
        q = stats.fit_quadratic(nu[sel], y[sel], T[sel], an["root"])
    except (ValueError, np.linalg.LinAlgError):
        return None
    inner = np.abs(nu - an["center"]) <= an["D"] + 1e-9
    x2 = float(np.average((nu[inner] - an["root"]) ** 2, weights=T[inner]))
    cv, cse = float(q["beta"][2]), float(math.sqrt(q["cov"][2, 2]))
    b = an["fit"]["b"]
    return {"curvature_per_hz2": cv, "curvature_se": cse, "line_root_shift_hz": -cv * x2 / b if b else None,
            "samples": int(sel.sum())}


def plot_search(res, path):
    """R against nu: every sample (R̂ and the counted R_net), the fitted line over its
    region, nu_c with its interval, the iterates' roots marked."""
    from jaxdem.output.io import agg_unless_notebook

    agg_unless_notebook()
    import matplotlib.pyplot as plt

    s = res["samples"]
    if not s:
        return
    nu = np.array([x["frequency_hz"] for x in s])
    it = np.array([x["iteration"] for x in s])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.scatter(nu, [x["R_net"] for x in s], s=10, marker="x", color="0.65", label="counted R_net (per sample)")
    sc = ax.scatter(nu, [x["rhat"] for x in s], s=14, c=it, cmap="viridis", label="R̂ = 2<v_x>/H (per sample)")
    fig.colorbar(sc, ax=ax, label="iteration")
    ax.axhline(0, color="0.3", lw=0.8)
    if res.get("fit") and res.get("region_hz"):
        f = res["fit"]
        lo, hi = res["region_hz"]
        xx = np.linspace(lo, hi, 50)
        if res.get("quadratic"):
            mid, hw = sum(res["region_hz"]) / 2, res.get("model_halfwidth_hz") or 0
            xx = np.linspace(mid - hw, mid + hw, 50) if hw else xx
            b = res["quadratic"]["beta"]
            u = xx - res["quadratic"]["center"]
            ax.plot(xx, b[0] + b[1] * u + b[2] * u * u, color="C3", lw=1.5, label="parabola in the region")
        else:
            ax.plot(xx, f["a"] + f["b"] * (xx - f["nu_bar"]), color="C3", lw=1.5, label="line in the region")
    if res.get("nu_c_hz") is not None:
        lo, hi = res["interval_hz"]
        ax.axvline(res["nu_c_hz"], color="C3", ls="--", lw=1)
        if lo is not None and hi is not None:
            ax.axvspan(lo, hi, color="C3", alpha=0.15, label=f"nu_c = {res['nu_c_hz']:.2f} [{lo:.2f}, {hi:.2f}] Hz")
    roots = [i["root"] for i in res["iterates"] if i.get("root") is not None and i.get("bounded")]
    ymin = ax.get_ylim()[0]
    ax.plot(roots, [ymin] * len(roots), "v", color="C1", ms=6, label="iterates (root estimates)")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("net flow rate (per grain per time unit)")
    ax.set_title(f"critical frequency: {res['status']}, {res['strategy']}, simulated time {res['simulated_time']:.0f}",
                 fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

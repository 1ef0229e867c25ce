"""The report of the critical-frequency study: experiments/results/critical/study.json and
its figures (run by ``python experiments/critical_study.py --report``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def _load(d):
    """A search's result, its root and interval re-derived from its samples with this
    version's model choice (a parabola where the curvature is significant; the searches
    of this study ran with the line only): the as-run values are kept under "as_run"."""
    p = Path(d) / "critical.json"
    if not p.exists():
        return None
    r = json.loads(p.read_text())
    if r.get("strategy") == "adaptive" and r.get("region_hz") and r.get("nu_c_hz") is not None:
        from jaxdem.studies.critical.search import reanalyse

        a = reanalyse(r)
        r["as_run"] = {k: r[k] for k in ("nu_c_hz", "interval_hz", "halfwidth_hz")}
        if a and a["bounded"]:
            r.update(nu_c_hz=a["root"], interval_hz=[a["lo"], a["hi"]], halfwidth_hz=a["halfwidth"], model=a["model"],
                     n_fit=a["n_fit"])
            if a["quadratic"]:  # the slope at the root, dR/dnu, from the parabola
                q = a["quadratic"]
                x = a["root"] - q["center"]
                g = np.array([0.0, 1.0, 2 * x])
                r.update(slope_per_hz=q["beta"][1] + 2 * q["beta"][2] * x,
                         slope_se_per_hz=float(math.sqrt(g @ np.array(q["cov"]) @ g)))
    return r


def grid_quadratic(res, D=None, level=0.95):
    """The dense grid's root from a parabola through the grid points within two spacings
    of the sign change (as ``strategy = "grid"`` now fits it), from its saved samples."""
    from jaxdem.studies.critical import stats

    s = res["samples"]
    nu = np.array([x["frequency_hz"] for x in s])
    y = np.array([x["rhat"] for x in s])
    T = np.array([x["T"] for x in s])
    f = np.unique(nu)
    step = f[1] - f[0]
    D = 2 * step if D is None else D
    lin = stats.fit_line(nu, y, T)
    c0 = lin["nu_bar"] - lin["a"] / lin["b"]
    for _ in range(3):  # recentre on the parabola's root
        sel = np.abs(nu - c0) <= D + 1e-9
        q = stats.fit_quadratic(nu[sel], y[sel], T[sel], c0)
        root, lo, hi = stats.quadratic_root(q, c0 - D, c0 + D, level)
        c0 = root
    return {"nu_c_hz": root, "interval_hz": [lo, hi], "halfwidth_hz": max(root - lo, hi - root), "n_fit": int(sel.sum()),
            "curvature": float(q["beta"][2]), "simulated_time": res["simulated_time"]}


def report(out):
    out = Path(out)
    rep = {}
    base = _load(out / "A2.0")
    grid = _load(out / "grid")
    if base and grid:
        gq = grid_quadratic(grid)
        w_a, w_g = base["halfwidth_hz"], gq["halfwidth_hz"]
        # at equal interval width: the width falls as 1/sqrt(simulated time)
        t_g_equal = grid["simulated_time"] * (w_g / w_a) ** 2
        rep["validation"] = {
            "adaptive": {k: base.get(k) for k in ("nu_c_hz", "interval_hz", "halfwidth_hz", "model", "as_run", "simulated_time",
                                                  "wall_time_s", "iterations", "n_samples", "cross_check", "polyak_average_hz")},
            "grid_line_as_run": {k: grid[k] for k in ("nu_c_hz", "interval_hz", "halfwidth_hz", "simulated_time", "wall_time_s")},
            "grid_quadratic": gq,
            "adaptive_in_grid_interval": bool(gq["interval_hz"][0] <= base["nu_c_hz"] <= gq["interval_hz"][1]),
            "grid_in_adaptive_interval": bool(base["interval_hz"][0] <= gq["nu_c_hz"] <= base["interval_hz"][1]),
            "grid_time_at_adaptive_width": t_g_equal,
            "time_ratio_adaptive_to_grid_at_equal_width": base["simulated_time"] / t_g_equal,
        }
    table = []
    for name in ("A1.0", "A1.5", "A2.0", "A2.5"):
        r = _load(out / name)
        if r and r.get("nu_c_hz") is not None:
            A = float(r["config"]["channel"]["A"])
            nu = r["nu_c_hz"]
            table.append({"A": A, "nu_c_hz": nu, "interval_hz": r["interval_hz"], "halfwidth_hz": r["halfwidth_hz"],
                          "model": r.get("model"), "as_run": r.get("as_run"), "status": r["status"],
                          "simulated_time": r["simulated_time"], "nu2A": nu * nu * A, "nuA": nu * A})
    rep["nu_c_of_A"] = table
    if len(table) >= 3:
        A = np.array([t["A"] for t in table])
        nu = np.array([t["nu_c_hz"] for t in table])
        se = np.array([t["halfwidth_hz"] / 1.96 for t in table])
        w = (nu / se) ** 2  # weights for log nu (se of log nu = se / nu)
        X = np.vstack([np.ones_like(A), np.log(A)]).T
        cov = np.linalg.inv(X.T @ (w[:, None] * X))
        beta = cov @ X.T @ (w * np.log(nu))
        resid = np.log(nu) - X @ beta
        chi2 = float((w * resid**2).sum())
        rep["collapse"] = {"exponent": float(beta[1]), "exponent_se": float(math.sqrt(cov[1, 1])),
                           "chi2_dof": chi2 / max(len(A) - 2, 1),
                           "nu2A_const_means_exponent": -0.5, "nuA_const_means_exponent": -1.0,
                           "spread_nu2A": float(np.std([t["nu2A"] for t in table]) / np.mean([t["nu2A"] for t in table])),
                           "spread_nuA": float(np.std([t["nuA"] for t in table]) / np.mean([t["nuA"] for t in table]))}
    mods = {}
    for name, what in (("clamp_off", "contact.clamp_normal = false"), ("lid_off", "channel.lid = false")):
        r = _load(out / name)
        if r and base and r.get("nu_c_hz") is not None:
            mods[name] = {"change": what, "nu_c_hz": r["nu_c_hz"], "interval_hz": r["interval_hz"],
                          "shift_hz": r["nu_c_hz"] - base["nu_c_hz"],
                          "shift_se_hz": math.hypot(r["halfwidth_hz"], base["halfwidth_hz"]) / 1.96,
                          "status": r["status"], "simulated_time": r["simulated_time"]}
    rep["modelling"] = mods
    from jaxdem.studies.critical.sensitivity import ift

    sens = {}
    shifted = {"A": [("A2.5", 0.5), ("A1.5", -0.5)], "theta_deg": [("theta1.5", 0.5), ("theta0.5", -0.5)],
               "mu": [("mu0.6", 0.1), ("mu0.4", -0.1)]}
    for param in ("A", "theta_deg", "mu"):
        p = out / f"slope_{param}" / "slope.json"
        if not p.exists() or not base:
            continue
        sl = json.loads(p.read_text())
        v, se = ift(sl["slope"], sl["se"], base["slope_per_hz"], base["slope_se_per_hz"])
        entry = {"dR_dp": sl["slope"], "dR_dp_se": sl["se"], "dR_dnu": base["slope_per_hz"],
                 "dnu_c_dp_ift": v, "dnu_c_dp_ift_se": se, "slope_simulated_time": sl["simulated_time"], "recomputed": []}
        for name, dp in shifted[param]:
            r = _load(out / name)
            if r and r.get("nu_c_hz") is not None:
                fd = (r["nu_c_hz"] - base["nu_c_hz"]) / dp
                fse = math.hypot(r["halfwidth_hz"], base["halfwidth_hz"]) / 1.96 / abs(dp)
                entry["recomputed"].append({"run": name, "dp": dp, "nu_c_hz": r["nu_c_hz"], "dnu_c_dp": fd, "se": fse,
                                            "halfwidth_hz": r["halfwidth_hz"],
                                            "agree_2sigma": bool(abs(fd - v) <= 2 * math.hypot(fse, se))})
        if len(entry["recomputed"]) == 2:  # both sides: the central difference
            a, b = entry["recomputed"]
            cd = (a["nu_c_hz"] - b["nu_c_hz"]) / (a["dp"] - b["dp"])
            cse = math.hypot(a["halfwidth_hz"], b["halfwidth_hz"]) / 1.96 / abs(a["dp"] - b["dp"])
            entry["central_difference"] = {"dnu_c_dp": cd, "se": cse,
                                           "agree_2sigma": bool(abs(cd - v) <= 2 * math.hypot(cse, se))}
        sens[param] = entry
    rep["sensitivities"] = sens
    est = out / "estimators.json"
    if est.exists():
        rep["estimators"] = summarise_estimators(json.loads(est.read_text()))
    (out / "study.json").write_text(json.dumps(rep, indent=1, default=float))
    plot(rep, out)
    return rep


def summarise_estimators(e):
    s = {}
    ref = e.get("reference", {})
    for k in ("smoothed", "surrogate", "search_line", "reference"):
        if k in e:
            v = e[k]
            s[k] = {"slope": v["slope"], "se": v["se"], "simulated_time": v.get("simulated_time"),
                    "bias_vs_reference": v["slope"] - ref["slope"] if ref and k != "reference" else None,
                    "se_x_sqrt_time": v["se"] * math.sqrt(v["simulated_time"]) if v.get("simulated_time") else None}
    if "pathwise" in e:
        pw = e["pathwise"]
        T = np.array(pw["T"])
        g = np.abs(np.array(pw["dRdnu"]))
        fd = np.array(pw["fd_crn"])
        pick = {}
        for frac in (0.25, 0.5, 1.0, 2.0):
            i = int(np.argmin(np.abs(T - frac * pw["period"])))
            pick[f"{frac:g}_periods"] = {"T": float(T[i]), "median_abs_pathwise": float(np.median(g[:, i])),
                                         "fd_crn_mean": float(fd[:, i].mean()), "fd_crn_sd": float(fd[:, i].std(ddof=1))}
        lg = np.log(np.median(g, axis=0))
        half = len(T) // 4
        rate = np.polyfit(T[half:], lg[half:], 1)[0]
        s["pathwise"] = {"by_window": pick, "growth_rate_per_time_unit": float(rate)}
    if "lyapunov" in e:
        s["lyapunov"] = {k: e["lyapunov"][k] for k in ("exponents_per_time_unit", "n_positive_of_k", "k", "time")}
    return s


def plot(rep, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base, grid = _load(out / "A2.0"), _load(out / "grid")
    if base and grid and "validation" in rep:
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        g = grid["samples"]
        nu = np.array([x["frequency_hz"] for x in g])
        y = np.array([x["rhat"] for x in g])
        for f in np.unique(nu):
            v = y[nu == f]
            ax.errorbar(f, v.mean(), yerr=2 * v.std(ddof=1) / np.sqrt(len(v)), fmt="s", color="C0", ms=4, capsize=3)
        ax.errorbar([], [], fmt="s", color="C0", label=f"dense grid: mean of {len(g) // len(np.unique(nu))} samples, 2 SE")
        a = base["samples"]
        ax.scatter([x["frequency_hz"] for x in a], [x["rhat"] for x in a], s=8, color="C1", alpha=0.6,
                   label="adaptive search: each sample")
        ax.axhline(0, color="0.3", lw=0.8)
        v = rep["validation"]
        for (r, lo_hi), col, lab in ((( v["adaptive"]["nu_c_hz"], v["adaptive"]["interval_hz"]), "C1", "adaptive"),
                                     ((v["grid_quadratic"]["nu_c_hz"], v["grid_quadratic"]["interval_hz"]), "C0", "grid")):
            ax.axvspan(*lo_hi, color=col, alpha=0.15, label=f"nu_c {lab}: {r:.2f} [{lo_hi[0]:.2f}, {lo_hi[1]:.2f}] Hz")
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("R̂ = 2<v_x>/H (per grain per time unit)")
        ax.set_title(f"baseline: adaptive {v['adaptive']['simulated_time']:.0f} vs grid {grid['simulated_time']:.0f} "
                     "time units", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "validation.png", dpi=110)
        plt.close(fig)

    t = rep.get("nu_c_of_A", [])
    if t:
        fig, ax = plt.subplots(figsize=(5.5, 4))
        A = np.array([r["A"] for r in t])
        nu = np.array([r["nu_c_hz"] for r in t])
        lo = nu - np.array([r["interval_hz"][0] for r in t])
        hi = np.array([r["interval_hz"][1] for r in t]) - nu
        ax.errorbar(A, nu, yerr=[lo, hi], fmt="o", capsize=4, label="nu_c (95 % interval)")
        i2 = int(np.argmin(np.abs(A - 2.0)))
        aa = np.linspace(A.min() * 0.95, A.max() * 1.05, 50)
        ax.plot(aa, nu[i2] * np.sqrt(A[i2] / aa), "--", label="nu^2 A fixed (peak acceleration)")
        ax.plot(aa, nu[i2] * A[i2] / aa, ":", label="nu A fixed (peak wall speed)")
        ax.set_xlabel("amplitude A (d)")
        ax.set_ylabel("critical frequency (Hz)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "nu_c_of_A.png", dpi=110)
        plt.close(fig)

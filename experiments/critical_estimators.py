"""Slope estimators for dE[R̂]/dnu at the baseline's critical frequency, measured for
bias, variance and cost against the long-run slope:

1. start states: one walker at 8 Hz, 100 time units of warm-up, then a snapshot every
   10 time units (8 states);
2. the Lyapunov spectrum's top k exponents (Benettin / QR, tangent vectors of the whole
   evolving state) from the first state: the horizon of pathwise derivatives, and the
   number of unstable directions least-squares shadowing would need;
3. pathwise dR̂/dnu (forward mode) of the window average against the window length,
   from 4 states, and finite differences nu +- 0.5 Hz with common random numbers (same
   start, same insertion stream) over the same windows;
4. Gaussian smoothing (sigma = 0.5 Hz, 8 antithetic pairs, one per start state, one
   vmapped batch, windows of 50);
5. the GP surrogate (optax) on the samples of the adaptive search, and the search's own
   local line, against the reference: the slope of the local quadratic through the dense
   grid's 108 samples.

Writes experiments/results/critical/estimators.json and estimators.png.

    python experiments/critical_estimators.py
"""

from __future__ import annotations

import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "critical"
NU0 = 8.0


def main():
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxdem.engine import step as stp
    from jaxdem.scene.channel import resolve
    from jaxdem.studies.critical.estimators import lyapunov, pathwise_running, smoothed, surrogate
    from jaxdem.studies.critical.walkers import Walkers, WalkerScene

    cfg = tomllib.loads((HERE.parent / "configs" / "baseline.toml").read_text())
    rcfg = resolve(cfg)
    sc = WalkerScene(rcfg)
    path = OUT / "estimators.json"
    res = json.loads(path.read_text()) if path.exists() else {}

    def save():
        path.write_text(json.dumps(res, indent=1, default=float))

    # 1. start states
    snap_path = OUT / "estimator_starts.npz"
    if not snap_path.exists():
        t0 = time.time()
        W = Walkers(rcfg, 1, mode="serial", log=lambda *a: None)
        snaps = []
        for k in range(8):
            W.run([{"frequency_hz": NU0}], 100.0 if k == 0 else 0.0, 10.0)
            snaps.append(W.snapshots()[0])
        np.savez(snap_path, **{f"s{k}_{n}": v for k, s in enumerate(snaps) for n, v in s.items()})
        res["starts"] = {"wall_s": time.time() - t0, "simulated_time": 180.0}
        save()
    d = np.load(snap_path)
    snaps = [{n.split("_", 1)[1]: d[n] for n in d.files if n.startswith(f"s{k}_")} for k in range(8)]
    states = [stp.prepare(sc.spec, sc.restore_params(s), sc.restore_state(s), extra_capacity=8) for s in snaps]
    params = [sc.restore_params(s) for s in snaps]
    period = 1.0 / (NU0 * sc.time_unit_s)

    # 2. Lyapunov spectrum
    if "lyapunov" not in res:
        t0 = time.time()
        k, every, n = 16, 100, 8000
        ex, run, _ = lyapunov(sc.spec, params[0], states[0], n, k=k, renorm_every=every)
        res["lyapunov"] = {"k": k, "renorm_every_steps": every, "time": n * sc.dt, "exponents_per_time_unit": ex.tolist(),
                           "n_positive_of_k": int(np.sum(ex > 0)), "running_top": run[:, :].max(axis=1).tolist(),
                           "wall_s": time.time() - t0}
        save()
        print("lyapunov", res["lyapunov"]["exponents_per_time_unit"][:4], res["lyapunov"]["n_positive_of_k"], flush=True)

    # 3. pathwise and FD-CRN against the window
    if "pathwise" not in res:
        t0 = time.time()
        every = 100
        nb = int(round(2 * period / (every * sc.dt)))
        runs, fd = [], []
        for st, p in zip(states[:4], params[:4]):
            r, g = pathwise_running(sc.spec, p, st, sc.H, sc.time_unit_s, {"frequency_hz": NU0}, "frequency_hz", nb, every)
            rp, _ = pathwise_running(sc.spec, p, st, sc.H, sc.time_unit_s, {"frequency_hz": NU0 + 0.5}, "frequency_hz",
                                     nb, every, derivative=False)
            rm, _ = pathwise_running(sc.spec, p, st, sc.H, sc.time_unit_s, {"frequency_hz": NU0 - 0.5}, "frequency_hz",
                                     nb, every, derivative=False)
            runs.append(g.tolist())
            fd.append(((rp - rm) / 1.0).tolist())
        T = (np.arange(1, nb + 1) * every * sc.dt).tolist()
        res["pathwise"] = {"T": T, "period": period, "dRdnu": runs, "fd_crn": fd, "wall_s": time.time() - t0,
                           "simulated_time": 4 * 3 * nb * every * sc.dt}
        save()
        print("pathwise done", time.time() - t0, flush=True)

    # 4. Gaussian smoothing
    if "smoothed" not in res:
        t0 = time.time()
        g = smoothed(sc, states, {"frequency_hz": NU0}, "frequency_hz", 0.5, 8, 50.0)
        res["smoothed"] = {**g, "sigma_hz": 0.5, "pairs": 8, "window": 50.0, "wall_s": time.time() - t0}
        save()
        print("smoothed", g["slope"], g["se"], flush=True)

    # 5. surrogate and reference
    ad = json.loads((OUT / "A2.0" / "critical.json").read_text())
    gr = json.loads((OUT / "grid" / "critical.json").read_text())
    s = ad["samples"]
    sur = surrogate([x["frequency_hz"] for x in s], [x["rhat"] for x in s], [x["T"] for x in s], ad["nu_c_hz"])
    res["surrogate"] = {**sur, "n": len(s), "simulated_time": ad["simulated_time"]}
    res["search_line"] = {"slope": ad["slope_per_hz"], "se": ad["slope_se_per_hz"], "simulated_time": ad["simulated_time"]}
    gs = gr["samples"]
    nu = np.array([x["frequency_hz"] for x in gs])
    y = np.array([x["rhat"] for x in gs])
    Tw = np.array([x["T"] for x in gs])
    sel = np.abs(nu - ad["nu_c_hz"]) <= 2.0 + 1e-9
    x = nu[sel] - ad["nu_c_hz"]
    X = np.vstack([np.ones_like(x), x, x * x]).T
    A = X.T @ (Tw[sel][:, None] * X)
    beta = np.linalg.solve(A, X.T @ (Tw[sel] * y[sel]))
    r = y[sel] - X @ beta
    cov = (Tw[sel] * r * r).sum() / (len(x) - 3) * np.linalg.inv(A)
    res["reference"] = {"slope": float(beta[1]), "se": float(np.sqrt(cov[1, 1])), "curvature": float(beta[2]),
                        "curvature_se": float(np.sqrt(cov[2, 2])), "from": "local quadratic, dense grid, |nu - nu_c| <= 2 Hz",
                        "simulated_time": gr["simulated_time"]}
    save()
    plot(res)
    return 0


def plot(res):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    if "pathwise" in res:
        pw = res["pathwise"]
        T = np.array(pw["T"]) / pw["period"]
        for g in pw["dRdnu"]:
            ax[0].semilogy(T, np.abs(g), color="C0", lw=0.8)
        for g in pw["fd_crn"]:
            ax[0].semilogy(T, np.abs(g), color="C1", lw=0.8, ls="--")
        ref = res.get("reference", {}).get("slope")
        if ref:
            ax[0].axhline(ref, color="k", lw=1, label="long-run slope (dense grid)")
        if "lyapunov" in res:
            lam = res["lyapunov"]["exponents_per_time_unit"][0]
            t = np.array(pw["T"])
            ax[0].semilogy(T, 1e-3 * np.exp(lam * t), color="C3", lw=1, ls=":", label=f"exp(lambda_1 t), lambda_1 = {lam:.2f}")
        ax[0].plot([], [], color="C0", label="pathwise |dR̂/dnu| (jvp), 4 starts")
        ax[0].plot([], [], color="C1", ls="--", label="FD +-0.5 Hz, common random numbers")
        ax[0].set_xlabel("window (drive periods at 8 Hz)")
        ax[0].set_ylabel("|slope| (per Hz)")
        ax[0].legend(fontsize=7)
    rows = [(k, res[k]) for k in ("smoothed", "surrogate", "search_line", "reference") if k in res]
    names = [k for k, _ in rows]
    ax[1].errorbar(range(len(rows)), [v["slope"] for _, v in rows], yerr=[2 * v["se"] for _, v in rows], fmt="o", capsize=4)
    ax[1].set_xticks(range(len(rows)), names, fontsize=8)
    ax[1].set_ylabel("dR/dnu at nu_c (per Hz), 2 sigma")
    ax[1].set_title("slope estimators at the baseline's nu_c", fontsize=9)
    fig.tight_layout()
    fig.savefig(OUT / "estimators.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    __import__("jaxdem").setup_jax()  # float64 and jaxdem's XLA:CPU flag, before the first jax computation
    sys.exit(main())

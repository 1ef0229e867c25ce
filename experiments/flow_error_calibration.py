"""Are the flow-rate error bars calibrated?  Many independent seeds of one short
micro-sorter scene, each analysed on its own; the coverage is the fraction of seeds
whose R lies within its own error of the seed mean.  For a 1-sigma (68.27 %) error it
should be 0.68 +- sqrt(0.68 * 0.32 / n) (binomial).

    python experiments/flow_error_calibration.py [--seeds 20] [--freq 9] [--duration 90]
        [--warmup 40] [--workers 2] [--windows 110:160,...]
        [--out experiments/out/flow_error_calibration]

Estimators compared on the same flow.csv files: the new one
(:func:`jaxdem.observe.flows.flow_rates`: whole drive periods, blocking, t factor, Poisson
fallback) and the previous one (:func:`jaxdem.observe.flowstats.equal_block_rates`: 10 equal
blocks of the window, std / sqrt(10)).  The scene is configs/baseline.toml at ``--freq``
Hz (N = 250, A = 2, theta = 1 deg).  Seeds run in ``--workers`` processes, each pinned
to one CPU core; a seed whose summary.json says completed is not run again, so an
interrupted run resumes.  Writes <out>/calibration.json and <out>/calibration.png.

The seed mean includes the seed itself, which makes the coverage read slightly high
(the deviation has variance sigma^2 (1 - 1/n)); the leave-one-out coverage (against
the mean of the other seeds, variance sigma^2 (1 + 1/(n - 1))) reads slightly low.
``--windows a:b,...`` re-analyses the same runs over other windows; the ensemble
autocorrelation of the counts per period (deviations from the mean over seeds) shows
correlations a single run is too short to see.

Results (seeds 1000-1019, 9 Hz, N = 250; 2 shared CPU cores):
- the default, 90 units with 40 of warm-up (8 whole periods; 30 min on the busy host
  it ran on, pours included): R_net coverage new 0.70, old 0.80 (R_up 0.80 / 0.85,
  R_down 0.75 / 0.70), band [0.475, 0.891].  The window is inside the start-up transient (the up rate
  falls from 5.0 to 2.3 per unit over the first ~100 units, in every seed), which
  inflates the single-run errors: the seed sd of R_net is 0.29 (new) and 0.76 (old) of
  the rms stated error.  The drift check flags 5 of 20 runs; MSER-5 flags none.
- ``--duration 300 --warmup 150`` (24 periods, stationary; 824 s, pours cached): R_net
  coverage new 0.50, old 0.50; R_up 0.35 / 0.30; R_down 0.50 / 0.65.  The up exits of one seed are
  correlated over the whole run: across seeds, the up rates of the two halves of the
  window correlate (0.45), and the ensemble 2 tau_int of the up counts per period grows
  to 3.4 by a lag of 20 periods without levelling off, while within one run Sokal's
  estimate is 2 tau_int <= 1.1 and blocking finds a plateau at 4 periods in 15 of 20.  Windows 110:160 to 200:300
  give R_net 0.40-0.65, R_up 0.25-0.50 for both estimators.  Single-run errors are
  therefore too small by ~1.2x (R_net) to ~1.5x (R_up) in steady state; only the scatter
  over seeds (:func:`jaxdem.observe.flows.combine_seeds`) is calibrated there.
"""

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def scene_cfg(seed, freq, duration, warmup, N=None, pour_seed=None):
    with open(ROOT / "configs" / "baseline.toml", "rb") as fh:
        cfg = tomllib.load(fh)
    cfg["channel"]["frequency_hz"] = float(freq)
    if N is not None:
        cfg["channel"]["N"] = int(N)
    cfg["scene"].update(seed=int(seed), duration=float(duration), name=f"calib_{freq:g}hz_seed{seed}")
    cfg["run"].update(warmup=float(warmup), progress=False)
    if pour_seed is not None:  # every seed from one pour: only the insertion streams differ
        cfg["run"]["pour_seed"] = int(pour_seed)
    return cfg


def _done(d):
    try:
        return json.loads((d / "summary.json").read_text()).get("status") == "completed"
    except (OSError, ValueError):
        return False


def _worker(core, jobs, queue):
    """Run the (seed, cfg, out_dir) jobs on one pinned core; jaxdem is imported here,
    after the pinning, so XLA:CPU sizes its thread pool to the one core."""
    if core is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {core})
    sys.path.insert(0, str(ROOT))
    import jaxdem
    from jaxdem.studies.sorter import run_sorter

    jaxdem.setup_jax()

    try:
        from jaxdem.engine.cache import use_compile_cache

        use_compile_cache()
    except Exception:  # pragma: no cover - cache is an optimisation only
        pass
    for seed, cfg, d in jobs:
        t0 = time.time()
        run_sorter(cfg, d, log=lambda *a, **k: None)
        queue.put((seed, time.time() - t0))


def run_seeds(seeds, out, freq, duration, warmup, workers=2, N=None, log=print, pour_seed=None):
    """Run every seed not yet completed under ``out``; returns the seed directories.
    ``pour_seed``: one shared pour (``run.pour_seed``) instead of one per seed."""
    dirs = {s: Path(out) / f"seed_{s:03d}" for s in seeds}
    todo = [(s, scene_cfg(s, freq, duration, warmup, N, pour_seed), str(dirs[s])) for s in seeds if not _done(dirs[s])]
    if todo and pour_seed is not None:  # pour once, before the workers share it through the cache
        sys.path.insert(0, str(ROOT))
        from jaxdem.scene.build import build
        from jaxdem.scene.channel import resolve
        from jaxdem.scene.pour import pour

        __import__("jaxdem").setup_jax()
        rc = resolve(todo[0][1])
        spec, params, channel, n, _ = build(rc)
        pour(rc, spec, params, channel, n, log=log)
    if todo:
        cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [None]
        K = max(1, min(workers, len(todo)))
        ctx = mp.get_context("spawn")
        q = ctx.Queue()
        procs = [ctx.Process(target=_worker, args=(cores[k % len(cores)], todo[k::K], q)) for k in range(K)]
        t0 = time.time()
        for p in procs:
            p.start()
        for i in range(len(todo)):
            while True:  # a worker that died (its exception is on its stderr) must not leave this waiting
                try:
                    seed, wall = q.get(timeout=5)
                    break
                except Exception:
                    dead = [p.exitcode for p in procs if p.exitcode not in (None, 0)]
                    if dead:
                        raise RuntimeError(f"a worker failed (exit code {dead[0]})") from None
            log(f"seed {seed} done in {wall:.0f} s ({i + 1}/{len(todo)}, {time.time() - t0:.0f} s elapsed)")
        for p in procs:
            p.join()
            if p.exitcode != 0:
                raise RuntimeError(f"a worker failed (exit code {p.exitcode})")
    return dirs


def read_flow(d):
    # t, up, down, inserted, n_active, mean_vx: the thermo columns after them are filled once a chunk
    a = np.loadtxt(Path(d) / "flow.csv", delimiter=",", skiprows=1, ndmin=2, usecols=range(6))
    return a[:, 0], a[:, 1], a[:, 2]


def coverage(vals, errs):
    """Fractions of seeds within their own error of the seed mean (with and without the
    seed itself in the mean)."""
    v, e = np.asarray(vals, float), np.asarray(errs, float)
    n = len(v)
    loo = (v.sum() - v) / (n - 1)
    return {"coverage": float(np.mean(np.abs(v - v.mean()) <= e)),
            "coverage_leave_one_out": float(np.mean(np.abs(v - loo) <= e)),
            "mean": float(v.mean()), "sd": float(v.std(ddof=1)), "rms_err": float(np.sqrt(np.mean(e**2))),
            "sd_over_rms_err": float(v.std(ddof=1) / np.sqrt(np.mean(e**2)))}


def analyse(dirs, N, period, warmup, t_max=None):
    """Both estimators on every seed's flow.csv (records up to ``t_max``), and their
    coverage."""
    sys.path.insert(0, str(ROOT))
    from jaxdem.observe import flows as observe
    from jaxdem.observe import flowstats

    per_seed, new, old = [], [], []
    for s, d in sorted(dirs.items()):
        t, up, down = read_flow(d)
        if t_max is not None:
            keep = t <= t_max + 1e-9
            t, up, down = t[keep], up[keep], down[keep]
        r = observe.flow_rates(t, up, down, N, warmup=warmup, period=period)
        o = flowstats.equal_block_rates(t, up, down, N, warmup=warmup, n_blocks=10)
        new.append(r)
        old.append(o)
        per_seed.append({"seed": s, "new": {k: r[k] for k in ("R_up", "R_up_err", "R_down", "R_down_err", "R_net", "R_net_err",
                                                          "n_up", "n_down", "method", "n_blocks", "block_periods",
                                                          "window_periods", "warmup_detected", "warning")},
                         "net_plateau": r["streams"]["net"]["plateau"], "net_tau_int": r["streams"]["net"]["tau_int"],
                         "trend_z": {k: r["streams"][k].get("trend_z") for k in ("up", "down", "net")},
                         "old": {k: o[k] for k in ("R_up", "R_up_err", "R_down", "R_down_err", "R_net", "R_net_err")}})
    n = len(new)
    band = np.sqrt(0.6827 * (1 - 0.6827) / n)
    res = {"n_seeds": n, "target": 0.6827, "binomial_sigma": float(band),
           "band_2sigma": [float(0.6827 - 2 * band), float(0.6827 + 2 * band)], "new": {}, "old": {}}
    for q in ("R_net", "R_up", "R_down"):
        res["new"][q] = coverage([r[q] for r in new], [r[q + "_err"] for r in new])
        res["old"][q] = coverage([r[q] for r in old], [r[q + "_err"] for r in old])
    res["new"]["methods"] = {m: sum(r["method"] == m for r in new) for m in sorted({r["method"] for r in new})}
    res["new"]["warnings"] = sum(r["warning"] is not None for r in new)
    res["new"]["plateau_net"] = sum(bool(p["net_plateau"]) for p in per_seed)
    # a drift shared by all seeds (a transient not over) shows as a mean trend z far from 0
    res["trend_z_mean"] = {k: float(np.mean([p["trend_z"][k] for p in per_seed if p["trend_z"][k] is not None]))
                           for k in ("up", "down", "net")}
    res["combined_new"] = observe.combine_seeds(new)
    res["combined_new"] = {k: v for k, v in res["combined_new"].items() if not isinstance(v, (dict, list))}
    return res, per_seed


def ensemble_acf(dirs, period, t_from, max_lag=20):
    """Autocorrelation of the exits per drive period from the ensemble: each seed's counts
    per period minus the mean over seeds of that period (which removes a transient
    shared by all seeds), pooled over seeds and periods after ``t_from``.  Returns per
    stream rho(1..max_lag), 2 tau_int(W) = 1 + 2 sum_{l<=W} rho(l), the Fano factor and,
    across seeds, the correlation of the rate in the first and second half of the
    window (a component that persists over the whole run shows as a positive value)."""
    X = {"up": [], "down": []}
    for d in dirs.values():
        t, up, down = read_flow(d)
        b = np.arange(t_from, t[-1] + 1e-9, period)
        e = np.clip(np.searchsorted(t, b - 1e-9), 0, len(t) - 1)
        X["up"].append(np.diff(up[e]))
        X["down"].append(np.diff(down[e]))
    out = {}
    for k in ("up", "down", "net"):
        A = np.array(X["up"], float) - np.array(X["down"], float) if k == "net" else np.array(X[k], float)
        n, M = A.shape
        D = A - A.mean(axis=0)
        v = np.mean(D * D) * n / (n - 1)
        L = min(max_lag, M - 2)
        rho = [float(np.mean(D[:, :M - lag] * D[:, lag:]) * n / (n - 1) / v) for lag in range(1, L + 1)]
        h = M // 2
        out[k] = {"periods": M, "rho": rho, "two_tau_int": (1 + 2 * np.cumsum(rho)).tolist(),
                  "fano": float(v / A.mean()) if k != "net" else None,
                  "halves_corr": float(np.corrcoef(A[:, :h].sum(1), A[:, h:2 * h].sum(1))[0, 1])}
    return out


def plot(res, per_seed, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a0, a1) = plt.subplots(1, 2, figsize=(10, 4), gridspec_kw={"width_ratios": [2.2, 1]})
    s = np.array([p["seed"] for p in per_seed])
    styles = (("new", -0.15, "C0", "new (whole periods, blocking, t)"), ("old", 0.15, "C3", "old (10 equal blocks)"))
    for key, dx, c, lab in styles:
        v = np.array([p[key]["R_net"] for p in per_seed])
        e = np.array([p[key]["R_net_err"] for p in per_seed])
        a0.errorbar(s + dx, v, yerr=e, fmt="o", ms=3, capsize=2, color=c, label=lab)
    m, sd = res["new"]["R_net"]["mean"], res["new"]["R_net"]["sd"]
    a0.axhline(m, color="0.3", lw=1)
    a0.axhspan(m - sd, m + sd, color="0.85", zorder=0, label="seed mean +- sd")
    a0.set_xlabel("seed")
    a0.set_ylabel("R_net (fraction of N per time unit)")
    a0.legend(fontsize=7)
    qs = ["R_net", "R_up", "R_down"]
    x = np.arange(len(qs))
    a1.bar(x - 0.2, [res["new"][q]["coverage"] for q in qs], 0.4, color="C0", label="new")
    a1.bar(x + 0.2, [res["old"][q]["coverage"] for q in qs], 0.4, color="C3", label="old")
    lo, hi = res["band_2sigma"]
    a1.axhspan(lo, hi, color="0.85", zorder=0, label="68 % +- 2 sigma (binomial)")
    a1.axhline(res["target"], color="0.3", lw=1)
    a1.set_xticks(x, qs)
    a1.set_ylim(0, 1)
    a1.set_ylabel(f"coverage over {res['n_seeds']} seeds")
    a1.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--freq", type=float, default=9.0, help="drive frequency, Hz")
    ap.add_argument("--N", type=int, default=None, help="grains (default: the baseline's 250)")
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--warmup", type=float, default=40.0)
    ap.add_argument("--windows", default="", help="more windows to analyse on the same runs, e.g. 110:160,150:300")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--pour-seed", type=int, default=None, help="one shared pour (run.pour_seed) for every seed")
    ap.add_argument("--out", default=str(HERE / "out" / "flow_error_calibration"))
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    seeds = list(range(a.first_seed, a.first_seed + a.seeds))
    dirs = run_seeds(seeds, out, a.freq, a.duration, a.warmup, a.workers, a.N, pour_seed=a.pour_seed)
    cfg = scene_cfg(seeds[0], a.freq, a.duration, a.warmup, a.N)
    N = int(cfg["channel"]["N"])
    period = 1.0 / (a.freq * cfg["scene"]["time_unit_s"])
    res, per_seed = analyse(dirs, N, period, a.warmup)
    res["ensemble_acf"] = ensemble_acf(dirs, period, a.warmup)
    res["windows"] = {}
    for w in filter(None, a.windows.split(",")):
        w0, w1 = (float(x) for x in w.split(":"))
        r, _ = analyse(dirs, N, period, w0, t_max=w1)
        res["windows"][w] = {key: {q: r[key][q]["coverage"] for q in ("R_net", "R_up", "R_down")} for key in ("new", "old")}
        res["windows"][w]["sd_over_rms_err_net"] = {key: r[key]["R_net"]["sd_over_rms_err"] for key in ("new", "old")}
    res.update(scene={"freq_hz": a.freq, "N": N, "period": period, "duration": a.duration, "warmup": a.warmup,
                      "seeds": seeds}, wall_time_s=time.time() - t0)
    (out / "calibration.json").write_text(json.dumps({"summary": res, "per_seed": per_seed}, indent=1, default=str))
    plot(res, per_seed, out / "calibration.png")
    for key in ("new", "old"):
        print(key, {q: round(res[key][q]["coverage"], 3) for q in ("R_net", "R_up", "R_down")},
              "sd/rms(err) R_net:", round(res[key]["R_net"]["sd_over_rms_err"], 2))
    print("band (2 sigma):", [round(x, 3) for x in res["band_2sigma"]], f"wall {res['wall_time_s']:.0f} s")
    for k, v in res["ensemble_acf"].items():
        print(f"ensemble {k}: 2 tau_int(W=1,5,10,last) =", [round(v["two_tau_int"][i], 2) for i in (0, 4, 9, -1)
                                                           if i < len(v["two_tau_int"])],
              "halves corr", round(v["halves_corr"], 2))
    for w, v in res["windows"].items():
        print("window", w, {key: {q: round(c, 2) for q, c in v[key].items()} for key in ("new", "old")})
    return res


if __name__ == "__main__":
    main()

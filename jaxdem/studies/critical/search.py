"""The critical frequency nu_c: a safeguarded stochastic secant on the flow (``find``).

Walkers (:mod:`.walkers`) are simulations that keep running; each iteration moves every
walker to one point of a stencil in frequency, lets it re-equilibrate for
``critical.warm``, and takes one sample of R̂ (or of the counted R_net) over
``critical.window``.  Then:

1. **fit.**  A line through the samples within the trust region [c - D, c + D] around the
   current root c, weighted by window length, with sigma^2 from the residuals
   (:mod:`.stats`): the scatter between independent windows and walkers calibrates the
   error, not a model of one run.  The root and its Fieller interval follow.  This is a
   local-regression surrogate of R(nu); its slope is the secant's slope, and the fit over
   every sample in the region averages the iterates.
2. **safeguard.**  The first stencil spans ``critical.bracket_hz``.  A root outside the
   bracket, or a slope not significant at the level, moves nothing: the stencil is
   sampled again (the region widens until it holds 3 samples at 2 frequencies).  If R
   keeps one sign over the whole bracket the search stops with an error that says so.
3. **next stencil.**  ``walkers`` points spread over c +- D/2: the samples pile up near
   the root, where they shrink the interval most.  D shrinks to 3 half-widths of the
   interval, never below ``critical.trust_hz``.
4. **stop** when the interval's larger half-width is <= ``critical.tol_hz`` with at least
   ``critical.min_samples`` samples in the region, or when the simulated time reaches
   ``critical.max_time`` (then unconverged, and said so).

``strategy = "grid"`` is the dense sweep to compare with: ``grid_points`` walkers stay at
the points of a grid over the bracket (no re-equilibration after the first round), every
round samples them all, and the fit uses the grid points within two spacings of the sign
change.

After every iteration the samples and the walkers' states are saved (``DIR/critical_state.json``,
``DIR/walkers.npz``); ``resume=True`` carries on from there.
"""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from pathlib import Path

import numpy as np

from jaxdem.scene.defaults import without_execution_keys
from jaxdem.scene.reader import ConfigError
from jaxdem.studies.critical import settings, stats
from jaxdem.studies.critical.outputs import plot_search, result_of
from jaxdem.studies.critical.sampling import values_y

STATE = "critical_state.json"
WALKERS = "walkers.npz"


class CriticalError(ConfigError):
    """The search cannot proceed as asked (no sign change in the bracket, a checkpoint of
    another search); the message names the setting and the fix."""


def _fingerprint(rcfg, c):
    body = {k: v for k, v in without_execution_keys(rcfg).items() if k != "warnings"}
    # (a run.pour_seed left at its default does not change the physics of a checkpoint)
    body["run"] = {k: v for k, v in body["run"].items() if k != "progress" and not (k == "pour_seed" and v is None)}
    body["critical"] = {k: v for k, v in c.items() if k not in ("tol_hz", "max_time", "mode", "workers", "min_samples")}
    return json.dumps(body, sort_keys=True, default=str)


def analyse(samples, c, center, D):
    """The fit in the region around ``center`` (all samples if None): a dict with the
    root, its interval, the fit and the region, or None if too few samples."""
    nu = np.array([s["frequency_hz"] for s in samples])
    T = np.array([s["T"] for s in samples])
    y = values_y(samples, c)
    lo_b, hi_b = c["bracket_hz"]
    if center is None:
        center, D = (lo_b + hi_b) / 2, (hi_b - lo_b) / 2 + 1e-9
    while True:  # widen until 3 samples at 2 frequencies
        sel = np.abs(nu - center) <= D + 1e-9
        if (sel.sum() >= 3 and len(np.unique(nu[sel])) >= 2) or D > (hi_b - lo_b):
            break
        D *= 2
    if sel.sum() < 3 or len(np.unique(nu[sel])) < 2:
        return None
    fit = stats.fit_line(nu[sel], y[sel], T[sel])
    root, lo, hi = stats.fieller_root(fit, c["level"])
    quad, Dq = None, D
    if c["strategy"] == "grid" and sel.sum() >= 4 and len(np.unique(nu[sel])) >= 3:
        # the grid's region spans +-2 spacings, where R bends: a parabola, not a line
        quad = stats.fit_quadratic(nu[sel], y[sel], T[sel], center)
        root, lo, hi = stats.quadratic_root(quad, center - D, center + D, c["level"])
    elif c["strategy"] == "adaptive" and math.isfinite(lo) and math.isfinite(hi):
        # a line's root is off by -c <x^2> / b where R bends (the baseline: -0.06 Hz, 0.6 of
        # the default tolerance): where a parabola through twice the region finds the
        # curvature significant (> 2 sigma), its root and interval are used instead
        wide = np.abs(nu - center) <= 2 * D + 1e-9
        if wide.sum() >= 6 and len(np.unique(nu[wide])) >= 4:
            q = stats.fit_quadratic(nu[wide], y[wide], T[wide], root)
            if abs(q["beta"][2]) > 2 * math.sqrt(q["cov"][2, 2]):
                r2, l2, h2 = stats.quadratic_root(q, center - 2 * D, center + 2 * D, c["level"])
                if math.isfinite(r2):
                    quad, Dq, root, lo, hi = q, 2 * D, r2, l2, h2
                    sel = wide
    ok = math.isfinite(lo) and math.isfinite(hi) and fit["b"] != 0 and lo_b <= root <= hi_b
    hw = max(root - lo, hi - root) if ok else math.inf
    return {"root": root, "lo": lo, "hi": hi, "halfwidth": hw, "bounded": ok, "fit": fit, "n_fit": int(sel.sum()),
            "center": center, "D": D, "model": "quadratic" if quad else "line", "model_halfwidth_hz": Dq,
            "quadratic": {"beta": quad["beta"].tolist(), "center": quad["center"], "cov": quad["cov"].tolist()}
            if quad else None}


def reanalyse(res):
    """A finished search's result (critical.json) analysed again from its samples with
    this version's model choice (the region as it ended); returns the new analysis."""
    c = res["critical"]
    lo, hi = res["region_hz"]
    return analyse(res["samples"], c, (lo + hi) / 2, (hi - lo) / 2)


def n_scan(c, n_walkers):
    """Iterations of the opening scan: a uniform grid of >= 4 points over the bracket."""
    return 0 if c["strategy"] == "grid" else -(-4 // n_walkers)


def scan_root(samples, c):
    """After the scan: where R changes sign between neighbouring scan frequencies,
    interpolated linearly (regula falsi; with several changes, noise, the one nearest
    the root of a line through all); an error if R keeps one sign over the bracket."""
    nu = np.array([s["frequency_hz"] for s in samples])
    y = values_y(samples, c)
    T = np.array([s["T"] for s in samples])
    f = np.unique(nu)
    m = np.array([np.average(y[nu == v], weights=T[nu == v]) for v in f])
    lin = stats.fit_line(nu, y, T)
    guess = lin["nu_bar"] - lin["a"] / lin["b"]
    cross = [f[i] - m[i] * (f[i + 1] - f[i]) / (m[i + 1] - m[i]) for i in range(len(f) - 1)
             if np.sign(m[i]) != np.sign(m[i + 1]) and np.sign(m[i + 1] - m[i]) == np.sign(lin["b"])]
    if not cross:
        at = ", ".join(f"{v:.3g} at {x:g} Hz" for x, v in zip(f, m))
        raise CriticalError(f"R does not change sign in critical.bracket_hz = {c['bracket_hz']}: {at}; "
                            "widen the bracket (or check the scene)")
    return float(min(cross, key=lambda r: abs(r - guess)))


def next_points(c, it, an, n_walkers):
    lo_b, hi_b = c["bracket_hz"]
    if c["strategy"] == "grid":
        return list(np.linspace(lo_b, hi_b, c["grid_points"]))
    k = n_scan(c, n_walkers)
    if it < k:
        grid = np.linspace(lo_b, hi_b, k * n_walkers)
        return list(grid[it::k][:n_walkers])  # walker w covers grid[w k : (w + 1) k], in small moves
    center, h = (an["root"] if an["bounded"] else an["center"]), an["D"] / 2
    pts = center + h * np.linspace(-1.0, 1.0, n_walkers)
    return list(np.clip(pts, lo_b, hi_b))


def _new_region(c, an, D_prev, it, samples, n_walkers):
    """(center, D) for the next fit."""
    lo_b, hi_b = c["bracket_hz"]
    if c["strategy"] == "grid":
        if an is None or not an["bounded"]:
            return None, None
        step = (hi_b - lo_b) / (c["grid_points"] - 1)
        return an["root"], 2 * step
    k = n_scan(c, n_walkers)
    if it < k - 1:
        return None, None
    if it == k - 1:
        spacing = (hi_b - lo_b) / (k * n_walkers - 1)
        return scan_root(samples, c), max(c["trust_hz"], spacing)
    if an is None or not an["bounded"]:
        return an["center"], an["D"]
    D = max(c["trust_hz"], min(D_prev, 3 * an["halfwidth"]))
    return an["root"], D


def _save(out, state, walkers):
    tmp = out / (STATE + ".tmp")
    tmp.write_text(json.dumps(state, default=float))
    snaps = walkers.snapshots()
    arrays = {f"w{i}_{k}": v for i, s in enumerate(snaps) for k, v in s.items()}
    wt = out / "walkers.tmp.npz"
    np.savez(wt, **arrays)
    os.replace(wt, out / WALKERS)
    os.replace(tmp, out / STATE)


def _load(out, fp, n):
    p = out / STATE
    if not p.exists() or not (out / WALKERS).exists():
        raise CriticalError(f"--resume: no search checkpoint in {out}/ ({STATE} and {WALKERS}); drop --resume to start afresh")
    state = json.loads(p.read_text())
    if state["fingerprint"] != fp:
        raise CriticalError(f"--resume: {out}/ holds the checkpoint of another search (another scene or [critical] "
                            "settings); rerun with the same file and --set options, or use another --out")
    d = np.load(out / WALKERS)
    snaps = [{k.split("_", 1)[1]: d[k] for k in d.files if k.startswith(f"w{i}_")} for i in range(n)]
    return state, snaps


def find(cfg: dict, out_dir=None, *, resume=False, log=print, progress=True, walkers_class=None, samples_from=None,
         **overrides):
    """Find nu_c for a channel scene file (parsed TOML) with a ``[critical]`` section (or
    its defaults); ``overrides`` are ``[critical]`` keys.  Writes ``critical.json`` and
    ``critical.png`` to ``out_dir`` (when given) and returns the result dict: ``nu_c_hz``,
    ``interval_hz``, ``converged``, the iterates, the samples, the simulated time (summed
    over walkers) and grain-time, the wall time.  ``walkers_class``: a stand-in for
    :class:`~jaxdem.studies.critical.walkers.Walkers` (the tests drive the search with a known R).
    ``samples_from``: the critical.json of a finished search of the same scene, whose
    samples and iterates this one starts with (to narrow an interval further, or to
    re-decide it with this version's model); its walkers start afresh from the pour."""
    from jaxdem.output.progress import Progress
    from jaxdem.scene import ConfigWarning
    from jaxdem.scene.channel import frames_unused, resolve
    from jaxdem.studies.critical.walkers import Walkers

    rcfg = resolve(cfg)
    for w in frames_unused(rcfg, "a critical-frequency search"):
        warnings.warn(w, ConfigWarning, stacklevel=2)
    c = settings.read(cfg, overrides)
    settings.check_scene(c, rcfg)
    mode, workers = settings.pick_mode(c)
    n_walk = c["grid_points"] if c["strategy"] == "grid" else c["walkers"]
    fp = _fingerprint(rcfg, c)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    state = {"fingerprint": fp, "samples": [], "iterates": [], "iteration": 0, "simulated_time": 0.0, "wall_time_s": 0.0,
             "center": None, "D": None}
    snaps = None
    if samples_from is not None:
        old = json.loads(Path(samples_from).read_text())
        state.update(samples=old["samples"], iterates=old["iterates"], iteration=old["iterations"],
                     simulated_time=old["simulated_time"], wall_time_s=old["wall_time_s"])
        if old.get("region_hz"):
            lo, hi = old["region_hz"]
            state.update(center=(lo + hi) / 2, D=(hi - lo) / 2)
        log(f"critical: starting with the {len(old['samples'])} samples of {samples_from}")
    if resume:
        if out is None:
            raise CriticalError("--resume needs --out, the directory of the interrupted search")
        state, snaps = _load(out, fp, n_walk)
        log(f"resume: carrying on after iteration {state['iteration']} ({len(state['samples'])} samples)")
    log(f"critical: {c['strategy']} search in {c['bracket_hz']} Hz, {n_walk} walkers, mode {mode}"
        + (f" ({min(workers, n_walk)} worker processes)" if mode == "workers" else ""))
    walkers = (walkers_class or Walkers)(rcfg, n_walk, mode=mode, workers=workers, restore=snaps, log=log)
    sc = walkers.scene
    status, an, t0 = "running", None, time.time() - state["wall_time_s"]
    if state["samples"]:
        an = analyse(state["samples"], c, state["center"], state["D"])
    bar = Progress(c["max_time"], unit="τ", desc="critical", enabled=progress, initial=state["simulated_time"])
    first_it = state["iteration"]
    try:
        while True:
            it = state["iteration"]
            pts = next_points(c, it, an, n_walk)
            # from the pour (also fresh walkers that take over old samples), or a long move: the full warm-up
            scanning = it < max(1, n_scan(c, n_walk)) or (it == first_it and snaps is None)
            warm = rcfg["run"]["warmup"] if scanning else (0.0 if c["strategy"] == "grid" else c["warm"])
            new = walkers.run([{"frequency_hz": float(p)} for p in pts], warm, c["window"])
            for s in new:
                s["iteration"] = it
            state["samples"] += new
            state["simulated_time"] += n_walk * sc.chunks(warm + c["window"]) * sc.chunk * sc.dt
            an = analyse(state["samples"], c, state["center"], state["D"])
            state["center"], state["D"] = _new_region(c, an, state["D"], it, state["samples"], n_walk)
            if state["center"] is not None:
                an = analyse(state["samples"], c, state["center"], state["D"])
            summary = {k: an[k] for k in ("root", "lo", "hi", "halfwidth", "n_fit", "bounded")} if an else {}
            state["iterates"].append({"iteration": it, "points_hz": [float(p) for p in pts], **summary})
            state["iteration"] = it + 1
            state["wall_time_s"] = time.time() - t0
            if out is not None:
                _save(out, state, walkers)
            note = f"nu_c {an['root']:.3f} ± {an['halfwidth']:.3f} Hz" if an and an["bounded"] else "bracketing"
            if an and an["bounded"] and an["halfwidth"] < math.inf:  # ETA: the interval shrinks as 1/sqrt(time)
                need = state["simulated_time"] * max(1.0, (an["halfwidth"] / c["tol_hz"]) ** 2)
                bar.bar.total = max(int(min(need, c["max_time"])), int(state["simulated_time"]) + 1)
            bar.update(state["simulated_time"], note=note)
            if an and an["bounded"] and an["halfwidth"] <= c["tol_hz"] and an["n_fit"] >= c["min_samples"]:
                status = "converged"
                break
            if state["simulated_time"] >= c["max_time"]:
                status = "budget"
                log(f"critical: the budget critical.max_time = {c['max_time']:g} is spent before the interval "
                    f"reached ±{c['tol_hz']:g} Hz; raise it (and --resume) for a narrower interval")
                break
    except KeyboardInterrupt:
        status = "interrupted"
    finally:
        bar.close()
        walkers.close()
    state["wall_time_s"] = time.time() - t0
    res = result_of(rcfg, c, state, an, status, sc, mode, workers)
    sc_ = res.get("sign_check")
    if sc_ and sc_["interval_misses"]:
        lo, hi = sc_["bracket_hz"]
        log(f"critical: warning: the fitted interval {res['interval_hz']} Hz lies where every window's "
            f"{c['observable']} has one sign; the windows change sign between {lo:g} and {hi:g} Hz. R is not "
            f"close to the fitted {res.get('model', 'line')} there: narrow critical.bracket_hz to that stretch "
            "and search again")
    if out is not None:
        from jaxdem.output.io import to_json

        (out / "critical.json").write_text(to_json(res, indent=2))
        plot_search(res, out / "critical.png")
        if status == "converged" or status == "budget":
            for f in (STATE, WALKERS):
                (out / f).unlink(missing_ok=True)
    if status == "interrupted":
        raise KeyboardInterrupt
    return res

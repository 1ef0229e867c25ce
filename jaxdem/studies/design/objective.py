"""The DEM objectives of a design: the signed flow contrast of two species of a mixture
at the design's frequency, or the window between their critical frequencies.

A design (values of the ``[design]`` variables) is put into the scene file
(:func:`design_config`), which then runs once per seed, every seed its own pour, as the
points of one vmapped sweep (:func:`jaxdem.studies.sweep.command.run_sweep`).  Per seed s
the contrast is c_s = R_net,a - R_net,b (eq. 5.3 per species, per grain of the species);
the objective is their mean with the standard error of the mean over the seeds (the
calibrated error of a flow is the scatter over seeds: one run's blocks underestimate it),
and the cost the simulated time of all seeds.  ``min_throughput``: a design whose mixture
leaves at R_up + R_down below it scores its contrast less the shortfall.

The window (:func:`evaluate_window`): W = nu_c(a) - nu_c(b), the frequencies solved for
by one ``jaxdem critical`` search of species a (the scene's ``[critical]`` settings) with
the paired contrast it gives (``species_contrast``: both species' R̂ in the same windows,
read at a's root; :func:`jaxdem.studies.critical.outputs.species_contrast`), and its
delta-method error; the cost is the search's simulated time.
"""

from __future__ import annotations

import copy
import math

import numpy as np


def design_config(base: dict, design: dict) -> dict:
    """The scene file ``base`` (without its [design]) with the design's values: channel.A,
    theta_deg, phi_deg, frequency_hz (channel.nu removed), U = U_over_L * L and every
    species' mu_wall."""
    cfg = copy.deepcopy({k: v for k, v in base.items() if k != "design"})
    ch = cfg.setdefault("channel", {})
    for k in ("A", "theta_deg", "phi_deg", "frequency_hz"):
        if k in design:
            ch[k] = float(design[k])
    if "frequency_hz" in design:
        ch.pop("nu", None)
    if "U_over_L" in design:
        from jaxdem.scene.defaults import CHANNEL_DEFAULTS

        ch["U"] = float(design["U_over_L"]) * float(ch.get("L", CHANNEL_DEFAULTS["channel"]["L"]))
        ch.pop("H", None)
    if "mu_wall" in design:
        for sp in cfg.get("species") or []:
            sp["mu_wall"] = float(design["mu_wall"])
    return cfg


def contrast(rows, a, b, min_throughput=0.0):
    """(value, se, cost, details) from the per-seed sweep rows of one design."""
    c = np.array([r[f"R_net_{a}"] - r[f"R_net_{b}"] for r in rows], dtype=np.float64)
    q = np.array([r["R_up"] + r["R_down"] for r in rows], dtype=np.float64)
    n = len(c)
    mean, se = float(c.mean()), float(c.std(ddof=1) / math.sqrt(n))
    through = float(q.mean())
    short = max(0.0, min_throughput - through)
    cost = float(sum(r["simulated_time"] for r in rows))
    return mean - short, se, cost, {"contrast": mean, "contrast_se": se, "throughput": through,
                                    "throughput_se": float(q.std(ddof=1) / math.sqrt(n)), "shortfall": short,
                                    "per_seed": c.tolist(), **{f"R_net_{s}": float(np.mean([r[f"R_net_{s}"] for r in rows]))
                                                               for s in (a, b)}}


def evaluate(base: dict, design: dict, settings: dict, out_dir, seed0=0, log=None):
    """Run one design (``settings``: the resolved [design]) with seeds seed0, seed0 + 1, ...;
    returns (value, se, cost, details)."""
    from jaxdem.studies.sweep.command import run_sweep

    cfg = design_config(base, design)
    cfg["sweep"] = {"seed": [int(seed0) + k for k in range(settings["seeds"])]}
    rows = run_sweep(cfg, out_dir, progress=False, log=log or (lambda *a: None), one_by_one=False, write=False)
    a, b = settings["species"]
    return contrast(rows, a, b, settings["min_throughput"])


def evaluate_window(base: dict, design: dict, settings: dict, out_dir, log=None, walkers_class=None, seed=None):
    """The window W = nu_c(a) - nu_c(b) at a design (``settings``: the resolved [design],
    species (a, b)); returns (value, se, cost, details).  A search that brackets no nu_c
    of a raises :class:`~jaxdem.studies.design.optimize.DesignFailed`.
    ``walkers_class``: as :func:`jaxdem.studies.critical.search.find`'s (tests); ``seed``:
    the search's scene.seed (its walkers' pours and insertion streams), if given."""
    import json
    from pathlib import Path

    from jaxdem.studies.critical.search import STATE, CriticalError, find
    from jaxdem.studies.design.optimize import DesignFailed

    a, b = settings["species"]
    cfg = design_config(base, design)
    cfg["critical"] = {**(cfg.get("critical") or {}), "species": a}
    if seed is not None:
        cfg.setdefault("scene", {})["seed"] = int(seed)
    try:
        res = find(cfg, out_dir, progress=False, log=log or (lambda *x: None), walkers_class=walkers_class)
    except CriticalError as e:  # R of one sign over the whole bracket: this design has no nu_c of a there
        state = Path(out_dir) / STATE
        spent = json.loads(state.read_text())["simulated_time"] if state.exists() else 0.0
        raise DesignFailed(str(e), cost=max(spent, 1e-9)) from None
    cost = float(res["simulated_time"])
    pair = (res.get("species_contrast") or {}).get(b)
    if res.get("nu_c_hz") is None or pair is None or not math.isfinite(pair["delta_nu_se_hz"]):
        raise DesignFailed(f"the critical search brackets no nu_c of {a} in critical.bracket_hz "
                           f"{res['critical']['bracket_hz']} (root estimate {res.get('root_estimate_hz')})", cost=cost)
    return float(pair["delta_nu_hz"]), float(pair["delta_nu_se_hz"]), cost, {
        "window_hz": float(pair["delta_nu_hz"]), "window_se_hz": float(pair["delta_nu_se_hz"]),
        f"nu_c_{a}_hz": float(res["nu_c_hz"]), f"nu_c_{a}_interval_hz": res["interval_hz"],
        f"nu_c_{b}_hz": float(res["nu_c_hz"]) - float(pair["delta_nu_hz"]), "converged": bool(res.get("converged"))}

"""The DEM objective of a design: the signed flow contrast of two species of a mixture.

A design (values of the ``[design]`` variables) is put into the scene file
(:func:`design_config`), which then runs once per seed, every seed its own pour, as the
points of one vmapped sweep (:func:`jaxdem.studies.sweep.command.run_sweep`).  Per seed s
the contrast is c_s = R_net,a - R_net,b (eq. 5.3 per species, per grain of the species);
the objective is their mean with the standard error of the mean over the seeds (the
calibrated error of a flow is the scatter over seeds: one run's blocks underestimate it),
and the cost the simulated time of all seeds.  ``min_throughput``: a design whose mixture
leaves at R_up + R_down below it scores its contrast less the shortfall.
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
    """Run one design (``settings``: the resolved [design]); returns (value, se, cost, details)."""
    from jaxdem.studies.sweep.command import run_sweep

    cfg = design_config(base, design)
    cfg["sweep"] = {"seed": [int(seed0) + k for k in range(settings["seeds"])]}
    rows = run_sweep(cfg, out_dir, progress=False, log=log or (lambda *a: None), one_by_one=False, write=False)
    a, b = settings["species"]
    return contrast(rows, a, b, settings["min_throughput"])

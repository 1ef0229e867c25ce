"""The science of the critical frequency, on 2 worker processes:

* nu_c(A) for A = 1, 1.5, 2, 2.5 and which collapses it: nu^2 A (peak acceleration),
  nu A (peak wall speed), or neither;
* nu_c with the modelling choices changed: contact.clamp_normal = false, channel.lid = false;
* d nu_c / dp for p = A, theta_deg, mu by the implicit function theorem (dR/dp from walkers
  held at nu_c, dR/dnu from the search), checked against nu_c recomputed at a shifted p.

Each job writes experiments/results/critical/<name>/ (critical.json, critical.png, or
slope.json) and is skipped when its result exists, so the study resumes.  Then
``python experiments/critical_study.py --report`` writes study.json and the plots.

``--wall-model`` picks ``contact.wall_model``: ``flat`` (R_eff = R, m_eff = m) writes
experiments/results/critical/, ``virtual_grain`` (the thesis's wall, the channel scenes'
default) experiments/results/critical/virtual_grain/.

    python experiments/critical_study.py [--wall-model flat|virtual_grain] [--only NAME ...] [--report]
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
WALL_MODELS = ("flat", "virtual_grain")
WALL_MODEL = "flat"  # the wall model config() sets (main's --wall-model)


def out_dir(root: Path, wall_model: str) -> Path:
    """Where a study's results go: ``root`` for flat walls, root/virtual_grain for the thesis's."""
    return root if wall_model == "flat" else root / wall_model


OUT = HERE / "results" / "critical"
BASE = HERE.parent / "configs" / "baseline.toml"

#: (name, overrides of the baseline, [critical] settings)
SEARCHES = [
    ("A2.0", {}, {"tol_hz": 0.1}),
    ("A1.5", {"channel": {"A": 1.5}}, {"tol_hz": 0.2, "bracket_hz": [5.0, 16.0]}),
    # the guard at 8 %: with virtual-grain walls (softer than flat ones) the impacts at A = 2.5
    # overlap by 5 % of a diameter (the flat-wall search never came near its 5 % guard)
    ("A2.5", {"channel": {"A": 2.5}, "guard": {"max_overlap": 0.08}}, {"tol_hz": 0.2, "bracket_hz": [3.0, 12.0]}),
    ("theta1.5", {"channel": {"theta_deg": 1.5}}, {"tol_hz": 0.2}),
    ("mu0.4", {"contact": {"mu": 0.4}}, {"tol_hz": 0.2}),
    ("A1.0", {"channel": {"A": 1.0}}, {"tol_hz": 0.2, "bracket_hz": [6.0, 20.0]}),
    ("clamp_off", {"contact": {"clamp_normal": False}}, {"tol_hz": 0.2}),
    ("lid_off", {"channel": {"lid": False}}, {"tol_hz": 0.2}),
    ("theta0.5", {"channel": {"theta_deg": 0.5}}, {"tol_hz": 0.2}),
    ("mu0.6", {"contact": {"mu": 0.6}}, {"tol_hz": 0.2}),
]
#: (param, delta, rounds) for dR/dp at the baseline's nu_c
SLOPES = [("A", 0.25, 8), ("theta_deg", 0.5, 8), ("mu", 0.1, 8)]


def config(over):
    """The baseline with ``over`` merged in: tables updated key by key (a key set to None
    is removed), arrays of tables ([[species]]) replaced."""
    cfg = tomllib.loads(BASE.read_text())
    cfg = copy.deepcopy(cfg)
    cfg.setdefault("contact", {})["wall_model"] = WALL_MODEL
    for sec, kv in over.items():
        if isinstance(kv, list):
            cfg[sec] = copy.deepcopy(kv)
            continue
        tab = cfg.setdefault(sec, {})
        for k, v in kv.items():
            if v is None:
                tab.pop(k, None)
            else:
                tab[k] = v
    return cfg


def run_search(name, over, crit, out=None, samples_from=None):
    """One search into out/name (skipped when its result is there and converged; an
    unconverged one carries on from its samples).  ``samples_from``: another search's
    critical.json to start from (its samples are reused)."""
    from jaxdem.studies.critical import find

    d = (OUT if out is None else out) / name
    cfg = config(over)
    cfg["critical"] = {**cfg.get("critical", {}), **crit}
    prior = None
    if (d / "critical.json").exists() and json.loads((d / "critical.json").read_text())["status"] != "interrupted":
        from jaxdem.studies.critical.search import reanalyse

        old = json.loads((d / "critical.json").read_text())
        a = reanalyse(old) if old.get("region_hz") else None
        if a is None or (a["bounded"] and a["halfwidth"] <= cfg["critical"]["tol_hz"]):
            return
        # run with the line only before the curvature check: carry on from its samples
        prior = d / "critical.prior.json"
        prior.write_text((d / "critical.json").read_text())
    if prior is None and samples_from is not None and Path(samples_from).exists():
        prior = Path(samples_from)
    resume = prior is None and (d / "critical_state.json").exists()
    res = find(cfg, d, resume=resume, progress=False, log=lambda m: print(f"[{name}] {m}", flush=True),
               mode="workers", workers=2, samples_from=prior)
    print(f"[{name}] nu_c = {res['nu_c_hz']} {res['interval_hz']} ({res['status']}), "
          f"simulated {res['simulated_time']:.0f}, wall {res['wall_time_s']:.0f} s", flush=True)


def run_slope(param, delta, rounds):
    from jaxdem.studies.critical.sensitivity import slope

    d = OUT / f"slope_{param}"
    if (d / "slope.json").exists():
        return
    base = json.loads((OUT / "A2.0" / "critical.json").read_text())
    cfg = config({})
    cfg0 = config({})
    at = {"frequency_hz": base["nu_c_hz"], param: {"A": cfg0["channel"]["A"], "theta_deg": cfg0["channel"]["theta_deg"],
                                                   "mu": 0.5}[param]}
    res = slope(cfg, param, at, delta, rounds, mode="workers", workers=2, log=lambda m: None)
    d.mkdir(parents=True, exist_ok=True)
    (d / "slope.json").write_text(json.dumps(res, indent=1, default=float))
    print(f"[slope {param}] dR/dp = {res['slope']:.4g} +- {res['se']:.2g}, simulated {res['simulated_time']:.0f}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--report", action="store_true")
    ap.add_argument("--wall-model", choices=WALL_MODELS, default="flat")
    a = ap.parse_args(argv)
    global WALL_MODEL, OUT
    WALL_MODEL, OUT = a.wall_model, out_dir(HERE / "results" / "critical", a.wall_model)
    if a.report:
        from critical_report import report  # noqa: PLC0415

        report(OUT)
        return 0
    jobs = [("search", s) for s in SEARCHES[:3]] + [("slope", s) for s in SLOPES] + [("search", s) for s in SEARCHES[3:]]
    if a.only:  # in the order given
        names = {(j[0] if k == "search" else f"slope_{j[0]}"): (k, j) for k, j in jobs}
        jobs = [names[n] for n in a.only]
    for kind, job in jobs:
        name = job[0] if kind == "search" else f"slope_{job[0]}"
        if a.only and name not in a.only:
            continue
        run_search(*job) if kind == "search" else run_slope(*job)
    return 0


if __name__ == "__main__":
    __import__("jaxdem").setup_jax()  # float64 and jaxdem's XLA:CPU flag, before the first jax computation
    sys.path.insert(0, str(HERE))
    sys.exit(main())

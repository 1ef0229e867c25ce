"""Per-species critical frequencies (the thesis's future work, Sec. 6.2, items
1-3 and 5), on 2 worker processes, each a ``jaxdem critical`` search of the baseline
micro-sorter (configs/baseline.toml) with [[species]]:

* the binary mixture ("wheat" d = 1, density 1, mass 1; "chaff" d = 0.8, density 0.5,
  mass 0.256; 50/50 by number, N = 250, dt = 4e-4): nu_c of each species in the mixture
  (critical.species; the second search starts from the first one's samples, which hold
  both species' R̂);
* one species at a time, the rest of the baseline kept (the base area fraction eta =
  0.542 of N = 250 unit grains held as the diameter changes):
  - diameter d = 0.7 and 1.4 (N = 510 and 127),
  - density 0.25 and 4 (the contact stiffness kept: heavier grains are softer),
  - grain-grain friction mu = 0.2 and 0.8 (grain-wall kept at 0.5),
  - grain-wall friction mu_wall = 0.2 and 0.8 (grain-grain kept at 0.5).

The baseline itself (d = 1, density 1, mu = mu_wall = 0.5: nu_c = 8.08 [7.98, 8.18] Hz)
is experiments/results/critical/A2.0.  Each job writes
experiments/results/species/<name>/critical.json and is skipped when done, so the study
resumes; ``--report`` writes study.json and nu_c_of_species.png.

``--wall-model virtual_grain`` runs them with the thesis's walls into
experiments/results/species/virtual_grain/ (the baseline from
experiments/results/critical/virtual_grain/A2.0); ``flat``, the default, is the folder above.

    python experiments/species_study.py [--wall-model flat|virtual_grain] [--only NAME ...] [--report]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "species"
CRIT = HERE / "results" / "critical"  # the baseline's nu_c
WALL_MODEL = "flat"  # main's --wall-model
ETA = 0.5424041160987494  # the baseline's base area fraction (N = 250 unit grains)
WHEAT = {"name": "wheat", "fraction": 0.5, "diameter": 1.0, "density": 1.0}
CHAFF = {"name": "chaff", "fraction": 0.5, "diameter": 0.8, "density": 0.5}
#: the mixture's scene: dt 4e-4 keeps >= 20 steps in the chaff-chaff contact (26 at dt = 4e-4)
MIX = {"species": [WHEAT, CHAFF], "scene": {"dt": 4e-4}}
TOL = 0.25  # the mixture's searches
TOL_ONE = 0.3  # one species at a time (in the order of SEARCHES, the most telling first)


def one(**kw):
    """One species (the rest of the baseline) at the baseline's area fraction."""
    return {"species": [{"name": "grain", "fraction": 1.0, **kw}], "channel": {"N": None, "eta": ETA}}


#: (name, overrides of the baseline, [critical] settings, start from the samples of)
SEARCHES = [
    ("mix_wheat", MIX, {"tol_hz": TOL, "species": "wheat"}, None),
    ("mix_chaff", MIX, {"tol_hz": TOL, "species": "chaff"}, "mix_wheat"),
    ("d0.7", one(diameter=0.7), {"tol_hz": TOL_ONE}, None),
    ("d1.4", one(diameter=1.4), {"tol_hz": TOL_ONE}, None),
    ("rho4", one(density=4.0), {"tol_hz": TOL_ONE}, None),
    ("mu0.2", one(mu=0.2, mu_wall=0.5), {"tol_hz": TOL_ONE}, None),
    ("muw0.2", one(mu=0.5, mu_wall=0.2), {"tol_hz": TOL_ONE}, None),
    ("mu0.8", one(mu=0.8, mu_wall=0.5), {"tol_hz": TOL_ONE}, None),
    ("muw0.8", one(mu=0.5, mu_wall=0.8), {"tol_hz": TOL_ONE}, None),
    ("rho0.25", one(density=0.25), {"tol_hz": TOL_ONE}, None),
]
#: what each monodisperse search varies, and its value at the baseline
STUDIES = {"diameter": (["d0.7", "d1.4"], [0.7, 1.4], 1.0), "density": (["rho0.25", "rho4"], [0.25, 4.0], 1.0),
           "mu (grain-grain)": (["mu0.2", "mu0.8"], [0.2, 0.8], 0.5),
           "mu_wall (grain-wall)": (["muw0.2", "muw0.8"], [0.2, 0.8], 0.5)}


def run(name, over, crit, start_from):
    import critical_study  # noqa: PLC0415
    from critical_study import run_search  # noqa: PLC0415

    critical_study.WALL_MODEL = WALL_MODEL

    src = OUT / start_from / "critical.json" if start_from else None
    run_search(name, over, crit, out=OUT, samples_from=src)


def report():
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def get(d):
        p = d / "critical.json"
        if not p.exists():
            return None
        r = json.loads(p.read_text())
        return {"nu_c_hz": r.get("nu_c_hz"), "interval_hz": r.get("interval_hz"), "status": r["status"],
                "simulated_time": r.get("simulated_time"), "wall_time_s": r.get("wall_time_s"), "model": r.get("model")}

    base = get(CRIT / "A2.0")
    res = {"baseline": base, "searches": {n: get(OUT / n) for n, *_ in SEARCHES}}
    # the paired contrast of the mixture's two searches (jaxdem.studies.critical.outputs.species_contrast)
    from jaxdem.studies.critical.outputs import species_contrast
    from jaxdem.studies.critical.search import reanalyse

    res["contrast"] = {}
    for n in ("mix_wheat", "mix_chaff"):
        p = OUT / n / "critical.json"
        if p.exists():
            r = json.loads(p.read_text())
            an = reanalyse(r)
            res["contrast"][n] = species_contrast(r["samples"], r["critical"], an, an["fit"])
    (OUT / "study.json").write_text(json.dumps(res, indent=1, default=float))
    fig, axes = plt.subplots(1, 5, figsize=(16, 3.6), sharey=True)
    ax = axes[0]
    for j, n in enumerate(("mix_wheat", "mix_chaff")):
        r = res["searches"][n]
        if r and r["nu_c_hz"] is not None:
            lo, hi = r["interval_hz"]
            ax.errorbar([j], [r["nu_c_hz"]], yerr=[[r["nu_c_hz"] - lo], [hi - r["nu_c_hz"]]], fmt="o", capsize=4)
    ax.set_xticks([0, 1], ["wheat\n(d 1, rho 1)", "chaff\n(d 0.8, rho 0.5)"])
    ax.set_title("in the 50/50 mixture", fontsize=9)
    ax.set_ylabel("nu_c (Hz), 95 % interval")
    for ax, (what, (names, xs, x0)) in zip(axes[1:], STUDIES.items()):
        pts = [(x0, base)] + [(x, res["searches"][n]) for n, x in zip(names, xs)]
        pts = sorted([(x, r) for x, r in pts if r and r["nu_c_hz"] is not None], key=lambda p: p[0])
        x = [p[0] for p in pts]
        y = [p[1]["nu_c_hz"] for p in pts]
        err = [[p[1]["nu_c_hz"] - p[1]["interval_hz"][0] for p in pts], [p[1]["interval_hz"][1] - p[1]["nu_c_hz"] for p in pts]]
        ax.errorbar(x, y, yerr=err, fmt="o-", capsize=4)
        if what == "diameter":  # the A/d scaling of nu_c(A): nu_c ~ sqrt(d) at fixed A
            xx = [min(x), max(x)] if x else [0.7, 1.4]
            ax.plot(xx, [base["nu_c_hz"] * math.sqrt(v) for v in xx], ":", color="0.5", label="8.08 sqrt(d)")
            ax.legend(fontsize=7)
        if what == "density":
            ax.set_xscale("log")
        ax.set_xlabel(what)
        ax.set_title("one species", fontsize=9)
    fig.tight_layout()
    fig.savefig(OUT / "nu_c_of_species.png", dpi=120)
    print(json.dumps(res, indent=1, default=float))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--report", action="store_true")
    ap.add_argument("--wall-model", choices=("flat", "virtual_grain"), default="flat")
    a = ap.parse_args(argv)
    global WALL_MODEL, OUT, CRIT
    WALL_MODEL = a.wall_model
    if WALL_MODEL != "flat":
        OUT, CRIT = OUT / WALL_MODEL, CRIT / WALL_MODEL
    if a.report:
        report()
        return 0
    jobs = {s[0]: s for s in SEARCHES}
    for name in a.only or list(jobs):
        try:
            run(*jobs[name])
        except Exception as e:  # a failed search (no sign change in the bracket...) is reported, the rest run
            print(f"[{name}] failed: {type(e).__name__}: {e}", flush=True)
    return 0


if __name__ == "__main__":
    __import__("jaxdem").setup_jax()  # float64 and jaxdem's XLA:CPU flag, before the first jax computation
    sys.path.insert(0, str(HERE))
    sys.exit(main())

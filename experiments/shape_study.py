"""How much grain shape moves the critical frequency: ``jaxdem critical`` searches of the
baseline micro-sorter (configs/baseline.toml, the thesis's walls: contact.wall_model =
"virtual_grain") with one species of rigid clumps of the unit grain's volume and mass:

* ``aspect1.5``, ``aspect2``: elongated grains, 3 spheres on a line (``aspect`` = length /
  width), N = 250 as for the sphere; ``aspect1.5_low`` carries aspect 1.5's search on in
  [1.5, 4] Hz from its samples, ``aspect1.5_narrow`` searches [3, 3.7] Hz afresh and
  ``aspect1.5_grid`` runs a grid of 7 fixed walkers over [3.1, 3.5] Hz;
* the sphere itself is experiments/results/critical/virtual_grain/A2.0;
* ``mix_wheat``, ``mix_chaff``: the binary mixture of experiments/species_study.py
  (50/50, N = 250, dt = 4e-4, guard.max_overlap = 0.08) with elongated heavy grains and flat light ones: "wheat"
  (aspect 2, d = 1, density 1) and "chaff" (a disc of spheres, flat = 2, d = 0.8,
  density 0.5); nu_c of each species (critical.species; chaff's search starts from
  wheat's samples, which hold both species' R); ``mix_wheat_narrow``,
  ``mix_chaff_narrow``: the same in [3.4, 5] Hz, where the [2, 12] Hz samples put the sign
  change; ``mix_wheat_grid`` a grid of 7 fixed walkers over [3.4, 4.4] Hz, carried on for more
  windows by ``mix_chaff_grid`` and ``mix_grid_more`` (each window measures both species;
  the report gives each grid's crossing, jaxdem.studies.critical.crossing).

Each job writes experiments/results/shape/<name>/critical.json and is skipped when done,
so the study resumes; ``--report`` writes study.json (nu_c with its interval against the
sphere's, and the shift with its interval from the two independent intervals).

    python experiments/shape_study.py [--only NAME ...] [--tol HZ] [--max-time T] [--report]
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "shape"
SPHERE = HERE / "results" / "critical" / "virtual_grain" / "A2.0" / "critical.json"
# the sphere's bracket, [4, 12] Hz, holds no sign change of R for the aspect-2 grain (R > 0 from 4 Hz
# up): the clumps are searched in [2, 10] Hz
BRACKET = [2.0, 10.0]
WHEAT = {"name": "wheat", "fraction": 0.5, "diameter": 1.0, "density": 1.0, "aspect": 2.0}
CHAFF = {"name": "chaff", "fraction": 0.5, "diameter": 0.8, "density": 0.5, "flat": 2.0}
# the guard at 0.08: at the default 0.05 a chaff disc's component sphere (d 0.49) passed it
# in a walker's ordinary impacts (0.0505 of its diameter at t = 58)
MIX = {"species": [WHEAT, CHAFF], "scene": {"dt": 4e-4}, "guard": {"max_overlap": 0.08}}
#: (name, overrides of the baseline, [critical] settings, start from the samples of)
SEARCHES = [(f"aspect{a:g}", {"species": [{"name": "grain", "aspect": a}]}, {}, None) for a in (2.0, 1.5)] + [
    # aspect 1.5's sign change lies between its samples at 2 and 3.3 Hz: carried on in a bracket
    # that reaches below 2 Hz (one drive period there is 28 to 37 time units), from its samples
    ("aspect1.5_low", {"species": [{"name": "grain", "aspect": 1.5}]}, {"bracket_hz": [1.5, 4.0], "max_time": 3600.0},
     "aspect1.5"),
    # both fits put the root in the flat stretch below the sign change: searched again, fresh,
    # in the bracket around where the windows change sign (3.28-3.34 Hz)
    ("aspect1.5_narrow", {"species": [{"name": "grain", "aspect": 1.5}]}, {"bracket_hz": [3.0, 3.7], "max_time": 1500.0},
     None),
    # the adaptive walkers sat at that bracket's ends: a grid of walkers that stay put across the jump
    ("aspect1.5_grid", {"species": [{"name": "grain", "aspect": 1.5}]},
     {"bracket_hz": [3.1, 3.5], "strategy": "grid", "grid_points": 7, "max_time": 2400.0, "tol_hz": 0.05}, None),
    ("mix_wheat", MIX, {"species": "wheat", "bracket_hz": [2.0, 12.0]}, None),
    ("mix_chaff", MIX, {"species": "chaff", "bracket_hz": [2.0, 12.0]}, "mix_wheat"),
    # in [2, 12] Hz both species' R is flat and negative up to 3.9 Hz and rises steeply past
    # 4.3 Hz: the searches' straight line put the root near 2.6 Hz, between negative samples.
    # Searched again, fresh, in the bracket that holds the sign change
    ("mix_wheat_narrow", MIX, {"species": "wheat", "bracket_hz": [3.4, 5.0], "max_time": 900.0}, None),
    ("mix_chaff_narrow", MIX, {"species": "chaff", "bracket_hz": [3.4, 5.0], "max_time": 1200.0}, "mix_wheat_narrow"),
    # the adaptive walkers do not spread across a jump: a grid of fixed walkers over it, as for aspect 1.5
    ("mix_wheat_grid", MIX, {"species": "wheat", "bracket_hz": [3.4, 4.4], "strategy": "grid", "grid_points": 7,
                             "max_time": 3000.0, "tol_hz": 0.05}, None),
    ("mix_chaff_grid", MIX, {"species": "chaff", "bracket_hz": [3.4, 4.4], "strategy": "grid", "grid_points": 7,
                             "max_time": 4500.0, "tol_hz": 0.05}, "mix_wheat_grid"),
    # both species' R̂ in every window: more windows of the same grid, for the window between them
    ("mix_grid_more", MIX, {"species": "chaff", "bracket_hz": [3.4, 4.4], "strategy": "grid", "grid_points": 7,
                            "max_time": 6600.0, "tol_hz": 0.05}, "mix_chaff_grid")]


def _shape(over, crit):
    """The searched species' aspect (1 for a sphere) and flat (None unless a disc)."""
    sp = over["species"]
    s = next((x for x in sp if x["name"] == crit.get("species")), sp[0])
    return s.get("aspect", 1.0), s.get("flat")


def run(name, over, crit, start_from, tol, max_time):
    """One search; where R has one sign over the whole bracket (no nu_c in it), the scan's
    R at each frequency goes to <name>/no_sign_change.json instead of a critical.json."""
    import critical_study  # noqa: PLC0415

    from jaxdem.studies.critical.search import CriticalError

    if (OUT / name / "no_sign_change.json").exists():
        return
    critical_study.WALL_MODEL = "virtual_grain"
    src = OUT / start_from / "critical.json" if start_from else None
    crit = {"tol_hz": tol, "max_time": max_time, "bracket_hz": BRACKET, **crit}
    try:
        critical_study.run_search(name, over, crit, out=OUT, samples_from=src)
    except CriticalError as e:
        if "does not change sign" not in str(e):
            raise
        scan = [{"frequency_hz": float(f), "rhat": float(r)} for r, f in re.findall(r"([-+0-9.e]+) at ([0-9.]+) Hz", str(e))]
        (OUT / name / "no_sign_change.json").write_text(json.dumps({"message": str(e), "bracket_hz": crit["bracket_hz"],
                                                                    "scan": scan}, indent=1))
        print(f"[{name}] {e}", flush=True)


def report():
    from jaxdem.studies.critical.crossing import crossing
    from jaxdem.studies.critical.outputs import sign_check

    rows = []
    s = json.loads(SPHERE.read_text())
    sph = {"name": "sphere", "aspect": 1.0, "nu_c_hz": s["nu_c_hz"], "interval_hz": s["interval_hz"],
           "status": s["status"], "simulated_time": s["simulated_time"], "wall_time_s": s["wall_time_s"]}
    rows.append(sph)
    half = lambda r: 0.5 * (r["interval_hz"][1] - r["interval_hz"][0])  # noqa: E731
    for name, over, crit, _ in SEARCHES:
        f = OUT / name / "critical.json"
        aspect, flat = _shape(over, crit)
        if (OUT / name / "no_sign_change.json").exists():
            d = json.loads((OUT / name / "no_sign_change.json").read_text())
            rows.append({"name": name, "aspect": aspect, "flat": flat, "nu_c_hz": None,
                         "status": "no sign change of R in the bracket", "bracket_hz": d["bracket_hz"], "scan": d["scan"]})
            continue
        if not f.exists():
            continue
        d = json.loads(f.read_text())
        r = {"name": name, "aspect": aspect, "flat": flat, "nu_c_hz": d["nu_c_hz"], "interval_hz": d["interval_hz"],
             "status": d["status"], "simulated_time": d["simulated_time"], "wall_time_s": d["wall_time_s"]}
        # where the windows change sign, against the fitted interval (the searches of
        # earlier versions did not record it)
        r["sign_check"] = sign_check(d["samples"], d["critical"], d["interval_hz"])
        if d["critical"].get("strategy") == "grid":  # the model-free zero (jaxdem.studies.critical.crossing)
            r["crossing"] = crossing(d["samples"], d["critical"], level=d["critical"]["level"])
        if d["nu_c_hz"] is not None and d["interval_hz"] and None not in d["interval_hz"]:
            r["shift_hz"] = d["nu_c_hz"] - sph["nu_c_hz"]
            r["shift_halfwidth_hz"] = math.hypot(half(r), half(sph))  # independent intervals, in quadrature
        rows.append(r)
    out = {"rows": rows, "note": "95 % intervals (Fieller); the shift's half-width adds the two in quadrature; "
           "modelling: the thesis's walls (virtual_grain), clamp on, lid on, the baseline chamber"}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "study.json").write_text(json.dumps(out, indent=1))
    for r in rows:
        print(r)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--tol", type=float, default=0.3)
    ap.add_argument("--max-time", type=float, default=2400.0)
    ap.add_argument("--report", action="store_true")
    a = ap.parse_args(argv)
    if a.report:
        return report()
    sys.path.insert(0, str(HERE))
    __import__("jaxdem").setup_jax()  # float64 and jaxdem's XLA:CPU flag, before the first jax computation
    for name, over, crit, start_from in SEARCHES:
        if a.only and name not in a.only:
            continue
        run(name, over, crit, start_from, a.tol, a.max_time)
    report()


if __name__ == "__main__":
    main()

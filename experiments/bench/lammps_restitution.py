"""Accuracy per cost against LAMMPS: the restitution error of the production law
in LAMMPS and in jaxdem against steps per contact, and the wall time each needs for a
given error at its own per-step cost on the production job.

    python experiments/bench/lammps_restitution.py
    python experiments/bench/lammps_restitution.py --quick     # smoke: 10 and 20 steps per contact

Scene (both codes): 5 head-on pairs of unit grains (d = m = 1), relative speed 1, no
gravity, Hertz K = 1e5 for the pair (LAMMPS ``hertz 2e5``), dashpot gamma_n = 15
(``damping mass_velocity``), total normal force clamped at >= 0 (``limit_damping``); pair
k first touches PHASES[k] of a step into the third step.  Error: the worst |e - e_RK4|
over the 5 phases, e_RK4 from jaxdem.verify.analytic.restitution_hertz_dashpot (the same
reference as work_precision.py's ``e_hertz_dashpot``).  jaxdem's errors are read from
out/work_precision.json (float64, cell list; onsets "touch" and "step"; without it
only LAMMPS's are measured); LAMMPS runs here (lammps.pairs_deck), one process, at
10 .. 6400 steps per contact.

Cost: steps per contact x microseconds per step of each code on the production job
(side_by_side.json next to this script: jaxdem's steady rate, LAMMPS's loop time,
N = 250, one core each), interpolated log-log in the steps per contact to each target error.  The ratio
is LAMMPS's wall time over jaxdem's for the same restitution error (> 1: jaxdem is
cheaper).  Writes out/lammps_restitution.json and, unless --quick, a copy next to this
script.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import harness  # noqa: E402
import lammps  # noqa: E402

PHASES = (0.1, 0.3, 0.5, 0.7, 0.9)
SPCS = (10, 20, 50, 100, 200, 400, 800, 1600, 3200, 6400)
TARGETS = (1e-3, 3e-4, 1e-4, 3e-5)


def lammps_e(lmp, spc, tc, d: Path):
    """LAMMPS's restitution coefficient of each pair at t_c/dt = ``spc``."""
    dt = tc / spc
    deck = lammps.pairs_deck(d, PHASES, dt, int(1.6 * spc) + 10)
    lammps.run(lmp, deck, timeout=300)
    vx = lammps.read_dump_vx(d / "final.dump")
    return [vx[2 * k + 2] - vx[2 * k + 1] for k in range(len(PHASES))]  # e = (v_2 - v_1)/v0 after, v0 = 1


def spc_for(err_by_spc, target):
    """Steps per contact at which the error falls to ``target`` (log-log interpolation of
    the measured points; None if it never does within them)."""
    s = sorted(err_by_spc.items())
    for (s0, e0), (s1, e1) in zip(s[:-1], s[1:]):
        if e0 >= target >= e1 and e0 > 0 and e1 > 0:
            f = math.log(e0 / target) / math.log(e0 / e1)
            return math.exp(math.log(s0) + f * math.log(s1 / s0))
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: 10 and 20 steps per contact, nothing copied")
    ap.add_argument("--out", default=str(HERE / "out"))
    a = ap.parse_args()
    from jaxdem.verify import analytic as an

    lmp = lammps.find()
    if lmp is None:
        print(lammps.MISSING)
        return
    out = Path(a.out)
    tc = float(an.hertz_contact_duration(0.5, 1e5, 1.0))
    e_ref = float(an.restitution_hertz_dashpot(1.0, 0.5, 1e5, 15.0, True).e)
    lam = {}
    for spc in SPCS[:2] if a.quick else SPCS:
        es = lammps_e(lmp, spc, tc, out / "lammps_restitution" / f"spc{spc}")
        lam[spc] = float(np.max(np.abs(np.array(es) - e_ref)))
        print(f"LAMMPS t_c/dt = {spc:4d}: max |e - e_RK4| = {lam[spc]:.3e}")
    wp_path = out / "work_precision.json"
    wp = json.loads(wp_path.read_text()) if wp_path.exists() else {"validation": []}
    jx = {on: {r["steps_per_contact"]: r["error"] for r in wp["validation"]
               if r["quantity"] == "e_hertz_dashpot" and r["dtype"] == "float64" and r["neighbor"] == "cell"
               and r.get("onset") == on} for on in ("touch", "step")}
    sbs = json.loads((HERE / "side_by_side.json").read_text())["summary"]["production"]
    us_j = 250 * 1e6 / sbs["jaxdem_steady"]
    us_l = 250 * 1e6 / sbs["lammps_loop"]
    rows = []
    for tgt in TARGETS:
        sl, sj = spc_for(lam, tgt), spc_for(jx["touch"], tgt)
        row = dict(target=tgt, lammps_steps_per_contact=sl, jaxdem_steps_per_contact=sj,
                   lammps_us=None if sl is None else sl * us_l, jaxdem_us=None if sj is None else sj * us_j)
        row["ratio_lammps_over_jaxdem"] = (row["lammps_us"] / row["jaxdem_us"]) if sl and sj else None
        rows.append(row)
        f = lambda x: "n/a" if x is None else f"{x:.0f}"  # noqa: E731
        print(f"error {tgt:.0e}: LAMMPS {f(sl)} steps/contact x {us_l:.1f} us = {f(row['lammps_us'])} us; "
              f"jaxdem {f(sj)} x {us_j:.1f} us = {f(row['jaxdem_us'])} us; ratio "
              f"{'n/a' if row['ratio_lammps_over_jaxdem'] is None else round(row['ratio_lammps_over_jaxdem'], 2)}")
    rec = dict(t_c=tc, e_ref=e_ref, phases=PHASES, lammps_error=lam, jaxdem_error=jx, us_per_step_production=dict(
        jaxdem=us_j, lammps=us_l), equal_error=rows, lammps=lmp)
    harness.write_json(out / "lammps_restitution.json", rec, copy_to=None if a.quick else HERE / "lammps_restitution.json")
    print(f"wrote {out / 'lammps_restitution.json'}" + ("" if a.quick else " (copied next to this script)"))


if __name__ == "__main__":
    main()

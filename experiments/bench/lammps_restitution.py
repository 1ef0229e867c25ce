"""Accuracy per cost against LAMMPS (issue 16): the restitution error of the production law
in LAMMPS and in jaxdem against steps per contact, and the wall time each needs for a
given error at its own per-step cost on the production job.

    python experiments/bench/lammps_restitution.py

Scene (both codes): 5 head-on pairs of unit grains (d = m = 1), relative speed 1, no
gravity, Hertz K = 1e5 for the pair (LAMMPS ``hertz 2e5``), dashpot gamma_n = 15
(``damping mass_velocity``), total normal force clamped at >= 0 (``limit_damping``); pair
k first touches PHASES[k] of a step into the third step.  Error: the worst |e - e_RK4|
over the 5 phases, e_RK4 from jaxdem.verify.analytic.restitution_hertz_dashpot (the same
reference as work_precision.py's ``e_hertz_dashpot``).  jaxdem's errors are read from
out/work_precision.json (float64, cell list; onsets "touch" and "step"); LAMMPS runs
here, one process, at 10 .. 6400 steps per contact.

Cost: steps per contact x microseconds per step of each code on the production job
(out/side_by_side.json: jaxdem's steady rate, LAMMPS's loop time, N = 250, one core
each), interpolated log-log in the steps per contact to each target error.  The ratio
is LAMMPS's wall time over jaxdem's for the same restitution error (> 1: jaxdem is
cheaper).  Writes out/lammps_restitution.json.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import lammps_compare as lc  # noqa: E402

PHASES = (0.1, 0.3, 0.5, 0.7, 0.9)
SPCS = (10, 20, 50, 100, 200, 400, 800, 1600, 3200, 6400)
R = 0.5
MODEL = "hertz 2e5 15.0 damping mass_velocity tangential linear_nohistory 1.0 0.5 limit_damping"
TARGETS = (1e-3, 3e-4, 1e-4, 3e-5)


def lammps_e(lmp, env, spc, tc, d: Path):
    dt = tc / spc
    n = int(1.6 * spc) + 10
    P = len(PHASES)
    lines = ["LAMMPS data: head-on pairs", "", f"{2 * P} atoms", "1 atom types", "",
             "-4 4 xlo xhi", f"-3 {3 * P} ylo yhi", "-3 3 zlo zhi", "", "Atoms # sphere", ""]
    vel = ["", "Velocities", ""]
    rho = 6.0 / math.pi
    for k, ph in enumerate(PHASES):
        x = R + 0.5 * (2.0 + ph) * dt
        lines.append(f"{2 * k + 1} 1 1.0 {rho:.17g} {-x:.17g} {3.0 * k} 0.0")
        lines.append(f"{2 * k + 2} 1 1.0 {rho:.17g} {x:.17g} {3.0 * k} 0.0")
        vel.append(f"{2 * k + 1} 0.5 0 0 0 0 0")
        vel.append(f"{2 * k + 2} -0.5 0 0 0 0 0")
    d.mkdir(parents=True, exist_ok=True)
    (d / "pairs.data").write_text("\n".join(lines + vel) + "\n")
    (d / "in.pairs").write_text(f"""units lj
atom_style sphere
boundary f f f
newton off
comm_modify vel yes
read_data pairs.data
neighbor 0.3 bin
neigh_modify every 1 delay 0 check yes
pair_style granular
pair_coeff * * {MODEL}
timestep {dt:.17g}
fix integ all nve/sphere
run {n}
write_dump all custom final.dump id vx modify format float %.17g sort id
""")
    p = subprocess.run([lc.find_lammps() if lmp is None else lmp, "-in", "in.pairs", "-log", "log.lammps", "-nocite"],
                       cwd=d, env=env, capture_output=True, text=True, timeout=300)
    if p.returncode:
        raise RuntimeError(p.stdout[-2000:] + p.stderr[-2000:])
    rows = [ln.split() for ln in (d / "final.dump").read_text().splitlines()[9:] if ln.strip()]
    vx = {int(a): float(b) for a, b in rows}
    return [vx[2 * k + 2] - vx[2 * k + 1] for k in range(P)]  # e = (v_2 - v_1)/v0 after, v0 = 1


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
    from jaxdem.verify import analytic as an

    lmp = lc.find_lammps()
    if lmp is None:
        print("no LAMMPS: pip install 'lammps[mpi]' into /tmp/lmpvenv (see lammps_compare.py)")
        return
    env = lc.lammps_env(lmp)
    out = HERE / "out"
    tc = float(an.hertz_contact_duration(0.5, 1e5, 1.0))
    e_ref = float(an.restitution_hertz_dashpot(1.0, 0.5, 1e5, 15.0, True).e)
    lam = {}
    for spc in SPCS:
        es = lammps_e(lmp, env, spc, tc, out / "lammps_restitution" / f"spc{spc}")
        lam[spc] = float(np.max(np.abs(np.array(es) - e_ref)))
        print(f"LAMMPS t_c/dt = {spc:4d}: max |e - e_RK4| = {lam[spc]:.3e}")
    wp = json.loads((out / "work_precision.json").read_text())
    jx = {on: {r["steps_per_contact"]: r["error"] for r in wp["validation"]
               if r["quantity"] == "e_hertz_dashpot" and r["dtype"] == "float64" and r["neighbor"] == "cell"
               and r.get("onset") == on} for on in ("touch", "step")}
    sbs = json.loads((out / "side_by_side.json").read_text())["summary"]["production"]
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
    (out / "lammps_restitution.json").write_text(json.dumps(rec, indent=2))
    (HERE / "lammps_restitution.json").write_text(json.dumps(rec, indent=2))
    print(f"wrote {out / 'lammps_restitution.json'} (copied next to this script)")


if __name__ == "__main__":
    main()

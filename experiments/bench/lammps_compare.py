"""Wall time per step: jaxdem against LAMMPS on the closed N = 250 micro-sorter chamber.

    python experiments/bench/lammps_compare.py                 # 20 000 steps, 2 repeats
    python experiments/bench/lammps_compare.py --quick         # smoke: 400 steps, 1 repeat

The scene (scenes.chamber, lammps.closed_deck), identical in both codes: N = 250 unit
grains from jaxdem's cached pour, at rest; the contact law of lammps.MODEL; base z = 0,
lid z = 6, ends x = 0 and x = H, the two slanted side walls; gravity along the 1 deg
incline; vibration A = 2 at 5 Hz along y, solved in the chamber's frame in both codes
(static walls plus the pseudo-force m A w^2 sin(w t)); dt = 5e-4, skin 0.3.

Timing: LAMMPS on one core (``Loop time``, set-up excluded); jaxdem in a subprocess
(harness.simulate_timed: checked chunks, the median chunk after the first), pinned to
one core, unpinned, and as one independent run pinned to each core at once (the
machine's throughput when the points of a sweep are split over the cores).  The runs
are interleaved (jaxdem 1 core, LAMMPS, jaxdem all cores, one per core) and the ratio is
taken from the best of each.  Both print the translational kinetic energy per grain at
the end as a sanity check.  Writes out/lammps_compare.json (decks in out/lammps/).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PIN_CORE = int(os.environ.get("JAXDEM_PIN_CORE", "0"))  # the core the one-core jaxdem run is pinned to
sys.path.insert(0, str(HERE))

import harness  # noqa: E402
import lammps  # noqa: E402
import scenes  # noqa: E402


def ke_per_grain(s):
    act = np.asarray(s.active)
    return float(0.5 * np.sum(np.asarray(s.mass)[act, None] * np.asarray(s.vel)[act] ** 2) / act.sum())


def jaxdem_child(steps, chunk, extra):
    """Run in a subprocess (so that it can be pinned): prints JAXDEM_RESULT {json}."""
    spec, p, st, _, _ = scenes.chamber(extra=extra)
    s, _, r = harness.simulate_timed(spec, p, st, steps, chunk, extra_capacity=extra)
    r.update(ke_trans_per_grain_end=ke_per_grain(s), affinity=sorted(os.sched_getaffinity(0)))
    print("JAXDEM_RESULT " + json.dumps(r, default=float), flush=True)


def child_cmd(steps, chunk, extra, core=None):
    cmd = [sys.executable, __file__, "--child", "--steps", str(steps), "--chunk", str(chunk), "--extra", str(extra)]
    return cmd if core is None else ["taskset", "-c", str(core)] + cmd


def child_result(stdout, stderr):
    m = re.search(r"JAXDEM_RESULT (.*)", stdout)
    if not m:
        raise RuntimeError(f"jaxdem child failed:\n{stdout[-2000:]}\n{stderr[-3000:]}")
    return json.loads(m.group(1))


def run_jaxdem(steps, chunk, extra, core=None):
    p = subprocess.run(child_cmd(steps, chunk, extra, core), capture_output=True, text=True, timeout=1800)
    return child_result(p.stdout, p.stderr)


def run_jaxdem_per_core(steps, chunk, extra):
    """One independent run pinned to each core, all at once; None with one core."""
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) < 2 or not shutil.which("taskset"):
        return None
    procs = [subprocess.Popen(child_cmd(steps, chunk, extra, c), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for c in cores]
    outs = [child_result(*p.communicate(timeout=1800)) for p in procs]
    return dict(runs=outs, cores=len(cores), particle_steps_per_s=sum(o["particle_steps_per_s"] for o in outs))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--chunk", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="smoke run: 400 steps in chunks of 100, 1 repeat")
    ap.add_argument("--extra", type=int, default=0,
                    help="jaxdem list slack (run.simulate's extra_capacity); 0, the default, is what a run gets")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=str(HERE / "out"))
    a = ap.parse_args()
    if a.quick:
        a.steps, a.chunk, a.repeats = 400, 100, 1
    if a.child:
        return jaxdem_child(a.steps, a.chunk, a.extra)
    lmp = lammps.find()
    if lmp is None:
        print(lammps.MISSING)
        return 0
    out = Path(a.out)
    _, _, _, pos, geo = scenes.chamber()
    deck = lammps.closed_deck(out / "lammps", pos, geo, a.steps)
    pin = PIN_CORE if shutil.which("taskset") else None
    print(f"LAMMPS: {lmp}; deck {deck}; {a.steps} steps of dt = {lammps.DT}", flush=True)
    res = {"steps": a.steps, "dt": lammps.DT, "geometry": geo, "jaxdem_extra_capacity": a.extra, "lammps_bin": lmp,
           "lammps": [], "jaxdem_1core": [], "jaxdem_all": [], "jaxdem_one_run_per_core": []}
    for k in range(a.repeats):
        j1 = run_jaxdem(a.steps, a.chunk, a.extra, pin)
        res["jaxdem_1core"].append(j1)
        lm = lammps.run(lmp, deck)
        res["lammps"].append(lm)
        ja = run_jaxdem(a.steps, a.chunk, a.extra)
        res["jaxdem_all"].append(ja)
        print(f"[{k}] us/step: jaxdem 1 core {j1['us_per_step']:.0f}, LAMMPS {lm['us_per_step']:.1f}, jaxdem all cores "
              f"{ja['us_per_step']:.0f}; KE/grain end {j1['ke_trans_per_grain_end']:.4g} vs "
              f"{lm['ke_trans_per_grain_end']:.4g}", flush=True)
        jp = run_jaxdem_per_core(a.steps, a.chunk, a.extra)
        if jp:
            res["jaxdem_one_run_per_core"].append(jp)
            print(f"[{k}] jaxdem, one run per core on {jp['cores']} cores: {jp['particle_steps_per_s']:.3g} "
                  "particle-steps/s in all", flush=True)
    best = lambda xs: min(x["us_per_step"] for x in xs)  # noqa: E731
    lm, j1, ja = best(res["lammps"]), best(res["jaxdem_1core"]), best(res["jaxdem_all"])
    s = res["summary"] = dict(lammps_us_per_step=lm, jaxdem_1core_us_per_step=j1, jaxdem_all_us_per_step=ja,
                              ratio_jaxdem_1core_over_lammps=lm / j1, ratio_jaxdem_all_over_lammps=lm / ja,
                              lammps_particle_steps_per_s=250e6 / lm, jaxdem_1core_particle_steps_per_s=250e6 / j1,
                              ratio_definition="jaxdem particle-steps/s / LAMMPS particle-steps/s (> 1: jaxdem faster)")
    if res["jaxdem_one_run_per_core"]:
        best_pc = max(x["particle_steps_per_s"] for x in res["jaxdem_one_run_per_core"])
        s.update(jaxdem_one_run_per_core_particle_steps_per_s=best_pc,
                 ratio_jaxdem_all_cores_runs_over_lammps_1core=best_pc / (250e6 / lm))
    print(json.dumps(s, indent=1))
    harness.write_json(out / "lammps_compare.json", res, lammps=res["lammps"][0]["version"])
    return 0


if __name__ == "__main__":
    sys.exit(main() or 0)

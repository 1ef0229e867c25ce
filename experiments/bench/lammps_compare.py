"""Wall time per step: jaxdem against LAMMPS on the closed N = 250 micro-sorter chamber.

    python experiments/bench/lammps_compare.py                 # 10 time units (20 000 steps), best of 2
    python experiments/bench/lammps_compare.py --steps 4000 --repeats 1

LAMMPS: the PyPI wheel (``pip install 'lammps[mpi]'``, here in a separate venv,
/tmp/lmpvenv).  The executable is found from $LAMMPS_BIN, /tmp/lmpvenv/bin/lmp or `lmp`
on PATH; its bundled MPICH (``<venv>/lib``) is put on LD_LIBRARY_PATH.  If there is no
LAMMPS the script prints why and exits 0.

Scene, identical in both codes (exits omitted: LAMMPS has no counted exits with masked
re-insertion, so both codes run the CLOSED chamber, with end walls at x = 0 and x = H):

* N = 250 unit grains (d = m = 1; LAMMPS density 6/pi), positions from jaxdem's cached
  pour (scenes.sorter), at rest;
* Hertz normal force, K = 1e5 for a grain pair (LAMMPS ``hertz k_n`` with
  F = k_n sqrt(R_eff) xi^{3/2}: k_n = 2e5), linear dashpot -gamma_n m_eff v_n with
  gamma_n = 15 (LAMMPS ``damping mass_velocity 15``), total normal force clamped at >= 0
  (``limit_damping``);
* tangential: viscous, capped by Coulomb, no history (LAMMPS ``linear_nohistory``,
  mu = 0.5, x_gamma_t = 1: eta_t = x_gamma_t gamma_n m_eff, which is jaxdem's
  gamma_t = 7.5 for a grain pair and 15 (2x) for a grain-wall contact, where LAMMPS's
  m_eff = m);
* walls: base z = 0, lid z = 6, ends x = 0 and x = H (``wall/gran ... zplane``,
  ``xplane``), two slanted side walls y = +-(L/2 + x tan 30 deg) (``wall/gran/region``
  on plane regions; jaxdem: rectangles, the same inside the chamber);
* gravity in the channel frame (1 deg incline), vibration A = 2, 5 Hz (nu = 0.09 per
  time unit) along y, solved in the chamber's frame in BOTH codes: static walls plus
  the uniform pseudo-force m A omega^2 sin(omega t) along y (jaxdem frame="drive";
  LAMMPS ``fix addforce`` with an equal-style variable);
* velocity Verlet, dt = 5e-4, neighbour skin 0.3 (LAMMPS ``neighbor 0.3 bin``,
  ``neigh_modify every 1 delay 0 check yes``); jaxdem: cell list, skin 0.3.

Timing: LAMMPS on one core (one MPI rank, OMP_NUM_THREADS=1, ``Loop time`` from its log,
setup excluded); jaxdem in a subprocess, once pinned to one core (taskset -c 0) and once
unpinned (all cores), and as one independent run pinned to each core at once (the
machine's throughput for this scene when, say, the points of a sweep are split over the
cores); steady state (compile and the first chunk excluded).  jaxdem runs as
``run.simulate`` does by default: checked chunks, lists with no extra slack
(``--extra``), reallocated and the chunk rerun on overflow, which is counted.  The runs
are interleaved (jaxdem 1 core, LAMMPS, jaxdem all cores, one per core, repeated) and
the ratio is taken from the best of each.  As a sanity check both print the translational kinetic
energy per grain at the end.  Writes out/lammps_compare.json (and out/lammps/ inputs).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PIN_CORE = int(os.environ.get("JAXDEM_PIN_CORE", "0"))  # the core the one-core jaxdem run is pinned to
sys.path.insert(0, str(HERE))

DT = 5e-4


def find_lammps():
    cands = [os.environ.get("LAMMPS_BIN"), "/tmp/lmpvenv/bin/lmp", shutil.which("lmp"), shutil.which("lmp_serial")]
    for c in cands:
        if c and Path(c).exists():
            return c
    return None


def lammps_env(lmp):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    venv_lib = Path(lmp).resolve().parent.parent / "lib"
    if (venv_lib / "libmpi.so.12").exists() or (venv_lib / "mpich").exists():
        env["LD_LIBRARY_PATH"] = f"{venv_lib}:{env.get('LD_LIBRARY_PATH', '')}"
    return env


# ---------------------------------------------------------------------------------
# the scene
# ---------------------------------------------------------------------------------


def chamber(N=250, extra=0):
    """jaxdem (spec, params, state) of the closed chamber and the geometry numbers; the
    lists get ``extra`` capacity (0: run.simulate's default)."""
    import dataclasses

    import scenes

    scenes.enable_x64()
    import jaxdem as jd
    from jaxdem.scene.build import build
    from jaxdem.scene.pour import pour
    from jaxdem.scene.channel import resolve
    from jaxdem.engine import step as stp
    from jaxdem.engine import walls as wl
    from jaxdem.engine.spec import cast_tree

    cfg = resolve(scenes.sorter_cfg(N, 5.0, DT, "float64", "cell"))
    spec, params, ch, N, nu = build(cfg)
    pos, vel, om = pour(cfg, spec, params, ch, N, log=lambda *a: None)
    ends = [wl.plane((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), name="end-"),
            wl.plane((ch.H, 0.0, 0.0), (-1.0, 0.0, 0.0), name="end+")]
    cspec = spec.replace(exits=None, walls=tuple(spec.walls) + tuple(e[0] for e in ends))
    cparams = dataclasses.replace(params, walls=tuple(params.walls) + tuple(cast_tree(e[1], spec.float_dtype)
                                                                            for e in ends))
    st = jd.make_state(cspec, pos=pos, vel=np.zeros_like(pos), omega=np.zeros_like(pos))
    st = stp.prepare(cspec, cparams, st, extra_capacity=extra)
    geo = dict(U=ch.U, L=ch.L, H=ch.H, phi=ch.phi, theta=ch.theta, h=cfg["channel"]["wall_height"], A=cfg["channel"]["A"],
               nu=nu, N=N)
    return cspec, cparams, st, np.asarray(pos), geo


def write_lammps(d: Path, pos, geo, steps):
    d.mkdir(parents=True, exist_ok=True)
    N = len(pos)
    U, L, H, h = geo["U"], geo["L"], geo["H"], geo["h"]
    tphi = math.tan(geo["phi"])
    lo = (-1.0, -U / 2 - 1.5, -1.0)
    hi = (H + 1.0, U / 2 + 1.5, h + 1.0)
    rho = 6.0 / math.pi
    lines = ["LAMMPS data: jaxdem micro-sorter pour, N = %d" % N, "", f"{N} atoms", "1 atom types", "",
             f"{lo[0]} {hi[0]} xlo xhi", f"{lo[1]} {hi[1]} ylo yhi", f"{lo[2]} {hi[2]} zlo zhi", "", "Atoms # sphere", ""]
    lines += [f"{i + 1} 1 1.0 {rho:.15g} {p[0]:.15g} {p[1]:.15g} {p[2]:.15g}" for i, p in enumerate(pos)]
    (d / "sorter.data").write_text("\n".join(lines) + "\n")
    w = 2 * math.pi * geo["nu"]
    th = geo["theta"]
    nrm = math.hypot(tphi, 1.0)
    model = "hertz 2e5 15.0 damping mass_velocity tangential linear_nohistory 1.0 0.5 limit_damping"
    inp = f"""# jaxdem micro-sorter, closed chamber (no exits), channel frame; see lammps_compare.py
units lj
atom_style sphere
dimension 3
boundary f f f
newton off
comm_modify vel yes
read_data sorter.data
neighbor 0.3 bin
neigh_modify every 1 delay 0 check yes
pair_style granular
pair_coeff * * {model}
timestep {DT}
fix integ all nve/sphere
fix grav all gravity 1.0 vector {-math.sin(th):.15g} 0.0 {-math.cos(th):.15g}
variable fy equal {geo['A'] * w * w:.15g}*sin({w:.15g}*step*{DT})
fix drive all addforce 0.0 v_fy 0.0
fix wz all wall/gran granular {model} zplane 0.0 {h}
fix wx all wall/gran granular {model} xplane 0.0 {H:.15g}
region sidep plane 0.0 {L / 2:.15g} 0.0 {tphi / nrm:.15g} {-1.0 / nrm:.15g} 0.0 side in
region sidem plane 0.0 {-L / 2:.15g} 0.0 {tphi / nrm:.15g} {1.0 / nrm:.15g} 0.0 side in
fix wsp all wall/gran/region granular {model} region sidep
fix wsm all wall/gran/region granular {model} region sidem
thermo_style custom step ke atoms
thermo {steps}
run {steps}
"""
    (d / "in.sorter").write_text(inp)
    return d / "in.sorter"


def run_lammps(lmp, d, env):
    t0 = time.perf_counter()
    p = subprocess.run([lmp, "-in", "in.sorter", "-log", "log.lammps", "-nocite"], cwd=d, env=env, capture_output=True,
                       text=True, timeout=1200)
    total = time.perf_counter() - t0
    out = p.stdout + p.stderr
    if p.returncode != 0:
        raise RuntimeError(f"LAMMPS failed (rc {p.returncode}):\n{out[-3000:]}")
    m = re.search(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", out)
    loop, procs, steps, atoms = float(m.group(1)), int(m.group(2)), int(m.group(3)), int(m.group(4))
    rows = re.findall(r"^\s*(\d+)\s+([0-9.eE+-]+)\s+(\d+)\s*$", out, re.M)
    ke_end = float(rows[-1][1]) if rows else float("nan")
    return dict(loop_s=loop, procs=procs, steps=steps, atoms=atoms, process_s=total, us_per_step=1e6 * loop / steps,
                ke_trans_per_grain_end=ke_end, version=(re.search(r"LAMMPS \(([^)]*)\)", out) or [None, None])[1])


# ---------------------------------------------------------------------------------
# jaxdem side (run in a subprocess so that it can be pinned to one core)
# ---------------------------------------------------------------------------------


def jaxdem_child(steps, chunk, extra):
    import jax

    from jaxdem.engine import run

    spec, p, st, _, geo = chamber(extra=extra)
    stamps = []
    info = {}
    s, _ = run.simulate(spec, p, st, steps, record_every=chunk, chunk_steps=chunk, check_dt_first=False, prepared=True,
                        callback=lambda s, r, done: stamps.append((time.perf_counter(), done)), info=info,
                        extra_capacity=extra)
    jax.block_until_ready(s.pos)
    (t1, d1), (t2, d2) = stamps[0], stamps[-1]
    act = np.asarray(s.active)
    ke = float(0.5 * np.sum(np.asarray(s.mass)[act, None] * np.asarray(s.vel)[act] ** 2) / act.sum())
    print("JAXDEM_RESULT " + json.dumps(dict(us_per_step=1e6 * (t2 - t1) / (d2 - d1), timed_steps=d2 - d1,
                                             ke_trans_per_grain_end=ke, affinity=sorted(os.sched_getaffinity(0)),
                                             **info,
                                             neighbor=spec.resolved_neighbor, jax=jax.__version__)))


def _child_cmd(steps, chunk, extra, core=None):
    cmd = [sys.executable, __file__, "--child", "--steps", str(steps), "--chunk", str(chunk), "--extra", str(extra)]
    return cmd if core is None else ["taskset", "-c", str(core)] + cmd


def _child_result(stdout, stderr):
    m = re.search(r"JAXDEM_RESULT (.*)", stdout)
    if not m:
        raise RuntimeError(f"jaxdem child failed:\n{stdout[-2000:]}\n{stderr[-3000:]}")
    return json.loads(m.group(1))


def run_jaxdem(steps, chunk, pin, extra):
    if pin and not shutil.which("taskset"):
        return None
    p = subprocess.run(_child_cmd(steps, chunk, extra, PIN_CORE if pin else None), capture_output=True, text=True,
                       timeout=1800)
    return _child_result(p.stdout, p.stderr)


def run_jaxdem_per_core(steps, chunk, extra):
    """One independent run pinned to each core, all at once (as the points of a sweep
    split over the cores would run); None without taskset or with one core."""
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) < 2 or not shutil.which("taskset"):
        return None
    procs = [subprocess.Popen(_child_cmd(steps, chunk, extra, c), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for c in cores]
    outs = [_child_result(*p.communicate(timeout=1800)) for p in procs]
    return dict(runs=outs, cores=len(cores), particle_steps_per_s=sum(250e6 / o["us_per_step"] for o in outs))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--chunk", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--extra", type=int, default=0,
                    help="jaxdem list slack (run.simulate's extra_capacity; it reallocates and reruns a chunk "
                         "if a list overflows); 0, the default, is what a run gets")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=str(HERE / "out"))
    a = ap.parse_args()
    if a.child:
        return jaxdem_child(a.steps, a.chunk, a.extra)
    lmp = find_lammps()
    if lmp is None:
        print("LAMMPS not found ($LAMMPS_BIN, /tmp/lmpvenv/bin/lmp, lmp on PATH): install it with\n"
              "  python3 -m venv /tmp/lmpvenv && /tmp/lmpvenv/bin/pip install 'lammps[mpi]'\n"
              "skipping the comparison.")
        return 0
    env = lammps_env(lmp)
    out = Path(a.out)
    d = out / "lammps"
    _, _, _, pos, geo = chamber()
    write_lammps(d, pos, geo, a.steps)
    print(f"LAMMPS: {lmp}; input {d / 'in.sorter'}; {a.steps} steps of dt = {DT}", flush=True)
    res = {"lammps": [], "jaxdem_1core": [], "jaxdem_all": [], "steps": a.steps, "dt": DT, "geometry": geo,
           "jaxdem_extra_capacity": a.extra,
           "lammps_bin": lmp, "cpu_count": os.cpu_count()}
    for k in range(a.repeats):
        j1 = run_jaxdem(a.steps, a.chunk, True, a.extra)
        if j1:
            res["jaxdem_1core"].append(j1)
            print(f"[{k}] jaxdem 1 core: {j1['us_per_step']:.0f} us/step  KE/grain end {j1['ke_trans_per_grain_end']:.4g}",
                  flush=True)
        try:
            lm = run_lammps(lmp, d, env)
        except (RuntimeError, OSError, subprocess.TimeoutExpired) as e:
            print(f"LAMMPS run failed, skipping the comparison: {e}")
            res["lammps_error"] = str(e)
            (out / "lammps_compare.json").write_text(json.dumps(res, indent=2))
            return 0
        res["lammps"].append(lm)
        print(f"[{k}] LAMMPS 1 core: {lm['us_per_step']:.1f} us/step  KE/grain end {lm['ke_trans_per_grain_end']:.4g}",
              flush=True)
        ja = run_jaxdem(a.steps, a.chunk, False, a.extra)
        res["jaxdem_all"].append(ja)
        print(f"[{k}] jaxdem all cores: {ja['us_per_step']:.0f} us/step", flush=True)
        jp = run_jaxdem_per_core(a.steps, a.chunk, a.extra)
        if jp:
            res.setdefault("jaxdem_one_run_per_core", []).append(jp)
            print(f"[{k}] jaxdem, one run per core on {jp['cores']} cores: {jp['particle_steps_per_s']:.3g} "
                  "particle-steps/s in all", flush=True)
    best = lambda xs: min(x["us_per_step"] for x in xs) if xs else float("nan")  # noqa: E731
    lm, j1, ja = best(res["lammps"]), best(res["jaxdem_1core"]), best(res["jaxdem_all"])
    res["summary"] = dict(lammps_us_per_step=lm, jaxdem_1core_us_per_step=j1, jaxdem_all_us_per_step=ja,
                          ratio_jaxdem_1core_over_lammps=j1 / lm, ratio_jaxdem_all_over_lammps=ja / lm,
                          lammps_particle_steps_per_s=250e6 / lm, jaxdem_1core_particle_steps_per_s=250e6 / j1)
    per_core = res.get("jaxdem_one_run_per_core")
    if per_core:
        best_pc = max(x["particle_steps_per_s"] for x in per_core)
        res["summary"].update(jaxdem_one_run_per_core_particle_steps_per_s=best_pc, cores=per_core[0]["cores"],
                              ratio_lammps_1core_over_jaxdem_all_cores_runs=(250e6 / lm) / best_pc)
    print(json.dumps(res["summary"], indent=2))
    (out / "lammps_compare.json").write_text(json.dumps(res, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main() or 0)

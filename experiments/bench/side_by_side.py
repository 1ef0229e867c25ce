"""jaxdem and LAMMPS side by side: both started at the same time, each pinned to its own core.

    python experiments/bench/side_by_side.py                       # all three scenes, 2 repeats
    python experiments/bench/side_by_side.py --scenes production --time 2 --repeats 1   # smoke
    python experiments/bench/side_by_side.py --scenes bed --bed-n 250,2000 --steps 1000 --repeats 1

Every pair is LAMMPS under ``taskset -c C0`` and jaxdem under ``taskset -c C1``, started
together by one ``Popen`` each (``--order jaxdem0`` swaps the cores, ``--order alternate``
swaps them on every other repeat; C0, C1 are the first two cores this process may use).
The machine's load average (``os.getloadavg``) is recorded before and after every pair.
The ratio given everywhere is **jaxdem particle-steps/s / LAMMPS particle-steps/s**
(> 1: jaxdem is faster), per pair and for the best of each code over the repeats.

Scenes (dt = 5e-4 everywhere; the same contact law in both codes: Hertz, K = 1e5 for a
grain pair = LAMMPS ``hertz 2e5``, dashpot gamma_n = 15 = ``damping mass_velocity``, the
total normal force clamped at >= 0 = ``limit_damping``, viscous Coulomb tangential with
mu = 0.5 = ``linear_nohistory 1.0 0.5``; see lammps_compare.py for the mapping and its one
known difference, LAMMPS's 2x wall tangential damping):

1. ``production``: the whole command ``jaxdem run configs/baseline.toml --set
   channel.frequency_hz=10 --set scene.duration=T --set run.warmup=0 --out DIR`` (the
   N = 250 micro-sorter with open ends, counted exits and re-insertion; T = ``--time``,
   default 100 time units = 200 000 steps), timed as a process (``Popen`` to exit), and
   its steady-state rate from the growth of ``DIR/flow.csv``, which the job appends to
   after every chunk (``run.chunk_time`` = 10 time units): the parent polls it every
   50 ms; the first chunk (compile) is left out.  ``summary.json``'s own
   ``wall_particle_steps_per_s`` (pour and compile included) is recorded too.
   LAMMPS runs the same scene from the same poured state (jaxdem's cached pour of that
   config, positions, velocities and spins, written to a data file), in the drive frame
   as jaxdem does: base and **lid** (z = 0 and z = 6, ``wall/gran zplane``), the two
   slanted side walls (``wall/gran/region`` planes; jaxdem: rectangles from x = 0 to H),
   **no end walls**, gravity along the 1 deg incline, the pseudo-force
   m A omega^2 sin(omega t) along y (``fix addforce``).  Exits and re-insertion in
   LAMMPS: the run is a loop of ``run M post no`` (M = ``--lmp-every``, default 100
   steps = 0.05 time units), and between two runs the input script

   * counts the grains past the ends (``count(all,rdn)``, x < 0, and ``count(all,rup)``,
     x > H) into running totals and deletes them (``delete_atoms region``);
   * re-inserts as many grains as are missing (N - atoms) with ``create_atoms random
     ... overlap 1.0 maxtry 16`` into jaxdem's insertion block (x in H/2 +- 3.5,
     y in +-4, z in 1.5..4.5, fixed in the lab), shifted to the drive frame by
     -A sin(omega t) along y, at rest in the lab: velocity -A omega cos(omega t) along y,
     no spin, d = 1, m = 1 (``set``).  A grain that finds no free spot in 16 tries waits
     for the next M steps, as jaxdem's waits for the next step.

   The differences from jaxdem, which checks the ends and inserts **every step** (up to
   ``max_insert`` = 4 grains per step, 16 candidate spots each, the same 1.0 centre
   distance from every active grain and a radius from every wall): LAMMPS checks every
   M steps, so an exited grain travels on past the end for up to M steps (about
   0.05 x 2 = 0.1 d at the drive's speed; a grain that comes back in within that time is
   not counted) and a re-insertion waits up to M steps; LAMMPS's insertion checks
   overlaps with grains only (jaxdem's block is clear of the walls at every phase, so
   this changes nothing); and every ``run`` of the loop does LAMMPS's set-up (neighbour
   lists rebuilt, forces recomputed, a few lines of log), which is the cost of exits in
   LAMMPS and is in its process time, not in its summed ``Loop time``.  (``fix
   evaporate`` would check every step but forces a neighbour-list rebuild on every step
   it acts, and ``fix deposit``/``fix pour`` insert on a clock, not to replace exits.)
   Both codes' exit counts (up, down, inserted) are reported side by side.

   **Each code at its own default dt** (``production_own_dt``): the same pair with jaxdem's
   command without ``scene.dt`` (jaxdem's default 8e-4, LAMMPS's deck 5e-4), over the same
   simulated time: the ratio is LAMMPS's process time over jaxdem's, the time to solution.
   Before the timed pairs each jaxdem command runs twice, untimed (``--no-warm`` skips it),
   so that the timed runs find their compiled programs and neighbour-list capacities in
   the cache, as a user's second run of a job does; LAMMPS has no such cache.

2. ``closed``: lammps_compare.py's closed N = 250 chamber at 5 Hz (end walls at x = 0 and
   x = H, its pour, its LAMMPS input), jaxdem as lammps_compare.py's child runs it
   (``run.simulate`` in checked chunks, the median chunk after the first, as for the
   bed), LAMMPS's ``Loop time``.  Default 20 000 steps.

3. ``bed``: ``scenes.bed(N)`` (six planes, Hertz + dashpot + viscous friction, gravity
   -z, random velocities 0.3) at N = ``--bed-n`` (default 250, 2 000, 20 000), the same
   positions and velocities written to a LAMMPS data file (box walls ``wall/gran
   xplane/yplane/zplane``), stepping rate per core: jaxdem steady state (the median
   chunk after the first: a chunk that overflowed a list and was rerun after a
   reallocation is left out; the window mean with it is kept as ``us_per_step_window``),
   LAMMPS ``Loop time``.  Default steps: 2e7 / N, within
   2 000..20 000.

``--steps`` or ``--time`` sets every selected scene's length (the production job's
duration is rounded down to whole 0.5-unit records, as ``jaxdem run`` does).  By default
(``--sync start``) both codes start together.  LAMMPS starts stepping in 0.1-0.3 s and
jaxdem only after its import and compile (seconds), so LAMMPS is often done
before jaxdem steps at all: each pair records how much the two timed windows overlapped
(``overlap``).  ``--sync stepping`` starts LAMMPS when jaxdem's first chunk is done
instead (production: when flow.csv first grows; with a single chunk, --time <= 10, that
is when jaxdem has finished), so that both step at once; the production job's
whole-process times are then still each code's own, from its own start.

Writes out/side_by_side.json (after every pair) and out/side_by_side.png, copied to
side_by_side.json/.png next to this file; LAMMPS inputs and logs in out/side_by_side/.
If there is no LAMMPS it says how to install it and exits 0.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path.insert(0, str(HERE))

import harness  # noqa: E402
import lammps  # noqa: E402
import lammps_compare as lcmp  # noqa: E402
import scenes  # noqa: E402

DT = lammps.DT
MODEL = lammps.MODEL
CONFIG = "configs/baseline.toml"
# LAMMPS's dt, and its walls: wall/gran is the flat wall (a channel scene's default is the virtual grain)
PROD_SETS = ("channel.frequency_hz=10", "scene.duration={T:g}", "run.warmup=0", "scene.dt=5e-4", "contact.wall_model=flat")
RECORD_STEPS = 1000  # run.record_interval 0.5 / dt: jaxdem run's step count is a multiple of it
SCENES = ("production", "closed", "bed")


# ---------------------------------------------------------------------------------
# small helpers
# ---------------------------------------------------------------------------------


def _sha(*arrays):
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())
    return h.hexdigest()[:16]


def bed_steps(N):
    return int(min(20000, max(2000, round(2e7 / N / 1000) * 1000)))


# ---------------------------------------------------------------------------------
# scene 1: the production job (open ends, exits, re-insertion)
# ---------------------------------------------------------------------------------


def production_cfg(time_units):
    from jaxdem.scene import apply_overrides, read_toml

    sets = [s.format(T=time_units) for s in PROD_SETS]
    return apply_overrides(read_toml(str(REPO / CONFIG)), sets), sets


def resolve_cfg(sets):
    """The baseline config with ``sets`` applied, resolved."""
    from jaxdem.scene import apply_overrides, read_toml
    from jaxdem.scene.channel import resolve

    return resolve(apply_overrides(read_toml(str(REPO / CONFIG)), list(sets)))


def production_scene(time_units, log=print):
    """The resolved config, the channel and the start state jaxdem run uses (the cached
    pour of this config; poured once, minutes, if it is not cached)."""
    from jaxdem.scene.build import build
    from jaxdem.scene.channel import resolve
    from jaxdem.scene.pour import start

    harness.setup()
    cfg, sets = production_cfg(time_units)
    rcfg = resolve(cfg)
    spec, params, ch, N, nu = build(rcfg)
    g = start(rcfg, spec, params, ch, N, log=log)
    pos, vel, om, act = g["pos"], g["vel"], g["omega"], g["active"]
    if not np.all(act):
        raise RuntimeError("production: the start state has waiting grains; this script expects a full pour")
    n_steps = (int(round(rcfg["scene"]["duration"] / DT)) // RECORD_STEPS) * RECORD_STEPS
    geo = dict(U=ch.U, L=ch.L, H=ch.H, phi=ch.phi, theta=ch.theta, h=ch.wall_height, A=rcfg["channel"]["A"], nu=nu,
               N=N, lid=bool(rcfg["channel"]["lid"]), insert_lo=list(ch.exits.insert_lo),
               insert_hi=list(ch.exits.insert_hi), max_insert=ch.exits.max_insert,
               n_candidates=ch.exits.n_candidates, domain_lo=list(ch.domain_lo), domain_hi=list(ch.domain_hi),
               dt=float(params.dt))
    if abs(geo["dt"] - DT) > 1e-15:
        raise RuntimeError(f"production: the config's dt is {geo['dt']}, this script assumes {DT}")
    return dict(cfg=rcfg, sets=sets, pos=np.asarray(pos), vel=np.asarray(vel), omega=np.asarray(om), geo=geo,
                n_steps=n_steps)


def write_lammps_production(d: Path, sc, every):
    """The LAMMPS deck of the production job (lammps.production_deck); returns (deck, LAMMPS steps)."""
    return lammps.production_deck(d, sc["pos"], sc["vel"], sc["omega"], sc["geo"], sc["n_steps"], every)


# ---------------------------------------------------------------------------------
# scene 3: the bed
# ---------------------------------------------------------------------------------


def write_lammps_bed(d: Path, N, steps):
    """The LAMMPS deck of scenes.bed(N) from jaxdem's own start state; returns (deck, state hash)."""
    spec, _, st = scenes.bed(N)
    pos, vel = np.asarray(st.pos), np.asarray(st.vel)
    return lammps.bed_deck(d, pos, vel, tuple(float(x) for x in spec.domain_hi), steps, N), _sha(pos, vel)


# ---------------------------------------------------------------------------------
# the jaxdem child of the closed chamber and the bed (run pinned, in a subprocess)
# ---------------------------------------------------------------------------------


def jaxdem_child(scene, N, steps, chunk):
    from jaxdem.engine.cache import use_compile_cache

    harness.setup()
    use_compile_cache()
    if scene == "closed":  # as lammps_compare.py runs it (no list slack: run.simulate's default)
        spec, p, st, _, _ = scenes.chamber(extra=0)
        extra = 0
    else:
        spec, p, st = scenes.bed(N)
        extra = scenes.EXTRA
    sha = _sha(st.pos, st.vel)

    def first(s, r, done):
        if done <= chunk:
            print("JAXDEM_STEPPING", flush=True)

    s, _, r = harness.simulate_timed(spec, p, st, steps, chunk, extra_capacity=extra, callback=first)
    r.update(ke_trans_per_grain_end=lcmp.ke_per_grain(s), affinity=sorted(os.sched_getaffinity(0)), state_sha=sha)
    print("JAXDEM_RESULT " + json.dumps(r, default=float), flush=True)


# ---------------------------------------------------------------------------------
# running a pair
# ---------------------------------------------------------------------------------


def _read(path):
    try:
        return Path(path).read_text(errors="replace")
    except OSError:
        return ""


def _flow_rows(path):
    """(rows, last t) of a flow.csv being appended to (complete lines only)."""
    txt = _read(path)
    lines = [ln for ln in txt.split("\n")[1:] if ln.strip()] if txt.endswith("\n") else \
        [ln for ln in txt.split("\n")[1:-1] if ln.strip()]
    if not lines:
        return 0, None
    return len(lines), float(lines[-1].split(",")[0])


def run_pair(lmp_cmd, lmp_cwd, lmp_env, jax_cmd, jax_cwd, jax_env, cores, work, watch=None, sync=False,
             timeout=3600):
    """Start LAMMPS on ``cores[0]`` and jaxdem on ``cores[1]`` together (or LAMMPS when
    jaxdem's first chunk is done, ``sync``); poll until both exit.  ``watch``: a flow.csv
    whose growth is stamped."""
    work.mkdir(parents=True, exist_ok=True)
    lcmd = ["taskset", "-c", str(cores[0])] + lmp_cmd
    jcmd = ["taskset", "-c", str(cores[1])] + jax_cmd
    fo = {k: open(work / f"{k}.out", "w") for k in ("lmp_stdout", "jax_stdout", "jax_stderr")}
    load0 = os.getloadavg()
    pj = subprocess.Popen(jcmd, cwd=jax_cwd, env=jax_env, stdout=fo["jax_stdout"], stderr=fo["jax_stderr"])
    t0j = time.time()
    pl, t0l = None, None

    def start_lmp():
        return subprocess.Popen(lcmd, cwd=lmp_cwd, env=lmp_env, stdout=fo["lmp_stdout"], stderr=subprocess.STDOUT), \
            time.time()

    if not sync:
        pl, t0l = start_lmp()
    ends, stamps, last_size = {}, [], -1
    while True:
        now = time.time()
        if watch is not None and watch.exists():
            sz = watch.stat().st_size
            if sz != last_size:
                last_size = sz
                n, t_last = _flow_rows(watch)
                if n and (not stamps or n != stamps[-1][1]):
                    stamps.append((now, n, t_last))
        if pl is None and (stamps or pj.poll() is not None or "JAXDEM_STEPPING" in _read(work / "jax_stdout.out")):
            pl, t0l = start_lmp()
        for name, p in (("lammps", pl), ("jaxdem", pj)):
            if p is not None and name not in ends and p.poll() is not None:
                ends[name] = now
        if len(ends) == 2:
            break
        if now - t0j > timeout:
            for p in (pl, pj):
                if p is not None and p.poll() is None:
                    p.kill()
            raise RuntimeError(f"pair timed out after {timeout} s")
        time.sleep(0.05)
    load1 = os.getloadavg()
    for f in fo.values():
        f.close()
    return dict(load_before=list(load0), load_after=list(load1), cores={"lammps": cores[0], "jaxdem": cores[1]},
                lammps=dict(start=t0l, end=ends["lammps"], process_s=ends["lammps"] - t0l, rc=pl.returncode),
                jaxdem=dict(start=t0j, end=ends["jaxdem"], process_s=ends["jaxdem"] - t0j, rc=pj.returncode),
                commands={"lammps": shlex.join(lcmd) + f"   (cwd {lmp_cwd})",
                          "jaxdem": shlex.join(jcmd) + f"   (cwd {jax_cwd})"},
                stamps=stamps, stdout={"jaxdem": _read(work / "jax_stdout.out"),
                                       "jaxdem_stderr": _read(work / "jax_stderr.out"),
                                       "lammps": _read(work / "lmp_stdout.out")})


def _overlap(a, b):
    """Length of the overlap of the time windows a and b over the length of a (0..1)."""
    if not a or not b or a[1] <= a[0]:
        return None
    return max(0.0, min(a[1], b[1]) - max(a[0], b[0])) / (a[1] - a[0])


def jaxdem_command(sets, out_dir):
    """``jaxdem run CONFIG --set ... --out out_dir`` with this interpreter's console script."""
    jbin = Path(sys.executable).parent / "jaxdem"  # the console script of this interpreter's environment
    jbin = str(jbin) if jbin.exists() else shutil.which("jaxdem")
    if jbin is None:
        raise RuntimeError("no `jaxdem` command next to this Python or on PATH (pip install -e .)")
    return [jbin, "run", CONFIG] + [a for s in sets for a in ("--set", s)] + ["--out", str(out_dir)]


def own_dt_sets(sets):
    """The production job's sets without ``scene.dt``: jaxdem at its own default dt."""
    return [s for s in sets if not s.startswith("scene.dt=")]


def warm_caches(sets, work, log=print, runs=2):
    """Run the jaxdem command ``runs`` times, untimed, so that the timed runs find its
    compiled programs and its neighbour-list capacities cached, as a user's rerun of a
    job does.  Twice: a first run that reallocates its list in its last, shorter chunk
    leaves the next run (which starts at the capacity it ended with) a whole chunk to
    compile.  Returns each run's seconds."""
    took = []
    for _ in range(runs):
        out_dir = Path(tempfile.mkdtemp(prefix="sbs_warm_", dir=work))
        t0 = time.time()
        r = subprocess.run(jaxdem_command(sets, out_dir), cwd=REPO, capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"jaxdem warm-up run failed (rc {r.returncode}):\n{r.stderr[-3000:]}")
        took.append(time.time() - t0)
        shutil.rmtree(out_dir, ignore_errors=True)
    log(f"warm-up runs ({' '.join(sets)}): " + ", ".join(f"{x:.1f}" for x in took) + " s")
    return took


def pair_production(lmp, env, d, sc, every, cores, work, timeout, tag="0", sync=False, sets=None, jdt=DT):
    """One production pair; ``sets``/``jdt``: jaxdem's sets and dt (default the scene's:
    LAMMPS's dt)."""
    out_dir = Path(tempfile.mkdtemp(prefix="sbs_prod_", dir=work))
    jcmd = jaxdem_command(sc["sets"] if sets is None else sets, out_dir)
    (d / "log.lammps").unlink(missing_ok=True)
    r = run_pair(lammps.command(lmp, d / "in.production"), d, env, jcmd, REPO, dict(os.environ), cores, out_dir / "_pair",
                 watch=out_dir / "flow.csv", sync=sync, timeout=timeout)
    lm = lammps.parse_log(_read(d / "log.lammps"))
    lammps.check(lm, r["lammps"]["rc"], str(d))
    if r["jaxdem"]["rc"] != 0:
        raise RuntimeError(f"jaxdem run failed (rc {r['jaxdem']['rc']}):\n{r['stdout']['jaxdem_stderr'][-3000:]}")
    summ = json.loads(_read(out_dir / "summary.json"))
    N, steps = sc["geo"]["N"], int(summ["steps"])
    st = r.pop("stamps")
    jx = r["jaxdem"]
    rate = summ.get("wall_particle_steps_per_s", summ.get("particle_steps_per_s"))  # the latter: older summaries
    jx.update(steps=steps, summary_wall_time_s=summ["wall_time_s"], summary_particle_steps_per_s=rate,
              counts=summ.get("counts"), status=summ["status"], neighbor_lists=summ.get("neighbor_lists"),
              versions=summ.get("versions"), chunk_stamps=[(t - jx["start"], n, tt) for t, n, tt in st],
              particle_steps_per_s_process=N * steps / jx["process_s"])
    if len(st) >= 2:  # steady state: from the end of the first chunk to the end of the last
        (ta, _, sa), (tb, _, sb) = st[0], st[-1]
        jx.update(steady_particle_steps_per_s=N * round((sb - sa) / jdt) / (tb - ta), steady_window=[ta, tb],
                  steady_steps=int(round((sb - sa) / jdt)), first_chunk_done_s=ta - jx["start"])
    else:
        jx.update(steady_particle_steps_per_s=None, steady_window=None,
                  first_chunk_done_s=(st[0][0] - jx["start"]) if st else None)
    lx = r["lammps"]
    lx.update(lm, particle_steps_per_s_loop=N * lm["steps"] / lm["loop_s"],
              particle_steps_per_s_process=N * lm["steps"] / lx["process_s"],
              setup_and_io_s=lx["process_s"] - lm["loop_s"], exit_check_every=every)
    lx["loop_window"] = [lx["end"] - lm["loop_s"], lx["end"]]  # approximately: the loop ends at exit
    ratio = dict(process=jx["particle_steps_per_s_process"] / lx["particle_steps_per_s_process"])
    if jx["steady_particle_steps_per_s"]:
        ratio["steady_over_loop"] = jx["steady_particle_steps_per_s"] / lx["particle_steps_per_s_loop"]
    r["ratio"] = ratio
    r["overlap"] = dict(jaxdem_process_within_lammps_process=_overlap([jx["start"], jx["end"]], [lx["start"], lx["end"]]),
                        lammps_process_within_jaxdem_process=_overlap([lx["start"], lx["end"]], [jx["start"], jx["end"]]),
                        jaxdem_steady_within_lammps_loop=_overlap(jx["steady_window"], lx["loop_window"]))
    jc, lcnt = jx.get("counts") or {}, lm.get("counts") or {}
    r["exits"] = {"jaxdem": jc, "lammps": lcnt}
    for k in ("up", "down"):
        a, b = jc.get(k), lcnt.get(k)
        if a is not None and b is not None:
            r["exits"][f"{k}_difference_in_sigma"] = (a - b) / math.sqrt(max(a + b, 1))
    for f in ("summary.json", "flow.csv"):  # kept next to the LAMMPS input (the work dir is removed)
        if (out_dir / f).exists():
            shutil.copy(out_dir / f, d / f"jaxdem_{tag}_{f}")
    shutil.copy(d / "log.lammps", d / f"log_{tag}.lammps")
    return r


def pair_rate(scene, N, lmp, env, d, inp, steps, chunk, cores, work, sync, timeout, sha=None, tag="0"):
    jcmd = [sys.executable, str(Path(__file__).resolve()), "--child", scene, "--child-n", str(N), "--steps", str(steps),
            "--chunk", str(chunk)]
    (d / "log.lammps").unlink(missing_ok=True)
    jenv = dict(os.environ)
    r = run_pair(lammps.command(lmp, inp), d, env, jcmd, REPO, jenv, cores, work, sync=sync, timeout=timeout)
    r.pop("stamps")
    lm = lammps.parse_log(_read(d / "log.lammps"))
    lammps.check(lm, r["lammps"]["rc"], str(d))
    m = re.search(r"JAXDEM_RESULT (.*)", r["stdout"]["jaxdem"])
    if not m:
        raise RuntimeError(f"jaxdem child failed (rc {r['jaxdem']['rc']}):\n{r['stdout']['jaxdem_stderr'][-3000:]}")
    jx = r["jaxdem"]
    jx.update(json.loads(m.group(1)))
    lx = r["lammps"]
    lx.update(lm, us_per_step=1e6 * lm["loop_s"] / lm["steps"], particle_steps_per_s=N * lm["steps"] / lm["loop_s"])
    lx["loop_window"] = [lx["end"] - lm["loop_s"], lx["end"]]
    r["ratio"] = dict(steady_over_loop=jx["particle_steps_per_s"] / lx["particle_steps_per_s"])
    r["overlap"] = dict(jaxdem_steady_within_lammps_loop=_overlap(jx["window"], lx["loop_window"]),
                        lammps_loop_within_jaxdem_steady=_overlap(lx["loop_window"], jx["window"]))
    if sha is not None:
        r["same_initial_state"] = jx.get("state_sha") == sha
    shutil.copy(d / "log.lammps", d / f"log_{tag}.lammps")
    return r


# ---------------------------------------------------------------------------------
# summary, plot
# ---------------------------------------------------------------------------------


def _best(xs):
    xs = [x for x in xs if x]
    return max(xs) if xs else None


def summarise(res):
    s = {}
    pr = res["scenes"].get("production", {}).get("pairs", [])
    if pr:
        jp = _best(p["jaxdem"]["particle_steps_per_s_process"] for p in pr)
        lp = _best(p["lammps"]["particle_steps_per_s_process"] for p in pr)
        js = _best(p["jaxdem"].get("steady_particle_steps_per_s") for p in pr)
        ll = _best(p["lammps"]["particle_steps_per_s_loop"] for p in pr)
        s["production"] = dict(jaxdem_process=jp, lammps_process=lp, ratio_process=jp / lp,
                               jaxdem_steady=js, lammps_loop=ll, ratio_steady_over_loop=js / ll if js else None,
                               jaxdem_process_s=min(p["jaxdem"]["process_s"] for p in pr),
                               lammps_process_s=min(p["lammps"]["process_s"] for p in pr),
                               exits=[p["exits"] for p in pr])
    ow = res["scenes"].get("production_own_dt", {}).get("pairs", [])
    if ow:
        js = min(p["jaxdem"]["process_s"] for p in ow)
        ls = min(p["lammps"]["process_s"] for p in ow)
        s["production_own_dt"] = dict(jaxdem_process_s=js, lammps_process_s=ls, ratio_time_to_solution=ls / js,
                                      jaxdem_steady=_best(p["jaxdem"].get("steady_particle_steps_per_s") for p in ow),
                                      exits=[p["exits"] for p in ow])
    cl = res["scenes"].get("closed", {}).get("pairs", [])
    if cl:
        j = _best(p["jaxdem"]["particle_steps_per_s"] for p in cl)
        lm = _best(p["lammps"]["particle_steps_per_s"] for p in cl)
        s["closed"] = dict(jaxdem=j, lammps=lm, ratio=j / lm)
    bed = res["scenes"].get("bed", {}).get("points", {})
    if bed:
        s["bed"] = {}
        for n, pt in bed.items():
            ps = pt["pairs"]
            if not ps:
                continue
            j = _best(p["jaxdem"]["particle_steps_per_s"] for p in ps)
            lm = _best(p["lammps"]["particle_steps_per_s"] for p in ps)
            s["bed"][n] = dict(jaxdem=j, lammps=lm, ratio=j / lm)
    return s


def plot(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    sm = res.get("summary", {})
    panels = [k for k in ("production", "closed", "bed") if k in sm]
    if not panels:
        return
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.2), squeeze=False)
    cj, cl = "tab:blue", "tab:orange"
    for ax, name in zip(axes[0], panels):
        if name == "bed":
            ns = sorted(sm["bed"], key=int)
            x = [int(n) for n in ns]
            for n in ns:  # every pair as a dot, the best as the line
                for p in res["scenes"]["bed"]["points"][n]["pairs"]:
                    ax.plot(int(n), p["jaxdem"]["particle_steps_per_s"], ".", color=cj, alpha=0.4)
                    ax.plot(int(n), p["lammps"]["particle_steps_per_s"], ".", color=cl, alpha=0.4)
            ax.plot(x, [sm["bed"][n]["jaxdem"] for n in ns], "o-", color=cj, label="jaxdem (steady state)")
            ax.plot(x, [sm["bed"][n]["lammps"] for n in ns], "s-", color=cl, label="LAMMPS (Loop time)")
            for n in ns:
                ax.annotate(f"{sm['bed'][n]['ratio']:.2f}x", (int(n), sm["bed"][n]["jaxdem"]), textcoords="offset points",
                            xytext=(0, 7), ha="center", fontsize=8)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xticks(x, [str(n) for n in x])
            ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
            ax.set_xlabel("N (grains)")
            ax.set_title("bed, 1 core each (ratio = jaxdem / LAMMPS)", fontsize=9)
        else:
            if name == "production":
                v = sm["production"]
                labels = ["whole process", "steady / Loop time"]
                jv = [v["jaxdem_process"], v["jaxdem_steady"] or 0.0]
                lv = [v["lammps_process"], v["lammps_loop"]]
                rt = [v["ratio_process"], v["ratio_steady_over_loop"]]
                title = (f"production job, N = 250, 10 Hz, {res['scenes']['production']['time_units']:g} time units\n"
                         f"jaxdem {v['jaxdem_process_s']:.1f} s, LAMMPS {v['lammps_process_s']:.1f} s (best)")
            else:
                v = sm["closed"]
                labels = ["steady / Loop time"]
                jv, lv, rt = [v["jaxdem"]], [v["lammps"]], [v["ratio"]]
                title = f"closed chamber, N = 250, 5 Hz, {res['scenes']['closed']['steps']} steps"
            xs = np.arange(len(labels))
            bj = ax.bar(xs - 0.2, jv, 0.4, color=cj, label="jaxdem")
            ax.bar(xs + 0.2, lv, 0.4, color=cl, label="LAMMPS")
            for b, r_ in zip(bj, rt):
                ax.annotate(f"{r_:.2f}x" if r_ else "n/a (one chunk)", (b.get_x() + b.get_width() / 2, b.get_height()),
                            textcoords="offset points", xytext=(0, 3), ha="center", fontsize=8)
            ax.set_xticks(xs, labels, fontsize=8)
            ax.set_title(title, fontsize=9)
        ax.set_ylabel("particle-steps / s (best of the repeats)")
        ax.legend(fontsize=7)
    la = [p["load_before"][0] for p in _all_pairs(res)] + [p["load_after"][0] for p in _all_pairs(res)]
    fig.suptitle(f"jaxdem (jax {res['versions'].get('jax')}) and LAMMPS ({res['versions'].get('lammps')}) side by side, "
                 f"one core each; 1-min load {min(la):.2f}-{max(la):.2f} on {res['meta']['host']['cpu_count']} cores", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _all_pairs(res):
    sc = res["scenes"]
    out = list(sc.get("production", {}).get("pairs", [])) + list(sc.get("closed", {}).get("pairs", []))
    for pt in sc.get("bed", {}).get("points", {}).values():
        out += pt["pairs"]
    return out


PAIR_KEYS = ("load_before", "load_after", "cores", "ratio", "overlap", "exits", "same_initial_state")
SIDE_KEYS = ("process_s", "us_per_step", "us_per_step_window", "particle_steps_per_s", "particle_steps_per_s_process",
             "particle_steps_per_s_loop", "steady_particle_steps_per_s", "summary_particle_steps_per_s",
             "first_chunk_done_s", "loop_s", "runs", "steps", "timed_steps", "setup_and_io_s", "counts", "status",
             "ke_trans_per_grain_end", "reallocations", "neighbor", "version")


def compact(res):
    """The record without per-step arrays, logs and start times: per pair the loads, the
    cores, both codes' rates, the ratio, the overlap and the exit counts."""
    def pair(p):
        out = {k: p[k] for k in PAIR_KEYS if k in p}
        for side in ("jaxdem", "lammps"):
            out[side] = {k: p[side][k] for k in SIDE_KEYS if k in p[side]}
        return out

    sc = {}
    for name, rec in res["scenes"].items():
        if "points" in rec:
            sc[name] = {"points": {n: dict({k: v for k, v in pt.items() if k not in ("pairs", "lammps_input")},
                                           pairs=[pair(x) for x in pt["pairs"]]) for n, pt in rec["points"].items()}}
        else:
            sc[name] = dict({k: v for k, v in rec.items() if k not in ("pairs", "geometry", "lammps_input")},
                            pairs=[pair(x) for x in rec["pairs"]])
    keep = ("meta", "cores", "order", "dt", "model_lammps", "jaxdem_kernel", "sync", "versions", "ratio_definition", "load_start",
            "load_end", "summary")
    return dict({k: res[k] for k in keep if k in res}, scenes=sc)


def _fmt(x):
    return "n/a" if x is None else f"{x:.3g}"


# ---------------------------------------------------------------------------------
# main
# ---------------------------------------------------------------------------------



def _report(label, pre, r, post):
    """One line per pair: the loads, both codes' rates, the ratio, the overlap of their
    timed windows, and ``post``."""
    print(f"[{label}] load {r['load_before'][0]:.2f} -> {r['load_after'][0]:.2f}; {pre}jaxdem "
          f"{r['jaxdem']['us_per_step']:.1f} us/step ({_fmt(r['jaxdem']['particle_steps_per_s'])} p-s/s), "
          f"LAMMPS {r['lammps']['us_per_step']:.1f} us/step ({_fmt(r['lammps']['particle_steps_per_s'])}); "
          f"ratio {r['ratio']['steady_over_loop']:.3f}; overlap "
          f"{_fmt(r['overlap']['jaxdem_steady_within_lammps_loop'])}; {post}", flush=True)

def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", default=",".join(SCENES), help="comma-separated: production,closed,bed")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--steps", type=int, default=None, help="steps of every selected scene")
    g.add_argument("--time", type=float, default=None, help="time units of every selected scene (dt = 5e-4)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--bed-n", default="250,2000,20000")
    ap.add_argument("--order", choices=("lammps0", "jaxdem0", "alternate"), default="lammps0",
                    help="lammps0: LAMMPS on the first core, jaxdem on the second (default); jaxdem0: swapped; "
                         "alternate: swapped on every other repeat")
    ap.add_argument("--lmp-every", type=int, default=100,
                    help="production: LAMMPS checks the exits and re-inserts every this many steps (default 100)")
    ap.add_argument("--sync", choices=("start", "stepping"), default="start",
                    help="start both at once (default), or LAMMPS when jaxdem's first chunk is done (production: "
                         "when flow.csv first grows)")
    ap.add_argument("--no-warm", action="store_true",
                    help="time the production job's first jaxdem run as it comes (default: two untimed runs first, "
                         "so the compile cache and the neighbour-list capacities are warm)")
    ap.add_argument("--timeout", type=float, default=3600, help="per pair, seconds")
    ap.add_argument("--out", default=str(HERE / "out"))
    ap.add_argument("--no-copy", action="store_true", help="do not write the compact JSON next to this script")
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: the closed chamber and the bed of 250, 400 steps, 1 repeat, nothing copied")
    ap.add_argument("--child", choices=("closed", "bed"), help=argparse.SUPPRESS)
    ap.add_argument("--child-n", type=int, default=250, help=argparse.SUPPRESS)
    ap.add_argument("--chunk", type=int, default=2000, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        return jaxdem_child(a.child, a.child_n, a.steps, a.chunk)
    if a.quick:
        a.scenes, a.bed_n, a.steps, a.time, a.repeats, a.no_copy = "closed,bed", "250", 400, None, 1, True
    scenes_sel = [s.strip() for s in a.scenes.split(",") if s.strip()]
    bad = [s for s in scenes_sel if s not in SCENES]
    if bad:
        ap.error(f"unknown scene(s) {bad}; choose from {','.join(SCENES)}")
    if a.repeats < 1:
        ap.error("--repeats must be >= 1")
    bed_ns = [int(x) for x in a.bed_n.split(",") if x.strip()]
    lmp = lammps.find()
    if lmp is None:
        print(lammps.MISSING)
        return 0
    if not shutil.which("taskset"):
        print("taskset not found: this benchmark pins each code to its own core; skipping.")
        return 0
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) < 2:
        print(f"only {len(cores)} core available: a side-by-side run needs two; skipping.")
        return 0
    cores = cores[:2]
    env = lammps.env(lmp)
    out = Path(a.out)
    base = out / "side_by_side"
    base.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="sbs_", dir=base))

    def steps_for(default):
        if a.steps is not None:
            return a.steps
        if a.time is not None:
            return int(round(a.time / DT))
        return default

    def cores_for(k):
        swap = a.order == "jaxdem0" or (a.order == "alternate" and k % 2 == 1)
        return (cores[1], cores[0]) if swap else (cores[0], cores[1])

    harness.setup()
    from jaxdem.engine.kernels.build import available

    kernel = "fused" if available() is None else "xla"  # what contact.kernel = "auto" takes (every scene here)
    res = dict(meta=harness.meta(), cores=cores, order=a.order, dt=DT, model_lammps=MODEL, lammps_bin=lmp,
               jaxdem_kernel=kernel,
               sync=a.sync, versions=harness.versions(), load_start=list(os.getloadavg()), scenes={},
               ratio_definition="jaxdem particle-steps/s divided by LAMMPS particle-steps/s (> 1: jaxdem faster)")
    json_path = out / "side_by_side.json"

    def save():
        res["summary"] = summarise(res)
        res["meta"]["versions"] = res["versions"]
        json_path.write_text(json.dumps(res, indent=1, default=float))

    def strip(r):  # the full stdout is long; keep its tail
        r["stdout"] = {k: v[-2000:] for k, v in r["stdout"].items()}
        return r

    print(f"LAMMPS {lmp}; cores {cores}; order {a.order}; work dir {work}", flush=True)
    if "production" in scenes_sel:
        T = (a.steps * DT) if a.steps is not None else (a.time if a.time is not None else 100.0)
        sc = production_scene(T, log=lambda m: print(f"  {m}", flush=True))
        d = base / "production"
        inp, lsteps = write_lammps_production(d, sc, a.lmp_every)
        rec = res["scenes"]["production"] = dict(
            time_units=T, jaxdem_steps=sc["n_steps"], lammps_steps=lsteps, lammps_input=str(inp),
            lammps_exit_check_every=a.lmp_every, jaxdem_exit_check_every=1, geometry=sc["geo"],
            jaxdem_command_equivalent=f"jaxdem run {CONFIG} " + " ".join(f"--set {s}" for s in sc["sets"]) + " --out DIR",
            pairs=[])
        print(f"production: jaxdem {sc['n_steps']} steps, LAMMPS {lsteps} steps (exits every {a.lmp_every})", flush=True)
        own = own_dt_sets(sc["sets"])
        own_dt = float(resolve_cfg(own)["scene"]["dt"])
        if not a.no_warm:  # both of jaxdem's commands once, untimed: the timed runs find warm caches
            rec["warm_up_s"] = [warm_caches(sc["sets"], work), warm_caches(own, work)]
        rec["warm_caches"] = not a.no_warm
        own_rec = res["scenes"]["production_own_dt"] = dict(
            time_units=T, jaxdem_dt=own_dt, lammps_dt=DT, jaxdem_steps=int(round(T / own_dt)), lammps_steps=lsteps,
            warm_caches=not a.no_warm,
            jaxdem_command_equivalent=f"jaxdem run {CONFIG} " + " ".join(f"--set {s}" for s in own) + " --out DIR",
            pairs=[])
        for k in range(a.repeats):
            r = pair_production(lmp, env, d, sc, a.lmp_every, cores_for(k), work, a.timeout, tag=f"own{k}",
                                sync=a.sync == "stepping", sets=own, jdt=own_dt)
            own_rec["pairs"].append(strip(r))
            print(f"[production, each code's own dt {k}] jaxdem (dt {own_dt:g}) {r['jaxdem']['process_s']:.2f} s, "
                  f"LAMMPS (dt {DT:g}) {r['lammps']['process_s']:.2f} s: time to solution "
                  f"{r['lammps']['process_s'] / r['jaxdem']['process_s']:.2f}x; exits {r['exits']}", flush=True)
            save()
        for k in range(a.repeats):
            r = pair_production(lmp, env, d, sc, a.lmp_every, cores_for(k), work, a.timeout, tag=str(k),
                                sync=a.sync == "stepping")
            rec["pairs"].append(strip(r))
            res["versions"]["lammps"] = r["lammps"]["version"]
            j, lm_ = r["jaxdem"], r["lammps"]
            ex = r["exits"]
            print(f"[production {k}] load {r['load_before'][0]:.2f} -> {r['load_after'][0]:.2f}; cores L{r['cores']['lammps']}"
                  f"/J{r['cores']['jaxdem']}\n"
                  f"   jaxdem: {j['process_s']:.1f} s process ({_fmt(j['particle_steps_per_s_process'])} p-s/s), steady "
                  f"{_fmt(j['steady_particle_steps_per_s'])} p-s/s, first chunk done at {_fmt(j['first_chunk_done_s'])} s\n"
                  f"   LAMMPS: {lm_['process_s']:.1f} s process ({_fmt(lm_['particle_steps_per_s_process'])} p-s/s), Loop "
                  f"{lm_['loop_s']:.2f} s over {lm_['runs']} runs ({_fmt(lm_['particle_steps_per_s_loop'])} p-s/s)\n"
                  f"   ratio jaxdem/LAMMPS: process {r['ratio']['process']:.3f}, steady/Loop "
                  f"{_fmt(r['ratio'].get('steady_over_loop'))}\n"
                  f"   exits jaxdem {ex['jaxdem']}  LAMMPS {ex['lammps']}", flush=True)
            save()
    if "closed" in scenes_sel:
        chunk, steps = harness.chunking(steps_for(20000))
        _, _, st, pos, geo = scenes.chamber()
        sha = _sha(st.pos, st.vel)
        d = base / "closed"
        inp = lammps.closed_deck(d, pos, geo, steps)
        rec = res["scenes"]["closed"] = dict(steps=steps, jaxdem_chunk=chunk, lammps_input=str(inp), geometry=geo, pairs=[])
        for k in range(a.repeats):
            r = pair_rate("closed", 250, lmp, env, d, inp, steps, chunk, cores_for(k), work / f"closed{k}",
                          a.sync == "stepping", a.timeout, sha, tag=str(k))
            rec["pairs"].append(strip(r))
            res["versions"]["lammps"] = r["lammps"]["version"]
            _report(f"closed {k}", "", r, f"KE/grain {r['jaxdem']['ke_trans_per_grain_end']:.4g} vs "
                    f"{_fmt(r['lammps']['ke_trans_per_grain_end'])}")
            save()
    if "bed" in scenes_sel:
        rec = res["scenes"]["bed"] = dict(points={})
        for N in bed_ns:
            chunk, steps = harness.chunking(steps_for(bed_steps(N)))
            d = base / f"bed{N}"
            inp, sha = write_lammps_bed(d, N, steps)
            pt = rec["points"][str(N)] = dict(N=N, steps=steps, jaxdem_chunk=chunk, lammps_input=str(inp), pairs=[])
            for k in range(a.repeats):
                r = pair_rate("bed", N, lmp, env, d, inp, steps, chunk, cores_for(k), work / f"bed{N}_{k}",
                              a.sync == "stepping", a.timeout, sha, tag=str(k))
                pt["pairs"].append(strip(r))
                res["versions"]["lammps"] = r["lammps"]["version"]
                _report(f"bed N={N} {k}", f"{steps} steps; ", r, f"same start {r.get('same_initial_state')}")
                save()
    res["load_end"] = list(os.getloadavg())
    save()
    print("summary (particle-steps/s, ratio = jaxdem / LAMMPS):")
    print(json.dumps(res["summary"], indent=1, default=float))
    plot(res, out / "side_by_side.png")
    if not a.no_copy:
        (HERE / "side_by_side.json").write_text(json.dumps(compact(res), indent=1, default=float) + "\n")
    print(f"wrote {json_path} and {out / 'side_by_side.png'}" + ("" if a.no_copy else f" (copied to {HERE})"))
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main() or 0)

"""A sweep of the production job over frequencies, time to solution on the 2 cores: jaxdem's
``jaxdem sweep`` against LAMMPS running the points as independent runs, 2 at a time, each
pinned to its own core (2 ranks of independent runs).

    python experiments/bench/sweep_side_by_side.py [--points 16] [--time 20] [--repeats 2]
    python experiments/bench/sweep_side_by_side.py --quick      # 4 points x 2 time units
    python experiments/bench/sweep_side_by_side.py --time 300 --modes workers --repeats 1 \
        --json sweep_side_by_side_300.json                      # the production job's length

The scene is side_by_side.py's production job (configs/baseline.toml, flat walls as
LAMMPS's ``wall/gran``, open ends with counted exits and re-insertion, 250 grains), at
``--points`` frequencies evenly over 4..12 Hz, ``--time`` time units each from the same
poured state, each code at its own default dt (jaxdem 8e-4, LAMMPS's deck 5e-4).

* jaxdem: the whole command ``jaxdem sweep FILE`` (a copy of the baseline with a [sweep]
  section), in two modes: ``--workers 2`` (one process per core, every point alone) and
  ``--batch`` (one vmapped batch on both cores).  Each mode runs twice untimed first, so
  its compile cache, pours and list capacities are warm.
* LAMMPS: one deck per frequency (side_by_side.py's production deck), run as a queue of
  processes on the two cores, a new one starting on a core as soon as that core's last
  one ends.

The time to solution is LAMMPS's wall time over jaxdem's (> 1: jaxdem faster), for the
same points and simulated time.  Both codes' exit counts per point are recorded.
Writes experiments/bench/sweep_side_by_side.json (and out/).
"""

from __future__ import annotations

import argparse
import csv
import os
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
import side_by_side as sbs  # noqa: E402

SETS = ("run.warmup=0", "contact.wall_model=flat", "run.progress=false")


def sweep_file(d: Path, freqs, T):
    """The baseline config with the sweep's duration and a [sweep] section."""
    text = (REPO / sbs.CONFIG).read_text()
    f = d / "sweep.toml"
    f.write_text(text + f"\n[sweep]\nfrequency_hz = [{', '.join(f'{x:.6g}' for x in freqs)}]\n")
    return f


def jaxdem_sweep(cfg: Path, out: Path, mode, T):
    cmd = [sys.executable, "-m", "jaxdem", "sweep", str(cfg), "--out", str(out), "--overwrite", "--no-progress", *mode]
    cmd += [a for s in SETS + (f"scene.duration={T:g}",) for a in ("--set", s)]
    t0 = time.time()
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.time() - t0
    if r.returncode != 0:
        raise RuntimeError(f"jaxdem sweep failed (rc {r.returncode}):\n{r.stderr[-3000:]}")
    with open(out / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    return wall, rows


def lammps_queue(lmp, decks, cores):
    """Run the decks as a queue on ``cores`` (one process per core at a time); returns
    (wall seconds, each deck's parsed log)."""
    env = lammps.env(lmp)
    todo = list(enumerate(decks))
    running = {}
    logs = [None] * len(decks)
    t0 = time.time()
    while todo or running:
        for c in cores:
            if c not in running and todo:
                k, deck = todo.pop(0)
                (Path(deck).parent / "log.lammps").unlink(missing_ok=True)
                p = subprocess.Popen(["taskset", "-c", str(c)] + lammps.command(lmp, deck), cwd=Path(deck).parent, env=env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
                running[c] = (k, p)
        for c, (k, p) in list(running.items()):
            if p.poll() is not None:
                log = lammps.parse_log((Path(decks[k]).parent / "log.lammps").read_text())
                lammps.check(log, p.returncode, str(decks[k]))
                logs[k] = log
                del running[c]
        time.sleep(0.02)
    return time.time() - t0, logs


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=16)
    ap.add_argument("--time", type=float, default=20.0, help="time units per point")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--modes", default="workers,batch", help="comma-separated jaxdem modes: workers,batch")
    ap.add_argument("--json", default="sweep_side_by_side.json", help="the JSON's name, here and in --out")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(HERE / "out"))
    a = ap.parse_args()
    if a.quick:
        a.points, a.time, a.repeats = 4, 2.0, 1
    lmp = lammps.find()
    if lmp is None:
        print(lammps.MISSING)
        return 0
    harness.setup()
    cores = sorted(os.sched_getaffinity(0))[:2]
    freqs = np.linspace(4.0, 12.0, a.points)
    Path(a.out).mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="sweep_sbs_", dir=a.out))
    cfg = sweep_file(work, freqs, a.time)
    sc = sbs.production_scene(a.time, log=lambda m: print(f"  {m}", flush=True))
    decks = []
    for k, f in enumerate(freqs):
        # the deck's drive in cycles per time unit: the production scene's (at 10 Hz) scaled
        sc_f = dict(sc, geo=dict(sc["geo"], nu=sc["geo"]["nu"] * float(f) / 10.0))
        decks.append(str(sbs.write_lammps_production(work / f"lammps_{k}", sc_f, 100)[0]))
    modes = {"workers 2": ["--workers", "2"], "batch": ["--batch"]}
    picked = {"workers": "workers 2", "batch": "batch"}
    try:
        modes = {picked[m]: modes[picked[m]] for m in a.modes.split(",")}
    except KeyError:
        ap.error(f"--modes: pick from workers,batch, got {a.modes!r}")
    for name, m in modes.items():  # warm: compile cache, pours, list capacities
        for _ in range(2):
            w, _ = jaxdem_sweep(cfg, work / "warm", m, a.time)
            print(f"warm-up {name}: {w:.1f} s", flush=True)
    res = {"points": a.points, "time_units": a.time, "frequencies_hz": freqs.tolist(), "cores": cores,
           "lammps_dt": lammps.DT, "jaxdem_dt": float(sbs.resolve_cfg(SETS)["scene"]["dt"]), "rounds": []}
    for r in range(a.repeats):
        rnd = {}
        for name, m in modes.items():
            w, rows = jaxdem_sweep(cfg, work / f"jaxdem_{r}", m, a.time)
            rnd[name] = {"wall_s": w, "rows": [{k: float(row[k]) for k in ("frequency_hz", "R_net", "counts_up", "counts_down")}
                                               for row in rows]}
            print(f"[round {r}] jaxdem sweep {name}: {w:.2f} s", flush=True)
        w, logs = lammps_queue(lmp, decks, cores)
        rnd["lammps"] = {"wall_s": w, "counts": [lg.get("counts") for lg in logs]}
        print(f"[round {r}] LAMMPS, {a.points} runs 2 at a time: {w:.2f} s", flush=True)
        rnd["ratio"] = {name: w / rnd[name]["wall_s"] for name in modes}
        print(f"[round {r}] time to solution, LAMMPS / jaxdem: " + ", ".join(f"{k} {v:.2f}" for k, v in rnd["ratio"].items()),
              flush=True)
        res["rounds"].append(rnd)
    best_l = min(x["lammps"]["wall_s"] for x in res["rounds"])
    res["summary"] = {name: {"jaxdem_wall_s": min(x[name]["wall_s"] for x in res["rounds"]), "lammps_wall_s": best_l,
                             "ratio_time_to_solution": best_l / min(x[name]["wall_s"] for x in res["rounds"])}
                      for name in modes}
    print(res["summary"])
    harness.write_json(Path(a.out) / a.json, res, copy_to=None if a.quick else HERE / a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

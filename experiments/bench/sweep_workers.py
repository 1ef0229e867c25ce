"""A frequency sweep of the N = 250 micro-sorter run the ways ``jaxdem sweep`` offers, end
to end through the command line (pours, compiles, checkpoints and outputs included).

    python experiments/bench/sweep_workers.py [--points 8] [--duration 15] [--repeats 2]
    python experiments/bench/sweep_workers.py --quick     # smoke: 2 points x 2 time units, 1 round

Modes: one vmapped batch on all cores (the default), the same batch on one core
(``--cores 1``), and the grid split over one worker per core (``--workers K``, every
point alone) and over one worker (``--workers 1``).  Each mode runs ``--repeats`` times,
the modes interleaved; every run after the first of a mode finds the compile cache and
the pours warm, so its wall time is mostly stepping.  Particle-steps/s counts the
steps of every point over the command's wall time.  With LAMMPS installed
(lammps.py says how) its one-core rate on the closed N = 250 chamber (lammps.closed_deck)
is measured in the same run, after each repeat of the modes.

Writes out/sweep_workers.json and .png.
"""

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))

import harness  # noqa: E402
import lammps  # noqa: E402

SWEEP = """
[channel]
N = 250
A = 2.0
[scene]
duration = {duration}
[run]
warmup = 1.0
record_interval = 0.5
chunk_time = 5.0
[sweep]
frequency_hz = {freqs}
"""


def run_mode(cfg, out, args, env):
    wall, _ = harness.time_command([sys.executable, "-m", "jaxdem", "sweep", str(cfg), "--out", str(out),
                                    "--no-progress", *args], env=env)
    return wall, json.loads((out / "sweep.json").read_text())


def lammps_rate(steps):
    lmp = lammps.find()
    if lmp is None:
        return None
    global _CHAMBER
    if _CHAMBER is None:  # the poured chamber (jaxdem, in this process; cached on disk)
        import scenes

        _CHAMBER = scenes.chamber(250)[3:]
    pos, geo = _CHAMBER
    with tempfile.TemporaryDirectory() as d:
        res = lammps.run(lmp, lammps.closed_deck(d, pos, geo, steps))
    return 250 * res["steps"] / res["loop_s"]


_CHAMBER = None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=8, help="frequencies, evenly over 2..9 Hz")
    ap.add_argument("--duration", type=float, default=15.0, help="simulated time units per point")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--lammps-steps", type=int, default=20000)
    ap.add_argument("--quick", action="store_true", help="smoke run: 2 points x 2 time units, 1 round, 400 LAMMPS steps")
    ap.add_argument("--out", default=str(HERE / "out"))
    a = ap.parse_args()
    if a.quick:
        a.points, a.duration, a.repeats, a.lammps_steps = 2, 2.0, 1, 400
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    ncores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    freqs = [round(2.0 + 7.0 * k / max(1, a.points - 1), 3) for k in range(a.points)]
    work = tempfile.mkdtemp(prefix="jaxdem_sweep_workers_")
    cfg = Path(work) / "sweep.toml"
    cfg.write_text(SWEEP.format(duration=a.duration, freqs=freqs))
    env = dict(os.environ, JAXDEM_CACHE_DIR=str(Path(work) / "cache"))
    modes = {"vmapped, all cores": [], "vmapped, --cores 1": ["--cores", "1"],
             f"--workers {ncores}": ["--workers", str(ncores)], "--workers 1": ["--workers", "1"]}
    runs = {m: [] for m in modes}
    lammps = []
    dt = 5e-4
    steps = int(round(a.duration / dt))
    for r in range(a.repeats):
        for m, args in modes.items():
            wall, meta = run_mode(cfg, Path(work) / f"out{len(runs[m])}_{m.replace(' ', '_')}", args, env)
            rows = [{k: row[k] for k in ("frequency_hz", "counts_up", "counts_down")}
                    for row in _rows(Path(work) / f"out{len(runs[m])}_{m.replace(' ', '_')}" / "sweep.csv")]
            runs[m].append({"wall_s": wall, "particle_steps_per_s": 250 * a.points * steps / wall,
                            "reallocations": sum(g.get("reallocations", 0) for g in meta["groups"]), "rows": rows})
            print(f"round {r} {m:22s} {wall:7.1f} s  {250 * a.points * steps / wall:.3g} p-steps/s", flush=True)
        lr = lammps_rate(a.lammps_steps)
        if lr is not None:
            lammps.append(lr)
            print(f"round {r} LAMMPS, 1 core        {lr:.3g} p-steps/s", flush=True)
    best = {m: max(x["particle_steps_per_s"] for x in v) for m, v in runs.items()}
    rec = {"cores": ncores, "N": 250, "points": a.points, "frequencies_hz": freqs, "steps_per_point": steps, "dt": dt,
           "dtype": "float64", "device": "cpu", "runs": runs, "best_particle_steps_per_s": best,
           "lammps_one_core_particle_steps_per_s": lammps,
           "ratio_workers_over_vmapped": best[f"--workers {ncores}"] / best["vmapped, all cores"]}
    if lammps:
        rec["ratio_workers_over_lammps_per_round"] = [
            runs[f"--workers {ncores}"][r]["particle_steps_per_s"] / lammps[r] for r in range(len(lammps))]
    harness.write_json(out / "sweep_workers.json", rec)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    names = list(best) + (["LAMMPS, 1 core (closed chamber)"] if lammps else [])
    vals = list(best.values()) + ([max(lammps)] if lammps else [])
    ax.barh(names, vals)
    ax.set_xlabel("particle-steps / s (best run, whole command)")
    ax.set_title(f"N = 250, {a.points} frequencies x {a.duration:g} time units, {ncores} CPU cores", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "sweep_workers.png", dpi=110)
    print(json.dumps({k: v for k, v in rec.items() if k != "runs"}, indent=1))


def _rows(path):
    import csv

    with open(path) as fh:
        return list(csv.DictReader(fh))


if __name__ == "__main__":
    main()

"""The baseline's R_net against dt, contact onset and float precision, over seeds.

    python experiments/dt_study.py                  # 5 variants x 5 seeds, ~25 min on 2 cores
    python experiments/dt_study.py --report         # table and figure from the results on disk

Each variant is one ``jaxdem sweep`` of ``configs/baseline.toml`` (N = 250, 5 Hz, 300 time
units after 100 of warm-up) over ``scene.seed`` = 0..4, with ``--workers 2``; the seeds are
independent samples (the run is chaotic, and the seed drives the insertions).  A variant
agrees with the reference when its seed-mean R_net lies within twice the combined standard
error of the two means (the standard error from the scatter over seeds, not from the
reported block errors).

Writes experiments/results/dt_study/<variant>/ (the sweeps), dt_study.json and
docs/figures/dt_study.png.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "experiments" / "results" / "dt_study"
FIG = ROOT / "docs" / "figures" / "dt_study.png"
SEEDS = (0, 1, 2, 3, 4)
#: (name, dt, dtype, onset); the first is the reference (dt 5e-4 with the step onset, LAMMPS's choice)
VARIANTS = (
    ("dt5e-4_f64_step", 5e-4, "float64", "step"),
    ("dt5e-4_f64_touch", 5e-4, "float64", "touch"),
    ("dt8e-4_f64_touch", 8e-4, "float64", "touch"),
    ("dt5e-4_f32_touch", 5e-4, "float32", "touch"),
    ("dt8e-4_f32_touch", 8e-4, "float32", "touch"),
)


def run_variant(name, dt, dtype, onset, seeds, workers):
    d = OUT / name
    d.mkdir(parents=True, exist_ok=True)
    cfg = (ROOT / "configs" / "baseline.toml").read_text() + f"\n[sweep]\nseed = {list(seeds)}\n"
    f = d / "sweep_file.toml"
    f.write_text(cfg)
    cmd = [sys.executable, "-m", "jaxdem", "sweep", str(f), "--out", str(d), "--workers", str(workers), "--no-progress",
           "--set", f"scene.dt={dt}", "--set", f'scene.dtype="{dtype}"', "--set", f'contact.onset="{onset}"']
    t0 = time.time()
    p = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    wall = time.time() - t0
    (d / "stderr.txt").write_text(p.stderr)
    if p.returncode:
        print(p.stderr[-3000:])
        raise SystemExit(f"{name}: jaxdem sweep failed ({p.returncode})")
    return {"command": " ".join(cmd), "wall_s": wall}


def read(name):
    rows = list(csv.DictReader(open(OUT / name / "sweep.csv")))
    return [dict(seed=int(r["seed"]), R_net=float(r["R_net"]), R_net_err=float(r["R_net_err"]),
                 n_up=int(r["n_up"]), n_down=int(r["n_down"])) for r in rows]


def summarise(meta):
    res = {}
    for name, dt, dtype, onset in VARIANTS:
        if not (OUT / name / "sweep.csv").exists():
            continue
        rows = read(name)
        x = [r["R_net"] for r in rows]
        n = len(x)
        mean = sum(x) / n
        sd = math.sqrt(sum((v - mean) ** 2 for v in x) / (n - 1)) if n > 1 else float("nan")
        res[name] = dict(dt=dt, dtype=dtype, onset=onset, n_seeds=n, R_net_mean=mean, R_net_sd=sd,
                         R_net_se=sd / math.sqrt(n), mean_reported_err=sum(r["R_net_err"] for r in rows) / n,
                         rows=rows, **meta.get(name, {}))
    ref = res.get(VARIANTS[0][0])
    for name, r in res.items():
        if ref is None:
            break
        for rname in (VARIANTS[0][0], VARIANTS[1][0]):
            rr = res.get(rname)
            if rr is None or rname == name:
                continue
            diff = r["R_net_mean"] - rr["R_net_mean"]
            se = math.hypot(r["R_net_se"], rr["R_net_se"])
            r[f"vs_{rname}"] = dict(diff=diff, se=se, z=diff / se, within_2se=abs(diff) <= 2 * se)
    return res


def plot(res):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4))
    names = list(res)
    for k, name in enumerate(names):
        r = res[name]
        xs = [k + 0.06 * (j - 2) for j in range(r["n_seeds"])]
        ax.plot(xs, [1e4 * q["R_net"] for q in r["rows"]], "o", color="0.6", ms=4)
        ax.errorbar(k + 0.3, 1e4 * r["R_net_mean"], yerr=2e4 * r["R_net_se"], fmt="s", color="C0", capsize=4)
    ax.axhline(1e4 * res[names[0]]["R_net_mean"], color="C3", ls=":", lw=1, label="reference mean")
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels([n.replace("_", "\n") for n in names], fontsize=8)
    ax.set_ylabel("R_net x 1e4 (per grain per time unit)")
    ax.set_title("baseline (5 Hz, N = 250, 300 time units): seeds (grey), mean +- 2 s.e. (blue)", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    FIG.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIG, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--report", action="store_true")
    ap.add_argument("--only", default="", help="comma-separated variant names to run")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    jf = OUT / "dt_study.json"
    meta = json.loads(jf.read_text()).get("meta", {}) if jf.exists() else {}
    if not a.report:
        only = set(filter(None, a.only.split(",")))
        for name, dt, dtype, onset in VARIANTS:
            if only and name not in only:
                continue
            print(f"{name}: ...", flush=True)
            meta[name] = run_variant(name, dt, dtype, onset, SEEDS, a.workers)
            print(f"{name}: {meta[name]['wall_s']:.0f} s", flush=True)
            jf.write_text(json.dumps({"meta": meta}, indent=2))
    res = summarise(meta)
    jf.write_text(json.dumps({"meta": meta, "variants": res}, indent=2))
    for name, r in res.items():
        line = (f"{name:18s} R_net = {r['R_net_mean']:+.3e} +- {r['R_net_se']:.1e} (s.e. over {r['n_seeds']} seeds; "
                f"seed sd {r['R_net_sd']:.1e}, mean reported err {r['mean_reported_err']:.1e})")
        for k, v in r.items():
            if k.startswith("vs_"):
                line += f"  {k}: {v['z']:+.2f} s.e."
        if "wall_s" in r:
            line += f"  [{r['wall_s']:.0f} s]"
        print(line)
    if res:
        plot(res)
        print(f"wrote {jf} and {FIG}")


if __name__ == "__main__":
    main()

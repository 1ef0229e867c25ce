"""The micro-sorter's flows in LAMMPS and in jaxdem, compared by the scatter over seeds.

    python experiments/bench/lammps_flows.py                 # both wall models, FREQS x SEEDS
    python experiments/bench/lammps_flows.py --quick         # smoke: one short run per model
    python experiments/bench/lammps_flows.py --report        # the tables from what has run

The scene is configs/baseline.toml (N = 250, A = 2, theta = 1 deg, phi = 30 deg, lid at
6, 300 time units, the window from 100 to 300) with ``contact.wall_model`` set, and the
LAMMPS deck is lammps.production_deck: the chamber's frame (gravity along the incline,
the drive's pseudo-force), the base, the lid and the two side walls, open ends counted
and deleted every EVERY steps, as many grains re-inserted at random into jaxdem's
insertion block, at rest in the lab.  Each LAMMPS run starts from jaxdem's pour of the
same config and seed (the state ``jaxdem run`` starts from), with the seed also seeding
LAMMPS's insertions.  LAMMPS runs at its deck's dt = 5e-4 (its onset is first order in
dt); jaxdem's figures are experiments/wall_models.py's sweeps (its defaults: dt 8e-4).

The laws, set up in LAMMPS as jaxdem has them (``pair_style granular``, ``wall/gran``):

* pairs (lammps.MODEL): Hertz F = k_n sqrt(R_eff) xi^{3/2} with k_n = 2e5, i.e. jaxdem's
  K = 1e5 at R_eff = 1/4; dashpot gamma_n m_eff with gamma_n = 15; viscous friction
  capped by Coulomb, eta_t = x_gamma_t gamma_n m_eff = 7.5 (jaxdem's gamma_t), mu = 0.5;
  the total normal force clamped at >= 0 (``limit_damping``).
* walls, where LAMMPS's R_eff = R and m_eff = m:
  - ``flat`` (jaxdem R_eff = R, m_eff = m): k_n = 2e5 (K = sqrt(2) 1e5), damping 15,
    x_gamma_t = 0.5 so that eta_t = 7.5 as in jaxdem (LAMMPS's own default would be 15);
  - ``virtual_grain`` (jaxdem R_eff = R/2, m_eff = m/2): k_n = 2e5 / sqrt(2) (K = 1e5,
    the pair's), damping 7.5 (= 15 m/2), x_gamma_t = 1 (eta_t = 7.5).

Writes out/lammps_flows.json and, unless --quick, a copy next to this script
(``lammps_flows.json``) with per model and frequency the mean and standard error of
R_up, R_down and R_net over the seeds in each code and z = (LAMMPS - jaxdem) / se.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import tomllib
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import lammps  # noqa: E402

OUT = HERE / "out"
FREQS = [5.0, 7.0, 8.0, 9.0, 10.0, 12.0]
SEEDS = [1, 2, 3]
EVERY = 100
DT = 5e-4
_TAIL = "damping mass_velocity tangential linear_nohistory {x:g} 0.5 limit_damping"
WALLS = {"flat": f"hertz 2e5 15.0 {_TAIL.format(x=0.5)}",
         "virtual_grain": f"hertz {2e5 / math.sqrt(2.0):.12g} 7.5 {_TAIL.format(x=1.0)}"}
FLOWS = ("R_up", "R_down", "R_net")


def config(model, nu_hz, seed, duration=300.0, warmup=100.0):
    cfg = tomllib.loads((REPO / "configs" / "baseline.toml").read_text())
    cfg["channel"]["frequency_hz"] = nu_hz
    cfg["scene"].update(seed=seed, duration=duration)
    cfg["run"].update(warmup=warmup, progress=False)
    cfg.setdefault("contact", {})["wall_model"] = model
    return cfg


def scene(cfg):
    """jaxdem's start state of ``cfg`` (its cached pour) and the deck's geometry."""
    import jaxdem
    from jaxdem.scene.build import build
    from jaxdem.scene.channel import resolve
    from jaxdem.scene.pour import start

    jaxdem.setup_jax()
    rcfg = resolve(cfg)
    spec, params, ch, N, nu = build(rcfg)
    pos, vel, om, act = start(rcfg, spec, params, ch, N, log=lambda *a: None)
    if not np.all(np.asarray(act)):
        raise RuntimeError("the start state has waiting grains; this comparison expects a full pour")
    geo = dict(U=ch.U, L=ch.L, H=ch.H, phi=ch.phi, theta=ch.theta, h=ch.wall_height, A=rcfg["channel"]["A"], nu=nu,
               N=N, lid=bool(rcfg["channel"]["lid"]), insert_lo=list(ch.exits.insert_lo), insert_hi=list(ch.exits.insert_hi),
               domain_lo=list(ch.domain_lo), domain_hi=list(ch.domain_hi))
    return rcfg, np.asarray(pos), np.asarray(vel), np.asarray(om), geo


def flows(text, t0, t1, N, dt=DT):
    """R_up, R_down, R_net over [t0, t1] from the deck's LMP_FLOW lines (cumulative
    counts): exits / (N T), eqs. 5.1-5.3 as jaxdem.observe.flows."""
    rows = np.array([[float(x) for x in m] for m in re.findall(r"LMP_FLOW (\d+) (\d+) (\d+) (\d+)", text)])
    t = rows[:, 0] * dt
    k0, k1 = int(np.argmin(np.abs(t - t0))), int(np.argmin(np.abs(t - t1)))
    T = t[k1] - t[k0]
    up, dn = (rows[k1, 1] - rows[k0, 1]) / (N * T), (rows[k1, 2] - rows[k0, 2]) / (N * T)
    return {"R_up": up, "R_down": dn, "R_net": up - dn, "n_up": int(rows[k1, 1] - rows[k0, 1]),
            "n_down": int(rows[k1, 2] - rows[k0, 2]), "window": [float(t[k0]), float(t[k1])]}


def run_one(lmp, model, nu_hz, seed, duration, warmup, runs, every=None):
    every = EVERY if every is None else every
    d = runs / model / (f"{nu_hz:g}hz_s{seed}" + ("" if every == EVERY else f"_every{every}"))
    done = d / "flows.json"
    if done.exists():
        return json.loads(done.read_text())
    rcfg, pos, vel, om, geo = scene(config(model, nu_hz, seed, duration, warmup))
    n_steps = int(round(duration / DT))
    deck, _ = lammps.production_deck(d, pos, vel, om, geo, n_steps, every, seed=1000 + seed, wall=WALLS[model], dt=DT)
    lm = lammps.run(lmp, deck, timeout=3600)
    r = flows((d / "log.lammps").read_text(errors="replace"), warmup, duration, geo["N"])
    r.update(model=model, frequency_hz=nu_hz, seed=seed, process_s=lm["process_s"], version=lm["version"], every=every)
    done.write_text(json.dumps(r, indent=1))
    print(f"[lammps {model} {nu_hz:g} Hz seed {seed}] R_up {r['R_up']:.4g} R_down {r['R_down']:.4g} "
          f"R_net {r['R_net']:+.4g} ({lm['process_s']:.0f} s)", flush=True)
    return r


def jaxdem_rows(model):
    from wall_models import read  # noqa: PLC0415

    try:
        return read(model)
    except FileNotFoundError:
        return None


def report(quick=False):
    from wall_models import nu_c_line, root_range, stats  # noqa: PLC0415

    runs = OUT / ("lammps_flows_quick" if quick else "lammps_flows")
    res = {"dt_lammps": DT, "exit_check_every_lammps": EVERY, "walls_lammps": WALLS, "pairs_lammps": lammps.MODEL,
           "freqs_hz": FREQS, "seeds": SEEDS, "models": {}}
    worst = 0.0
    for model in WALLS:
        lrows = [json.loads(p.read_text()) for p in sorted((runs / model).glob("*/flows.json"))
                 if json.loads(p.read_text()).get("every", EVERY) == EVERY]
        jrows = jaxdem_rows(model) or []
        tab = {}
        for nu in FREQS:
            L = [r for r in lrows if abs(r["frequency_hz"] - nu) < 1e-9]
            J = [r for r in jrows if abs(r["frequency_hz"] - nu) < 1e-9]
            if not L:
                continue
            row = {}
            for k in FLOWS:
                ls = stats(L, k)
                js = stats(J, k) if len(J) > 1 else None
                ent = {"lammps": ls, "jaxdem": js}
                if js:
                    se = math.hypot(ls["se"], js["se"])
                    ent["z"] = (ls["mean"] - js["mean"]) / se
                    worst = max(worst, abs(ent["z"]))
                row[k] = ent
            tab[f"{nu:g}"] = row
        res["models"][model] = tab

        rng = root_range(jrows or lrows)  # the same frequencies in both codes
        lc = nu_c_line(lrows, *rng) if rng else None
        jc = nu_c_line(jrows, *rng) if rng and jrows else None
        res.setdefault("nu_c_line", {})[model] = {"lammps": lc, "jaxdem": jc,
                                                  "diff_hz": lc["nu_c_hz"] - jc["nu_c_hz"] if lc and jc else None,
                                                  "se_hz": math.hypot(lc["se_hz"], jc["se_hz"]) if lc and jc else None}
    res["worst_abs_z"] = worst
    OUT.mkdir(exist_ok=True)
    (OUT / "lammps_flows.json").write_text(json.dumps(res, indent=1))
    if not quick and all(res["models"].get(m) for m in WALLS):  # a checkout without the runs keeps the kept copy
        (HERE / "lammps_flows.json").write_text(json.dumps(res, indent=1))
    for model, tab in res["models"].items():
        print(f"\n{model}: mean +- s.e. over seeds (per time unit), z = (LAMMPS - jaxdem) / s.e.")
        for nu, row in tab.items():
            cells = []
            for k in FLOWS:
                e = row[k]
                j = e["jaxdem"]
                cells.append(f"{k} L {e['lammps']['mean']:+.4f}+-{e['lammps']['se']:.4f}"
                             + (f" J {j['mean']:+.4f}+-{j['se']:.4f} z {e['z']:+.1f}" if j else ""))
            print(f"  {nu:>4} Hz  " + " | ".join(cells))
        print(f"  nu_c (a fit next to the sign change, wall_models.nu_c_line): {res['nu_c_line'][model]}")
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one 20-unit run per model (smoke)")
    ap.add_argument("--report", action="store_true")
    ap.add_argument("--models", nargs="*", default=list(WALLS), choices=list(WALLS))
    ap.add_argument("--every", type=int, default=EVERY, help="steps between LAMMPS's exit checks (the runs "
                    "with another value than EVERY go to their own folders and into cadence.json, not the tables)")
    ap.add_argument("--freqs", type=float, nargs="*", default=None)
    a = ap.parse_args(argv)
    if not a.report:
        lmp = lammps.find()
        if lmp is None:
            print(lammps.MISSING)
            return 0
        for model in a.models:
            for nu in ([10.0] if a.quick else a.freqs or FREQS):
                for seed in ([1] if a.quick else SEEDS):
                    run_one(lmp, model, nu, seed, *((20.0, 5.0) if a.quick else (300.0, 100.0)),
                            OUT / ("lammps_flows_quick" if a.quick else "lammps_flows"), a.every)
        if a.every != EVERY:
            return 0
    report(a.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())

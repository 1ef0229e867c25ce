"""The micro-sorter's flows in LAMMPS and in jaxdem, compared by the scatter over seeds.

    python experiments/bench/lammps_flows.py --exits-every-step   # both wall models, FREQS x SEEDS (matched)
    python experiments/bench/lammps_flows.py                      # the same with exits every EVERY steps
    python experiments/bench/lammps_flows.py --quick              # smoke: one short run per model
    python experiments/bench/lammps_flows.py --report             # the tables from what has run

The matched comparison counts and deletes LAMMPS's exits at every step (as jaxdem does)
and takes jaxdem's sweeps with ``channel.side_walls = "planes"`` (the deck's side walls
are planes that go on past the chamber's ends; experiments/wall_models.py --planes).

The scene is configs/baseline.toml (N = 250, A = 2, theta = 1 deg, phi = 30 deg, lid at
6, 300 time units, the window from 100 to 300) with ``contact.wall_model`` set, and the
LAMMPS deck is lammps.production_deck: the chamber's frame (gravity along the incline,
the drive's pseudo-force), the base, the lid and the two side walls, open ends counted
and deleted every EVERY steps (every step with --exits-every-step), as many grains
re-inserted every EVERY steps at random into jaxdem's insertion block, at rest in the lab.
Each LAMMPS run starts from jaxdem's pour of the same config and seed (the state ``jaxdem
run`` starts from), with the seed also seeding
LAMMPS's insertions.  LAMMPS runs at its deck's dt = 5e-4 (its onset is first order in
dt); jaxdem's figures are experiments/wall_models.py's sweeps (its defaults: dt 8e-4;
the "matched_dt" comparison takes its sweeps at LAMMPS's dt and onset, --planes --matched;
"matched_lever" those with the walls' friction lever R as well, as LAMMPS's wall/gran takes
it, --planes --matched --lever-radius).  ``--markdown`` prints the validation page's tables.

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
    g = start(rcfg, spec, params, ch, N, log=lambda *a: None)
    pos, vel, om, act = g["pos"], g["vel"], g["omega"], g["active"]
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


def run_one(lmp, model, nu_hz, seed, duration, warmup, runs, every=None, exits_every_step=False):
    every = EVERY if every is None else every
    d = runs / model / (f"{nu_hz:g}hz_s{seed}" + ("" if every == EVERY else f"_every{every}")
                        + ("_exits_every_step" if exits_every_step else ""))
    done = d / "flows.json"
    if done.exists():
        return json.loads(done.read_text())
    rcfg, pos, vel, om, geo = scene(config(model, nu_hz, seed, duration, warmup))
    n_steps = int(round(duration / DT))
    deck, _ = lammps.production_deck(d, pos, vel, om, geo, n_steps, every, seed=1000 + seed, wall=WALLS[model], dt=DT,
                                     exits_every_step=exits_every_step)
    lm = lammps.run(lmp, deck, timeout=3600)
    r = flows((d / "log.lammps").read_text(errors="replace"), warmup, duration, geo["N"])
    r.update(model=model, frequency_hz=nu_hz, seed=seed, process_s=lm["process_s"], version=lm["version"], every=every,
             exits_every_step=exits_every_step)
    done.write_text(json.dumps(r, indent=1))
    print(f"[lammps {model} {nu_hz:g} Hz seed {seed}] R_up {r['R_up']:.4g} R_down {r['R_down']:.4g} "
          f"R_net {r['R_net']:+.4g} ({lm['process_s']:.0f} s)", flush=True)
    return r


def jaxdem_rows(model, names=None):
    from wall_models import SWEEPS, read  # noqa: PLC0415

    try:
        return read(model, names or tuple(SWEEPS))
    except FileNotFoundError:
        return None


def _exits_every_step(r):
    return r.get("every", EVERY) == EVERY and r.get("exits_every_step", False)


#: the comparisons: LAMMPS's runs (which of them) against jaxdem's sweeps (which of them)
COMPARISONS = {
    "matched": {"what": "LAMMPS with exits counted and deleted every step; jaxdem with channel.side_walls = 'planes' "
                        "(the deck's side walls go on past the ends) at its own dt (8e-4) and second-order onset",
                "lammps": _exits_every_step, "jaxdem": ("planes",)},
    "matched_dt": {"what": "as matched, with jaxdem also at LAMMPS's dt (5e-4) and first-order onset "
                           "(experiments/wall_models.py --planes --matched), where it has run",
                   "lammps": _exits_every_step, "jaxdem": ("lammps_settings",)},
    "matched_lever": {"what": "as matched_dt, with the walls' friction lever R in jaxdem too, as LAMMPS's wall/gran "
                              "takes it (contact.wall_lever = 'radius'; wall_models.py --planes --matched --lever-radius)",
                      "lammps": _exits_every_step, "jaxdem": ("lever_radius",)},
    "deck": {"what": f"LAMMPS with exits checked every {EVERY} steps; jaxdem with its finite side walls (the default)",
             "lammps": lambda r: r.get("every", EVERY) == EVERY and not r.get("exits_every_step", False),
             "jaxdem": None},
}


def welch(a, b, z):
    """Welch's test of two means from few seeds each: its degrees of freedom
    (Welch-Satterthwaite) and the two-sided p of |t| >= |z| (z is Welch's t).  With 3 and 4
    seeds the standard errors are themselves uncertain, so |z| > 2 happens more often than
    for a normal z: p says how often."""
    from scipy import stats as st  # noqa: PLC0415

    va, vb = a["se"] ** 2, b["se"] ** 2
    den = va * va / (a["n"] - 1) + vb * vb / (b["n"] - 1)
    dof = (va + vb) ** 2 / den if den > 0 else float("inf")
    return {"welch_dof": dof, "p": float(2 * st.t.sf(abs(z), dof))}


def compare(lrows, jrows):
    """Per frequency and flow: LAMMPS's and jaxdem's mean +- s.e. over seeds, and z; the
    parabola's nu_c in both codes over the same frequencies; the worst |z|."""
    from wall_models import nu_c_line, root_range, stats  # noqa: PLC0415

    tab, worst = {}, 0.0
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
            if js and ls["n"] > 1:
                se = math.hypot(ls["se"], js["se"])
                ent["z"] = (ls["mean"] - js["mean"]) / se
                ent.update(welch(ls, js, ent["z"]))
                worst = max(worst, abs(ent["z"]))
            row[k] = ent
        tab[f"{nu:g}"] = row
    rng = root_range(jrows or lrows)  # the same frequencies in both codes
    lc = nu_c_line(lrows, *rng) if rng and lrows else None
    jc = nu_c_line(jrows, *rng) if rng and jrows else None
    nu_c = {"lammps": lc, "jaxdem": jc, "diff_hz": lc["nu_c_hz"] - jc["nu_c_hz"] if lc and jc else None,
            "se_hz": math.hypot(lc["se_hz"], jc["se_hz"]) if lc and jc else None}
    return tab, nu_c, worst


def overall(models):
    """Over every frequency and wall model, for R_net: how many |z| exceed 2; each Welch p
    as the normal z it stands for, their squares summed against chi^2 with as many degrees
    of freedom (the plain z's squares are not chi^2: their standard errors come from 3-4
    seeds); and the smallest p with its Bonferroni bound (the chance that the smallest of n
    p-values is that small if both codes run the same physics)."""
    from scipy import stats as st  # noqa: PLC0415

    zs = [row["R_net"]["z"] for tab in models.values() for row in tab.values() if "z" in row["R_net"]]
    ps = [row["R_net"]["p"] for tab in models.values() for row in tab.values() if "p" in row["R_net"]]
    if not zs:
        return None
    chi2 = float(sum(st.norm.isf(p / 2) ** 2 for p in ps))
    return {"n": len(zs), "n_abs_z_over_2": sum(abs(z) > 2 for z in zs), "chi2_R_net": chi2,
            "p_chi2": float(st.chi2.sf(chi2, len(ps))), "min_p": min(ps), "min_p_bonferroni": min(1.0, min(ps) * len(ps))}


def report(quick=False):
    runs = OUT / ("lammps_flows_quick" if quick else "lammps_flows")
    res = {"dt_lammps": DT, "insert_every_lammps": EVERY, "walls_lammps": WALLS, "pairs_lammps": lammps.MODEL,
           "freqs_hz": FREQS, "seeds": SEEDS, "comparisons": {}}
    for name, c in COMPARISONS.items():
        out = {"what": c["what"], "models": {}, "nu_c_line": {}, "worst_abs_z": 0.0}
        for model in WALLS:
            allrows = [json.loads(p.read_text()) for p in sorted((runs / model).glob("*/flows.json"))]
            lrows = [r for r in allrows if c["lammps"](r)]
            if not lrows:
                continue
            tab, nu_c, worst = compare(lrows, jaxdem_rows(model, c["jaxdem"]) or [])
            out["models"][model], out["nu_c_line"][model] = tab, nu_c
            out["worst_abs_z"] = max(out["worst_abs_z"], worst)
        out["overall"] = overall(out["models"])
        res["comparisons"][name] = out
    OUT.mkdir(exist_ok=True)
    (OUT / "lammps_flows.json").write_text(json.dumps(res, indent=1))
    full = all(res["comparisons"][n]["models"].get(m) for n in ("matched", "deck") for m in WALLS)
    if not quick and full:  # a checkout without the runs keeps the kept copy
        (HERE / "lammps_flows.json").write_text(json.dumps(res, indent=1))
    for name, out in res["comparisons"].items():
        print(f"\n== {name}: {out['what']}")
        for model, tab in out["models"].items():
            print(f"{model}: mean +- s.e. over seeds (per time unit), z = (LAMMPS - jaxdem) / s.e.")
            for nu, row in tab.items():
                cells = []
                for k in FLOWS:
                    e = row[k]
                    j = e["jaxdem"]
                    cells.append(f"{k} L {e['lammps']['mean']:+.4f}+-{e['lammps']['se']:.4f}"
                                 + (f" J {j['mean']:+.4f}+-{j['se']:.4f}" if j else "")
                                 + (f" z {e['z']:+.1f}" if j and e.get("z") is not None else ""))
                print(f"  {nu:>4} Hz  " + " | ".join(cells))
            print(f"  nu_c (a fit next to the sign change, wall_models.nu_c_line): {out['nu_c_line'][model]}")
        print(f"  overall: {out['overall']}")
    return res


def markdown(res: dict) -> str:
    """The validation page's tables from a report: per comparison, R_net in both codes per
    point with z, Welch's p and the R_up and R_down z; the overall test; nu_c."""
    out = []
    for name, c in res["comparisons"].items():
        out += [f"**{name}**: {c['what']}", "",
                "| wall model | ν (Hz) | seeds L / J | R_net LAMMPS (10⁻³) | R_net jaxdem (10⁻³) | z | p (Welch) | R_up z "
                "| R_down z |", "|---|---|---|---|---|---|---|---|---|"]
        for model, tab in c["models"].items():
            for nu, row in tab.items():
                e, j = row["R_net"], row["R_net"]["jaxdem"]
                if not j or "z" not in e:  # no jaxdem runs here, or one seed a side (no scatter)
                    continue
                f = lambda s: f"{1e3 * s['mean']:+.2f} ± {1e3 * s['se']:.2f}"  # noqa: E731
                out.append(f"| `{model}` | {nu} | {e['lammps']['n']} / {j['n']} | {f(e['lammps'])} | {f(j)} | "
                           f"{e['z']:+.1f} | {e['p']:.2f} | {row['R_up']['z']:+.1f} | {row['R_down']['z']:+.1f} |")
        o = c["overall"]
        if o:
            out += ["", f"R_net over the {o['n']} points: |z| > 2 at {o['n_abs_z_over_2']}; the Welch p's as normal z's "
                    f"give χ² = {o['chi2_R_net']:.1f} on {o['n']} degrees of freedom (p = {o['p_chi2']:.2f}); the "
                    f"smallest p is {o['min_p']:.3f}, {o['min_p_bonferroni']:.2f} after Bonferroni."]
        out += ["", "| wall model | ν_c LAMMPS (Hz) | ν_c jaxdem (Hz) | difference (Hz) |", "|---|---|---|---|"]
        for model, v in c["nu_c_line"].items():
            if v and v.get("jaxdem"):
                out.append(f"| `{model}` | {v['lammps']['nu_c_hz']:.2f} ± {v['lammps']['se_hz']:.2f} | "
                           f"{v['jaxdem']['nu_c_hz']:.2f} ± {v['jaxdem']['se_hz']:.2f} | {v['diff_hz']:+.2f} ± "
                           f"{v['se_hz']:.2f} |")
        out.append("")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one 20-unit run per model (smoke)")
    ap.add_argument("--report", action="store_true")
    ap.add_argument("--markdown", action="store_true", help="print the validation page's tables from lammps_flows.json")
    ap.add_argument("--models", nargs="*", default=list(WALLS), choices=list(WALLS))
    ap.add_argument("--every", type=int, default=EVERY, help="steps between LAMMPS's exit checks (the runs "
                    "with another value than EVERY go to their own folders and into cadence.json, not the tables)")
    ap.add_argument("--freqs", type=float, nargs="*", default=None)
    ap.add_argument("--seeds", type=int, nargs="*", default=None, help="the seeds (default SEEDS)")
    ap.add_argument("--exits-every-step", action="store_true",
                    help="count and delete exits at every LAMMPS step (fix evaporate), as jaxdem does: the matched runs")
    a = ap.parse_args(argv)
    if a.markdown:
        print(markdown(json.loads((HERE / "lammps_flows.json").read_text())))
        return 0
    if not a.report:
        lmp = lammps.find()
        if lmp is None:
            print(lammps.MISSING)
            return 0
        for model in a.models:
            for nu in ([10.0] if a.quick else a.freqs or FREQS):
                for seed in ([1] if a.quick else a.seeds or SEEDS):
                    run_one(lmp, model, nu, seed, *((20.0, 5.0) if a.quick else (300.0, 100.0)),
                            OUT / ("lammps_flows_quick" if a.quick else "lammps_flows"), a.every,
                            a.exits_every_step)
        if a.every != EVERY:
            return 0
    report(a.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())

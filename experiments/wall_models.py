"""The flows of the baseline micro-sorter with each wall model (``contact.wall_model``):
the thesis's virtual grain (R_eff = R/2, m_eff = m/2) and the flat contact
(R_eff = R, m_eff = m).

For each model, one ``jaxdem sweep`` of configs/baseline.toml (N = 250, A = 2, 300 time
units with 100 of warm-up, dt 8e-4) over the frequencies FREQS and the seeds SEEDS, on
2 worker processes.  ``--report`` writes experiments/results/wall_models/study.json (per
model and frequency: R_up, R_down and R_net as the mean over seeds with the standard
error from their scatter, and the difference between the models over its error) and
flows.png.  The critical frequencies at A = 2 come from experiments/critical_study.py
(``--wall-model``).

``--planes --matched [--freqs F ...] [--seeds S ...]`` runs it with planes and LAMMPS's dt
(5e-4) and first-order onset too, into <model>/lammps_settings_<freqs>_s<seeds>; with
``--lever-radius`` also with the walls' friction lever R (``contact.wall_lever = "radius"``,
LAMMPS's wall/gran), into <model>/lever_radius_<freqs>_s<seeds>.

``--planes`` runs the same sweep with ``channel.side_walls = "planes"`` (the side walls go
on past the chamber's ends, as the LAMMPS deck's region planes do) into <model>/planes:
the geometry of experiments/bench/lammps_flows.py.

    python experiments/wall_models.py [--only flat|virtual_grain] [--matched] [--planes] [--report] [--markdown]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "wall_models"
BASE = HERE.parent / "configs" / "baseline.toml"
#: the sweeps of each model, by folder: the frequencies and, below ν_c, 7 Hz
SWEEPS = {"flows": [5.0, 8.0, 9.0, 10.0, 12.0], "flows_7hz": [7.0]}
FREQS = sorted(f for fs in SWEEPS.values() for f in fs)
SEEDS = [1, 2, 3, 4]
MODELS = ("virtual_grain", "flat")
FLOWS = ("R_up", "R_down", "R_net")


def _toml(cfg: dict) -> str:
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    return "\n".join(f"[{sec}]\n" + "\n".join(f"{k} = {val(v)}" for k, v in tab.items()) + "\n" for sec, tab in cfg.items())


#: LAMMPS's settings (experiments/bench/lammps_flows.py): its dt and its first-order onset
MATCHED = {"freqs": [7.0, 8.0], "seeds": [1, 2, 3], "scene": {"dt": 5e-4}, "contact": {"onset": "step"}}


def sweep_file(model: str, name: str = "flows", freqs=None, seeds=None) -> Path:
    cfg = tomllib.loads(BASE.read_text())
    cfg.setdefault("contact", {})["wall_model"] = model
    cfg["scene"]["name"] = f"walls_{model}"
    cfg["run"]["progress"] = False
    tagged = ("planes", "lammps_settings", "lever_radius")
    cfg["sweep"] = {"frequency_hz": SWEEPS[name], "seed": SEEDS} if name in SWEEPS else \
        {"frequency_hz": freqs or FREQS, "seed": seeds or SEEDS} if name.startswith(tagged) else \
        {"frequency_hz": MATCHED["freqs"], "seed": MATCHED["seeds"]}
    if name.startswith(tagged):
        cfg["channel"]["side_walls"] = "planes"
    if name == "matched" or name.startswith(("lammps_settings", "lever_radius")):
        cfg["scene"].update(MATCHED["scene"])
        cfg["contact"].update(MATCHED["contact"])
    if name.startswith("lever_radius"):  # and the walls' friction lever as LAMMPS's wall/gran: R
        cfg["contact"]["wall_lever"] = "radius"
    d = OUT / model
    d.mkdir(parents=True, exist_ok=True)
    f = d / ("sweep.toml" if name == "flows" else f"sweep_{name}.toml")
    f.write_text(_toml(cfg))
    return f


def run(model: str, names=tuple(SWEEPS), freqs=None, seeds=None) -> None:
    for name in names:
        f = sweep_file(model, name, freqs, seeds)
        out = f.parent / name
        resume = ["--resume"] if (out / "workers" / "plan.json").exists() and not (out / "sweep.csv").exists() else []
        if (out / "sweep.csv").exists():
            continue
        cmd = [sys.executable, "-m", "jaxdem", "sweep", str(f), "--out", str(out), "--workers", "2", *resume]
        print("$", " ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)


def read(model: str, names=tuple(SWEEPS)) -> list[dict]:
    """Every run of the model's sweeps ``names`` (the finite side walls' by default):
    frequency, seed and the three flows."""
    rows = []
    # "planes": the full sweep and any with more seeds (planes_<freqs>_s<seeds>, --freqs/--seeds)
    # "lammps_settings": planes at LAMMPS's dt and onset (--planes --matched)
    # "lever_radius": those with the walls' friction lever R as well (--lever-radius)
    globbed = ("planes", "lammps_settings", "lever_radius")
    paths = [q for name in names for q in ([OUT / model / name / "sweep.csv"] if name not in globbed else
                                           sorted((OUT / model).glob(f"{name}*/sweep.csv")))]
    for p in paths:
        if p.exists():
            with p.open() as fh:
                rows += [{k: float(r[k]) for k in ("frequency_hz", "seed", *FLOWS)} for r in csv.DictReader(fh)]
    if not rows:
        raise FileNotFoundError(OUT / model)
    return rows


def stats(rows, key):
    """Mean over seeds and its standard error from their scatter (the calibrated error)."""
    xs = [r[key] for r in rows]
    n = len(xs)
    m = sum(xs) / n
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1)) if n > 1 else float("nan")
    return {"mean": m, "se": sd / math.sqrt(n), "sd": sd, "n": n}


def difference(a, b):
    """a - b for two stats() entries, with its standard error and z."""
    se = math.hypot(a["se"], b["se"])
    return {"diff": a["mean"] - b["mean"], "se": se, "z": (a["mean"] - b["mean"]) / se}


def root_range(rows):
    """[lo, hi]: the measured frequencies next to the sign change of the mean R_net, and
    one more on each side (the line of :func:`nu_c_line` is fitted there)."""
    fs = sorted({r["frequency_hz"] for r in rows})
    m = [sum(r["R_net"] for r in rows if r["frequency_hz"] == f) / sum(r["frequency_hz"] == f for r in rows) for f in fs]
    k = next((i for i in range(len(fs) - 1) if m[i] < 0 <= m[i + 1]), None)
    if k is None:
        return None
    return [fs[max(k - 1, 0)], fs[min(k + 2, len(fs) - 1)]]


def nu_c_line(rows, lo, hi):
    """nu_c where a least-squares fit through the runs' R_net (one point per run) in
    [lo, hi] Hz crosses zero: a parabola over three or more frequencies (R(nu) bends),
    a line over two; its standard error by the delta method from the fit's covariance
    (the residual scatter: the seeds' scatter calibrates it)."""
    import numpy as np

    pts = np.array([(r["frequency_hz"], r["R_net"]) for r in rows if lo - 1e-9 <= r["frequency_hz"] <= hi + 1e-9])
    nf = len(set(pts[:, 0])) if len(pts) else 0
    deg = min(2, nf - 1)
    if deg < 1 or len(pts) < deg + 2:
        return None
    x0 = float(pts[:, 0].mean())
    X = np.stack([(pts[:, 0] - x0) ** p for p in range(deg + 1)], axis=1)
    coef, *_ = np.linalg.lstsq(X, pts[:, 1], rcond=None)
    res = pts[:, 1] - X @ coef
    cov = float(res @ res) / (len(pts) - deg - 1) * np.linalg.inv(X.T @ X)
    roots = [r.real - 0.0 for r in np.roots(coef[::-1]) if abs(r.imag) < 1e-12 and lo - x0 <= r.real <= hi - x0]
    if not roots:
        return None
    u = min(roots, key=lambda r: abs(r))
    dR = sum(p * coef[p] * u ** (p - 1) for p in range(1, deg + 1))  # dR/dnu at the root
    g = -np.array([u**p for p in range(deg + 1)]) / dR  # d root / d coef (implicit function)
    return {"nu_c_hz": float(x0 + u), "se_hz": float(np.sqrt(g @ cov @ g)), "slope_per_hz": float(dR),
            "fit": "parabola" if deg == 2 else "line", "range_hz": [lo, hi], "n_runs": len(pts)}


def report() -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res: dict = {"config": str(BASE.relative_to(HERE.parent)), "freqs_hz": FREQS, "seeds": SEEDS, "models": {}}
    for model in MODELS:
        try:
            rows = read(model)
        except FileNotFoundError:
            continue
        res["models"][model] = {f"{nu:g}": {k: stats([r for r in rows if abs(r["frequency_hz"] - nu) < 1e-9], k)
                                            for k in FLOWS} for nu in FREQS
                                if any(abs(r["frequency_hz"] - nu) < 1e-9 for r in rows)}
        rng = root_range(rows)
        res.setdefault("nu_c_line", {})[model] = nu_c_line(rows, *rng) if rng else None
    if len(res["models"]) == 2:
        v, fl = res["models"]["virtual_grain"], res["models"]["flat"]
        res["difference_virtual_minus_flat"] = {nu: {k: difference(v[nu][k], fl[nu][k]) for k in FLOWS}
                                                for nu in v if nu in fl}
    for model in MODELS:  # the side walls as planes past the ends (--planes), against the finite ones
        try:
            rows = read(model, ("planes",))
        except FileNotFoundError:
            continue
        fin = res["models"].get(model, {})
        tab = {}
        for nu in FREQS:
            sel = [r for r in rows if abs(r["frequency_hz"] - nu) < 1e-9]
            if len(sel) < 2:
                continue
            d = {k: stats(sel, k) for k in FLOWS}
            if f"{nu:g}" in fin:
                for k in FLOWS:
                    d[k]["minus_finite"] = difference(d[k], fin[f"{nu:g}"][k])
            tab[f"{nu:g}"] = d
        res.setdefault("side_walls_planes", {})[model] = tab
        rng = root_range(rows)
        res.setdefault("nu_c_line_planes", {})[model] = nu_c_line(rows, *rng) if rng else None
    (OUT / "study.json").write_text(json.dumps(res, indent=1))
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, k in zip(axes, FLOWS):
        for model, mk in zip(res["models"], ("o-", "s--")):
            d = res["models"][model]
            fs = [float(nu) for nu in d]
            ax.errorbar(fs, [d[nu][k]["mean"] for nu in d], yerr=[2 * d[nu][k]["se"] for nu in d], fmt=mk, capsize=3,
                        label=model)
        ax.axhline(0, color="0.6", lw=0.8)
        ax.set_xlabel("frequency (Hz)")
        ax.set_title(f"{k} (per time unit), mean of {len(SEEDS)} seeds +- 2 s.e.", fontsize=9)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "flows.png", dpi=120)
    print(json.dumps(res, indent=1))
    return res


def markdown() -> str:
    """The tables of the docs' results page, from study.json and the LAMMPS comparison's
    experiments/bench/lammps_flows.json (where it has run)."""
    res = json.loads((OUT / "study.json").read_text())
    f = lambda e: f"{e['mean'] * 1e3:+.2f} ± {e['se'] * 1e3:.2f}"
    out = ["| ν (Hz) | wall model | R_up (10⁻³) | R_down (10⁻³) | R_net (10⁻³) |", "|---|---|---|---|---|"]
    for nu in [f"{x:g}" for x in FREQS]:
        for model in MODELS:
            d = res["models"].get(model, {}).get(nu)
            if d:
                out.append(f"| {nu} | `{model}` | " + " | ".join(f(d[k]) for k in FLOWS) + " |")
    diff = res.get("difference_virtual_minus_flat", {})
    if diff:
        out += ["", "| ν (Hz) | ΔR_up (10⁻³) | ΔR_down (10⁻³) | ΔR_net (10⁻³) | z of ΔR_net |", "|---|---|---|---|---|"]
        for nu, d in diff.items():
            out.append(f"| {nu} | " + " | ".join(f"{d[k]['diff'] * 1e3:+.2f} ± {d[k]['se'] * 1e3:.2f}" for k in FLOWS)
                       + f" | {d['R_net']['z']:+.1f} |")
    planes = res.get("side_walls_planes", {})
    if planes:
        out += ["", "| wall model | ν (Hz) | R_up planes (10⁻³) | R_down planes (10⁻³) | R_net planes (10⁻³) | "
                "R_net planes − finite (10⁻³) | z |", "|---|---|---|---|---|---|---|"]
        for model, tab in planes.items():
            for nu, d in tab.items():
                m = d["R_net"].get("minus_finite")
                out.append(f"| `{model}` | {nu} | " + " | ".join(f(d[k]) for k in FLOWS)
                           + (f" | {m['diff'] * 1e3:+.2f} ± {m['se'] * 1e3:.2f} | {m['z']:+.1f} |" if m else " | | |"))
    lf = HERE / "bench" / "lammps_flows.json"
    if lf.exists():
        lm = json.loads(lf.read_text())
        for name, cmp in lm.get("comparisons", {}).items():
            out += ["", f"*{name}*: {cmp['what']}", "",
                    "| wall model | ν (Hz) | seeds L / J | R_net LAMMPS (10⁻³) | R_net jaxdem (10⁻³) | z | p (Welch) | "
                    "R_up z | R_down z |", "|---|---|---|---|---|---|---|---|---|"]
            for model, tab in cmp["models"].items():
                for nu, row in tab.items():
                    e = row["R_net"]
                    if e.get("jaxdem") and "z" in e:
                        out.append(f"| `{model}` | {nu} | {e['lammps']['n']} / {e['jaxdem']['n']} | {f(e['lammps'])} | "
                                   f"{f(e['jaxdem'])} | {e['z']:+.1f} | {e['p']:.2f} | "
                                   f"{row['R_up']['z']:+.1f} | {row['R_down']['z']:+.1f} |")
            o = cmp.get("overall")
            if o:
                out += ["", f"R_net over the {o['n']} points: |z| > 2 at {o['n_abs_z_over_2']}; the Welch p's as normal "
                        f"z's give χ² = {o['chi2_R_net']:.1f} on {o['n']} degrees of freedom (p = {o['p_chi2']:.2f}); "
                        f"the smallest p is {o['min_p']:.3f}, {o['min_p_bonferroni']:.2f} after Bonferroni."]
            out += ["", "| wall model | ν_c LAMMPS (Hz) | ν_c jaxdem (Hz) | difference (Hz) |", "|---|---|---|---|"]
            for model, c in cmp.get("nu_c_line", {}).items():
                if c.get("lammps") and c.get("jaxdem"):
                    out.append(f"| `{model}` | {c['lammps']['nu_c_hz']:.2f} ± {c['lammps']['se_hz']:.2f} | "
                               f"{c['jaxdem']['nu_c_hz']:.2f} ± {c['jaxdem']['se_hz']:.2f} | "
                               f"{c['diff_hz']:+.2f} ± {c['se_hz']:.2f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=MODELS, nargs="*")
    ap.add_argument("--report", action="store_true")
    ap.add_argument("--markdown", action="store_true", help="print the results page's tables")
    ap.add_argument("--matched", action="store_true",
                    help="the runs at LAMMPS's dt (5e-4) and onset (step), 7 and 8 Hz, 3 seeds, into <model>/matched")
    ap.add_argument("--planes", action="store_true",
                    help="the sweep with channel.side_walls = 'planes' (the LAMMPS deck's geometry), into <model>/planes")
    ap.add_argument("--freqs", type=float, nargs="*", help="with --planes: these frequencies and --seeds only, "
                    "into <model>/planes_<freqs>_s<seeds> (more seeds where a comparison needs them)")
    ap.add_argument("--seeds", type=int, nargs="*")
    ap.add_argument("--lever-radius", action="store_true", help="with --planes --matched: contact.wall_lever = "
                    "'radius' too (LAMMPS's wall/gran lever), into <model>/lever_radius_<freqs>_s<seeds>")
    a = ap.parse_args(argv)
    if a.markdown:
        print(markdown())
        return 0
    if a.report:
        report()
        return 0
    for model in a.only or MODELS:
        if a.planes and (a.freqs or a.matched):
            tag = "-".join(f"{f:g}" for f in a.freqs or FREQS) + "hz_s" + "-".join(map(str, a.seeds or SEEDS))
            kind = ("lever_radius" if a.lever_radius else "lammps_settings") if a.matched else "planes"
            run(model, (f"{kind}_{tag}",), a.freqs, a.seeds)
            continue
        run(model, ("matched",) if a.matched else ("planes",) if a.planes else tuple(SWEEPS))
    report()
    return 0


if __name__ == "__main__":
    sys.exit(main())

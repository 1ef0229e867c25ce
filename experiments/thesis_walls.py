"""The thesis's quick grids with each wall model, side by side.

The flat-wall grids are the tables beside the figures on the docs' thesis page
(docs/figures/<study>_sweep.csv, from ``python experiments/study_<study>.py --wall-model
flat``). The virtual-grain grids are the study scripts' default run
(``python experiments/study_<study>.py``, into experiments/out/<study>/); this script copies
their tables to docs/figures/<study>_virtual_grain_sweep.csv, draws R_net for both models
in docs/figures/<study>_walls_R_net.png and writes experiments/results/thesis_walls.json:
per study and curve, the points of both models, the difference of R_net over its error
(each run's block error; one seed, so this understates the scatter, see the flow-rates
page) and where R_net first changes sign (linear between grid points; none where every
point of the curve is within 3 sigma of zero, as in the parallel channel).

    python experiments/thesis_walls.py [--markdown]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
FIG = HERE.parent / "docs" / "figures"
RUNS = HERE / "out"
OUT = HERE / "results" / "thesis_walls.json"
#: study -> (the curve's key in the table, or None for one curve per seed, its label)
STUDIES = {
    "fig5_2_amplitude": ("A", "A"),
    "fig5_5_incline": ("theta_deg", "θ (°)"),
    "fig5_8_area_fraction": ("N", "N"),
    "fig4_8_parallel": ("seed", "seed"),
    "fig5_11_taper_theta0": ("phi_deg", "φ (°)"),
    "fig5_14_taper_theta1": ("phi_deg", "φ (°)"),
}
Q = ("R_up", "R_down", "R_net")


def _num(v):
    try:
        return float(v)
    except ValueError:
        return v


def _rows(path: Path, **extra) -> list[dict]:
    """A sweep table's rows, numbers as floats (the error method and warnings as text)."""
    with path.open() as fh:
        return [{**{k: _num(v) for k, v in r.items() if v not in ("", None)}, **extra} for r in csv.DictReader(fh)]


def virtual_rows(study: str) -> list[dict] | None:
    d = RUNS / study
    if (d / "sweep.csv").exists():
        return _rows(d / "sweep.csv")
    parts = sorted(d.glob("phi*/sweep.csv"), key=lambda p: float(p.parent.name[3:]))
    if not parts:
        return None
    return [r for p in parts for r in _rows(p, phi_deg=float(p.parent.name[3:]))]


def crossing(pts) -> float | None:
    """The first frequency where R_net goes from < 0 to >= 0 (linear between points)."""
    for (f0, r0), (f1, r1) in zip(pts, pts[1:]):
        if r0 < 0 <= r1:
            return f0 + (f1 - f0) * (-r0) / (r1 - r0)
    return None


def compare(study: str, flat: list[dict], virt: list[dict]) -> dict:
    key = STUDIES[study][0]
    out = {}
    for c in sorted({r[key] for r in flat}):
        fr = {r["frequency_hz"]: r for r in flat if r[key] == c}
        vr = {r["frequency_hz"]: r for r in virt if r[key] == c}
        fs = sorted(set(fr) & set(vr))
        pts = []
        for f in fs:
            a, b = vr[f], fr[f]
            se = math.hypot(a["R_net_err"], b["R_net_err"])
            pts.append({"frequency_hz": f, **{f"{q}_virtual_grain": a[q] for q in Q}, **{f"{q}_flat": b[q] for q in Q},
                        "dR_net": a["R_net"] - b["R_net"], "z": (a["R_net"] - b["R_net"]) / se if se > 0 else None})
        zero = {m: all(abs(rs[f]["R_net"]) <= 3 * rs[f]["R_net_err"] for f in fs) for m, rs in (("virtual_grain", vr),
                                                                                              ("flat", fr))}
        out[f"{c:g}"] = {"points": pts,
                         "crossing_hz": {"virtual_grain": crossing([(f, vr[f]["R_net"]) for f in fs]),
                                         "flat": crossing([(f, fr[f]["R_net"]) for f in fs])},
                         "zero_within_3_sigma": zero,
                         "mean_dR_net": sum(p["dR_net"] for p in pts) / len(pts) if pts else None}
    return out


def plot(study: str, flat: list[dict], virt: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    key, label = STUDIES[study]
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, c in enumerate(sorted({r[key] for r in flat})):
        col = f"C{i}"
        for rows, ls, mk, name in ((virt, "-", "o", "virtual grain"), (flat, "--", "s", "flat")):
            rs = sorted((r for r in rows if r[key] == c), key=lambda r: r["frequency_hz"])
            ax.errorbar([r["frequency_hz"] for r in rs], [r["R_net"] for r in rs], yerr=[r["R_net_err"] for r in rs],
                        ls=ls, marker=mk, ms=3, capsize=2, color=col, mfc="none" if ls == "--" else col,
                        label=f"{label} = {c:g}, {name}")
    ax.axhline(0, color="0.6", lw=0.8)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("R_net (fraction of N per time unit)")
    ax.set_title(f"{study}: virtual-grain walls (solid) and flat walls (dashed)", fontsize=9)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(FIG / f"{study}_walls_R_net.png", dpi=110)
    plt.close(fig)


def _write_csv(path: Path, rows: list[dict]) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, restval="")
        w.writeheader()
        w.writerows(rows)


def markdown(res: dict) -> str:
    out = []
    for study, tab in res["studies"].items():
        label = STUDIES[study][1]
        out += [f"**{study}**", "", f"| {label} | R_net crossing, virtual grain (Hz) | flat (Hz) | mean ΔR_net (10⁻³) |"
                " largest \\|z\\| |", "|---|---|---|---|---|"]
        for c, e in tab.items():
            cr, zero = e["crossing_hz"], e.get("zero_within_3_sigma", {})

            def f(m):
                if zero.get(m):
                    return "none: zero within 3σ"
                if cr[m] is not None:
                    return f"{cr[m]:.1f}"
                first = e["points"][0][f"R_net_{m}"] if e["points"] else None
                return "below 2: positive throughout" if first is not None and first > 0 else "none in 2–10"

            zs = [abs(p["z"]) for p in e["points"] if p["z"] is not None]
            out.append(f"| {c} | {f('virtual_grain')} | {f('flat')} | {e['mean_dR_net'] * 1e3:+.2f} | {max(zs):.1f} |")
        out.append("")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", action="store_true", help="print the docs' table from thesis_walls.json")
    a = ap.parse_args(argv)
    if a.markdown:
        print(markdown(json.loads(OUT.read_text())))
        return 0
    res: dict = {"flat": "docs/figures/<study>_sweep.csv", "virtual_grain": "docs/figures/<study>_virtual_grain_sweep.csv",
                 "studies": {}, "missing": []}
    for study in STUDIES:
        flat = _rows(FIG / f"{study}_sweep.csv")
        virt = virtual_rows(study)
        if virt is None:
            kept = FIG / f"{study}_virtual_grain_sweep.csv"
            if not kept.exists():
                res["missing"].append(study)
                continue
            virt = _rows(kept)
        else:
            _write_csv(FIG / f"{study}_virtual_grain_sweep.csv", virt)
        res["studies"][study] = compare(study, flat, virt)
        plot(study, flat, virt)
    OUT.write_text(json.dumps(res, indent=1))
    print(markdown(res))
    if res["missing"]:
        print("not run yet:", ", ".join(res["missing"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

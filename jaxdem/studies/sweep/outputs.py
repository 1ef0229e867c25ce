"""What a sweep writes: its rows (flow rates per point), the tables, sweep.json, figures.

* ``sweep.csv``: one row per grid point: the axis values, R_up, R_down, R_net and their
  errors, counts, simulated time;
* ``sweep_seeds_combined.csv``: the rows averaged over the seed axis (when one has two
  or more seeds), with the standard error across seeds, a mixture's per-species rates
  included;
* ``sweep.json``: axes, base config, the groups with their timings, devices, versions;
* ``R_down.png``, ``R_up.png``, ``R_net.png``: each rate against the frequency;
* ``rows.json``: what one worker of ``--workers`` hands back (its rows, their grid
  indices and its groups), written atomically.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from jaxdem.output.io import jsonable

#: the flow-rate columns of a row, after the axis values
ROW_KEYS = ("R_up", "R_up_err", "R_down", "R_down_err", "R_net", "R_net_err", "n_up", "n_down", "counts_up",
            "counts_down", "simulated_time", "method", "block_periods", "warning")
_RATES = ROW_KEYS[:6]


def point_result(spec, t, flow, run_cfg, nu=None, flow_species=None, species=None, counts=None):
    """The flow rates (eqs. 5.1-5.3) of one point from its records: times ``t`` (T,) and
    cumulative counts ``flow`` (T, 3: up, down, inserted); errors over blocks of whole
    drive periods 1/nu (:func:`jaxdem.observe.flows.flow_rates`).  A mixture (``species`` and
    their grain ``counts``, ``flow_species`` (T, S, 3)) adds each species' rates per
    grain of that species as R_up_NAME, R_up_err_NAME, ... R_net_err_NAME."""
    from jaxdem.observe import flows as observe

    n_grains = spec.n_bodies or spec.n  # clumps count once each
    fr = observe.flow_rates(t, flow[:, 0], flow[:, 1], n_grains, warmup=run_cfg["warmup"], n_blocks=run_cfg["n_blocks"],
                            period=1.0 / nu if nu else None)
    fr = {k: (float(v) if isinstance(v, (np.floating, float)) else v) for k, v in fr.items()
          if k not in ("streams", "mser")}  # the per-stream diagnostics stay out of the rows and checkpoints
    fr.update(counts_up=int(flow[-1, 0]), counts_down=int(flow[-1, 1]), simulated_time=float(t[-1]))
    keys = []
    for s, (sp, Ns) in enumerate(zip(species or (), counts or ())):
        f = observe.flow_rates(t, flow_species[:, s, 0], flow_species[:, s, 1], Ns, warmup=run_cfg["warmup"],
                               n_blocks=run_cfg["n_blocks"], period=1.0 / nu if nu else None)
        for q in ("R_up", "R_down", "R_net"):
            fr[f"{q}_{sp['name']}"], fr[f"{q}_err_{sp['name']}"] = float(f[q]), float(f[q + "_err"])
            keys += [f"{q}_{sp['name']}", f"{q}_err_{sp['name']}"]
    if keys:
        fr["species_keys"] = keys
    return fr


def rows_of(points, results):
    """One row per point: its axis values, then :data:`ROW_KEYS` of its result."""
    return [{**p, **{k: r[k] for k in ROW_KEYS + tuple(r.get("species_keys", ()))}} for p, r in zip(points, results)]


def combined_over_seeds(rows, axes):
    """Rows averaged over the seed axis, with the standard error across seeds (each
    species' rates of a mixture too: R_up_NAME, R_up_err_NAME, ...)."""
    from jaxdem.observe import flows as observe

    if "seed" not in axes or len(axes["seed"]) < 2:
        return rows
    keys = [a for a in axes if a != "seed"]
    # a mixture's columns follow ROW_KEYS in runs of six per species (point_result)
    extra = [k for k in rows[0] if k not in axes and k not in ROW_KEYS and k.startswith("R_")]
    names = [extra[i][len("R_up_"):] for i in range(0, len(extra), 6)] if len(extra) % 6 == 0 else []
    groups = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for kv, rs in groups.items():
        c = observe.combine_seeds([dict(r, window=r["simulated_time"]) for r in rs])
        row = {**dict(zip(keys, kv)), **{k: c[k] for k in _RATES},
               "n_seeds": c["n_seeds"], "n_up": c["n_up"], "n_down": c["n_down"]}
        for nm in names:
            per = [{q: r[f"{q}_{nm}"] for q in ("R_up", "R_down", "R_net")} |
                   {f"{q}_err": r[f"{q}_err_{nm}"] for q in ("R_up", "R_down", "R_net")} |
                   {"n_up": 0, "n_down": 0, "window": r["simulated_time"]} for r in rs]
            cs = observe.combine_seeds(per)
            for q in ("R_up", "R_down", "R_net"):
                row[f"{q}_{nm}"], row[f"{q}_err_{nm}"] = cs[q], cs[q + "_err"]
        out.append(row)
    return out


def write_rows(out, done: dict):
    """A worker's ``rows.json`` (its rows, grid indices and groups), atomically."""
    tmp = Path(out) / "rows.json.tmp"
    tmp.write_text(json.dumps(done, default=jsonable))
    os.replace(tmp, Path(out) / "rows.json")


def read_rows(out) -> dict:
    return json.loads((Path(out) / "rows.json").read_text())


def _write_csv(path, rows):
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def write_outputs(out, rows, axes, base, group_info, wall, extra=None):
    """sweep.csv, sweep_seeds_combined.csv, sweep.json and the figures in ``out``."""
    import jax

    from jaxdem.output.io import versions as _versions

    out = Path(out)
    _write_csv(out / "sweep.csv", rows)
    comb = combined_over_seeds(rows, axes)
    if comb is not rows:
        _write_csv(out / "sweep_seeds_combined.csv", comb)
    meta = {"axes": axes, "base_config": base, "n_points": len(rows), "groups": group_info, "wall_time_s": wall,
            "devices": [str(d) for d in jax.devices()], "versions": _versions(), **(extra or {})}
    (out / "sweep.json").write_text(json.dumps(meta, indent=2, default=jsonable))
    # a sweep over seeds alone: its rows against the seed (the combined row has none)
    plot_sweep(rows if set(axes) == {"seed"} else comb, axes, out)


def plot_sweep(rows, axes, out, x="frequency_hz"):
    """R_down, R_up and R_net against frequency, one curve per value of the other axes."""
    from jaxdem.output.io import agg_unless_notebook

    agg_unless_notebook()
    import matplotlib.pyplot as plt

    if x not in axes:
        x = "nu" if "nu" in axes else next(iter(axes))
    others = [a for a in axes if a not in (x, "seed")]
    curves = {}
    for r in rows:
        curves.setdefault(tuple((k, r[k]) for k in others), []).append(r)
    names = [k[len("R_net_"):] for k in (rows[0] if rows else {}) if k.startswith("R_net_") and not k.startswith("R_net_err")]
    for q in ("R_down", "R_up", "R_net") + (("R_net_species",) if names else ()):
        fig, ax = plt.subplots(figsize=(5.5, 4))
        for key, rs in curves.items():
            rs = sorted(rs, key=lambda r: r[x])
            lab = ", ".join(f"{k}={v}" for k, v in key)
            for qq, ll in ([(f"R_net_{n}", n) for n in names] if q == "R_net_species" else [(q, None)]):
                ax.errorbar([r[x] for r in rs], [r[qq] for r in rs], yerr=[r[qq.replace("R_net", "R_net_err", 1)
                                                                              if ll else qq + "_err"] for r in rs],
                            marker="o", ms=3, capsize=2, label=", ".join(v for v in (ll, lab) if v) or None)
        if q == "R_net_species":
            ax.legend(fontsize=7)
        if q.startswith("R_net"):
            ax.axhline(0, color="0.6", lw=0.8)
        ax.set_xlabel(x.replace("_hz", " (Hz)"))
        ax.set_ylabel("R_net per species (fraction of N_s per time unit)" if q == "R_net_species"
                      else q + " (fraction of N per time unit)")
        if others:
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(Path(out) / f"{q}.png", dpi=110)
        plt.close(fig)

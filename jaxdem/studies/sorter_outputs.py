"""What a channel run writes: flow.csv (flushed after every chunk), summary.json's flow
section, flow.png, the thermo line of every chunk and the closing line's flow rates."""

from __future__ import annotations

import csv
from typing import Any

import numpy as np

FLOW_COLUMNS = ["t", "up", "down", "inserted", "n_active", "mean_vx"]
#: what a mixture records besides (per species: exit counts, sum of v_x, active grains)
SPECIES_OBSERVABLES = ("flow_species", "species_vx", "n_active_species")
#: the thermo observables at each chunk's end (jaxdem.engine.energy.thermo), after every other column;
#: the rows inside a chunk leave them empty
THERMO_COLUMNS = ["ke", "contacts", "wall_contacts", "max_overlap"]


def flow_columns(species=None):
    """flow.csv's columns: the totals, then per species up_NAME, down_NAME,
    inserted_NAME, n_active_NAME and mean_vx_NAME, then the thermo columns (filled on
    the last row of each chunk)."""
    cols = list(FLOW_COLUMNS)
    for s in species or ():
        cols += [f"{k}_{s['name']}" for k in ("up", "down", "inserted", "n_active", "mean_vx")]
    return cols + THERMO_COLUMNS


def start_flow_csv(path, keep_rows=None, species=None):
    """Write flow.csv's header, or, resuming, keep its header and first ``keep_rows``
    rows (those of the checkpoint) and drop the rest."""
    lines = []
    if keep_rows is not None and path.exists():
        lines = path.read_text().splitlines(keepends=True)[: 1 + keep_rows]
    if not lines:
        with open(path, "w", newline="") as fh:
            csv.writer(fh).writerow(flow_columns(species))
        return
    path.write_text("".join(lines))


def _species_mean_vx(rec, k):
    n = np.maximum(rec["n_active_species"][k], 1)
    return rec["species_vx"][k] / n


def _thermo_cells(th):
    return [f"{th['ke']:.6g}", int(th["contacts"]), int(th["wall_contacts"]), f"{th['max_overlap']:.6g}"]


def thermo_line(th):
    """The thermo line of a state (:func:`jaxdem.engine.energy.thermo`), as the log shows it."""
    return (f"t {th['t']:.6g}  active {th['active']}  ke {th['ke']:.4e}  contacts {th['contacts']}  "
            f"wall_contacts {th['wall_contacts']}  max_overlap {th['max_overlap']:.3e}")


def flow_line(summary):
    """R_up, R_down and R_net with their errors (per grain and time unit), for the closing line."""
    fl = summary.get("flow") or {}
    if "R_net" not in fl:
        return f"flow rates: {fl.get('error', 'none (no records)')}"
    return "  ".join(f"{k} {fl[k]:.4g} ± {fl[k + '_err']:.2g}" for k in ("R_up", "R_down", "R_net"))


def append_flow_csv(path, rec, thermo=None):
    """The chunk's records as rows; ``thermo`` (the state at the chunk's end) fills the
    thermo columns of its last row."""
    per = "flow_species" in rec
    blank = [""] * len(THERMO_COLUMNS)
    with open(path, "a", newline="") as fh:
        w = csv.writer(fh)
        for k in range(len(rec["t"])):
            f = rec["flow"][k]
            row = [f"{rec['t'][k]:.6g}", int(f[0]), int(f[1]), int(f[2]), int(rec["n_active"][k]),
                   f"{rec['mean_vx'][k]:.6g}"]
            if per:
                fs, vx = rec["flow_species"][k], _species_mean_vx(rec, k)
                for s in range(fs.shape[0]):
                    row += [int(fs[s, 0]), int(fs[s, 1]), int(fs[s, 2]), int(rec["n_active_species"][k][s]), f"{vx[s]:.6g}"]
            last = k == len(rec["t"]) - 1
            w.writerow(row + (_thermo_cells(thermo) if thermo is not None and last else blank))


def species_flows(rows, species, counts, ru, period=None):
    """Per species: its counts, its flow rates R_up, R_down, R_net per grain of the
    species (eqs. 5.1-5.3 with N -> N_s; errors by :func:`jaxdem.observe.flows.flow_rates`,
    calibrated as for the totals) and its mean v_x after the warm-up."""
    from jaxdem.observe import flows as observe

    t = np.concatenate([r["t"] for r in rows])
    fs = np.concatenate([r["flow_species"] for r in rows])  # (T, S, 3)
    vx = np.concatenate([r["species_vx"] for r in rows])
    na = np.concatenate([r["n_active_species"] for r in rows])
    sel = t >= ru["warmup"]
    out = {}
    for s, (sp, Ns) in enumerate(zip(species, counts)):
        d = {"N": int(Ns), "diameter": sp["diameter"], "density": sp["density"], "mass": sp["mass"],
             "mu": sp["mu"], "mu_wall": sp["mu_wall"],
             "counts": {"up": int(fs[-1, s, 0]), "down": int(fs[-1, s, 1]), "inserted": int(fs[-1, s, 2])}}
        try:
            d["flow"] = observe.flow_rates(t, fs[:, s, 0], fs[:, s, 1], Ns, warmup=ru["warmup"], n_blocks=ru["n_blocks"],
                                           period=period)
        except ValueError as e:
            d["flow"] = {"error": str(e)}
        d["mean_vx"] = float(vx[sel, s].sum() / max(na[sel, s].sum(), 1)) if sel.any() else None
        out[sp["name"]] = d
    return out


def summarise(rows, N, ru, channel, period=None, species=None, counts=None):
    """Counts, flow rates with errors (:func:`jaxdem.observe.flows.flow_rates`), mean v_x and the
    density profiles along x and y, from the records of every chunk; with ``species``
    (and their grain ``counts``) the same per species (:func:`species_flows`)."""
    from jaxdem.observe import flows as observe

    if not rows:
        return {}
    t = np.concatenate([r["t"] for r in rows])
    f = np.concatenate([r["flow"] for r in rows])
    res: dict[str, Any] = {"counts": {"up": int(f[-1, 0]), "down": int(f[-1, 1]), "inserted": int(f[-1, 2])}}
    try:
        res["flow"] = observe.flow_rates(t, f[:, 0], f[:, 1], N, warmup=ru["warmup"], n_blocks=ru["n_blocks"],
                                         period=period)
    except ValueError as e:
        res["flow"] = {"error": str(e)}
    vx = np.concatenate([r["mean_vx"] for r in rows])
    sel = t >= ru["warmup"]
    res["mean_vx"] = float(vx[sel].mean()) if sel.any() else None
    pos = np.concatenate([r["pos"] for r in rows])[sel]
    act = np.concatenate([r["active"] for r in rows])[sel]
    if len(pos):
        xc, px = observe.density_profile(pos, act, 0, 20, (0.0, channel.H))
        yc, py = observe.density_profile(pos, act, 1, 20, (-channel.U / 2, channel.U / 2))
        res["profiles"] = {"x": xc.tolist(), "density_x": px.tolist(), "y": yc.tolist(), "density_y": py.tolist()}
    if species and "flow_species" in rows[0]:
        res["species"] = species_flows(rows, species, counts, ru, period)
    return res


def plot_flow(rows, path, summary):
    """Cumulative exits up and down against time, the warm-up marked, the rates in the title."""
    if not rows:
        return
    from jaxdem.output.io import agg_unless_notebook

    agg_unless_notebook()
    import matplotlib.pyplot as plt

    t = np.concatenate([r["t"] for r in rows])
    f = np.concatenate([r["flow"] for r in rows])
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(t, f[:, 0], label="up (x > H)")
    ax.plot(t, f[:, 1], label="down (x < 0)")
    ax.plot(t, f[:, 0] - f[:, 1], color="0.3", lw=1, label="net (up - down)")
    sp = summary.get("species") or {}
    if sp and "flow_species" in rows[0]:
        fs = np.concatenate([r["flow_species"] for r in rows])
        for s, name in enumerate(sp):
            ax.plot(t, fs[:, s, 0], ls="--", lw=1, color=f"C{2 + 2 * s}", label=f"{name} up")
            ax.plot(t, fs[:, s, 1], ls=":", lw=1, color=f"C{3 + 2 * s}", label=f"{name} down")
    ax.axvline(summary["config"]["run"]["warmup"], color="0.6", ls="--", lw=1, label="warm-up")
    fl = summary.get("flow", {})
    if "R_net" in fl:
        ax.set_title(f"R_up={fl['R_up']:.4f}±{fl['R_up_err']:.4f}  R_down={fl['R_down']:.4f}±{fl['R_down_err']:.4f}  "
                     f"R_net={fl['R_net']:.4f}±{fl['R_net_err']:.4f}"
                     + "".join(f"\n{n}: R_net={d['flow']['R_net']:.4f}±{d['flow']['R_net_err']:.4f}"
                               for n, d in sp.items() if "R_net" in d.get("flow", {})), fontsize=8)
    ax.set_xlabel("t (time units)")
    ax.set_ylabel("cumulative exits")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def segregation_summary(rows, species, material, channel, window):
    """How a mixture separates (:mod:`jaxdem.observe.segregation`): each outlet's purity over
    windows of ``window`` time units and cumulatively, each species' recovery, the
    segregation index S(t) = (<x>_1 - <x>_0) / (H / 2) of species 1 against species 0,
    and the composition per chamber over the last tenth of the run."""
    from jaxdem.observe import segregation as sg
    from jaxdem.scene.zigzag import chamber_edges

    t = np.concatenate([r["t"] for r in rows])
    fs = np.concatenate([r["flow_species"] for r in rows])
    names = [s["name"] for s in species]
    res = {"species": names, "window": float(window), "note": (
        "purity_o[s]: the fraction of species s among the grains that left through outlet o (down: x < 0, the low end; "
        "up: x > H); recovery_o[s]: the fraction of species s's exits that went through o; index: (<x>_1 - <x>_0) / (H/2) "
        "over the grains inside, +1 when species 1 fills the high half and species 0 the low half")}
    if len(t) >= 2:
        pur = sg.outlet_purity(t, fs, min(window, float(t[-1] - t[0])))
        rec = sg.recovery(t, fs)
        res["t_window"] = pur["centres"].tolist()
        for o in ("down", "up"):
            res[f"purity_{o}"] = {n: _nan_list(pur[o][:, s]) for s, n in enumerate(names)}
            res[f"exits_{o}"] = pur[f"{o}_n"].astype(int).tolist()
            res[f"purity_{o}_total"] = {n: _nan(pur[f"{o}_cum"][-1, s]) for s, n in enumerate(names)}
            res[f"recovery_{o}"] = {n: _nan(rec[o][-1, s]) for s, n in enumerate(names)}
    pos = np.concatenate([r["pos"] for r in rows])
    act = np.concatenate([r["active"] for r in rows])
    if len(species) >= 2:
        res["t"] = t.tolist()
        res["index"] = _nan_list(sg.segregation_index(pos, act, material, channel.H))
    tail = slice(int(0.9 * len(t)), None)
    prof = sg.segregation_profile(pos[tail], act[tail], material, chamber_edges(channel), n_species=len(species))
    res["profile_edges"] = prof["edges"].tolist()
    res["profile_counts_mean"] = prof["counts"].mean(axis=0).tolist()  # (k, S), the last tenth of the run
    return res


def _nan(v):
    v = float(v)
    return None if not np.isfinite(v) else v


def _nan_list(a):
    return [_nan(v) for v in np.asarray(a)]


def plot_segregation(seg, path):
    """Outlet purities against time (windowed) and the segregation index."""
    from jaxdem.output.io import agg_unless_notebook

    agg_unless_notebook()
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    ax = axes[0]
    if "t_window" in seg:
        for j, n in enumerate(seg["species"]):
            for o, ls in (("down", "-"), ("up", "--")):
                y = np.array([np.nan if v is None else v for v in seg[f"purity_{o}"][n]])
                ax.plot(seg["t_window"], y, ls=ls, color=f"C{j}", label=f"{n} at the {o} outlet")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("t (time units)")
    ax.set_ylabel(f"outlet purity (windows of {seg['window']:g})")
    ax.legend(fontsize=7)
    ax = axes[1]
    if "index" in seg:
        ax.plot(seg["t"], [np.nan if v is None else v for v in seg["index"]], color="0.2")
        ax.axhline(0, color="0.7", lw=0.8)
    ax.set_xlabel("t (time units)")
    ax.set_ylabel(f"segregation index (<x>_{seg['species'][-1]} - <x>_{seg['species'][0]}) / (H/2)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def closing_line(name, out_dir):
    """The last line ``jaxdem run`` prints for a completed channel run: the flow rates
    with their errors (from ``out_dir/summary.json``) and where the outputs are; kept in
    ``log.txt`` too."""
    import json
    from pathlib import Path

    from jaxdem.output import runlog

    try:
        rates = flow_line(json.loads((Path(out_dir) / "summary.json").read_text()))
    except (OSError, ValueError):
        rates = "flow rates: see summary.json"
    line = f"jaxdem: completed: {name}; {rates}; outputs in {out_dir}/"
    runlog.append(out_dir, [line])
    return line

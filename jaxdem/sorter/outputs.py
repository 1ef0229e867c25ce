"""What a channel run writes: flow.csv (flushed after every chunk), summary.json's flow
section, flow.png."""

from __future__ import annotations

import csv

import numpy as np

FLOW_COLUMNS = ["t", "up", "down", "inserted", "n_active", "mean_vx"]


def start_flow_csv(path, keep_rows=None):
    """Write flow.csv's header, or, resuming, keep its header and first ``keep_rows``
    rows (those of the checkpoint) and drop the rest."""
    lines = []
    if keep_rows is not None and path.exists():
        lines = path.read_text().splitlines(keepends=True)[: 1 + keep_rows]
    if not lines:
        with open(path, "w", newline="") as fh:
            csv.writer(fh).writerow(FLOW_COLUMNS)
        return
    path.write_text("".join(lines))


def append_flow_csv(path, rec):
    with open(path, "a", newline="") as fh:
        w = csv.writer(fh)
        for k in range(len(rec["t"])):
            f = rec["flow"][k]
            w.writerow([f"{rec['t'][k]:.6g}", int(f[0]), int(f[1]), int(f[2]), int(rec["n_active"][k]),
                        f"{rec['mean_vx'][k]:.6g}"])


def summarise(rows, N, ru, channel, period=None):
    """Counts, flow rates with errors (:func:`jaxdem.observe.flow_rates`), mean v_x and the
    density profiles along x and y, from the records of every chunk."""
    from .. import observe

    if not rows:
        return {}
    t = np.concatenate([r["t"] for r in rows])
    f = np.concatenate([r["flow"] for r in rows])
    res = {"counts": {"up": int(f[-1, 0]), "down": int(f[-1, 1]), "inserted": int(f[-1, 2])}}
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
    return res


def plot_flow(rows, path, summary):
    """Cumulative exits up and down against time, the warm-up marked, the rates in the title."""
    if not rows:
        return
    from ..io import agg_unless_notebook

    agg_unless_notebook()
    import matplotlib.pyplot as plt

    t = np.concatenate([r["t"] for r in rows])
    f = np.concatenate([r["flow"] for r in rows])
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(t, f[:, 0], label="up (x > H)")
    ax.plot(t, f[:, 1], label="down (x < 0)")
    ax.plot(t, f[:, 0] - f[:, 1], color="0.3", lw=1, label="net (up - down)")
    ax.axvline(summary["config"]["run"]["warmup"], color="0.6", ls="--", lw=1, label="warm-up")
    fl = summary.get("flow", {})
    if "R_net" in fl:
        ax.set_title(f"R_up={fl['R_up']:.4f}±{fl['R_up_err']:.4f}  R_down={fl['R_down']:.4f}±{fl['R_down_err']:.4f}  "
                     f"R_net={fl['R_net']:.4f}±{fl['R_net_err']:.4f}", fontsize=8)
    ax.set_xlabel("t (time units)")
    ax.set_ylabel("cumulative exits")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

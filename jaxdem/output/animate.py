"""``jaxdem animate DIR``: a top view (x-y) and a side view (x-z) of a run, from the
trajectory it wrote (``traj.xyz`` or ``traj.pvd``, and ``walls.pvd``), in the lab frame:
the walls at their phase, the grains drawn to scale and coloured by their speed
relative to the channel (|v - v_drive|) or by species (material).  In a clump scene
every clump is drawn as its spheres, all in the colour of the clump (its centre of
mass's speed, from ``bodies.xyz`` / ``bodies.pvd``), and the clumps are counted.

An mp4 through the ffmpeg that pip installs with imageio-ffmpeg; a gif (Pillow) when
no ffmpeg is present or ``fmt="gif"``.
"""

from __future__ import annotations

from pathlib import Path
from typing import cast

import numpy as np

from jaxdem.output.trajectory import read_frames, read_walls

VIEWS = (("top view (x-y)", 0, 1), ("side view (x-z)", 0, 2))


def have_ffmpeg() -> bool:
    try:
        import imageio_ffmpeg

        return bool(imageio_ffmpeg.get_ffmpeg_exe())
    except Exception:  # not installed, or no binary for this platform
        return False


def _limits(frames, walls):
    """Fixed axis limits: every grain of every frame and every wall that is not a
    plane's patch (those span the whole domain box), plus a margin."""
    pts = [f["pos"] + s * f["radius"][:, None] for f in frames for s in (-1, 1) if len(f["pos"])]
    pts += [v for _, polys, planes in walls for v, pl in zip(polys, planes) if not pl]
    if not pts:
        pts = [v for _, polys, _ in walls for v in polys] or [np.zeros((1, 3))]
    p = np.concatenate(pts)
    lo, hi = p.min(axis=0), p.max(axis=0)
    pad = 0.05 * (hi - lo).max() + 0.5
    return lo - pad, hi + pad


def _colours(frames, color):
    import matplotlib
    import matplotlib.cm
    import matplotlib.colors

    if color == "species":
        cmap = matplotlib.colormaps["tab10"]
        return [cmap(f["material"].astype(int) % 10) for f in frames], None
    speeds = [np.linalg.norm(f["velo"] - f["drive_velocity"], axis=1) for f in frames]
    allv = np.concatenate(speeds) if any(len(s) for s in speeds) else np.zeros(1)
    norm = matplotlib.colors.Normalize(0.0, max(float(np.percentile(allv, 98)), 1e-9))
    cmap = matplotlib.colormaps["viridis"]
    return [cmap(norm(s)) for s in speeds], matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap)


def species_labels(out_dir, materials):
    """A label for each material index: the species' name from the run's summary.json
    (its resolved ``[[species]]``: species k is material k), else "material k"."""
    import json

    names = []
    path = Path(out_dir) / "summary.json"
    if path.exists():
        try:
            names = [sp["name"] for sp in json.loads(path.read_text()).get("config", {}).get("species") or []]
        except (ValueError, KeyError, TypeError):  # a summary of another shape: fall back to the indices
            names = []
    return [names[m] if m < len(names) else f"material {m}" for m in materials]


def _with_bodies(out_dir, frames):
    """A clump scene's frames with each sphere's ``velo`` replaced by its clump's
    centre-of-mass velocity and ``n_bodies`` set (frames without clumps unchanged)."""
    if not frames or "body" not in frames[0]:
        return frames
    bodies = read_frames(out_dir, "bodies")
    by_t = {round(b["t"], 9): b for b in bodies}
    for f in frames:
        b = by_t[round(f["t"], 9)]
        row = np.searchsorted(b["id"], f["body"])
        f["velo"], f["n_bodies"] = b["velo"][row], len(b["id"])
    return frames


def render_frames(out_dir, color="speed", max_frames=None, dpi=100, pick=None):
    """Yield the frames (H, W, 3) uint8 images of the run in ``out_dir``; ``pick``: the
    indices of the frames to draw (``[-1]``: the last), with the axes and colours of the
    whole animation."""
    from jaxdem.output.io import agg_unless_notebook

    agg_unless_notebook()
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import EllipseCollection, PolyCollection

    if color not in ("speed", "species"):
        raise ValueError(f"color = {color!r}: choose 'speed' or 'species'")
    frames = _with_bodies(out_dir, read_frames(out_dir))
    walls = read_walls(out_dir) if (Path(out_dir) / "walls.pvd").exists() else []
    if max_frames:
        frames = frames[:max_frames]
    if not frames:
        raise ValueError(f"{out_dir}: the trajectory has no frames")
    lo, hi = _limits(frames, walls)
    cols, mappable = _colours(frames, color)
    span = hi - lo
    w_in = 8.0
    scale = 5.6 / span[0]  # inches per d along x
    h_in = scale * (span[1] + span[2]) + 1.6
    h_in = max(3.2, round(h_in * dpi / 16) * 16 / dpi)  # a multiple of 16 pixels for the encoder
    fig, axes = plt.subplots(2, 1, figsize=(w_in, h_in), dpi=dpi,
                             gridspec_kw={"height_ratios": [span[1], span[2]]}, layout="constrained")
    for ax, (title, i, j) in zip(axes, VIEWS):
        ax.set_xlim(lo[i], hi[i])
        ax.set_ylim(lo[j], hi[j])
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("xyz"[i] + " (d)")
        ax.set_ylabel("xyz"[j] + " (d)")
    if mappable is not None:
        fig.colorbar(mappable, ax=axes, shrink=0.8, label="speed relative to the channel (d / time unit)")
    else:  # a legend of the species (or materials) present in the frames
        from matplotlib.patches import Patch

        mats = sorted({int(m) for f in frames for m in np.asarray(f["material"]).astype(int)})
        cmap = plt.get_cmap("tab10")
        handles = [Patch(facecolor=cmap(m % 10), edgecolor="k", label=lab)
                   for m, lab in zip(mats, species_labels(out_dir, mats))]
        axes[0].legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, title="species",
                       title_fontsize=8)
    stamp = fig.suptitle("")
    drawn = []
    wall_at = {round(t, 9): (polys, planes) for t, polys, planes in walls}
    order_k = range(len(frames)) if pick is None else [range(len(frames))[i] for i in pick]
    for k in order_k:
        f = frames[k]
        for a in drawn:
            a.remove()
        drawn = []
        polys, planes = wall_at.get(round(f["t"], 9), ([], []))
        for ax, (_, i, j) in zip(axes, VIEWS):
            edge = [(0.55, 0.55, 0.55, 0.6 if pl else 1.0) for pl in planes]
            pc = PolyCollection([v[:, [i, j]] for v in polys], facecolors="none", edgecolors=edge, linewidths=1.2)
            drawn.append(ax.add_collection(pc))
            if len(f["pos"]):
                order = np.argsort(f["pos"][:, 3 - i - j])  # far grains first
                d = 2 * f["radius"][order]
                ec = EllipseCollection(d, d, np.zeros_like(d), units="xy", offsets=f["pos"][order][:, [i, j]],
                                       offset_transform=ax.transData, facecolors=cols[k][order], edgecolors="k",
                                       linewidths=0.3)
                drawn.append(ax.add_collection(ec))
        count = f"{f['n_bodies']} clumps ({len(f['pos'])} spheres)" if "n_bodies" in f else f"{len(f['pos'])} grains"
        stamp.set_text(f"t = {f['t']:.2f} time units   {count}")
        canvas = cast(FigureCanvasAgg, fig.canvas)  # Agg, or the notebook's Agg-based inline backend
        canvas.draw()
        yield np.asarray(canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)


def animate(out_dir, path=None, fmt="auto", color="speed", fps=10, max_frames=None, log=print) -> Path:
    """Render the run in ``out_dir`` to ``path`` (default ``out_dir/animation.mp4`` or
    ``.gif``); fmt "auto" (mp4 when an ffmpeg is present, else gif), "mp4" or "gif".
    Returns the path written."""
    import imageio.v2 as iio

    if fmt not in ("auto", "mp4", "gif"):
        raise ValueError(f"format {fmt!r}: choose auto, mp4 or gif")
    if fmt == "auto":
        fmt = "mp4" if have_ffmpeg() else "gif"
    elif fmt == "mp4" and not have_ffmpeg():
        raise RuntimeError("no ffmpeg: `pip install imageio-ffmpeg`, or use --format gif")
    path = Path(path) if path else Path(out_dir) / f"animation.{fmt}"
    if fmt == "mp4":
        writer = iio.get_writer(path, format="FFMPEG", fps=fps, codec="libx264", quality=7, macro_block_size=16)
    else:
        writer = iio.get_writer(path, format="GIF", mode="I", duration=1000.0 / fps, loop=0)
    n = 0
    with writer:
        for img in render_frames(out_dir, color=color, max_frames=max_frames):
            writer.append_data(img)
            n += 1
    log(f"animate: {n} frames -> {path}")
    return path

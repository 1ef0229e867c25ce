"""A picture of the micro-sorter's chamber, drawn from the geometry the engine runs
(:func:`jaxdem.scene.geometry.micro_sorter`): a top view with U, L, H and phi, the side
walls, the lab-fixed insertion block, the two exits and the drive, and a side view with
the incline theta, the base, the lid and gravity.  The README's figure
``docs/figures/chamber.png`` is made by ``python -m jaxdem.output.geometry_plot``."""

from __future__ import annotations

import math
import sys
from pathlib import Path


def draw_chamber(path=None, channel=None, A=2.0, ax_top=None, ax_side=None):
    """Draw ``channel`` (a :class:`~jaxdem.scene.geometry.Channel`; default the thesis's
    baseline chamber, U = 30, L = 8, phi = 30 deg, theta = 1 deg) vibrated with
    amplitude ``A``.  Saves to ``path`` when given; returns the figure."""
    from jaxdem.output.io import agg_unless_notebook

    agg_unless_notebook()
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch, Polygon, Rectangle

    from jaxdem.scene import geometry as geo

    ch = channel or geo.micro_sorter(A=A)
    U, L, H, phi, theta, h = ch.U, ch.L, ch.H, ch.phi, ch.theta, ch.wall_height
    ex = ch.exits
    if ax_top is None:
        fig, (ax_top, ax_side) = plt.subplots(2, 1, figsize=(7.5, 8.2), gridspec_kw={"height_ratios": [3.2, 1]},
                                              layout="constrained")
    else:
        fig = ax_top.figure

    def arrow(ax, a, b, text=None, at=0.5, off=(0, 0), style="<|-|>", color="k", **kw):
        ax.add_patch(FancyArrowPatch(a, b, arrowstyle=style, mutation_scale=12, color=color, lw=1.2, shrinkA=0,
                                     shrinkB=0))
        if text:
            ax.text(a[0] + at * (b[0] - a[0]) + off[0], a[1] + at * (b[1] - a[1]) + off[1], text, color=color,
                    ha="center", va="center", **kw)

    # top view: the base between the side walls y = +-(L/2 + x tan phi)
    corners = [(0, -L / 2), (H, -U / 2), (H, U / 2), (0, L / 2)]
    ax_top.add_patch(Polygon(corners, closed=True, facecolor="#f3ead9", edgecolor="none"))
    for s in (1, -1):
        ax_top.plot([0, H], [s * L / 2, s * U / 2], color="k", lw=2.5)
    for x, name, col, d in ((0.0, "exit down (x < 0)", "#1f77b4", -1), (H, "exit up (x > H)", "#d62728", 1)):
        hw = L / 2 if x == 0 else U / 2
        ax_top.plot([x, x], [-hw, hw], color=col, lw=1.5, ls="--")
        arrow(ax_top, (x, 0.0), (x + 2.2 * d, 0.0), style="-|>", color=col)
        ax_top.text(x + 1.2 * d, -hw - 1.6, name.replace(" (", "\n("), color=col, ha="center", va="top", fontsize=9)
    if ex is not None:
        lo, hi = ex.insert_lo, ex.insert_hi
        ax_top.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], facecolor="#9fd39f", edgecolor="g",
                                   alpha=0.8))
        ax_top.text((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, f"insertion\nblock\n(lab-fixed,\nz in {lo[2]:g}..{hi[2]:g})",
                    ha="center", va="center", fontsize=7.5, color="darkgreen")
    arrow(ax_top, (0, -U / 2 - 5.0), (H, -U / 2 - 5.0), f"H = {H:.2f}", off=(0, -1.0))
    arrow(ax_top, (H + 3.5, -U / 2), (H + 3.5, U / 2), f"U = {U:g}", off=(1.6, 0), rotation=90)
    arrow(ax_top, (-4.0, -L / 2), (-4.0, L / 2), f"L = {L:g}", off=(-1.2, 0), rotation=90)
    for s in (1, -1):
        ax_top.plot([-4.3, 0], [s * L / 2, s * L / 2], color="0.6", lw=0.6)
    r = 6.0  # the taper angle, between the side wall and the x axis
    ax_top.plot([0, r + 2], [-L / 2, -L / 2], color="0.4", lw=0.8, ls=":")  # on the lower wall, clear of the block
    ts = [i / 20 * phi for i in range(21)]
    ax_top.plot([r * math.cos(t) for t in ts], [-L / 2 - r * math.sin(t) for t in ts], color="0.3", lw=1)
    ax_top.text(r + 0.4, -L / 2 - 0.5 * r * math.sin(phi), f"φ = {math.degrees(phi):g}°", fontsize=9, va="center")
    ya = U / 2 + 1.5  # the drive: the whole chamber moves along y
    xa = 0.78 * H
    arrow(ax_top, (xa, ya), (xa, ya + 2 * A), style="<|-|>", color="purple")
    ax_top.text(xa + 0.8, ya + A, f"drive: y_w = A sin(2πνt), A = {A:g}", color="purple", fontsize=9, va="center")
    gx = min(0.28 * H, ex.insert_lo[0] - 0.5) if ex is not None else 0.28 * H
    arrow(ax_top, (gx, 0.0), (gx - 3.0, 0.0), style="-|>", color="0.35")
    ax_top.text(gx - 1.5, 0.6, "g sin θ", color="0.35", fontsize=8, ha="center", va="bottom")
    ax_top.set_xlim(-7, H + 7)
    ax_top.set_ylim(-U / 2 - 7.5, U / 2 + 2 * A + 3)
    ax_top.set_aspect("equal")
    ax_top.set_xlabel("x (d): narrow end at 0, wide end at H")
    ax_top.set_ylabel("y (d)")
    ax_top.set_title("top view: side walls y = ±(L/2 + x tan φ), H = (U − L)/(2 tan φ); N grains of diameter 1",
                     fontsize=9)

    # side view, in the lab: the base inclined by theta (drawn exaggerated), narrow end lower
    shown = 6.0 if theta > 0 else math.degrees(theta)  # 1 deg would look flat
    tdraw = math.radians(shown)
    c, s = math.cos(tdraw), math.sin(tdraw)

    def lab(x, z):
        return x * c - z * s, x * s + z * c

    base = [lab(0, 0), lab(H, 0)]
    lid = [lab(0, h), lab(H, h)]
    ax_side.add_patch(Polygon([lab(0, 0), lab(H, 0), lab(H, h), lab(0, h)], closed=True, facecolor="#f3ead9",
                              edgecolor="none"))
    ax_side.plot(*zip(*base), color="k", lw=2.5)
    has_lid = any(w[0].name == "lid" for w in ch.walls)
    ax_side.plot(*zip(*lid), color="k", lw=1.2, ls="-" if has_lid else ":")
    ax_side.text(*lab(H / 2, h + 0.6), f"lid at the wall height {h:g}" if has_lid else f"side walls {h:g} high, no lid",
                 ha="center", fontsize=8)
    ax_side.text(*lab(H / 2, -1.4), "base z = 0", ha="center", fontsize=8)
    ax_side.plot([0, H * c], [0, 0], color="0.4", lw=0.8, ls=":")
    ts = [i / 20 * tdraw for i in range(21)]
    ax_side.plot([0.6 * H * math.cos(t) for t in ts], [0.6 * H * math.sin(t) for t in ts], color="0.3", lw=1)
    ax_side.text(0.62 * H, 0.3, f"θ = {math.degrees(theta):g}° (drawn {shown:g}°)", fontsize=8, va="bottom")
    arrow(ax_side, (H * c + 2.5, h), (H * c + 2.5, h - 3.5), "g", style="-|>", off=(0.7, 0))
    ax_side.set_xlim(-6.5, H + 7)
    ax_side.set_aspect("equal")
    ax_side.set_xlabel("along the incline (d)")
    ax_side.set_ylabel("height (d)")
    ax_side.set_title("side view: the narrow end lower; in the channel frame g = (−sin θ, 0, −cos θ)", fontsize=9)
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    path = argv[0] if argv else "docs/figures/chamber.png"
    draw_chamber(path)
    print(f"chamber -> {path}")


if __name__ == "__main__":
    main()

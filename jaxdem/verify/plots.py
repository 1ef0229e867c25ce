"""The figures of ``jaxdem verify``, in the form of the thesis's Figs. 4.1-4.6 (time in
units of sqrt(d/g) = 0.018 s, heights in diameters, forces in m g)."""

from __future__ import annotations

from pathlib import Path


def _fig(ax_n=1, w=6.0, h=3.6):
    from jaxdem.output.io import agg_unless_notebook

    agg_unless_notebook()
    import matplotlib.pyplot as plt

    return plt.subplots(1, ax_n, figsize=(w * ax_n if ax_n > 1 else w, h), squeeze=False)


def _save(fig, path):
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def _series_plot(s, key, ylabel, title, path, zero=False):
    fig, ax = _fig()
    ax = ax[0, 0]
    ax.plot(s["t"], s[key], lw=1)
    if zero:
        ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("t (time units, 0.018 s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def plot_all(series, out) -> list:
    """Write the figures whose cases ran; returns their paths."""
    out = Path(out)
    paths = []
    inc = [(k, series[k]) for k in ("incline_slide", "incline_roll") if k in series]
    if inc:
        fig, axes = _fig(len(inc))
        for ax, (k, s) in zip(axes[0], inc):
            ax.plot(s["t"], s["distance"], lw=2, label="jaxdem")
            ax.plot(s["t"], s["expected"], "k--", lw=1, label="analytic a t^2 / 2")
            law = "g sin(theta)" if k == "incline_slide" else "(5/7) g sin(theta)"
            ax.set_title(f"{'(a) sliding, no friction' if k == 'incline_slide' else '(b) rolling, friction'}: "
                         f"a = {s['a']:.5f} vs {law}", fontsize=9)
            ax.set_xlabel("t (time units)")
            ax.set_ylabel("distance down the incline (d)")
            ax.legend(fontsize=8)
        paths.append(_save(fig, out / "fig4_1_incline.png"))
    if "drop_elastic" in series:
        s = series["drop_elastic"]
        paths.append(_series_plot(s, "height", "height above the base (d)", "Fig. 4.2: zero damping, height",
                                  out / "fig4_2_height_elastic.png"))
        paths.append(_series_plot(s, "F_elastic", "normal elastic force (m g)", "Fig. 4.3: zero damping, normal force",
                                  out / "fig4_3_force_elastic.png"))
    if "drop_damped" in series:
        s = series["drop_damped"]
        paths.append(_series_plot(s, "height", "height above the base (d)", "Fig. 4.4: finite damping, height",
                                  out / "fig4_4_height_damped.png"))
        paths.append(_series_plot(s, "F_elastic", "normal elastic force (m g)", "Fig. 4.5: finite damping, elastic force",
                                  out / "fig4_5_force_elastic_damped.png"))
        paths.append(_series_plot(s, "F_damping", "normal damping force (m g)",
                                  "Fig. 4.6: normal damping force (negative while separating)",
                                  out / "fig4_6_force_damping.png", zero=True))
    return paths

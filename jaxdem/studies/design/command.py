"""``jaxdem design CONFIG``: the design of a mixture scene that maximises the species' flow
contrast, within a budget of simulated time.

Each design is evaluated by :func:`jaxdem.studies.design.objective.evaluate` (its seeds as
one vmapped sweep, in ``DIR/evaluations/NNN``) and chosen by
:func:`jaxdem.studies.design.optimize.optimize`.  After every evaluation ``DIR/design_state.json``
holds the history (atomically), so ``--resume`` carries on where a stopped search was;
at the end ``design.json`` (the best design, the region that may hold the optimum, each
variable's relevance, every evaluation, the modelling choices in force) and
``design.png`` (the surrogate over the two most relevant variables, the others at the
best design, with the evaluated designs).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from jaxdem.scene.defaults import without_execution_keys
from jaxdem.scene.reader import ConfigError
from jaxdem.studies.design import settings as ds
from jaxdem.studies.design.optimize import DesignFailed, Variable, optimize, ran, summarise


class DesignError(ConfigError):
    """A design search that cannot start or carry on (the message names the fix)."""


def _fingerprint(cfg):
    """What a resumed search must share with the stopped one: the scene and the [design],
    less its budget (a search may carry on with a larger one)."""
    body = without_execution_keys(cfg)
    body["design"] = {k: v for k, v in (cfg.get("design") or {}).items() if k != "budget"}
    if body["design"].get("objective", "contrast") == "contrast":
        body.pop("critical", None)  # the contrast does not use it
    return json.dumps(body, sort_keys=True, default=str)


def _write(path, obj):
    tmp = Path(path).with_name(f".{Path(path).name}.tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=float))
    os.replace(tmp, path)


def run_design(cfg: dict, out_dir, resume=False, log=print, progress=True, evaluate=None) -> dict:
    """Run the design search of a parsed scene file; returns design.json's content.
    ``evaluate(design, k) -> (value, se, cost, details)`` replaces the DEM objective
    (tests); by default each design runs as :func:`~jaxdem.studies.design.objective.evaluate`."""
    import jax

    from jaxdem.engine.run import SimulationError
    from jaxdem.output.io import versions
    from jaxdem.output.progress import Progress
    from jaxdem.scene.build import build
    from jaxdem.scene.channel import resolve
    from jaxdem.studies.design import objective
    from jaxdem.studies.sorter import modelling_choices

    st = ds.read(cfg)
    base = {k: v for k, v in cfg.items() if k != "design"}
    rcfg = resolve(base)  # the base scene must be valid before anything runs
    variables = [Variable(n, lo, hi) for n, lo, hi in st["variables"]]
    ds.check_box(st, cfg)  # every corner of the box must make a valid scene
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    state_path = out / "design_state.json"
    fp = _fingerprint(cfg)
    history = []
    wall0 = 0.0  # the wall time of the search's earlier processes (a resumed search adds to it)
    if resume:
        if not state_path.exists():
            raise DesignError(f"--resume: no design_state.json in {out}/; drop --resume to start afresh")
        saved = json.loads(state_path.read_text())
        if saved.get("fingerprint") != fp:
            raise DesignError(f"--resume: {out} holds the search of another scene or [design]; use another --out")
        history = saved["history"]
        wall0 = float(saved.get("wall_time_s", 0.0))
        log(f"resume: carrying on after {len(history)} design(s)")
    details = {int(h["k"]): h.get("details") for h in history if "k" in h}

    def f(design):
        k = len(details)
        try:
            where = out / "evaluations" / f"{k:03d}"
            # every design its own seeds: a design proposed again is a new draw, as the surrogate's noise assumes
            seed = int(rcfg["scene"]["seed"]) + k * st["seeds"]
            if evaluate is not None:
                value, se, cost, det = evaluate(design, k)
            elif st["objective"] == "window":
                value, se, cost, det = objective.evaluate_window(base, design, st, where, seed=seed)
            else:
                value, se, cost, det = objective.evaluate(base, design, st, where, seed0=seed)
        except SimulationError as e:  # the guard stopped a run: the design fails, the search goes on
            details[k] = {"failed": str(e)}
            t_stop = e.step * float(rcfg["scene"]["dt"]) if e.step is not None else float(rcfg["scene"]["duration"])
            log(f"design {k + 1} failed: {e}")
            runs = st["seeds"] if st["objective"] == "contrast" else 1  # a window's search: at least one walker's time
            raise DesignFailed(str(e), cost=runs * max(t_stop, float(rcfg["scene"]["dt"]))) from None
        except DesignFailed as e:  # the objective's own: a window search that brackets no nu_c
            details[k] = {"failed": str(e)}
            log(f"design {k + 1} failed: {e}")
            raise
        finally:
            # each design compiles its own programs (its chamber, its N): drop them, or a long search runs out of the
            # process's memory maps for compiled code (about 750 a design even for a 12-grain scene)
            jax.clear_caches()
        details[k] = det
        return value, se, cost

    spent0 = sum(h["cost"] for h in history)
    bar = Progress(st["budget"], initial=min(spent0, st["budget"]), unit="time", desc="design", enabled=progress)
    t0 = time.time()

    def save_state(hist):  # the history, and the wall time of every process of the search to now
        wall = wall0 + time.time() - t0
        _write(state_path, {"fingerprint": fp, "history": hist, "wall_time_s": wall})
        return wall

    def saved_each(hist):
        for k, h in enumerate(hist):
            h.setdefault("k", k)
            h.setdefault("details", details.get(k))
        save_state(hist)
        note = None
        if len(ran(hist)) >= 2 and bar.active:
            best = summarise(variables, hist, level=st["level"])["best"]
            note = "best " + ", ".join(f"{k}={v:.3g}" for k, v in best["design"].items()) + f": {best['value']:.3g}"
        bar.update(sum(h["cost"] for h in hist), note)

    with bar:
        try:
            res = optimize(f, variables, st["budget"], n_init=st["n_init"], seed=int(rcfg["scene"]["seed"]),
                           history=history, level=st["level"], on_evaluation=saved_each,
                           log=lambda m: log(m) if not progress else None)
        except ValueError as e:  # the budget bought fewer than two designs that ran
            raise DesignError(f"{e}: raise design.budget, or narrow design.variables away from the failed designs "
                              f"(their reasons are in {state_path}); then --resume") from None
    for k, h in enumerate(res["history"]):
        h.setdefault("details", details.get(k))
    a, b = st["species"]
    body = {"objective": f"window nu_c({a}) - nu_c({b}) (Hz)" if st["objective"] == "window" else
            f"contrast R_net({a}) - R_net({b})",
            "settings": {**st, "variables": {n: [lo, hi] for n, lo, hi in st["variables"]}},
            **{k: res[k] for k in ("best", "region", "level", "region_fraction", "relevance", "slope_at_best", "failed")},
            "simulated_time": float(sum(h["cost"] for h in res["history"])),
            "evaluations": res["history"], "modelling": modelling_choices(rcfg, build(rcfg)[2]), "versions": versions()}
    plot_landscape(variables, res["history"], res["best"], out / "design.png")
    body["wall_time_s"] = save_state(res["history"])
    _write(out / "design.json", body)
    return body


def plot_landscape(variables, history, best, path):
    """The surrogate's mean over the two most relevant variables (the others at the best
    design), with the evaluated designs and the best one."""
    from jaxdem.output.io import agg_unless_notebook
    from jaxdem.studies.design.surrogate import fit

    agg_unless_notebook()
    import matplotlib.pyplot as plt

    failed = [h for h in history if h.get("failed")]
    history = ran(history)
    u = np.array([[(h["design"][v.name] - v.lo) / (v.hi - v.lo) for v in variables] for h in history])
    gp = fit(u, np.array([h["value"] for h in history]), np.array([h["se"] for h in history]))
    order = np.argsort(gp.ell)[:2]
    b = np.array([(best["design"][v.name] - v.lo) / (v.hi - v.lo) for v in variables])
    fig, ax = plt.subplots(figsize=(5.5, 4.2), layout="constrained")
    if len(variables) == 1:
        g = np.linspace(0, 1, 200)[:, None]
        mu, sd = gp.predict(g)
        x = variables[0].lo + g[:, 0] * (variables[0].hi - variables[0].lo)
        ax.plot(x, mu, "k-")
        ax.fill_between(x, mu - 2 * sd, mu + 2 * sd, color="0.8")
        ax.errorbar([h["design"][variables[0].name] for h in history], [h["value"] for h in history],
                    yerr=[2 * h["se"] for h in history], fmt="o", ms=3)
        ax.set_xlabel(variables[0].name)
        ax.set_ylabel("objective")
    else:
        i, j = (int(k) for k in order)
        g = np.linspace(0, 1, 60)
        G = np.tile(b, (60 * 60, 1))
        G[:, i], G[:, j] = np.repeat(g, 60), np.tile(g, 60)
        mu, _ = gp.predict(G)
        vi, vj = variables[i], variables[j]
        X = vi.lo + G[:, i].reshape(60, 60) * (vi.hi - vi.lo)
        Y = vj.lo + G[:, j].reshape(60, 60) * (vj.hi - vj.lo)
        cs = ax.contourf(X, Y, mu.reshape(60, 60), levels=20, cmap="viridis")
        fig.colorbar(cs, ax=ax, label="surrogate mean of the objective")
        ax.plot([h["design"][vi.name] for h in history], [h["design"][vj.name] for h in history], "w.", ms=5)
        ax.plot([h["design"][vi.name] for h in failed], [h["design"][vj.name] for h in failed], "rx", ms=6,
                label="failed (a run stopped, or no root in the bracket)" if failed else None)
        ax.plot([best["design"][vi.name]], [best["design"][vj.name]], "r*", ms=12)
        if failed:
            ax.legend(loc="upper right", fontsize=7)
        ax.set_xlabel(vi.name)
        ax.set_ylabel(vj.name)
    ax.set_title("design search: surrogate and evaluated designs", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)

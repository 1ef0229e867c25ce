"""The fused kernels against the XLA path over long runs: the same physics, apart by
round-off growth only, and the same flows over seeds.

1. **Divergence.** Each scene stepped 10 000 times from one state on both paths, and the
   XLA path against itself from positions changed by one part in 1e15: the largest
   position difference every 250 steps.  Two paths that differ only in round-off part as
   a 1e-15 perturbation does, at the scene's Lyapunov rate.  The scenes (``--scenes``):
   the micro-sorter (N = 250, 10 Hz, dt 8e-4, the production job's laws, walls and
   exits); the same with history friction (springs between the grains and at the
   walls); a bed of 2 000 grains with history friction in a box of planes; the sorter
   with the wheat/chaff mixture; and a zigzag chain of two chambers fed with the mixture.
   The chain starts from its pour lattice squeezed toward its centre, moving at random
   (contacts from the first step), the mixture from its pour lattice, the grains moving
   slowly at random.  No list may overflow in the 10 000 unchecked steps (checked).
2. **Flows over seeds.** ``jaxdem run configs/baseline.toml`` at 10 Hz for ``--time`` time
   units (warm-up ``--warmup``) for ``--seeds`` seeds on each path: R_net per seed, the
   mean and its standard error over seeds per path, and their difference in units of the
   combined error.

Writes experiments/results/fused_equivalence/fused_equivalence.json and .png.

    python experiments/fused_equivalence.py [--seeds 4] [--time 100] [--warmup 30]
    python experiments/fused_equivalence.py --divergence-only   # keeps the JSON's flows
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "fused_equivalence"
sys.path.insert(0, str(HERE / "bench"))


MIX = [{"name": "wheat", "fraction": 0.5, "diameter": 1.0, "density": 1.0},
       {"name": "chaff", "fraction": 0.5, "diameter": 0.8, "density": 0.5}]
SCENES = {"sorter": "micro-sorter, N = 250, 10 Hz, dt 8e-4", "sorter_history": "micro-sorter, history friction",
          "bed_history": "bed of 2 000, history friction", "mixture": "micro-sorter, wheat/chaff mixture",
          "zigzag": "zigzag chain, k = 2, mixture, dt 4e-4"}


def scene(name):
    import scenes

    quiet = lambda *a: None  # noqa: E731
    if name == "sorter":
        return scenes.sorter(250, frequency_hz=10.0, dt=8e-4, log=quiet)
    if name == "sorter_history":
        return scenes.sorter(250, frequency_hz=10.0, dt=8e-4, log=quiet, tangential="history")
    if name == "bed_history":  # the slack its lists need over 10 000 unchecked steps
        return scenes.bed(2000, tangential="history", extra=8)
    if name == "mixture":
        return scenes.squeezed({"channel": {"N": 250, "frequency_hz": 10.0}, "species": MIX, "scene": {"dt": 8e-4}},
                               squeeze=1.0, speed=0.1, extra=8)
    return scenes.squeezed({"channel": {"kind": "zigzag", "k": 2, "N": 160, "frequency_hz": 7.5, "feed_rate": 50.0},
                            "species": MIX, "scene": {"dt": 4e-4}}, extra=8)


def divergence(name="sorter", steps=10000, every=250):
    import jax
    import jax.numpy as jnp
    from jax import lax

    from jaxdem.engine import neighbors as nb
    from jaxdem.engine import step as stp

    spec, params, st = scene(name)

    def roll(sp):
        def block(s, _):
            s = lax.scan(lambda q, _: (stp.step(sp, params, q), None), s, None, length=every)[0]
            return s, (s.pos, s.active)
        return jax.jit(lambda s: lax.scan(block, s, None, length=steps // every))

    def run(f, s):  # the records, after checking that no list overflowed (the scans do not reallocate)
        end, rec = f(s)
        over = nb.overflowed(end.nbrs) or nb.overflowed_pairs(end.pairs) if end.nbrs is not None else False
        if over:
            raise RuntimeError(f"{name}: a neighbour list overflowed within {steps} steps; give the scene more slack")
        return rec

    xla, fused = roll(spec.replace(kernel="xla")), roll(spec.replace(kernel="fused"))
    a, b = run(xla, st), run(fused, st)
    c = run(xla, st.replace(pos=st.pos * (1.0 + 1e-15)))
    both = lambda u, v: jnp.max(jnp.where((u[1] & v[1])[..., None], jnp.abs(u[0] - v[0]), 0.0), axis=(1, 2))  # noqa: E731
    t = (np.arange(steps // every) + 1) * every * float(params.dt)
    return {"t": t.tolist(), "fused_vs_xla": np.asarray(both(a, b)).tolist(),
            "xla_vs_perturbed_xla": np.asarray(both(a, c)).tolist(), "dt": float(params.dt), "steps": steps,
            "N": spec.n, "history": spec.history, "title": SCENES[name]}


def flows(seeds, T, warmup):
    from jaxdem.scene import apply_overrides, read_toml
    from jaxdem.studies import sorter

    base = read_toml(str(HERE.parent / "configs" / "baseline.toml"))
    res = {}
    for kernel in ("fused", "xla"):
        rows = []
        for seed in range(seeds):
            cfg = apply_overrides(base, ["channel.frequency_hz=10", f"scene.duration={T:g}", f"run.warmup={warmup:g}",
                                         f"scene.seed={seed}", f"contact.kernel={kernel}", "run.progress=false"])
            out = OUT / "runs" / f"{kernel}_seed{seed}"
            s = sorter.run_sorter(cfg, out, log=lambda *a: None)
            f = s["flow"]
            rows.append({"seed": seed, "R_net": f["R_net"], "R_net_err": f["R_net_err"], "kernel": s.get("kernel"),
                         "wall_time_s": s["wall_time_s"]})
            print(f"{kernel} seed {seed}: R_net {f['R_net']:+.5f} ± {f['R_net_err']:.5f} ({s['wall_time_s']:.1f} s)",
                  flush=True)
        r = np.array([x["R_net"] for x in rows])
        res[kernel] = {"runs": rows, "mean": float(r.mean()), "sem": float(r.std(ddof=1) / math.sqrt(len(r)))}
    d = res["fused"]["mean"] - res["xla"]["mean"]
    res["difference"] = {"fused_minus_xla": d, "in_combined_sem": d / math.hypot(res["fused"]["sem"], res["xla"]["sem"])}
    return res


def plot(divs, path):
    from jaxdem.output.io import agg_unless_notebook

    agg_unless_notebook()
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(divs), figsize=(4.2 * len(divs), 3.6), squeeze=False)
    for ax, div in zip(axes[0], divs.values()):
        ax.semilogy(div["t"], np.maximum(div["fused_vs_xla"], 1e-17), label="fused kernels vs XLA path")
        ax.semilogy(div["t"], np.maximum(div["xla_vs_perturbed_xla"], 1e-17), ls="--",
                    label="XLA vs XLA from positions x (1 + 1e-15)")
        ax.set_xlabel("t (time units)")
        ax.set_ylabel("largest position difference")
        ax.set_title(div["title"], fontsize=9)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--time", type=float, default=100.0)
    ap.add_argument("--warmup", type=float, default=30.0)
    ap.add_argument("--scenes", nargs="*", default=list(SCENES), choices=list(SCENES))
    ap.add_argument("--divergence-only", action="store_true", help="keep the flows of the JSON already written")
    a = ap.parse_args(argv)
    __import__("jaxdem").setup_jax()
    OUT.mkdir(parents=True, exist_ok=True)
    divs = {}
    for name in a.scenes:
        divs[name] = div = divergence(name)
        for k in (0, 3, 7, 15, 39):
            print(f"{name} t = {div['t'][k]:.2f}: fused vs XLA {div['fused_vs_xla'][k]:.2e}, XLA vs perturbed XLA "
                  f"{div['xla_vs_perturbed_xla'][k]:.2e}", flush=True)
    plot(divs, OUT / "fused_equivalence.png")
    old = json.loads((OUT / "fused_equivalence.json").read_text()) if a.divergence_only else {}
    res = {"divergence": divs, "flows": old["flows"] if a.divergence_only else flows(a.seeds, a.time, a.warmup),
           "command": "python experiments/fused_equivalence.py " + " ".join(sys.argv[1:] if argv is None else argv)}
    if a.divergence_only:
        res["flows_command"] = old.get("flows_command", old["command"])
    (OUT / "fused_equivalence.json").write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps(res["flows"]["difference"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

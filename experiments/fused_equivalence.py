"""The fused kernels against the XLA path over long runs: the same physics, apart by
round-off growth only, and the same flows over seeds.

1. **Divergence.** The micro-sorter (N = 250, 10 Hz, dt 8e-4, the production job's laws,
   walls and exits) stepped 10 000 times from one state on both paths, and the XLA path
   against itself from positions changed by one part in 1e15: the largest position
   difference every 250 steps.  Two paths that differ only in round-off part as a 1e-15
   perturbation does, at the scene's Lyapunov rate.
2. **Flows over seeds.** ``jaxdem run configs/baseline.toml`` at 10 Hz for ``--time`` time
   units (warm-up ``--warmup``) for ``--seeds`` seeds on each path: R_net per seed, the
   mean and its standard error over seeds per path, and their difference in units of the
   combined error.

Writes experiments/results/fused_equivalence/fused_equivalence.json and .png.

    python experiments/fused_equivalence.py [--seeds 4] [--time 100] [--warmup 30]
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


def divergence(steps=10000, every=250):
    import jax
    import jax.numpy as jnp
    import scenes
    from jax import lax

    from jaxdem.engine import step as stp

    spec, params, st = scenes.sorter(250, frequency_hz=10.0, dt=8e-4, log=lambda *a: None)

    def roll(sp):
        def block(s, _):
            s = lax.scan(lambda q, _: (stp.step(sp, params, q), None), s, None, length=every)[0]
            return s, (s.pos, s.active)
        return jax.jit(lambda s: lax.scan(block, s, None, length=steps // every)[1])

    xla, fused = roll(spec.replace(kernel="xla")), roll(spec.replace(kernel="fused"))
    a, b = xla(st), fused(st)
    c = xla(st.replace(pos=st.pos * (1.0 + 1e-15)))
    both = lambda u, v: jnp.max(jnp.where((u[1] & v[1])[..., None], jnp.abs(u[0] - v[0]), 0.0), axis=(1, 2))  # noqa: E731
    t = (np.arange(steps // every) + 1) * every * float(params.dt)
    return {"t": t.tolist(), "fused_vs_xla": np.asarray(both(a, b)).tolist(),
            "xla_vs_perturbed_xla": np.asarray(both(a, c)).tolist(), "dt": float(params.dt), "steps": steps}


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


def plot(div, path):
    from jaxdem.output.io import agg_unless_notebook

    agg_unless_notebook()
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.semilogy(div["t"], np.maximum(div["fused_vs_xla"], 1e-17), label="fused kernels vs XLA path")
    ax.semilogy(div["t"], np.maximum(div["xla_vs_perturbed_xla"], 1e-17), ls="--",
                label="XLA vs XLA from positions x (1 + 1e-15)")
    ax.set_xlabel("t (time units)")
    ax.set_ylabel("largest position difference")
    ax.set_title("micro-sorter, N = 250, 10 Hz, dt 8e-4", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--time", type=float, default=100.0)
    ap.add_argument("--warmup", type=float, default=30.0)
    a = ap.parse_args(argv)
    __import__("jaxdem").setup_jax()
    OUT.mkdir(parents=True, exist_ok=True)
    div = divergence()
    for k in (0, 3, 7, 15, 39):
        print(f"t = {div['t'][k]:.1f}: fused vs XLA {div['fused_vs_xla'][k]:.2e}, XLA vs perturbed XLA "
              f"{div['xla_vs_perturbed_xla'][k]:.2e}", flush=True)
    plot(div, OUT / "fused_equivalence.png")
    res = {"divergence": div, "flows": flows(a.seeds, a.time, a.warmup),
           "command": "python experiments/fused_equivalence.py " + " ".join(sys.argv[1:] if argv is None else argv)}
    (OUT / "fused_equivalence.json").write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps(res["flows"]["difference"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

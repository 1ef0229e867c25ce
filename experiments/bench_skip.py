"""What the trace-time skip of unused physics saves: the same N-grain bed stepped with
tangential='none' (no tangential force, no torque, no rotation), 'viscous' and 'history'.

Writes experiments/out/bench_skip.json and .png.  Timings are steady state (compile
excluded, block_until_ready), repeated and interleaved; quote the ratios, which are
measured within one run.

    python experiments/bench_skip.py [--n 250] [--steps 2000] [--repeats 5]
"""

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

import jaxdem as jd
from jaxdem.engine import run, step as stp, walls as wl


def scene(tangential, N, seed=0):
    side = int(np.ceil(np.sqrt(N / 3)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side), np.arange(3), indexing="ij"), -1).reshape(-1, 3)[:N]
    rng = np.random.default_rng(seed)
    pos = g * 1.0 + 0.7 + rng.normal(0, 0.02, g.shape)
    hi = (side + 1.5, side + 1.5, 6.0)
    walls = wl.box_walls((0, 0, 0), hi)
    spec = jd.SceneSpec(n=N, normal="hertz", damping="dashpot", tangential=tangential, neighbor="cell",
                        domain_lo=(0, 0, 0), domain_hi=hi, walls=tuple(w[0] for w in walls))
    p = jd.make_params(spec, dt=5e-4, hertz_k=1e5, gamma_n=15.0, gamma_t=7.5, mu=0.5, k_t=2e4,
                       walls=tuple(w[1] for w in walls))
    st = jd.make_state(spec, pos=pos, vel=rng.normal(0, 0.3, pos.shape))
    st = stp.prepare(spec, p, st, extra_capacity=2)
    return spec, p, st


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=250)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).parent / "out"))
    a = ap.parse_args()
    laws = ("none", "viscous", "history")
    scenes = {k: scene(k, a.n) for k in laws}
    compile_s, times = {}, {k: [] for k in laws}
    for k in laws:
        spec, p, st = scenes[k]
        t0 = time.perf_counter()
        jax.block_until_ready(run.advance(spec, p, st, a.steps).pos)
        compile_s[k] = time.perf_counter() - t0
    for _ in range(a.repeats):
        for k in laws:  # interleaved, so machine noise hits all alike
            spec, p, st = scenes[k]
            t0 = time.perf_counter()
            jax.block_until_ready(run.advance(spec, p, st, a.steps).pos)
            times[k].append(time.perf_counter() - t0)
    best = {k: min(v) for k, v in times.items()}
    rec = {
        "device": str(jax.devices()[0]), "dtype": "float64", "N": a.n, "steps": a.steps, "repeats": a.repeats,
        "compile_plus_first_run_s": compile_s, "steady_s": times, "best_s": best,
        "particle_steps_per_s": {k: a.n * a.steps / best[k] for k in laws},
        "time_saved_vs_viscous": 1 - best["none"] / best["viscous"],
        "ratio_viscous_over_none": best["viscous"] / best["none"],
        "ratio_history_over_none": best["history"] / best["none"],
    }
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_skip.json").write_text(json.dumps(rec, indent=2))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.bar(laws, [rec["particle_steps_per_s"][k] for k in laws], color=["C2", "C0", "C1"])
    ax.set_ylabel("particle-steps / s")
    ax.set_title(f"N={a.n}, {rec['device']}, float64: frictionless saves {100 * rec['time_saved_vs_viscous']:.0f}%", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "bench_skip.png", dpi=110)
    print(json.dumps({k: rec[k] for k in ("particle_steps_per_s", "ratio_viscous_over_none", "ratio_history_over_none", "time_saved_vs_viscous")}, indent=1))


if __name__ == "__main__":
    main()

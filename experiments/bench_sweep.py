"""Vmapped sweep against the same runs one after another (the sweep issue's measure).

A 10-frequency (1..10 Hz) sweep of the N = 250 baseline, run (a) as ONE vmapped batch
with one neighbour / insertion decision per batch, and (b) as 10 single runs one after
another, each with its own decisions.  Both from the same poured state, the same number
of steps, compile excluded (a warm-up call first), block_until_ready; the two are
alternated ``--repeats`` times so machine noise hits both.

Writes experiments/out/bench_sweep_<device>_b<batch>.json and .png.
    python experiments/bench_sweep.py [--steps 10000] [--repeats 2] [--batch 10]
On a GPU: bash experiments/gpu_sweep_bench.sh (a batch of 64; compare its vmapped
particle-steps/s with the CPU figure of the same script).
"""

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

import jaxdem as jd
from jaxdem.engine import run
from jaxdem.scene.build import build
from jaxdem.scene.pour import pour
from jaxdem.scene.channel import resolve
from jaxdem.studies import sweep


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--n", type=int, default=250)
    ap.add_argument("--batch", type=int, default=10, help="copies: frequencies evenly spread over 1..10 Hz")
    ap.add_argument("--sequential-runs", type=int, default=None,
                    help="how many of the copies to time one after another (default: all; the ratio is per copy)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "out"))
    a = ap.parse_args()
    freqs = [float(f) for f in np.linspace(1.0, 10.0, a.batch)]
    cfgs = [resolve({"channel": {"N": a.n, "frequency_hz": f}}) for f in freqs]
    built = [build(c) for c in cfgs]
    spec = built[0][0]
    pos, vel, om = pour(cfgs[0], spec, built[0][1], built[0][2], a.n)
    st0 = jd.make_state(spec, pos=pos, vel=vel, omega=om)
    plist = [b[1] for b in built]
    every = 1000
    extra = 2

    n_seq = a.sequential_runs or len(plist)

    def sequential():
        t = 0.0
        for p in plist[:n_seq]:
            s = jd.step.prepare(spec, p, st0, extra_capacity=extra)
            t0 = time.perf_counter()
            s, _ = run.simulate(spec, p, s, a.steps, record_every=every, chunk_steps=a.steps, observables=("t", "flow"),
                                check_dt_first=False, prepared=True, extra_capacity=extra)
            jax.block_until_ready(s.pos)
            t += time.perf_counter() - t0
        return t

    pb = sweep.stack_trees(plist)
    sb0 = sweep.prepare_batch(spec, pb, sweep.stack_trees([st0] * len(plist)), extra)

    def batched():
        t0 = time.perf_counter()
        s, _, _ = sweep.run_batch(spec, pb, sb0, a.steps, every, a.steps, prepared=True, extra_capacity=extra)
        jax.block_until_ready(s.pos)
        return time.perf_counter() - t0

    t0 = time.perf_counter()
    sequential()
    compile_seq = time.perf_counter() - t0
    t0 = time.perf_counter()
    batched()
    compile_b = time.perf_counter() - t0
    ts, tb = [], []
    for _ in range(a.repeats):
        ts.append(sequential())
        tb.append(batched())
    work = a.n * len(freqs) * a.steps
    work_seq = a.n * n_seq * a.steps
    rec = {
        "device": str(jax.devices()[0]), "dtype": spec.dtype, "N": a.n, "batch": len(freqs), "steps": a.steps,
        "first_call_s": {"sequential": compile_seq, "vmapped": compile_b},
        "steady_s": {"sequential": ts, "vmapped": tb},
        "particle_steps_per_s": {"sequential": work_seq / min(ts), "vmapped": work / min(tb)},
        "ratio_vmapped_over_sequential": (work / min(tb)) / (work_seq / min(ts)),
    }
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = f"bench_sweep_{rec['device'].split(':')[0]}_b{len(freqs)}"
    (out / f"{tag}.json").write_text(json.dumps(rec, indent=2))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.bar([f"{n_seq} runs in sequence", f"one vmapped batch of {len(freqs)}"], [rec["particle_steps_per_s"]["sequential"], rec["particle_steps_per_s"]["vmapped"]])
    ax.set_ylabel("particle-steps / s")
    ax.set_title(f"N={a.n}, 10 frequencies, {rec['device']}: ratio {rec['ratio_vmapped_over_sequential']:.2f}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / f"{tag}.png", dpi=110)
    print(json.dumps(rec, indent=1))


if __name__ == "__main__":
    main()

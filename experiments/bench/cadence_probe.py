"""Checks at a cadence (issue 16): the micro-sorter step with ``spec.check_every`` = k,
the engine's blocks (jaxdem.engine.step.cadence_rollout): the rebuild decision, with its
early-rebuild bound, and the re-insertion once per k steps; exits counted every step;
each grain's path accumulated; a sticky flag if a bound broke (simulate would rerun).

    taskset -c 1 python experiments/bench/cadence_probe.py [--ks 1,5,10,25] [--hz 8]

One chunk of --steps steps (records every --every steps, a multiple of each k) from the
same poured state, compiled first, then interleaved, best of --repeats; one core.
Writes out/cadence_probe.json.
"""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import scenes  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ks", default="1,5,10,25")
    ap.add_argument("--hz", type=float, default=8.0)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--every", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=4)
    a = ap.parse_args()
    scenes.enable_x64()
    import jax
    import numpy as np

    from jaxdem.engine import run
    from jaxdem.engine import step as stp

    ks = [int(k) for k in a.ks.split(",")]
    spec, params, st = scenes.sorter(250, frequency_hz=a.hz, dt=8e-4, log=lambda *x: None)
    st = stp.prepare(spec.replace(check_every=max(ks)), params, st, extra_capacity=scenes.EXTRA)
    n_rec = a.steps // a.every

    def chunk(k):
        return run.run_chunk(spec.replace(check_every=k), params, st, n_rec, a.every, ("t", "flow"))

    outs = {k: jax.block_until_ready(chunk(k)) for k in ks}
    ts = {k: [] for k in ks}
    for _ in range(a.repeats):
        for k in ks:
            t0 = time.perf_counter()
            jax.block_until_ready(chunk(k))
            ts[k].append(time.perf_counter() - t0)
    rec = dict(scenes.device_info(), N=250, frequency_hz=a.hz, steps=a.steps, us_per_step={}, all_us={}, broken={},
               flow={})
    for k in ks:
        s, r = outs[k]
        rec["us_per_step"][k] = 1e6 * min(ts[k]) / a.steps
        rec["all_us"][k] = [round(1e6 * t / a.steps, 2) for t in ts[k]]
        rec["broken"][k] = None if k == 1 else bool(s.cadence.broken)
        rec["flow"][k] = np.asarray(r["flow"][-1]).tolist()
        print(f"k = {k:3d}: {rec['us_per_step'][k]:6.1f} us/step (all {rec['all_us'][k]}), bound broken: "
              f"{rec['broken'][k]}, [up, down, inserted] = {rec['flow'][k]}")
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    (out / "cadence_probe.json").write_text(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()

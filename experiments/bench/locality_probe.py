"""Locality (issue 16): does the grains' order in memory matter for the step, and what
does ``scene.reorder`` (jaxdem.engine.reorder: the grains in cell order through each chunk) win?

    taskset -c 1 python experiments/bench/locality_probe.py [--n 20000] [--steps 200]

The bed of scenes.bed(N) starts in lattice order (grains that are neighbours in space are
mostly neighbours in memory, as a reorder by cell at each rebuild would keep them).  The
same bed with its grains randomly permuted is what a flowing scene drifts towards
without a reorder; "random, in cell order" is that bed put in cell order by
jaxdem.engine.reorder.to_cell_order, as simulate does at each chunk's start.  All run the same
steps (run.advance), interleaved, best of --repeats, one core.  The cost of putting a
state in cell order and back (once per chunk) is timed too.  Writes
out/locality_probe_N<N>.json.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import scenes  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    scenes.enable_x64()
    import jax

    import jaxdem as jd
    from jaxdem.engine import run
    from jaxdem.engine import step as stp

    spec, p, st = scenes.bed(a.n)
    perm = np.random.default_rng(1).permutation(a.n)
    st_r = jd.make_state(spec, pos=np.asarray(st.pos)[perm], vel=np.asarray(st.vel)[perm])
    st_r = stp.prepare(spec, p, st_r, extra_capacity=scenes.EXTRA)
    from jaxdem.engine import reorder as ro

    st_c, perm = ro.to_cell_order(spec, p, st_r)
    states = {"lattice order": st, "random order": st_r, "random, in cell order": st_c}
    jax.block_until_ready(ro.back(spec, p, st_c, perm).pos)
    tr = []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        c, q = ro.to_cell_order(spec, p, st_r)
        jax.block_until_ready(ro.back(spec, p, c, q).pos)
        tr.append(time.perf_counter() - t0)
    for s in states.values():
        jax.block_until_ready(run.advance(spec, p, s, a.steps).pos)
    ts = {k: [] for k in states}
    for _ in range(a.repeats):
        for k, s in states.items():
            t0 = time.perf_counter()
            out = run.advance(spec, p, s, a.steps)
            jax.block_until_ready(out.pos)
            ts[k].append(time.perf_counter() - t0)
    us = {k: 1e6 * min(v) / a.steps for k, v in ts.items()}
    rec = dict(scenes.device_info(), N=a.n, steps=a.steps, us_per_step=us, all_s=ts,
               ratio_random_over_lattice=us["random order"] / us["lattice order"],
               ratio_random_over_reordered=us["random order"] / us["random, in cell order"],
               reorder_and_back_ms=1e3 * min(tr))
    for k, v in us.items():
        print(f"{k:14s} {v:9.0f} us/step  {a.n / v * 1e6:.3g} particle-steps/s")
    print(f"random / lattice: {rec['ratio_random_over_lattice']:.2f}; random / in cell order: "
          f"{rec['ratio_random_over_reordered']:.2f}; to cell order and back: {rec['reorder_and_back_ms']:.1f} ms")
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    (out / f"locality_probe_N{a.n}.json").write_text(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()

"""A batch's neighbour rebuilds: every copy when one needs it, or only the copies that do.

    taskset -c 1 python experiments/bench/batch_rebuild_probe.py [--batch 10] [--steps 8000] [--repeats 3]

B micro-sorters (N = 250, 1..10 Hz, dt 8e-4) stepped by ``jaxdem.engine.step.batched_step`` in
one process, with ``maybe_rebuild(..., each=True)`` (a CPU's default: only the copies past
skin/2 are rebuilt, in a loop of real conds) and ``each=False`` (one vectorised rebuild of
every copy whenever any needs it), and one scene alone (``run.rollout``); interleaved,
best of --repeats, compile excluded.  Also counts, over the same steps, the steps on
which any copy needed a rebuild against each copy's own count, and times one rebuild of
one scene and of the whole batch.  Writes out/batch_rebuild_probe.json.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import scenes  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=10)
    ap.add_argument("--steps", type=int, default=8000)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    scenes.enable_x64()
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxdem.engine import run
    from jaxdem.studies import sweep
    from jaxdem.engine import step as stp

    spec, params, st = scenes.sorter(250, log=lambda *x: None, dt=8e-4)
    B, n = a.batch, a.steps
    ps = [params.replace(drive=params.drive.replace(nu=jnp.asarray(0.018 * f))) for f in np.linspace(1, 10, B)]
    pb = sweep.stack_trees(ps)
    sb = sweep.prepare_batch(spec, pb, sweep.stack_trees([st] * B), scenes.EXTRA)
    orig = stp.maybe_rebuild

    def batch_fn(each, count=False):
        def body(c, _):
            stp.maybe_rebuild = functools.partial(orig, each=each)  # batched_step looks it up at trace time
            try:
                need = None
                if count:  # the copies that would rebuild at this step (predict repeated: counting only)
                    pred = jax.vmap(stp.predict, in_axes=(None, 0, 0))(spec, pb, c)
                    need = jax.vmap(stp.needs_rebuild, in_axes=(None, 0))(spec, pred)
                return stp.batched_step(spec, pb, c), need
            finally:
                stp.maybe_rebuild = orig
        return jax.jit(lambda s: jax.lax.scan(body, s, None, length=n))

    fns = {"each copy": (batch_fn(True), sb), "every copy": (batch_fn(False), sb),
           "one scene": (jax.jit(lambda s: (run.rollout(spec, params, s, n), None)), st)}
    for f, s0 in fns.values():
        jax.block_until_ready(f(s0)[0].pos)
    needs = np.asarray(batch_fn(True, count=True)(sb)[1])
    ts = {k: [] for k in fns}
    for _ in range(a.repeats):
        for k, (f, s0) in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(s0)[0].pos)
            ts[k].append(time.perf_counter() - t0)
    per_copy = {k: 1e6 * min(v) / n / (1 if k == "one scene" else B) for k, v in ts.items()}
    rs = jax.jit(lambda s: stp.maybe_rebuild(spec, s, jnp.asarray(True), params=params))
    rb = jax.jit(lambda s: stp.maybe_rebuild(spec, s, jnp.asarray(True), batched=True, params=pb))
    rebuild_ms = {}
    for k, f, s0 in (("one scene", rs, st), ("whole batch", rb, sb)):
        jax.block_until_ready(f(s0).pos)
        t0 = time.perf_counter()
        for _ in range(20):
            o = f(s0)
        jax.block_until_ready(o.pos)
        rebuild_ms[k] = 1e3 * (time.perf_counter() - t0) / 20
    rec = dict(scenes.device_info(), B=B, N=250, steps=n, dt=8e-4, us_per_copy_step=per_copy, all_s=ts,
               steps_any_copy_needed=int(needs.any(1).sum()), rebuilds_per_copy_alone=needs.sum(0).tolist(),
               rebuild_ms=rebuild_ms)
    for k, v in per_copy.items():
        print(f"{k:11s} {v:7.1f} us per copy-step")
    print(f"steps on which any copy needed a rebuild: {rec['steps_any_copy_needed']} of {n}; each copy alone: "
          f"{np.mean(rec['rebuilds_per_copy_alone']):.1f} on average")
    print(f"one rebuild: one scene {rebuild_ms['one scene']:.2f} ms, the whole batch {rebuild_ms['whole batch']:.2f} ms")
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    (out / "batch_rebuild_probe.json").write_text(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()

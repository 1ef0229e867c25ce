"""Checks at a cadence (issue 16), tried and dropped: the micro-sorter step with the
neighbour-rebuild check and the insertion run every k steps instead of every step.

    taskset -c 1 python experiments/bench/cadence_probe.py

The block of k steps: k - 1 steps with no rebuild decision and no insertion (exits are
still counted every step, so none is missed), each grain's path length accumulated,
then one full step whose check rebuilds early enough for the next block (displacement +
max(2 k dt |v|, 2 x the last block's path) > skin/2) and raises a sticky flag if the
bound (displacement at the last check + path since) ever exceeded skin/2 (the chunk would
then be rerun checking every step).  Interleaved, best of 4, one core, compile excluded;
writes out/cadence_probe.json.
"""

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import scenes  # noqa: E402
scenes.enable_x64()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from jax import lax  # noqa: E402

from jaxdem import exits as ex  # noqa: E402
from jaxdem import neighbors as nb  # noqa: E402
from jaxdem import step as stp  # noqa: E402

spec, params, st = scenes.sorter(250, log=lambda *a: None)
n = 4000
lay = nb.layout(spec)


def full(s, _):
    return stp.step(spec, params, s), None


def make_block(k):
    def fast(c, _):
        s, S = c
        s = stp.predict(spec, params, s)
        S = S + params.dt * jnp.sqrt(jnp.sum(s.vel * s.vel, axis=1))
        s = stp.correct(spec, params, s)
        s = ex.count_exits(spec, s)
        return (s, S), None
    def block(c, _):
        s, d0, broken = c
        (s, S), _ = lax.scan(fast, (s, jnp.zeros(spec.n, s.pos.dtype)), None, length=k - 1)
        broken = broken | jnp.any(d0 + S > 0.5 * lay.skin)
        s = stp.predict(spec, params, s)
        s = ex._maybe_insert(spec, params, s, ex._waiting(spec, s), False)
        p = nb.box_positions(lay, s.pos, s.active)
        d = jnp.sqrt(jnp.sum((p - s.nbrs.reference_position) ** 2, axis=-1))
        v = jnp.sqrt(jnp.sum(s.vel * s.vel, axis=1))
        need = jnp.any(d + jnp.maximum(2 * k * params.dt * v, 2 * S) > 0.5 * lay.skin)
        s = stp.maybe_rebuild(spec, s, need, params=params)
        d0 = jnp.where(need, 0.0, d)
        s = stp.correct(spec, params, s)
        s = ex.count_exits(spec, s)
        return (s, d0, broken), None
    return block


fns = {"every_step": jax.jit(lambda s: lax.scan(full, s, None, length=n)[0])}
for k in (4, 10, 20):
    b = make_block(k)
    fns[f"k={k}"] = jax.jit(lambda s, b=b, k=k: lax.scan(b, (s, jnp.zeros(spec.n, s.pos.dtype), jnp.asarray(False)),
                                                          None, length=n // k)[0])
outs = {}
for name, f in fns.items():
    outs[name] = jax.block_until_ready(f(st))
ts = {k: [] for k in fns}
for _ in range(4):
    for name, f in fns.items():
        t0 = time.perf_counter()
        jax.block_until_ready(f(st))
        ts[name].append(time.perf_counter() - t0)
rec = dict(scenes.device_info(), N=250, steps=n, us_per_step={}, all_us={}, broken={})
for name in fns:
    o = outs[name]
    s = o if name == "every_step" else o[0]
    rec["us_per_step"][name] = 1e6 * min(ts[name]) / n
    rec["all_us"][name] = [1e6 * t / n for t in ts[name]]
    rec["broken"][name] = None if name == "every_step" else bool(o[2])
    print(f"{name:10s} {rec['us_per_step'][name]:7.1f} us/step  (all {[round(x, 1) for x in rec['all_us'][name]]}) "
          f"broken={rec['broken'][name]}")
out = Path(__file__).parent / "out"
out.mkdir(exist_ok=True)
(out / "cadence_probe.json").write_text(json.dumps(rec, indent=2))

"""Where the micro-sorter's step spends its time (N = 250, 10 Hz, dt 8e-4, the production
job's laws), each part alone as a jitted ``lax.scan`` of ``--steps`` calls from the same
prepared state, timed round-robin in one process (harness.interleave):

* the whole step on the XLA path and with the fused kernels; the fused step without exits
  and without the guard (what those stages cost);
* the pair pass, the wall pass and a neighbour-list rebuild alone, each on both paths
  (a rebuild runs at every call here; a step rebuilds once every ~40 steps at 10 Hz), the
  exits stage alone, and an empty loop (the scan's own cost).  A part alone feeds its forces back into the
  velocities by 1e-12, so that it is not dropped, and scales the positions by 1 + 1e-15,
  so that XLA cannot hoist their share of the pass out of the loop.

What the parts do not account for is the integration (predict, correct, rotation) and the
neighbour-list check.  Writes experiments/bench/step_parts.json.

    taskset -c 1 python experiments/bench/step_parts.py [--steps 2000] [--repeats 5]
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import harness  # noqa: E402

HERE = Path(__file__).parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    harness.setup()
    import jax
    import scenes
    from jax import lax

    from jaxdem.engine import exits as ex
    from jaxdem.engine import pairs as pp
    from jaxdem.engine import step as stp
    from jaxdem.engine import wall_pass as wp

    spec, params, st = scenes.sorter(250, frequency_hz=10.0, dt=8e-4, log=lambda *x: None)
    sx, sf = spec.replace(kernel="xla"), spec.replace(kernel="fused")
    n = a.steps

    def loop(body):
        return jax.jit(lambda s: lax.scan(lambda q, _: (body(q), None), s, None, length=n)[0])

    def nudged(s, F):  # the positions change too, so XLA cannot hoist their part out of the loop
        return s.replace(vel=s.vel + 1e-12 * F.T, pos=s.pos * (1.0 + 1e-15))

    def pairs(sp):
        return lambda s: nudged(s, pp.pair_pass(sp, params, s, s.pos.T, s.vel.T, s.omega.T, pp.pair_list(sp, s), None)[0])

    def walls(sp):
        return lambda s: nudged(s, wp.wall_pass(sp, params, s, s.pos.T, s.vel.T, s.omega.T, s.t, s.wall_history)[0])

    def rebuilds(sp):  # a rebuild at positions that change every call (no loop-invariant hoisting)
        return lambda s: stp.rebuild(sp, s.replace(pos=s.pos * (1.0 + 1e-15)), params).replace(pos=s.pos * (1.0 + 1e-15))

    parts = {
        "step, XLA path": loop(lambda s: stp.step(sx, params, s)),
        "step, fused kernels": loop(lambda s: stp.step(sf, params, s)),
        "step, fused, no exits": loop(lambda s: stp.step(sf.replace(exits=None), params, s)),
        "step, fused, no guard": loop(lambda s: stp.step(sf.replace(max_overlap=None, check_domain=False), params, s)),
        "pair pass alone, XLA": loop(pairs(sx)),
        "pair pass alone, fused": loop(pairs(sf)),
        "wall pass alone, XLA": loop(walls(sx)),
        "wall pass alone, fused": loop(walls(sf)),
        "list rebuild alone, XLA (jax-md)": loop(rebuilds(sx)),
        "list rebuild alone, fused": loop(rebuilds(sf)),
        "exits stage alone": loop(lambda s: ex.exits_stage(sf, params, s)),
        "empty loop": loop(lambda s: s.replace(vel=s.vel * 1.0000001)),
    }
    t = harness.interleave({k: (lambda f=f: jax.block_until_ready(f(st).pos)) for k, f in parts.items()}, a.repeats)
    res = {k: {"us_per_step_best": 1e6 * v["best_s"] / n, "us_per_step_median": 1e6 * v["median_s"] / n}
           for k, v in t.items()}
    for k, v in res.items():
        print(f"{k:28s} {v['us_per_step_best']:7.1f} us/step (best), {v['us_per_step_median']:7.1f} (median)")
    harness.write_json(HERE / "out" / "step_parts.json", {"parts": res, "steps": n, "repeats": a.repeats},
                       copy_to=HERE / "step_parts.json")


if __name__ == "__main__":
    main()

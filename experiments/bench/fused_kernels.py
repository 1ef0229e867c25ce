"""The fused kernels (``contact.kernel = "fused"``: the grain-grain pass, the walls'
pass, the neighbour-list rebuild) against the XLA path, side by side in one
process: whole steps (``step.step``, or
``step.batched_step`` for a batch) as jitted ``lax.scan``s of ``--steps`` steps from
the same prepared state, timed round-robin (harness.interleave), on one core.

Scenes: the micro-sorter (N = 250, the production job's laws, walls and exits, dt 8e-4,
10 Hz), the same with history friction (springs between the grains and at the walls),
beds of 2 000 and 20 000 grains (scenes.bed), the bed of 2 000 with history
friction, and an 8-copy batch of the sorter (the sweep's flattened pair pass).  Also the largest position difference after the
scans (round-off growth), and each scene's share of the step the pair pass was.
Writes experiments/bench/fused_kernels.json.

    taskset -c 1 python experiments/bench/fused_kernels.py [--steps 1000] [--repeats 5] [--quick]
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import harness  # noqa: E402

HERE = Path(__file__).parent


def _scan(spec, params, st, n, batched):
    import jax
    from jax import lax

    from jaxdem.engine import step as stp

    f = stp.batched_step if batched else stp.step
    return jax.jit(lambda s: lax.scan(lambda q, _: (f(spec, params, q), None), s, None, length=n)[0])


def measure(name, spec, params, st, n, repeats, batched=False, B=1):
    import jax
    import jax.numpy as jnp

    spec = spec.replace(kernel="xla")
    runs = {k: _scan(spec.replace(kernel=k), params, st, n, batched) for k in ("xla", "fused")}
    ends = {k: f(st) for k, f in runs.items()}
    diff = float(jnp.max(jnp.abs(ends["xla"].pos - ends["fused"].pos)))
    t = harness.interleave({k: (lambda f=f: jax.block_until_ready(f(st).pos)) for k, f in runs.items()}, repeats)
    N = spec.n * B
    out = {"N": spec.n, "copies": B, "steps": n, "max_position_difference": diff}
    for k, v in t.items():
        out[k] = {"us_per_step_best": 1e6 * v["best_s"] / n, "us_per_step_median": 1e6 * v["median_s"] / n,
                  "particle_steps_per_s_best": N * n / v["best_s"]}
    out["speedup_best"] = t["xla"]["best_s"] / t["fused"]["best_s"]
    out["speedup_median"] = t["xla"]["median_s"] / t["fused"]["median_s"]
    print(f"{name}: xla {out['xla']['us_per_step_best']:.1f} us/step, fused {out['fused']['us_per_step_best']:.1f} "
          f"(best of {repeats}): {out['speedup_best']:.2f}x; positions {diff:.1e} apart after {n} steps", flush=True)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="the sorter and the bed of 2 000 only, 200 steps")
    a = ap.parse_args()
    harness.setup()
    import scenes

    from jaxdem.engine.kernels import build

    assert build.available() is None, build.available()
    n = 200 if a.quick else a.steps
    res = {}
    spec, p, st = scenes.sorter(250, frequency_hz=10.0, dt=8e-4, log=lambda *x: None)
    res["sorter_250"] = measure("sorter N=250", spec, p, st, n, a.repeats)
    spec, p, st = scenes.sorter(250, frequency_hz=10.0, dt=8e-4, log=lambda *x: None, tangential="history")
    res["sorter_250_history"] = measure("sorter N=250, history friction", spec, p, st, n, a.repeats)
    for N in (2000,) if a.quick else (2000, 20000):
        spec, p, st = scenes.bed(N)
        res[f"bed_{N}"] = measure(f"bed N={N}", spec, p, st, max(n // (5 if N > 2000 else 1), 50), a.repeats)
    spec, p, st = scenes.bed(2000, tangential="history")
    res["bed_2000_history"] = measure("bed N=2000, history friction", spec, p, st, n, a.repeats)
    if not a.quick:
        B = 8
        spec, p, st = scenes.sorter(250, frequency_hz=10.0, dt=8e-4, log=lambda *x: None)
        res["sorter_250_x8"] = measure("sorter N=250 x 8 copies", spec, scenes.stacked(p, B), scenes.stacked(st, B),
                                       n // 4, a.repeats, batched=True, B=B)
    harness.write_json(HERE / "out" / "fused_kernels.json", {"scenes": res, "steps": n, "repeats": a.repeats},
                       copy_to=None if a.quick else HERE / "fused_kernels.json")


if __name__ == "__main__":
    main()

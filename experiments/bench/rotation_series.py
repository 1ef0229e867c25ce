"""The clump step of the production chamber (240 aspect-2 rods, 5 Hz, exits, the cell list,
dt 5e-4) with NO_SQUISH's two ways of taking its half angles' cos and sin, side by side in
one process: ``short`` (what ``rigid.free_rotation`` takes when every half angle is below
``rigid.SMALL_HALF_ANGLE``: the Taylor series to x^8) and ``full`` (``rigid.cos_sin``,
good to |x| <= 2).  Each is a jitted ``lax.scan`` of ``step.step`` over ``--steps``
steps from the same poured state, timed round-robin (harness.interleave); also the
largest difference of the positions at the end.  Writes experiments/bench/rotation_series.json.

    python experiments/bench/rotation_series.py [--steps 1000] [--repeats 6]
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import harness  # noqa: E402

HERE = Path(__file__).parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=6)
    a = ap.parse_args()
    harness.setup()
    import clump_scene
    import jax
    import numpy as np
    from jax import lax

    from jaxdem.engine import rigid
    from jaxdem.engine import step as stp

    spec, p, st = clump_scene.scene({"channel": {"N": 240}, "species": [{"name": "rod", "aspect": 2.0}]}, print)
    n = a.steps

    def scan():
        return jax.jit(lambda s: lax.scan(lambda q, _: (stp.step(spec, p, q), None), s, None, length=n)[0])

    f_short = scan()
    out_short = jax.block_until_ready(f_short(st))  # traced now, with free_rotation as it is
    assert bool(rigid.small_angles(st.bodies.L, st.bodies.moments, float(p.dt))), "the start state's half angles are not small"
    kept = rigid.free_rotation
    rigid.free_rotation = lambda q, L, I, dt: rigid._free_rotation(q, L, I, dt, rigid.cos_sin)
    try:
        f_full = scan()
        out_full = jax.block_until_ready(f_full(st))
    finally:
        rigid.free_rotation = kept
    dpos = float(np.max(np.abs(np.asarray(out_short.pos) - np.asarray(out_full.pos))))
    t = harness.interleave({"short": lambda: jax.block_until_ready(f_short(st).pos),
                            "full": lambda: jax.block_until_ready(f_full(st).pos)}, repeats=a.repeats, warmup=1)
    rec = {"steps": n, "bodies": 240, "spheres": int(st.pos.shape[0]), "max_abs_dpos_at_end": dpos}
    for k, v in t.items():
        rec[k] = {"us_per_step_best": 1e6 * v["best_s"] / n, "us_per_step_median": 1e6 * v["median_s"] / n,
                  "us_per_step_all": [1e6 * x / n for x in v["times_s"]]}
    rec["speedup_best"] = rec["full"]["us_per_step_best"] / rec["short"]["us_per_step_best"]
    rec["speedup_median"] = rec["full"]["us_per_step_median"] / rec["short"]["us_per_step_median"]
    print(f"short {rec['short']['us_per_step_best']:.0f} / full {rec['full']['us_per_step_best']:.0f} us per step (best); "
          f"medians {rec['short']['us_per_step_median']:.0f} / {rec['full']['us_per_step_median']:.0f}; "
          f"positions differ by {dpos:.2g} after {n} steps", flush=True)
    print(harness.write_json(HERE / "rotation_series.json", {**rec, "command": " ".join(["python", *sys.argv])}))


if __name__ == "__main__":
    main()

"""The micro-sorter step's cost for the contact onset and the float precision (issue 16).

    taskset -c 1 python experiments/bench/step_probe.py [--steps 4000] [--repeats 4]

The N = 250 micro-sorter (scenes.sorter, 5 Hz, exits and re-insertion, dt 5e-4) stepped
by run.advance in four variants: float64 with onset "touch" (the default) and "step"
(LAMMPS's scheme), float32 with "touch", and float64 "touch" at dt 8e-4 (the new channel
default: 1.6x fewer steps per time unit).  Interleaved, best
of --repeats, compile excluded, one process on the cores it is given (pin it with
taskset).  Writes out/step_probe.json.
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
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--repeats", type=int, default=4)
    a = ap.parse_args()
    scenes.enable_x64()
    import jax

    from jaxdem.engine import run

    variants = {"float64 touch": dict(dtype="float64", onset="touch"),
                "float64 step": dict(dtype="float64", onset="step"),
                "float32 touch": dict(dtype="float32", onset="touch"),
                "float64 touch dt 8e-4": dict(dtype="float64", onset="touch", dt=8e-4)}
    built = {k: scenes.sorter(250, log=lambda *x: None, **kw) for k, kw in variants.items()}
    for spec, p, st in built.values():
        jax.block_until_ready(run.advance(spec, p, st, a.steps).pos)
    ts = {k: [] for k in built}
    for _ in range(a.repeats):
        for k, (spec, p, st) in built.items():
            t0 = time.perf_counter()
            jax.block_until_ready(run.advance(spec, p, st, a.steps).pos)
            ts[k].append(time.perf_counter() - t0)
    us = {k: 1e6 * min(v) / a.steps for k, v in ts.items()}
    base = us["float64 touch"]
    rec = dict(scenes.device_info(), N=250, steps=a.steps, us_per_step=us, all_s=ts,
               ratio_to_float64_touch={k: v / base for k, v in us.items()})
    for k, v in us.items():
        print(f"{k:22s} {v:7.1f} us/step  {250 / v * 1e6:.3g} particle-steps/s  ({v / base:.2f} of float64 touch)")
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    (out / "step_probe.json").write_text(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()

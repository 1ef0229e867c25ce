"""Throughput: particle-steps/s against N and against batch size, compile time apart.

    python experiments/bench/throughput.py                 # small: N in (250, 2000), batch (1, 8)
    python experiments/bench/throughput.py --full          # N in (250, 2000, 20000), batch (1, 8, 64)
    python experiments/bench/throughput.py --dtype float32
    python experiments/bench/throughput.py --quick         # smoke: N = 250, batch 1 and 2, 50 steps

Scene: a granular bed in a box of six planes (experiments/bench/scenes.py: bed), about
3 layers deep, so the box grows with N (N = 20 000: 82 x 82 footprint), Hertz + dashpot +
viscous friction, cell list.  Also the micro-sorter (N = 250, exits) for reference.
Batches: jaxdem.engine.step.batched_step under jit + lax.scan, params/state stacked along a
leading axis (as tests/test_implementation.py::test_batched_step_equals_single_steps).
Timing by harness.time_call: the first call (compile + one run) apart, then the best of
``--repeats`` (block_until_ready).  Writes out/throughput_<dtype>.json (with the host and
versions) and out/throughput_<dtype>.png.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import harness  # noqa: E402
import scenes  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--n", type=int, nargs="*")
    ap.add_argument("--batch", type=int, nargs="*")
    ap.add_argument("--dtype", default="float64")
    ap.add_argument("--steps", type=int, default=0, help="steps per timed call (default: ~5e5 particle-steps)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="smoke run: N = 250, batch 1 and 2, 50 steps, 1 repeat")
    ap.add_argument("--out", default=str(Path(__file__).parent / "out"))
    a = ap.parse_args()
    if a.quick:
        a.n, a.batch, a.steps, a.repeats = [250], [1, 2], 50, 1
    harness.setup()
    import jax
    from jax import lax

    from jaxdem.engine import run
    from jaxdem.engine import step as stp

    Ns = a.n or ([250, 2000, 20000] if a.full else [250, 2000])
    Bs = a.batch or ([1, 8, 64] if a.full else [1, 8])
    info = dict(device=str(jax.devices()[0]))
    recs = []

    def timed(fn, arg, n_ps):
        t = harness.time_call(lambda: jax.block_until_ready(fn(arg)), a.repeats)
        return t["first_s"], t["best_s"], t["times_s"]

    def steps_for(n_total):
        return a.steps or max(50, int(5e5 / n_total))

    # against N (batch 1), single scene via run.advance
    for N in Ns:
        spec, p, st = scenes.bed(N, dtype=a.dtype)
        S = steps_for(N)
        first, best, ts = timed(lambda s: run.advance(spec, p, s, S).pos, st, N * S)
        g = run.advance(spec, p, st, S)
        rec = dict(info, kind="N", scene="bed", N=N, batch=1, dtype=a.dtype, steps=S, compile_plus_first_s=first,
                   steady_s=best, all_s=ts, particle_steps_per_s=N * S / best, us_per_step=1e6 * best / S,
                   neighbor_capacity=int(st.nbrs.idx.shape[1]), pair_capacity=int(st.pairs.i.shape[0]), guard=int(g.guard.code),
                   list_overflowed=run.nb.overflowed(g.nbrs) or run.nb.overflowed_pairs(g.pairs))
        recs.append(rec)
        print(f"bed N={N:6d} {a.dtype}: {rec['particle_steps_per_s']:.3g} p-steps/s  compile {first:.1f}s", flush=True)
    spec, p, st = scenes.sorter(250, dtype=a.dtype, log=lambda *x: None)
    S = steps_for(250)
    first, best, ts = timed(lambda s: run.advance(spec, p, s, S).pos, st, 250 * S)
    recs.append(dict(info, kind="N", scene="sorter", N=250, batch=1, dtype=a.dtype, steps=S, compile_plus_first_s=first,
                     steady_s=best, all_s=ts, particle_steps_per_s=250 * S / best, us_per_step=1e6 * best / S))
    print(f"sorter N=250 {a.dtype}: {recs[-1]['particle_steps_per_s']:.3g} p-steps/s", flush=True)

    # against batch size (N = 250 bed)
    N = 250
    spec, p, st = scenes.bed(N, dtype=a.dtype)
    for B in Bs:
        pb, sb = scenes.stacked(p, B), scenes.stacked(st, B)
        S = steps_for(N * B)

        @jax.jit
        def run_b(sb, pb=pb, S=S):
            return lax.scan(lambda s, _: (stp.batched_step(spec, pb, s), None), sb, None, length=S)[0].pos

        first, best, ts = timed(run_b, sb, N * B * S)
        rec = dict(info, kind="batch", scene="bed", N=N, batch=B, dtype=a.dtype, steps=S, compile_plus_first_s=first,
                   steady_s=best, all_s=ts, particle_steps_per_s=N * B * S / best)
        recs.append(rec)
        print(f"bed N={N} batch={B:3d} {a.dtype}: {rec['particle_steps_per_s']:.3g} p-steps/s", flush=True)

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    harness.write_json(out / f"throughput_{a.dtype}.json", {"records": recs})
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
        rn = [r for r in recs if r["kind"] == "N" and r["scene"] == "bed"]
        ax[0].loglog([r["N"] for r in rn], [r["particle_steps_per_s"] for r in rn], "o-")
        ax[0].set_xlabel("N")
        ax[0].set_ylabel("particle-steps / s")
        ax[0].set_title(f"bed, {a.dtype}, {info['device']}", fontsize=8)
        rb = [r for r in recs if r["kind"] == "batch"]
        ax[1].semilogx([r["batch"] for r in rb], [r["particle_steps_per_s"] for r in rb], "o-", base=2)
        ax[1].set_xlabel("batch size (N = 250)")
        fig.tight_layout()
        fig.savefig(out / f"throughput_{a.dtype}.png", dpi=110)
    except ImportError:  # pragma: no cover
        pass


if __name__ == "__main__":
    main()

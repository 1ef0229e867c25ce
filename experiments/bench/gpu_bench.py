"""One-command accelerator benchmark (called by gpu_bench.sh): particle-steps/s of

* the N = 250 micro-sorter step (exits, re-insertion; batched_step over B copies),
* a granular bed (scenes.bed) at N = 2000 and N = 20 000,

after the check that the fused pair and wall kernels of the backend (on a GPU the CUDA
ones, pairs.cu and walls.cu) agree with the XLA passes on the sorter
(jaxdem.engine.pairs.fused_agreement, jaxdem.engine.wall_pass.fused_agreement), at
batch sizes 1, 8, 64 (B copies stacked on a leading axis, jaxdem.engine.step.batched_step
under jit + lax.scan, as throughput.py), float32 and float64, each on both paths
(``--kernels``: ``contact.kernel = "xla"`` and ``"fused"``; on a GPU the fused path runs
the pair and wall passes as the CUDA kernels and the list rebuild as the XLA pass).
Then, as the budget allows, the sweep's 1 024 copies of the sorter and a bed of 10^6
grains (float32).  Steady state (the first
call compiles and is reported apart), best of --repeats, block_until_ready.  A time
budget (--budget, seconds) stops starting new cases once spent; the JSON is rewritten
after every case, so a killed run keeps what it measured.  Neighbour overflow is
checked after the timed runs and reported (an overflowed case is flagged, not rerun).

On a machine without an accelerator (jax.default_backend() == "cpu") it runs tiny
sizes (the CPU fallback: --cpu-sizes) so the path can be tested anywhere.

    python experiments/bench/gpu_bench.py                       # GPU sizes
    python experiments/bench/gpu_bench.py --cpu-sizes --budget 120
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import harness  # noqa: E402
import scenes  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dtypes", nargs="*", default=["float32", "float64"])
    ap.add_argument("--bed-n", type=int, nargs="*", default=None)
    ap.add_argument("--batches", type=int, nargs="*", default=None)
    ap.add_argument("--target", type=float, default=None, help="particle-steps per timed call")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--kernels", nargs="*", default=["fused", "xla"], help="the paths each case runs")
    ap.add_argument("--budget", type=float, default=420.0, help="seconds; no new case starts after this")
    ap.add_argument("--cpu-sizes", action="store_true", help="tiny sizes (forced on a CPU backend)")
    ap.add_argument("--out", default=str(HERE / "out" / "gpu_bench.json"))
    a = ap.parse_args()
    t_start = time.time()
    harness.setup()
    import jax
    import jax.numpy as jnp
    from jax import lax

    from jaxdem.engine import step as stp

    cpu = jax.default_backend() == "cpu" or a.cpu_sizes
    bed_n = a.bed_n or ([300] if cpu else [2000, 20000])
    batches = a.batches or ([1, 2] if cpu else [1, 8, 64])
    target = a.target or (2e4 if cpu else 5e7)
    try:
        import jax_md  # noqa: F401

        have_md = True
    except Exception as e:  # noqa: BLE001
        have_md = False
        print(f"jax_md not importable ({type(e).__name__}: {e}); the cell list is unavailable, only the "
              "all-pairs sorter runs (see gpu_bench.sh for the wheels)", flush=True)
    res = { "cpu_fallback": cpu, "args": vars(a), "have_jax_md": have_md, "cases": [], "skipped": []}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def save():
        res["wall_s_total"] = time.time() - t_start
        harness.write_json(out, res)

    # first: the fused pair and wall kernels of this backend (CUDA's on a GPU) against the XLA passes
    from jaxdem.engine import pairs, wall_pass

    for part, check in (("pair_kernel", pairs.fused_agreement), ("wall_kernel", wall_pass.fused_agreement)):
        res[part] = []
        for dtype in a.dtypes:
            try:
                spec, p, st = scenes.sorter(250, dtype=dtype, neighbor="cell" if have_md else "all_pairs",
                                            log=lambda *x: None)
                r = check(spec, p, st)
                print(f"{part} {dtype} on {r['backend']}: force rel diff {r['force_rel_diff']:.2g}, torque "
                      f"{r['torque_rel_diff']:.2g}, worst overlap {r['worst_overlap_rel_diff']:.2g}; "
                      f"{1e6 * r['fused_s']:.0f} us against the XLA pass's {1e6 * r['xla_s']:.0f} us", flush=True)
            except Exception as e:  # noqa: BLE001  (no nvcc and no JAXDEM_CUDA_KERNELS, a driver error ...)
                r = {"dtype": dtype, "failed": f"{type(e).__name__}: {str(e)[:600]}"}
                print(f"FAILED {part} {dtype}: {r['failed']}", flush=True)
            res[part].append(r)
            save()

    # order: most wanted first (the budget may cut the tail)
    cases = []
    for dtype in a.dtypes:
        cases += [("sorter", 250, B, dtype, k) for B in batches for k in a.kernels]
        cases += [("bed", n, B, dtype, k) for n in bed_n for B in batches for k in a.kernels]
    if not cpu:  # the largest cases, last
        cases += [("sorter", 250, 1024, "float32", k) for k in a.kernels]
        cases += [("bed", 10**6, 1, "float32", k) for k in a.kernels]
    for scene, N, B, dtype, kernel in cases:
        if time.time() - t_start > a.budget:
            res["skipped"].append(dict(scene=scene, N=N, batch=B, dtype=dtype, kernel=kernel, why="time budget"))
            print(f"skip {scene} N={N} B={B} {dtype} {kernel}: time budget", flush=True)
            continue
        try:
            t0 = time.perf_counter()
            if scene == "sorter":
                spec, p, st = scenes.sorter(250, dtype=dtype, neighbor="cell" if have_md else "all_pairs",
                                            log=lambda *x: None)
            else:
                if not have_md:
                    res["skipped"].append(dict(scene=scene, N=N, batch=B, dtype=dtype, why="no jax_md"))
                    continue
                spec, p, st = scenes.bed(N, dtype=dtype)
            spec = spec.replace(kernel=kernel)
            build_s = time.perf_counter() - t0
            pb, sb = scenes.stacked(p, B), scenes.stacked(st, B)
            S = int(min(2000, max(20, target / (N * B))))

            @jax.jit
            def run_b(sb, pb, S=S, spec=spec):
                return lax.scan(lambda s, _: (stp.batched_step(spec, pb, s), None), sb, None, length=S)[0]

            t = harness.time_call(lambda sb=sb, pb=pb: jax.block_until_ready(run_b(sb, pb)), a.repeats)
            first, ts, best = t["first_s"], t["times_s"], t["best_s"]
            r = run_b(sb, pb)
            over = bool(jnp.any(r.nbrs.did_buffer_overflow != 0)) if getattr(r, "nbrs", None) is not None else None
            guard = int(jnp.max(r.guard.code))
            rec = dict(scene=scene, N=N, batch=B, dtype=dtype, kernel=kernel, steps=S, neighbor=spec.resolved_neighbor,
                       build_s=build_s, compile_plus_first_s=first, steady_s=best, all_s=ts,
                       particle_steps_per_s=N * B * S / best, us_per_step=1e6 * best / S, neighbor_overflow=over,
                       guard=guard)
            res["cases"].append(rec)
            print(f"{scene:6s} N={N:7d} B={B:4d} {dtype} {kernel:5s}: {rec['particle_steps_per_s']:.3g} p-steps/s "
                  f"({rec['us_per_step']:.0f} us/step, {S} steps; compile+first {first:.1f} s)"
                  + ("  NEIGHBOUR OVERFLOW" if over else "") + (f"  guard={guard}" if guard else ""), flush=True)
            del r, sb, pb
        except Exception as e:  # noqa: BLE001  (e.g. out of memory at N = 20000, B = 64)
            res["skipped"].append(dict(scene=scene, N=N, batch=B, dtype=dtype, kernel=kernel,
                                       why=f"{type(e).__name__}: {str(e)[:300]}"))
            print(f"FAILED {scene} N={N} B={B} {dtype} {kernel}: {type(e).__name__}: {str(e)[:300]}", flush=True)
        save()
    save()
    print(f"wrote {out} ({time.time() - t_start:.0f} s)")


if __name__ == "__main__":
    main()

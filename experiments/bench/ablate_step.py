"""Where the step's time goes: the micro-sorter step with stages removed, in one process.

    python experiments/bench/ablate_step.py [--steps 4000] [--repeats 3] [--batch 10]

Variants (interleaved, best of ``--repeats``, compile excluded, block_until_ready):
the full step; the full step with the pair pass, or the wall pass, replaced by zeros
(so ``full - no_pairs`` is what the pair pass costs in place); without the exits stage;
without the neighbour-rebuild check and its cond; the pair pass alone and the wall pass
alone.  With ``--batch B`` the same for a batch of B copies (frequencies 1..10 Hz)
through batched_step's stages.  The stripped variants are not physics: timing only.

Caution: with no rebuild in the loop the half list is loop-invariant, and XLA hoists the
per-slot work that depends only on the list out of the loop, so ``no_rebuild_check``
and ``pair_pass_only`` (whose list is invariant too) understate what the pair pass
costs inside the real step; ``full - no_pairs`` does not have that bias.  Writes
out/ablate_step_b<B>.json.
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
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch", type=int, default=0)
    ap.add_argument("--out", default=str(Path(__file__).parent / "out"))
    a = ap.parse_args()
    scenes.enable_x64()
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax import lax

    from jaxdem.engine import exits as ex
    from jaxdem.engine import pairs as prs
    from jaxdem.engine import step as stp
    from jaxdem.engine.pairs import pair_pass
    from jaxdem.engine.wall_pass import wall_pass
    from jaxdem.engine import wall_pass as wps
    from jaxdem.studies import sweep
    from jaxdem.engine.state import replace

    spec, params, st = scenes.sorter(250, log=lambda *x: None)
    n = a.steps

    zero_report = lambda: (jnp.zeros((), st.pos.dtype), jnp.zeros((), jnp.int32))
    no_pairs = lambda spec, params, st, pos, vel, omega, pairs, hist: (
        jnp.zeros_like(pos), jnp.zeros_like(pos), hist, zero_report())
    no_walls = lambda spec, params, st, pos, vel, omega, t, whist: (
        jnp.zeros_like(pos), jnp.zeros_like(pos), whist, st.wall_force, zero_report())

    def single(rebuild, exits, drop=None):
        def body(s, _):
            saved = pair_pass, wall_pass  # the names step.forces calls
            if drop == "pairs":  # swapped in at trace time only
                pair_pass = no_pairs
            if drop == "walls":
                wall_pass = no_walls
            try:
                s = stp.predict(spec, params, s)
                if rebuild:
                    s = stp.maybe_rebuild(spec, s, stp.needs_rebuild(spec, s), params=params)
                s = stp.correct(spec, params, s)
                if exits:
                    s = ex.exits_stage(spec, params, s)
            finally:
                pair_pass, wall_pass = saved
            return s, None
        return body

    def pairs_only(s, _):
        F, T, _, rel = prs.pair_pass(spec, params, s, s.pos.T, s.vel.T, s.omega.T, s.pairs, None)
        return replace(s, pos=s.pos + 1e-12 * (F.T + rel[0]), omega=s.omega + 1e-12 * T.T), None

    def walls_only(s, _):
        F, T, *_ = wps.wall_pass(spec, params, s, s.pos.T, s.vel.T, s.omega.T, s.t, None)
        return replace(s, pos=s.pos + 1e-12 * F.T, omega=s.omega + 1e-12 * T.T), None

    B = a.batch
    if B:
        ps = [params.replace(drive=params.drive.replace(nu=jnp.asarray(0.018 * f))) for f in np.linspace(1, 10, B)]
        pb = sweep.stack_trees(ps)
        st = sweep.prepare_batch(spec, pb, sweep.stack_trees([st] * B), scenes.EXTRA)

        def batched(rebuild, exits):
            def body(s, _):
                s = jax.vmap(stp.predict, in_axes=(None, 0, 0))(spec, pb, s)
                if rebuild:
                    need = jnp.any(jax.vmap(stp.needs_rebuild, in_axes=(None, 0))(spec, s))
                    s = stp.maybe_rebuild(spec, s, need, batched=True, params=pb)
                v, w = jax.vmap(stp.predicted_velocities, in_axes=(None, 0, 0))(spec, pb, s)
                po = prs.batched_pair_pass(spec, pb, s, s.pos, v, w)
                s = jax.vmap(stp.correct, in_axes=(None, 0, 0, 0))(spec, pb, s, po)
                if exits:
                    s = ex.batched_exits_stage(spec, pb, s)
                return s, None
            return body

        bodies = {"full": batched(1, 1), "no_rebuild_check": batched(0, 1), "no_exits": batched(1, 0),
                  "neither": batched(0, 0)}
    else:
        bodies = {"full": single(1, 1), "no_pairs": single(1, 1, "pairs"), "no_walls": single(1, 1, "walls"),
                  "no_exits": single(1, 0), "no_rebuild_check": single(0, 1), "pair_pass_only": pairs_only,
                  "wall_pass_only": walls_only}
    fns = {k: jax.jit(lambda s, b=b: lax.scan(b, s, None, length=n)[0]) for k, b in bodies.items()}
    for f in fns.values():
        jax.block_until_ready(f(st).pos)
    ts = {k: [] for k in fns}
    for _ in range(a.repeats):
        for k, f in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(st).pos)
            ts[k].append(time.perf_counter() - t0)
    work = 250 * max(B, 1) * n
    rec = dict(scenes.device_info(), N=250, batch=max(B, 1), steps=n, dtype=spec.dtype,
               us_per_step={k: 1e6 * min(v) / n for k, v in ts.items()},
               particle_steps_per_s={k: work / min(v) for k, v in ts.items()}, all_s=ts)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"ablate_step_b{max(B, 1)}.json").write_text(json.dumps(rec, indent=2))
    for k in fns:
        print(f"{k:18s} {rec['us_per_step'][k]:8.1f} us/step  {rec['particle_steps_per_s'][k]:.3g} p-steps/s")


if __name__ == "__main__":
    main()

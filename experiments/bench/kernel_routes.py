"""The two routes to a fused pair pass, side by side on one core: the C++ XLA FFI kernel
jaxdem ships (``contact.kernel = "fused"``, jaxdem/engine/kernels/pairs.cc) and an NVIDIA
Warp kernel of the same physics called through ``warp.jax_kernel``, against the XLA pass.

The physics is the micro-sorter's: Hertz, dashpot, viscous Coulomb friction, onset
"touch", the clamp, one material.  The Warp kernel runs one thread per half-list slot
and scatters with atomic adds (Warp's CPU backend runs the threads of a launch in turn).
Each route runs ``--passes`` pair passes in a jitted ``lax.scan`` (the forces fed back
into the velocities by 1e-12, so that no pass is dropped), timed round-robin; the forces
are compared with the XLA pass's.  Scenes: the micro-sorter (N = 250) and the bed of
20 000 grains (scenes.bed).  Needs ``pip install warp-lang`` (without it only the XLA
pass and the C++ kernel run).  Writes experiments/bench/kernel_routes.json.

    taskset -c 1 python experiments/bench/kernel_routes.py [--passes 2000] [--repeats 5]
"""

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import harness  # noqa: E402

HERE = Path(__file__).parent


def warp_pass():
    """f(pos, vel, omega (N, 3), active, i, j (C,), Ri, Rj, sigma, sqrt_R_eff, m_eff (C,),
    consts (5,): K4_3, gamma_n, gamma_t, mu, dt) -> (force, torque) (N, 3), by Warp."""
    import jax.numpy as jnp
    import warp as wp

    wp.config.quiet = True
    wp.init()

    @wp.kernel
    def pair(pos: wp.array(dtype=wp.vec3d), vel: wp.array(dtype=wp.vec3d), om: wp.array(dtype=wp.vec3d),  # type: ignore
             act: wp.array(dtype=wp.int32), I: wp.array(dtype=wp.int32), J: wp.array(dtype=wp.int32),  # type: ignore
             Ri: wp.array(dtype=wp.float64), Rj: wp.array(dtype=wp.float64), sg: wp.array(dtype=wp.float64),  # type: ignore
             sR: wp.array(dtype=wp.float64), me: wp.array(dtype=wp.float64), k: wp.array(dtype=wp.float64),  # type: ignore
             F: wp.array(dtype=wp.vec3d), T: wp.array(dtype=wp.vec3d)):  # type: ignore
        c = wp.tid()
        i = I[c]
        j = J[c]
        d = pos[i] - pos[j]
        r2 = wp.dot(d, d)
        sigma = sg[c]
        dt = k[4]
        reach = sigma + wp.float64(10.0) * dt
        if act[i] == 0 or act[j] == 0 or r2 <= wp.float64(0.0) or r2 >= reach * reach * wp.float64(1.000000000001):
            return
        r = wp.sqrt(r2)
        n = d / r
        u = vel[i] - vel[j]
        vn = wp.dot(u, n)
        xi = sigma - r
        if xi <= wp.float64(-10.0) * dt:
            return
        xp = wp.max(xi, wp.float64(0.0))
        fel = sR[c] * k[0] * xp * wp.sqrt(xp)
        fd = -k[1] * me[c] * vn
        a = wp.abs(vn) * dt
        w = wp.float64(1.0)
        if xi < wp.float64(0.5) * a:
            w = wp.clamp(xi / wp.max(a, wp.float64(1e-30)) + wp.float64(0.5), wp.float64(0.0), wp.float64(1.0))
        fn = wp.max(fel + w * fd, wp.float64(0.0))
        ri = Ri[c]
        rj = Rj[c]
        wavg = (ri * om[i] + rj * om[j]) / sigma
        t = u - vn * n - wp.cross(wavg, d)
        cap = fn * k[3]
        g_t = w * k[2]
        sq = wp.dot(t, t)
        coef = g_t
        if cap * cap < g_t * g_t * sq:
            coef = cap / wp.sqrt(sq)
        ft = -coef * t
        f = fn * n + ft
        q = wp.cross(d, ft) / sigma
        wp.atomic_add(F, i, f)
        wp.atomic_sub(F, j, f)
        wp.atomic_sub(T, i, ri * q)
        wp.atomic_sub(T, j, rj * q)

    call = wp.jax_kernel(pair, num_outputs=2, in_out_argnames=["F", "T"])

    def f(pos, vel, om, act, i, j, Ri, Rj, sg, sR, me, consts):
        # two distinct zero buffers (identical constants would be merged into one aliased buffer)
        F, T = call(pos, vel, om, act.astype(jnp.int32), i.astype(jnp.int32), j.astype(jnp.int32), Ri, Rj, sg, sR, me,
                    consts, pos * 0.0, om * 0.0, launch_dims=(i.shape[0],))  # one thread per slot
        return F, T

    return f


def measure(name, spec, params, st, passes, repeats, with_warp):
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax import lax

    from jaxdem.engine import pairs as pp
    from jaxdem.engine.kernels import laws

    pl = st.pairs
    ps = pl.static

    def xla_or_fused(kernel):
        sp = spec.replace(kernel=kernel)
        return lambda s: pp.pair_pass(sp, params, s, s.pos.T, s.vel.T, s.omega.T, pl, None)[0].T

    routes = {"xla": xla_or_fused("xla"), "cpp_ffi": xla_or_fused("fused")}
    if with_warp:
        wf = warp_pass()
        tab = laws.table(spec, params, 1, False)[0, 0, 0]
        consts = jnp.stack([tab[0], tab[2], tab[3], tab[4], jnp.asarray(params.dt, tab.dtype)])
        routes["warp"] = lambda s: wf(s.pos, s.vel, s.omega, s.active, ps.i, ps.j, ps.Ri, ps.Rj, ps.sigma, ps.sqrt_R_eff,
                                      ps.m_eff, consts)[0]
    forces = {k: np.asarray(jax.jit(f)(st)) for k, f in routes.items()}
    scale = float(np.max(np.abs(forces["xla"])))
    diff = {k: float(np.max(np.abs(v - forces["xla"]))) / scale for k, v in forces.items()}

    def loop(f):
        return jax.jit(lambda s: lax.scan(lambda q, _: (q.replace(vel=q.vel + 1e-12 * f(q)), None), s, None,
                                          length=passes)[0])

    runs = {k: loop(f) for k, f in routes.items()}
    t0 = time.perf_counter()
    t = harness.interleave({k: (lambda f=f: jax.block_until_ready(f(st).vel)) for k, f in runs.items()}, repeats)
    live = int(np.sum(np.asarray(pl.i) < spec.n))
    out = {"N": spec.n, "slots": int(pl.i.shape[0]), "pairs": live, "passes": passes,
           "force_difference_relative": diff, "seconds": time.perf_counter() - t0}
    for k, v in t.items():
        us = 1e6 * v["best_s"] / passes
        out[k] = {"us_per_pass_best": us, "ns_per_pair": 1e3 * us / live, "first_call_s": v.get("first_s")}
    print(name + ": " + ", ".join(f"{k} {out[k]['us_per_pass_best']:.1f} us ({out[k]['ns_per_pair']:.1f} ns/pair)"
                                  for k in routes) + "; forces vs XLA " + ", ".join(f"{k} {d:.1e}" for k, d in diff.items()),
          flush=True)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--passes", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    harness.setup()
    import scenes

    try:
        import warp  # noqa: F401
        with_warp = True
    except ImportError:
        with_warp = False
        print("warp-lang is not installed: the XLA pass and the C++ kernel only")
    res = {}
    spec, p, st = scenes.sorter(250, frequency_hz=10.0, dt=8e-4, log=lambda *x: None)
    res["sorter_250"] = measure("sorter N=250", spec, p, st, a.passes, a.repeats, with_warp)
    spec, p, st = scenes.bed(20000)
    res["bed_20000"] = measure("bed N=20000", spec, p, st, max(a.passes // 50, 10), a.repeats, with_warp)
    extra = {"warp": __import__("warp").__version__} if with_warp else {}
    harness.write_json(HERE / "out" / "kernel_routes.json", {"scenes": res, "repeats": a.repeats},
                       copy_to=HERE / "kernel_routes.json", **extra)


if __name__ == "__main__":
    main()

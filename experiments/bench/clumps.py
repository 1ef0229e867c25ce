"""The cost of rigid clumps: a bed of B aspect-2 clumps (3 spheres each) against a bed of
3B free spheres of the same radius, per component-sphere-step.

    python experiments/bench/clumps.py [--bodies 100 400] [--steps 2000] [--repeats 3]

Both beds: a closed box of six planes, Hertz + dashpot + viscous friction, the cell list,
gravity, four layers; the same sphere radius (the clump template's, for an aspect-2 grain
of the unit grain's volume), the clumps one per lattice cell along x, the spheres on a
lattice 2.4 radii apart.  Each timed call is ``--steps`` steps in one jitted ``lax.scan``
from a prepared state (no neighbour-list overflow in the window); the two are warmed up,
then timed round-robin (``harness.interleave``), and the median is kept.  Writes
experiments/bench/clumps.json and out/clumps.png.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

import harness  # noqa: E402

HERE = Path(__file__).parent


def beds(B, seed=0):
    """(spec, params, state) of B clumps and of 3B spheres, each prepared."""
    harness.setup()
    import jaxdem as jd
    from jaxdem.engine import clump_step
    from jaxdem.engine import step as stp
    from jaxdem.engine import walls as wl
    from jaxdem.scene.clumps import line_template

    t = line_template(2.0, n=3)
    r = t.radii[0]
    span = max(o[0] for o in t.offsets) - min(o[0] for o in t.offsets) + 2 * r
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(B / 3)))
    a = 1.1 * span  # one clump per lattice cell, lying along x
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side), np.arange(4), indexing="ij"), -1).reshape(-1, 3)[:B]
    com = g * np.array([a, 2.4 * r, 2.4 * r]) + np.array([span, 2 * r, 2 * r])
    hi = (a * side + span, 2.4 * r * side + 2 * r, 2.4 * r * 4 + 4.0)
    walls = wl.box_walls((0, 0, 0), hi)
    kw = dict(normal="hertz", damping="dashpot", tangential="viscous", neighbor="cell", domain_lo=(0, 0, 0),
              domain_hi=hi, walls=tuple(w[0] for w in walls), max_radius=r, skin=0.2)
    pk = dict(dt=1e-4, hertz_k=1e5, gamma_n=15.0, gamma_t=7.5, mu=0.5, walls=tuple(w[1] for w in walls))
    cs = jd.SceneSpec(n=3 * B, n_bodies=B, **kw)
    cp = jd.make_params(cs, **pk)
    vel = rng.normal(0, 0.3, (B, 3))
    st_c = clump_step.make_clump_state(cs, [t], [0] * B, com, vel=vel, density=6.0 / np.pi)
    # the spheres on their own lattice, 2.4 r apart, 4 layers, in a box of the same height
    n_s = 3 * B
    side_s = int(np.ceil(np.sqrt(n_s / 4)))
    gs = np.stack(np.meshgrid(np.arange(side_s), np.arange(side_s), np.arange(4), indexing="ij"), -1).reshape(-1, 3)
    pos_s = gs[:n_s] * 2.4 * r + 2 * r
    hi_s = (2.4 * r * side_s + 2 * r, 2.4 * r * side_s + 2 * r, hi[2])
    walls_s = wl.box_walls((0, 0, 0), hi_s)
    ss = jd.SceneSpec(n=n_s, **dict(kw, domain_hi=hi_s, walls=tuple(w[0] for w in walls_s)))
    sp = jd.make_params(ss, **dict(pk, walls=tuple(w[1] for w in walls_s)))
    st_s = jd.make_state(ss, pos=pos_s, vel=rng.normal(0, 0.3, (n_s, 3)), radius=r, mass=float(st_c.bodies.mass[0]) / 3)
    return (cs, cp, stp.prepare(cs, cp, st_c, extra_capacity=64)), (ss, sp, stp.prepare(ss, sp, st_s, extra_capacity=64))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bodies", type=int, nargs="*", default=[100, 400])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(HERE / "out"))
    a = ap.parse_args()
    harness.setup()
    import jax
    from jax import lax

    from jaxdem.engine import step as stp

    recs = []
    for B in a.bodies:
        runs = {}
        for name, (spec, p, st) in zip(("clumps", "spheres"), beds(B)):
            go = jax.jit(lambda s, spec=spec, p=p: lax.scan(lambda q, _: (stp.step(spec, p, q), None), s, None,
                                                            length=a.steps)[0])
            runs[name] = (go, st, spec)
        t = harness.interleave({k: (lambda g=g, s=s: jax.block_until_ready(g(s).pos)) for k, (g, s, _) in runs.items()},
                               a.repeats)
        for g, s, _ in runs.values():
            out = g(s)
            assert not bool(out.pairs.overflow), "the neighbour list overflowed in the timed window: raise extra_capacity"
        rec = {"bodies": B, "n_spheres": 3 * B, "steps": a.steps}
        for k in runs:
            rec[k] = {**t[k], **harness.rate(3 * B, a.steps, t[k]["median_s"])}
        rec["cost_ratio"] = t["clumps"]["median_s"] / t["spheres"]["median_s"]
        print(f"B = {B}: clumps {rec['clumps']['us_per_step']:.0f} us/step, spheres {rec['spheres']['us_per_step']:.0f}"
              f" us/step: {rec['cost_ratio']:.2f}x per component-sphere-step", flush=True)
        recs.append(rec)
    path = harness.write_json(HERE / "clumps.json", {"runs": recs, "command": " ".join(["python", *sys.argv])})
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    x = np.arange(len(recs))
    ax.bar(x - 0.2, [r["clumps"]["us_per_step"] / r["n_spheres"] for r in recs], 0.4, label="clumps (3 spheres each)")
    ax.bar(x + 0.2, [r["spheres"]["us_per_step"] / r["n_spheres"] for r in recs], 0.4, label="free spheres")
    ax.set_xticks(x, [f"{r['n_spheres']} spheres" for r in recs])
    ax.set_ylabel("us per sphere-step")
    ax.legend()
    fig.tight_layout()
    Path(a.out).mkdir(parents=True, exist_ok=True)
    fig.savefig(Path(a.out) / "clumps.png", dpi=120)
    print(path)


if __name__ == "__main__":
    main()

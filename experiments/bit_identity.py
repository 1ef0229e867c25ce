"""Bit-identity check of an engine restructure: run the same scenes with two trees, in
separate processes, and compare the final states bit for bit (np.array_equal).

    PYTHONPATH=/path/to/old python experiments/bit_identity.py run  old.npz
    PYTHONPATH=/path/to/new python experiments/bit_identity.py run  new.npz
    python experiments/bit_identity.py compare old.npz new.npz

Scenes (public API only, so that an older tree runs them too):

* ``sorter``: the thesis baseline micro-sorter (configs/baseline.toml), poured, then
  ``run.simulate`` with exits, driven frame, viscous friction, wall lists;
* ``box``: a closed box bed with Cundall-Strack history friction (cell list, wall lists,
  history remap at rebuilds);
* ``twomat``: two materials (pair matrices for mu, e, gamma_t; Tsuji damping), all pairs;
* ``batch``: two copies of the box bed with different mu through ``step.batched_step``
  (one neighbour decision, the flattened pair pass).
"""

from __future__ import annotations

import sys
import tomllib

import numpy as np

FIELDS = ("pos", "vel", "omega", "force", "torque", "active", "t", "step")


def _grab(st, prefix, out):
    for f in FIELDS:
        out[f"{prefix}.{f}"] = np.asarray(getattr(st, f))
    if st.flow is not None:
        out[f"{prefix}.flow"] = np.asarray([st.flow.up, st.flow.down, st.flow.inserted])
    if st.history is not None:
        out[f"{prefix}.history"] = np.asarray(st.history)
    out[f"{prefix}.guard"] = np.asarray(st.guard.code)


def _sorter(out, n_steps):
    import jaxdem
    from jaxdem.engine import run
    from jaxdem.scene.build import build
    from jaxdem.scene.channel import resolve
    from jaxdem.scene.pour import pour

    cfg = resolve(tomllib.load(open("configs/baseline.toml", "rb")))
    spec, params, ch, N, nu = build(cfg)
    g = pour(cfg, spec, params, ch, N, log=lambda *a: None)
    pos, vel, om = g["pos"], g["vel"], g["omega"]
    out["sorter.pour_pos"] = np.asarray(pos)
    st = jaxdem.make_state(spec, pos=pos, vel=vel, omega=om, seed=int(cfg["scene"]["seed"]))
    st, rec = run.simulate(spec, params, st, n_steps, record_every=500, observables=("flow", "energy"))
    _grab(st, "sorter", out)
    out["sorter.rec_flow"] = rec["flow"]
    out["sorter.rec_energy"] = rec["energy"]


LO, HI = (0.0, 0.0, 0.0), (9.0, 9.0, 9.0)


def _bed(n_side=6, layers=4, spacing=0.995, seed=0):
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(n_side), np.arange(n_side), np.arange(layers), indexing="ij"), -1)
    pos = g.reshape(-1, 3) * spacing + 0.8 + rng.normal(0, 0.01, (g.size // 3, 3))
    return pos, rng.normal(0, 0.3, pos.shape), rng.normal(0, 1.0, pos.shape)


def _box(mu=0.5):
    import jaxdem as jd
    from jaxdem.engine import walls as wl

    pos, vel, om = _bed()
    walls = wl.box_walls(LO, HI)
    spec = jd.SceneSpec(n=len(pos), normal="hertz", damping="dashpot", tangential="history", neighbor="cell",
                        domain_lo=LO, domain_hi=HI, walls=tuple(w[0] for w in walls), max_overlap=0.2)
    p = jd.make_params(spec, dt=2e-4, hertz_k=1e5, gamma_n=15.0, gamma_t=7.5, mu=mu, k_t=2e4,
                       walls=tuple(w[1] for w in walls))
    return spec, p, jd.make_state(spec, pos=pos, vel=vel, omega=om)


def _box_run(out, n_steps):
    from jaxdem.engine import run

    spec, p, st = _box()
    st, rec = run.simulate(spec, p, st, n_steps, record_every=500, observables=("energies", "wall_force"),
                           check_dt_first=False)
    _grab(st, "box", out)
    for k, v in rec["energies"].items():
        out[f"box.rec_energy_{k}"] = v
    out["box.rec_wall_force"] = rec["wall_force"]


def _twomat(out, n_steps):
    import jaxdem as jd
    from jaxdem.engine import run
    from jaxdem.engine import walls as wl

    pos, vel, om = _bed(n_side=4, layers=3, seed=1)
    walls = wl.box_walls(LO, HI)
    spec = jd.SceneSpec(n=len(pos), normal="hertz", damping="tsuji", tangential="viscous", neighbor="all_pairs",
                        walls=tuple(w[0] for w in walls), n_materials=2, max_overlap=0.2)
    mat = np.arange(len(pos)) % 2
    p = jd.make_params(spec, dt=2e-4, Y=[3e5, 1e5], poisson=[0.3, 0.25], e=[[0.9, 0.7], [0.7, 0.5]],
                       gamma_t=[[5.0, 7.5], [7.5, 10.0]], mu=[[0.3, 0.5], [0.5, 0.8]],
                       walls=tuple(w[1] for w in walls))
    st = jd.make_state(spec, pos=pos, vel=vel, omega=om, material=mat, radius=np.where(mat, 0.45, 0.5))
    st, _ = run.simulate(spec, p, st, n_steps, check_dt_first=False)
    _grab(st, "twomat", out)


def _batch(out, n_steps):
    import jax
    import jax.numpy as jnp

    from jaxdem.engine import step as stp

    copies = []
    for mu in (0.2, 0.6):
        spec, p, st = _box(mu)
        copies.append((p, stp.prepare(spec, p, st)))
    stack = lambda *xs: jnp.stack(xs)  # noqa: E731
    p_b = jax.tree_util.tree_map(stack, *(c[0] for c in copies))
    st_b = jax.tree_util.tree_map(stack, *(c[1] for c in copies))

    @jax.jit
    def go(p_b, st_b):
        return jax.lax.scan(lambda s, _: (stp.batched_step(spec, p_b, s), None), st_b, None, length=n_steps)[0]

    st_b = go(p_b, st_b)
    ovf = bool(jnp.any(st_b.nbrs.did_buffer_overflow != 0)) or bool(jnp.any(st_b.pairs.overflow))
    assert not ovf, "batch: list overflow, shorten the run"
    _grab(st_b, "batch", out)


def main():
    if sys.argv[1] == "run":
        out = {}
        _sorter(out, 20000)
        _box_run(out, 4000)
        _twomat(out, 4000)
        _batch(out, 2000)
        import jaxdem
        print("jaxdem from", jaxdem.__file__)
        np.savez(sys.argv[2], **out)
        print(f"wrote {len(out)} arrays to {sys.argv[2]}")
        return
    a, b = np.load(sys.argv[2]), np.load(sys.argv[3])
    bad = 0
    if set(a.files) != set(b.files):
        print("different keys:", sorted(set(a.files) ^ set(b.files)))
        bad += 1
    for k in sorted(set(a.files) & set(b.files)):
        same = np.array_equal(a[k], b[k])
        bad += not same
        extra = "" if same else f"  max |diff| = {np.max(np.abs(a[k].astype(float) - b[k].astype(float))):.3e}"
        print(f"{'same' if same else 'DIFF'}  {k}  {a[k].shape}{extra}")
    print(f"flow (up, down, inserted) of the sorter: {a['sorter.flow'].tolist()}")
    print("BIT-IDENTICAL" if not bad else f"{bad} arrays differ")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    __import__("jaxdem").setup_jax()  # float64 and jaxdem's XLA:CPU flag, before the first jax computation
    main()

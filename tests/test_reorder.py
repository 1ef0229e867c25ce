"""Locality (``spec.reorder``, jaxdem.engine.reorder): the grains in cell order through each
chunk.  The run is the same run (to round-off: the sums run in another order), and
everything the host sees keeps the grains' own order."""

import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import reorder as ro
from jaxdem.engine import run
from jaxdem.engine import step as stp
from jaxdem.scene import geometry as geo
from jaxdem.scene.build import build
from jaxdem.scene.channel import resolve
from jaxdem.studies import sweep
from jaxdem.studies.sweep.batch import stack_trees


def _scene(hz=8.0, N=60, seed=0, tangential=None, **scene):
    """The micro-sorter's grains in two lattice layers (the nearest sites to one point),
    the upper one falling onto the lower, stored in a random order (so cell order is far
    from the order they came in)."""
    cfg = {"channel": {"N": N, "frequency_hz": hz}, "scene": {"seed": seed, **scene}}
    if tangential:
        cfg["contact"] = {"tangential": tangential}
    spec, params, ch = build(resolve(cfg))[:3]
    sites = geo.pour_lattice(ch, 400, z0=0.6, seed=seed)
    pos = []
    for z in np.unique(np.round(sites[:, 2], 6))[:2]:
        layer = sites[np.isclose(sites[:, 2], z)]
        near = np.argsort(np.linalg.norm(layer[:, :2] - np.array([4.0, 0.0]), axis=1))
        pos.append(layer[near[:N // 2]])
    pos = np.concatenate(pos)[np.random.default_rng(1).permutation(N)]
    return spec, params, jd.make_state(spec, pos=pos, seed=seed)


def _run(spec, params, st, n=1000, every=250, obs=("t", "flow", "pos", "vel")):
    return run.simulate(spec, params, st, n, record_every=every, chunk_steps=500, observables=obs,
                        check_dt_first=False, extra_capacity=4)


def test_cell_order_sorts_the_grains_by_cell_and_back_undoes_it():
    spec, params, st = _scene(reorder=True)
    st = stp.prepare(spec, params, st, extra_capacity=4)
    moved, perm = ro.to_cell_order(spec, params, st)
    perm = np.asarray(perm)
    assert sorted(perm.tolist()) == list(range(spec.n)) and not np.array_equal(perm, np.arange(spec.n))
    # neighbours in memory are neighbours in space: along the new order, consecutive grains
    # lie far closer than along the old one
    step = lambda p: np.median(np.linalg.norm(np.diff(p, axis=0), axis=1))  # noqa: E731
    assert step(np.asarray(moved.pos)) < 0.5 * step(np.asarray(st.pos))
    np.testing.assert_array_equal(np.asarray(moved.pos), np.asarray(st.pos)[perm])
    # the half list holds the same pairs under the new names
    def names(s, p):
        return {tuple(sorted((int(p[i]), int(p[j])))) for i, j in zip(np.asarray(s.pairs.i), np.asarray(s.pairs.j))
                if i < spec.n}
    assert names(moved, perm) == names(st, np.arange(spec.n))
    again = ro.back(spec, params, moved, perm)
    for k in ("pos", "vel", "radius", "mass", "material", "active", "force"):
        np.testing.assert_array_equal(np.asarray(getattr(again, k)), np.asarray(getattr(st, k)))


@pytest.mark.parametrize("tangential", ["viscous", pytest.param("history", marks=pytest.mark.slow)])
def test_a_run_in_cell_order_is_the_same_run(tangential):
    """With and without the reorder, 1 000 steps over 2 chunks: positions and velocities to
    round-off, the records of pos and vel in the grains' own order, the same exits.  With
    the history law the springs follow their pairs (a wrong sign on a swapped pair, or a
    spring left at its old slot, moves the grains far more than the tolerance)."""
    spec, params, st = _scene(tangential=tangential)
    a, ra = _run(spec, params, st)
    b, rb = _run(spec.replace(reorder=True), params, st)
    np.testing.assert_allclose(np.asarray(b.pos), np.asarray(a.pos), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(b.vel), np.asarray(a.vel), rtol=0, atol=1e-8)
    np.testing.assert_allclose(rb["pos"], ra["pos"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(rb["vel"], ra["vel"], rtol=0, atol=1e-8)
    np.testing.assert_array_equal(rb["flow"], ra["flow"])
    if tangential == "history":
        live = np.linalg.norm(np.asarray(a.history), axis=1) > 0
        assert live.sum() > 20  # springs in use: the test exercises their remapping
        def names(s):
            return {(int(i), int(j)): h for i, j, h in zip(np.asarray(s.pairs.i), np.asarray(s.pairs.j),
                                                           np.asarray(s.history)) if i < spec.n}
        ha, hb = names(a), names(b)
        for key, h in ha.items():
            np.testing.assert_allclose(hb.get(key, np.zeros(3)), h, rtol=0, atol=1e-9)


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_springs_follow_their_pairs_when_every_pair_swaps():
    """The reversed order swaps i and j of every pair: with the history law's springs in
    use, the forces and torques of the permuted state are the permuted forces and
    torques, bit for bit (a spring that kept its sign is off by ~4 in the force)."""
    import jax.numpy as jnp

    spec, params, st = _scene(tangential="history")
    a, _ = _run(spec, params, st, obs=("t",))
    assert (np.linalg.norm(np.asarray(a.history), axis=1) > 0).sum() > 20
    perm = jnp.arange(spec.n, dtype=jnp.int32)[::-1]
    b = ro.permute(spec.replace(reorder=True), params, a, perm)
    fa, fb = stp.init_forces(spec, params, a), stp.init_forces(spec, params, b)
    p = np.asarray(perm)
    np.testing.assert_array_equal(np.asarray(fb.force), np.asarray(fa.force)[p])
    np.testing.assert_array_equal(np.asarray(fb.torque), np.asarray(fa.torque)[p])


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_a_batch_in_cell_order_is_the_same_batch():
    """Two copies (8 and 10 Hz), each in its own cell order, as one batch: each equals its
    scene run alone without the reorder (the program of the test above), to round-off."""
    built = [_scene(hz=h) for h in (8.0, 10.0)]
    spec = built[0][0]
    pb, sb = stack_trees([b[1] for b in built]), stack_trees([b[2] for b in built])
    st_b, recs, _ = sweep.run_batch(spec.replace(reorder=True), pb, sb, 1000, 250, 500, extra_capacity=4)
    for k, (_, p, s) in enumerate(built):
        one, r1 = _run(spec, p, s)
        np.testing.assert_allclose(np.asarray(st_b.pos[k]), np.asarray(one.pos), rtol=0, atol=1e-9)
        np.testing.assert_array_equal(np.concatenate([r["flow"] for r in recs])[:, k], r1["flow"])


def test_a_config_turns_the_reorder_on_and_bad_values_name_the_key():
    from jaxdem.scene import ConfigError

    assert _scene(reorder=True)[0].reorder is True
    with pytest.raises(ConfigError, match=r"scene\.reorder"):
        _scene(reorder="yes")
    with pytest.raises(ValueError, match=r"spec\.reorder must be True or False"):
        _scene()[0].replace(reorder=1)


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_a_guard_error_in_cell_order_names_the_grain_by_its_own_index():
    """Two grains started 0.3 diameters into each other: the runtime guard stops the run
    and names one of them by the index the caller gave it, not its index in cell order."""
    from jaxdem.engine.state import replace

    spec, params, st = _scene(reorder=True)
    pos = st.pos.at[5].set(st.pos[7] + np.array([0.7, 0.0, 0.0]))
    with pytest.raises(run.SimulationError, match="overlap") as err:
        _run(spec, params, replace(st, pos=pos), n=250, every=250)
    assert err.value.particle in (5, 7)
    perm = np.asarray(ro.cell_order(spec, stp.prepare(spec, params, replace(st, pos=pos), extra_capacity=4)))
    assert {int(np.argmax(perm == 5)), int(np.argmax(perm == 7))} != {5, 7}  # the two orders differ here

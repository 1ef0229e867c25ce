"""Implementation checks: neighbour list vs all pairs, overflow and rerun, no retracing,
trace-time skipping of unused physics, dtype discipline."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import neighbors as nb
from jaxdem.engine import pairs as prs
from jaxdem.engine import run
from jaxdem.engine import step as stp
from jaxdem.engine import wall_lists as wls
from jaxdem.engine import wall_pass as wps
from jaxdem.engine import walls as wl
from jaxdem.engine.state import replace as replace_state

LO, HI = (0.0, 0.0, 0.0), (9.0, 9.0, 9.0)


def _bed(n_side=6, layers=4, spacing=0.995, seed=0):
    """A slightly compressed lattice of unit grains (many contacts) with random motion."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(n_side), np.arange(n_side), np.arange(layers), indexing="ij"), -1)
    pos = g.reshape(-1, 3) * spacing + 0.8 + rng.normal(0, 0.01, (g.size // 3, 3))
    vel = rng.normal(0, 0.3, pos.shape)
    om = rng.normal(0, 1.0, pos.shape)
    return pos, vel, om


def _scene(mode, tangential="viscous", pos=None, vel=None, om=None, **kw):
    walls = wl.box_walls(LO, HI)
    spec = jd.SceneSpec(
        n=len(pos), normal="hertz", damping="dashpot", tangential=tangential, neighbor=mode,
        domain_lo=LO, domain_hi=HI, walls=tuple(w[0] for w in walls), max_overlap=0.2, **kw,
    )
    p = jd.make_params(spec, dt=2e-4, hertz_k=1e5, gamma_n=15.0, gamma_t=7.5, mu=0.5, k_t=2e4,
                       walls=tuple(w[1] for w in walls))
    st = jd.make_state(spec, pos=pos, vel=vel, omega=om)
    return spec, p, st


@pytest.mark.parametrize("tangential", [pytest.param("none", marks=pytest.mark.slow),
                                        pytest.param("viscous", marks=pytest.mark.slow), "history"])
def test_cell_list_matches_all_pairs(tangential):
    """Same forces to 1e-12 (float64), at the start and after 400 steps of a dense bed."""
    pos, vel, om = _bed()
    out = {}
    for mode in ("all_pairs", "cell"):
        spec, p, st = _scene(mode, tangential, pos, vel, om)
        st = stp.prepare(spec, p, st)
        f0 = np.asarray(st.force)
        st, _ = run.simulate(spec, p, st, 400, chunk_steps=200, check_dt_first=False, prepared=True)
        out[mode] = (f0, np.asarray(st.force), np.asarray(st.pos), np.asarray(st.omega))
    scale = np.max(np.abs(out["all_pairs"][0]))
    assert scale > 10.0  # there are real contacts
    np.testing.assert_allclose(out["cell"][0], out["all_pairs"][0], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(out["cell"][1], out["all_pairs"][1], rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(out["cell"][2], out["all_pairs"][2], rtol=0, atol=1e-12)


def test_auto_mode_picks_cell_list_for_large_scenes():
    small = jd.SceneSpec(n=10, domain_lo=LO, domain_hi=HI)
    big = jd.SceneSpec(n=500, domain_lo=LO, domain_hi=HI)
    nodomain = jd.SceneSpec(n=500)
    assert small.resolved_neighbor == "all_pairs"
    assert big.resolved_neighbor == "cell"
    assert nodomain.resolved_neighbor == "all_pairs"
    assert jd.SceneSpec(n=500, neighbor="all_pairs", domain_lo=LO, domain_hi=HI).resolved_neighbor == "all_pairs"


def _falling_cloud(seed=1):
    """A dilute cloud that falls onto a base: the neighbour count grows and overflows."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(5), np.arange(5), np.arange(6), indexing="ij"), -1).reshape(-1, 3)
    pos = g * 1.6 + 1.0 + rng.normal(0, 0.05, g.shape)
    walls = wl.box_walls(LO, (9.0, 9.0, 12.0))
    spec = jd.SceneSpec(
        n=len(pos), normal="hertz", damping="dashpot", tangential="history", neighbor="cell",
        domain_lo=LO, domain_hi=(9.0, 9.0, 12.0), walls=tuple(w[0] for w in walls), capacity_multiplier=1.0,
    )
    p = jd.make_params(spec, dt=5e-4, hertz_k=1e5, gamma_n=15.0, gamma_t=7.5, mu=0.5, k_t=2e4,
                       walls=tuple(w[1] for w in walls))
    return spec, p, jd.make_state(spec, pos=pos)


@pytest.mark.slow  # 19-42 s: marked slow to keep the default run under ~10 min
def test_overflow_rerun_equals_run_that_never_overflowed():
    spec, p, st0 = _falling_cloud()
    info = {}
    # one chunk: the overflow is found after it and the chunk is rerun from its start
    st_a, rec_a = run.simulate(spec, p, st0, 4000, chunk_steps=4000, record_every=1000,
                               observables=("t", "pos"), info=info)
    assert info["reallocations"] >= 1, "the scene was meant to overflow"
    assert not nb.overflowed(st_a.nbrs) and not nb.overflowed_pairs(st_a.pairs)
    # a run given that capacity from the start never overflows and gives the same result
    info_b = {}
    st_b, rec_b = run.simulate(spec, p, st0, 4000, chunk_steps=4000, record_every=1000,
                               observables=("t", "pos"), extra_capacity=info["extra_capacity"], info=info_b)
    assert info_b["reallocations"] == 0
    np.testing.assert_array_equal(np.asarray(st_a.pos), np.asarray(st_b.pos))
    np.testing.assert_array_equal(np.asarray(st_a.history), np.asarray(st_b.history))
    np.testing.assert_array_equal(rec_a["pos"], rec_b["pos"])
    # and it agrees with the all-pairs path (no neighbour ever missed)
    spec_ap = spec.replace(neighbor="all_pairs")
    st_c, _ = run.simulate(spec_ap, p, jd.make_state(spec_ap, pos=np.asarray(st0.pos)), 4000, chunk_steps=4000)
    np.testing.assert_allclose(np.asarray(st_a.pos), np.asarray(st_c.pos), atol=1e-9)


@pytest.mark.slow  # one of the default run's heaviest cases (compile-bound); CI runs it with the slow tests
def test_overflow_in_a_later_chunk_loses_no_step():
    spec, p, st0 = _falling_cloud()
    info = {}
    st_a, rec = run.simulate(spec, p, st0, 4000, chunk_steps=500, record_every=500, observables=("t",), info=info)
    assert info["reallocations"] >= 1
    assert int(st_a.step) == 4000
    np.testing.assert_allclose(rec["t"], 5e-4 * 500 * np.arange(1, 9), rtol=1e-12)
    spec_ap = spec.replace(neighbor="all_pairs")
    st_c, _ = run.simulate(spec_ap, p, jd.make_state(spec_ap, pos=np.asarray(st0.pos)), 4000, chunk_steps=4000)
    np.testing.assert_allclose(np.asarray(st_a.pos), np.asarray(st_c.pos), atol=1e-9)


def test_changing_parameter_values_does_not_retrace():
    pos, vel, om = _bed(4, 2)
    spec, p, st = _scene("cell", "viscous", pos, vel, om)
    run.simulate(spec, p, st, 200, chunk_steps=100, check_dt_first=False, extra_capacity=8)
    n0 = run.TRACE_COUNT["chunk"]
    for mu, dt, gn in [(0.3, 1e-4, 10.0), (0.9, 3e-4, 30.0)]:
        p2 = p.replace(mu=jnp.asarray(mu), dt=jnp.asarray(dt), gamma_n=jnp.asarray(gn),
                       gravity=jnp.asarray([0.1, 0.0, -1.0]))
        info = {}
        s2, _ = run.simulate(spec, p2, st, 200, chunk_steps=100, check_dt_first=False, extra_capacity=8, info=info)
        assert np.isfinite(np.asarray(s2.pos)).all()
        assert info["reallocations"] == 0  # a capacity change would recompile legitimately
    assert run.TRACE_COUNT["chunk"] == n0, "a parameter value change recompiled the chunk"


def _lowered_text(spec, p, st):
    st = stp.prepare(spec, p, st)
    return jax.jit(stp.step, static_argnums=0).lower(spec, p, st).as_text(debug_info=True), st


@pytest.mark.slow  # one of the default run's heaviest cases (compile-bound); CI runs it with the slow tests
def test_frictionless_step_does_no_tangential_work():
    pos, vel, om = _bed(4, 2)
    spec_f, p_f, st_f = _scene("all_pairs", "viscous", pos, vel, om)
    spec_0, p_0, st_0 = _scene("all_pairs", "none", pos, vel, om)
    txt_f, _ = _lowered_text(spec_f, p_f, st_f)
    txt_0, st0p = _lowered_text(spec_0, p_0, st_0)
    assert "pair_tangential" in txt_f
    assert "pair_tangential" not in txt_0
    # the frictionless jaxpr is smaller, and omega/torque pass through untouched
    jx_f = jax.make_jaxpr(lambda s: stp.step(spec_f, p_f, s))(stp.prepare(spec_f, p_f, st_f))
    jx_0 = jax.make_jaxpr(lambda s: stp.step(spec_0, p_0, s))(st0p)
    assert len(jx_0.jaxpr.eqns) < 0.75 * len(jx_f.jaxpr.eqns)
    out = stp.step(spec_0, p_0, st0p)
    np.testing.assert_array_equal(np.asarray(out.omega), np.asarray(st0p.omega))
    np.testing.assert_array_equal(np.asarray(out.torque), 0.0)


def test_single_grain_has_no_pair_pass_and_no_walls_no_wall_pass():
    spec1 = jd.SceneSpec(n=1, tangential="none")
    p1 = jd.make_params(spec1)
    st1 = stp.prepare(spec1, p1, jd.make_state(spec1, pos=[[0.0, 0.0, 0.0]]))
    jx1 = jax.make_jaxpr(lambda s: stp.step(spec1, p1, s))(st1)
    # free fall only: a handful of equations
    assert len(jx1.jaxpr.eqns) < 80
    s = st1
    for _ in range(10):
        s = stp.step(spec1, p1, s)
    np.testing.assert_allclose(float(s.pos[0, 2]), -0.5 * (10 * 1e-4) ** 2, rtol=1e-12)


def test_history_free_laws_carry_no_history():
    pos, vel, om = _bed(3, 2)
    for tang, has in [("none", False), ("viscous", False), ("history", True)]:
        spec, p, st = _scene("cell", tang, pos, vel, om)
        st = stp.prepare(spec, p, st)
        assert (st.history is not None) == has
        assert (st.wall_history is not None) == has


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_float32_scene_stays_float32():
    pos, vel, om = _bed(3, 2)
    spec, p, st = _scene("cell", "history", pos, vel, om, dtype="float32")
    assert p.dt.dtype == jnp.float32 and st.pos.dtype == jnp.float32
    st, rec = run.simulate(spec, p, st, 300, chunk_steps=100, record_every=100,
                           observables=("t", "energy"), check_dt_first=False)
    for leaf in (st.pos, st.vel, st.omega, st.force, st.history, st.t):
        assert leaf.dtype == jnp.float32, leaf.dtype
    assert np.isfinite(np.asarray(st.pos)).all()
    # and agrees with float64 to float32 precision over this short run
    spec64, p64, st64 = _scene("cell", "history", pos, vel, om)
    st64, _ = run.simulate(spec64, p64, st64, 300, chunk_steps=100, check_dt_first=False)
    np.testing.assert_allclose(np.asarray(st.pos), np.asarray(st64.pos), atol=2e-4)


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_batched_step_equals_single_steps():
    """vmapped copies with one neighbour decision give each copy's own trajectory."""
    pos, vel, om = _bed(4, 2)
    spec, p, st = _scene("cell", "history", pos, vel, om)
    st = stp.prepare(spec, p, st)
    mus = [0.2, 0.8]
    ps = [p.replace(mu=jnp.asarray(m)) for m in mus]
    pb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *ps)
    sb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), st, st)

    @jax.jit
    def run_b(pb, sb):
        return jax.lax.scan(lambda s, _: (stp.batched_step(spec, pb, s), None), sb, None, length=300)[0]

    sb = run_b(pb, sb)
    for b, pk in enumerate(ps):
        s1, _ = run.simulate(spec, pk, st, 300, chunk_steps=300, check_dt_first=False, prepared=True)
        np.testing.assert_allclose(np.asarray(sb.pos[b]), np.asarray(s1.pos), atol=1e-12)


@pytest.mark.slow  # one of the default run's heaviest cases (compile-bound); CI runs it with the slow tests
def test_continuing_a_run_keeps_the_contact_springs():
    """prepare() on a running state reallocates the list and carries each spring to its
    pair's new slot (neither zeroed nor misaligned)."""
    pos, vel, om = _bed()
    spec, p, st = _scene("cell", "history", pos, vel, om)
    st, _ = run.simulate(spec, p, st, 300, chunk_steps=300, check_dt_first=False)
    st2 = stp.prepare(spec, p, st, extra_capacity=7)
    assert st2.pairs.i.shape[0] > st.pairs.i.shape[0]  # the new list is larger
    p1 = list(zip(np.asarray(st.pairs.i), np.asarray(st.pairs.j)))
    p2 = {pq: c for c, pq in enumerate(zip(np.asarray(st2.pairs.i), np.asarray(st2.pairs.j)))}
    h1, h2 = np.asarray(st.history), np.asarray(st2.history)
    live = np.linalg.norm(h1, axis=-1) > 0
    assert live.sum() > 20
    for c in np.nonzero(live)[0]:
        np.testing.assert_array_equal(h2[p2[p1[c]]], h1[c])
    # and every slot of the new list that has no old pair starts from zero
    old = set(p1)
    for pq, c in p2.items():
        if pq not in old:
            assert not np.any(h2[c])


def test_grain_larger_than_max_radius_is_refused_with_the_cell_list():
    pos, vel, om = _bed(3, 2, spacing=1.3)
    walls = wl.box_walls(LO, HI)
    spec = jd.SceneSpec(n=len(pos), neighbor="cell", domain_lo=LO, domain_hi=HI, walls=tuple(w[0] for w in walls))
    p = jd.make_params(spec, walls=tuple(w[1] for w in walls))
    st = jd.make_state(spec, pos=pos, radius=np.where(np.arange(len(pos)) == 3, 0.6, 0.5))
    with pytest.raises(ValueError, match="particle 3 has radius 0.6 > spec.max_radius"):
        stp.prepare(spec, p, st)


def test_half_list_holds_every_pair_within_the_cutoff_once():
    """The half list compacted from jax-md's Dense list is exactly the set of pairs i < j
    closer than cutoff + skin (brute force), and it flags an overflow when short."""
    pos, vel, om = _bed(5, 3)
    spec, p, st = _scene("cell", "viscous", pos, vel, om)
    st = stp.prepare(spec, p, st)
    lay = nb.layout(spec)
    x = np.asarray(st.pos)
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    i, j = np.nonzero(np.triu(d < lay.rc + lay.skin, k=1))
    want = set(zip(i.tolist(), j.tolist()))
    pi, pj = np.asarray(st.pairs.i), np.asarray(st.pairs.j)
    valid = pi < spec.n
    got = list(zip(pi[valid].tolist(), pj[valid].tolist()))
    assert len(got) == len(set(got)) == len(want) > 100
    assert set(got) == want
    assert np.all(pi[valid] < pj[valid]) and np.all(np.diff(pi[valid]) >= 0)
    assert np.all(pj[~valid] == spec.n)
    count = int(nb.count_pairs(st.nbrs.idx))
    assert count == len(want)
    assert not bool(nb.pairs_from_dense(st.nbrs.idx, count).overflow)
    assert bool(nb.pairs_from_dense(st.nbrs.idx, count - 1).overflow)
    # Newton's third law: the pair forces sum to zero (walls excluded)
    F, T, _, _ = prs.pair_pass(spec, p, st, st.pos.T, st.vel.T, st.omega.T, st.pairs, None)
    scale = float(np.max(np.abs(np.asarray(F))))
    assert scale > 1.0
    np.testing.assert_allclose(np.asarray(F).sum(axis=1), 0.0, atol=1e-12 * scale * spec.n)


@pytest.mark.filterwarnings("ignore:scatter inputs have incompatible types")  # jax-md's all-candidates path under x64
@pytest.mark.parametrize("side, mult, extra", [(8.0, 1.5, 0), (8.0, 1.25, 2), (3.5, 1.5, 0)])
def test_jitted_allocation_equals_jax_md_allocate(side, mult, extra):
    """nb.allocate (jitted fill into buffers sized on the host) gives jax-md's own
    ``allocate``: the same cell capacity, width and Dense list, and so the same rebuilds.
    side = 3.5 is under 3 cells wide: jax-md then lists every grain as a candidate."""
    rng = np.random.default_rng(int(side * 10) + extra)
    N = 300 if side > 4 else 60
    pos = jnp.asarray(rng.uniform(0.5, side - 0.5, (N, 3)))
    act = jnp.asarray(rng.uniform(size=N) > 0.1)  # some parked grains
    spec = jd.SceneSpec(n=N, neighbor="cell", domain_lo=LO, domain_hi=(side,) * 3, capacity_multiplier=mult)
    lay = nb.layout(spec)
    ours = nb.allocate(lay, pos, act, extra)
    ref = nb._fns(lay.key).allocate(nb.box_positions(lay, pos, act), extra_capacity=extra)
    assert (ours.cell_list_capacity is None) == (side < 4)
    assert ours.cell_list_capacity == ref.cell_list_capacity
    assert ours.max_occupancy == ref.max_occupancy > 5
    np.testing.assert_array_equal(np.asarray(ours.idx), np.asarray(ref.idx))
    assert not nb.overflowed(ours)
    moved = pos + jnp.asarray(rng.normal(0, 0.1, pos.shape))
    np.testing.assert_array_equal(np.asarray(nb.rebuild(lay, moved, act, ours).idx),
                                  np.asarray(nb.rebuild(lay, moved, act, ref).idx))


def test_half_list_does_not_depend_on_list_capacity():
    """jax-md orders a Dense row by the cell buffers, so a larger cell capacity reorders
    the neighbours (checked here, or the test would prove nothing); the half list is
    sorted by (i, j) and comes out the same, so the force sums keep their order."""
    rng = np.random.default_rng(7)
    N = 300
    pos = jnp.asarray(rng.uniform(0.5, 7.5, (N, 3)))
    act = jnp.ones(N, bool)
    spec = jd.SceneSpec(n=N, neighbor="cell", domain_lo=LO, domain_hi=(8.0,) * 3)
    lay = nb.layout(spec)
    lists = [nb.allocate(lay, pos, act, extra) for extra in (0, 4)]
    assert lists[1].cell_list_capacity > lists[0].cell_list_capacity
    rows = [np.asarray(lst.idx) for lst in lists]
    assert any(not np.array_equal(a[a < N], b[b < N]) for a, b in zip(*rows))
    halves = [nb.allocate_pairs(lst.idx, spec.capacity_multiplier, extra) for lst, extra in zip(lists, (0, 4))]
    (i0, j0), (i4, j4) = [(np.asarray(h.i), np.asarray(h.j)) for h in halves]
    assert len(i4) > len(i0) and np.all(i4[len(i0):] == N)
    np.testing.assert_array_equal(i0, i4[:len(i0)])
    np.testing.assert_array_equal(j0, j4[:len(j0)])
    key = i0[i0 < N] * N + j0[i0 < N]
    assert np.all(np.diff(key) > 0)


# compile-bound: the slow run takes both (tests/test_fused_kernel.py differentiates the pair pass by default)
@pytest.mark.slow
@pytest.mark.parametrize("mode", ["all_pairs", "cell"])
def test_gradient_through_the_half_list_matches_finite_differences(mode):
    """d/dmu of a rollout (200 steps of a frictional bed) through the scatter of the half
    list: jax.grad against a central difference."""
    pos, vel, om = _bed(4, 2)
    spec, p, st = _scene(mode, "viscous", pos, vel, om)
    st = stp.prepare(spec, p, st)

    def f(mu):
        pp = p.replace(mu=mu)
        s = run.rollout(spec, pp, st, 200, remat=True)  # remat: the choice made where the gradient is taken
        return jnp.sum(s.pos[:, 0] ** 2)

    g = float(jax.grad(f)(jnp.asarray(0.5)))
    h = 1e-5
    f0, fp, fm = (float(f(jnp.asarray(0.5 + d))) for d in (0.0, h, -h))
    assert abs(g) > 1e-4
    # With onset = "touch" the rollout is continuous in mu but has kinks (a contact's
    # onset share reaching 0 or 1 at some step); mu = 0.5 sits 0-2e-5 below one here,
    # where the slope changes by 4e-5 of itself (measured on a grid of step 2e-5; the
    # AD gradient equals the slope on its side).  So the central difference straddles
    # it, and the test accepts agreement with the central or a one-sided difference
    # (truncation ~1e-6 of g here): a wrong gradient agrees with none.
    fds = ((fp - fm) / (2 * h), (fp - f0) / h, (f0 - fm) / h)
    assert min(abs(g - fd) for fd in fds) < 1e-5 * abs(g), (g, fds)


def test_remat_only_where_asked():
    """The forward runs (run.advance, run.run_chunk) trace no jax.checkpoint; the rollout
    asked for remat=True (a gradient through a long rollout) wraps each step in one."""
    pos, vel, om = _bed(3, 1)
    spec, p, st = _scene("all_pairs", "viscous", pos, vel, om)
    st = stp.prepare(spec, p, st)

    def remats(f):
        text = str(jax.make_jaxpr(f)(st))
        return text.count("remat") + text.count("checkpoint[")

    assert remats(lambda s: run.advance(spec, p, s, 3)) == 0
    assert remats(lambda s: run.run_chunk(spec, p, s, 2, 2, ("t",))) == 0
    assert remats(lambda s: run.rollout(spec, p, s, 3)) == 0
    assert remats(lambda s: run.rollout(spec, p, s, 3, remat=True)) >= 1


def test_rectangle_wall_clamp_equals_the_polygon_edge_search():
    """A rectangle's closest point by clamping in its own axes (the fast path) agrees with
    the general convex-polygon search over edges, inside, outside, behind and off the
    corners; a quadrilateral that is not a rectangle keeps the edge search."""
    import dataclasses

    sp, pp = wl.polygon([(0.0, 0.5, 0.0), (10.0, 3.2, 0.0), (10.0, 3.2, 4.0), (0.0, 0.5, 4.0)])
    assert sp.rectangle
    rng = np.random.default_rng(3)
    x = jnp.asarray(rng.uniform([-3, -2, -3], [13, 6, 7], (4000, 3)))
    shift = jnp.asarray([0.1, -0.2, 0.05])
    fast = wl.foot_point(sp, pp, x, shift)
    slow = wl.foot_point(dataclasses.replace(sp, rectangle=False), pp, x, shift)
    for a, b in zip(fast, slow):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-11)
    assert not wl.polygon([(0, 0, 0), (1, 0, 0), (1.2, 1, 0), (0, 1, 0)])[0].rectangle


@pytest.mark.slow  # 19-42 s: marked slow to keep the default run under ~10 min
def test_half_list_static_part_matches_the_grains_and_the_step():
    """The per-slot data carried with the half list (radii, sigma, R_eff, sqrt R_eff,
    m_eff, clamped indices) equals what the grains give, after allocation and after a
    rebuild inside a run; a step with it equals a step that computes it afresh."""
    pos, vel, om = _bed(5, 3)
    rng = np.random.default_rng(1)
    spec, p, st = _scene("cell", "viscous", pos, vel, om)
    st = jd.make_state(spec, pos=pos, vel=vel, omega=om, radius=rng.uniform(0.45, 0.5, len(pos)))
    st = stp.prepare(spec, p, st)
    # a rebuild through the step's cond, at the positions 300 steps on
    st2 = jax.jit(lambda s: stp.maybe_rebuild(spec, s, jnp.asarray(True), params=p))(run.advance(spec, p, st, 300))
    assert not np.array_equal(np.asarray(st2.nbrs.reference_position), np.asarray(st.nbrs.reference_position))
    for s in (st, st2):
        ps = s.pairs.static
        ok = np.asarray(s.pairs.i) < spec.n
        i, j = np.asarray(s.pairs.i)[ok], np.asarray(s.pairs.j)[ok]
        R, m = np.asarray(s.radius), np.asarray(s.mass)
        np.testing.assert_array_equal(np.asarray(ps.i)[ok], i)
        np.testing.assert_array_equal(np.asarray(ps.i)[~ok], spec.n - 1)
        np.testing.assert_allclose(np.asarray(ps.sigma)[ok], R[i] + R[j], rtol=1e-15)
        np.testing.assert_allclose(np.asarray(ps.R_eff)[ok], R[i] * R[j] / (R[i] + R[j]), rtol=1e-15)
        np.testing.assert_allclose(np.asarray(ps.sqrt_R_eff)[ok], np.sqrt(R[i] * R[j] / (R[i] + R[j])), rtol=1e-15)
        np.testing.assert_allclose(np.asarray(ps.m_eff)[ok], m[i] * m[j] / (m[i] + m[j]), rtol=1e-15)
    a = stp.step(spec, p, st2)
    b = stp.step(spec, p, replace_state(st2, pairs=st2.pairs._replace(static=None)))
    np.testing.assert_allclose(np.asarray(a.force), np.asarray(b.force), rtol=0, atol=1e-13)
    assert float(np.max(np.abs(np.asarray(a.force)))) > 1.0


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_wall_lists_give_the_forces_of_every_grain_against_every_wall():
    """Static walls see only the grains listed near them at the last rebuild: the wall
    pass with the lists equals the pass over every grain (forces, torques, the force on
    each wall, the worst overlap); a list one slot short flags an overflow."""
    pos, vel, om = _bed(5, 3)
    pos[:, 0] -= 0.33  # the first layers press on the walls x = 0 and z = 0
    pos[:, 2] -= 0.33
    spec, p, st = _scene("cell", "viscous", pos, vel, om)
    st = stp.prepare(spec, p, st)
    st = run.advance(spec, p, st, 200)
    lists = st.wall_lists.idx
    n_listed = [int(np.sum(np.asarray(i) < spec.n)) for i in lists]
    assert any(0 < k for k in n_listed) and any(i.shape[0] < spec.n for i in lists)
    args = (spec, p, st, st.pos.T, st.vel.T, st.omega.T, st.t, st.wall_history)
    a = wps.wall_pass(*args)
    b = wps.wall_pass(spec, p, replace_state(st, wall_lists=None), *args[3:])
    scale = float(np.max(np.abs(np.asarray(b[0]))))
    assert scale > 1.0
    for x, y in ((a[0], b[0]), (a[1], b[1]), (a[3], b[3])):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=0, atol=1e-12 * scale)
    assert float(a[4][0]) == float(b[4][0]) and int(a[4][1]) == int(b[4][1])
    kw = int(np.argmax([k if i.shape[0] < spec.n else -1 for k, i in zip(n_listed, lists)]))
    short = wls.WallLists(tuple(i if k != kw else jnp.full((n_listed[kw] - 1,), spec.n, jnp.int32)
                                for k, i in enumerate(lists)), jnp.asarray(False))
    full = wls.WallLists(tuple(i if k != kw else jnp.full((n_listed[kw],), spec.n, jnp.int32)
                               for k, i in enumerate(lists)), jnp.asarray(False))
    assert bool(wls.build_wall_lists(spec, p, st.pos, st.radius, st.active, short).overflow)
    assert not bool(wls.build_wall_lists(spec, p, st.pos, st.radius, st.active, full).overflow)


def test_grain_thrown_from_afar_at_a_listed_wall_bounces():
    """A grain far from a static wall (not in its list) thrown at it at speed 20 joins the
    list at a rebuild before it touches: it bounces off and never crosses the wall."""
    pos = np.array([[4.5, 4.5, 5.0]] + [[1.0 + 1.2 * k, 1.0, 0.6] for k in range(6)])
    vel = np.zeros_like(pos)
    vel[0] = (0.0, 0.0, -20.0)
    spec, p, st = _scene("cell", "viscous", pos, vel, np.zeros_like(pos))
    p = p.replace(dt=jnp.asarray(1e-4), gravity=jnp.zeros(3))
    st = stp.prepare(spec, p, st)
    base = [k for k, w in enumerate(spec.walls) if w.name == "z-"][0]
    assert int(np.sum(np.asarray(st.wall_lists.idx[base]) == 0)) == 0  # grain 0 is not listed at first
    st, rec = run.simulate(spec, p, st, 4000, record_every=20, observables=("pos", "vel"), check_dt_first=False)
    z = rec["pos"][:, 0, 2]
    assert z.min() > 0.3 and z.min() < 0.5  # it reached the base, and did not pass it
    assert rec["vel"][-1, 0, 2] > 5.0  # and came back up

"""The fused neighbour-list rebuild (kernels/neighbors.cc) against the XLA path it replaces
on the fused path (jax-md's Dense cell list, then neighbors.pairs_from_dense): the same
Dense list (jax-md's rows sorted), the same sorted half list, the same reference positions
and overflow bits, for the micro-sorter, a bed, rigid clumps (pairs inside a clump left
out), inactive grains, a box too small for a cell list, a batch under vmap and float32."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from kernel_checks import bench_scenes

from jaxdem.engine import neighbors as nb
from jaxdem.engine import step as stp
from jaxdem.engine.kernels import build as kb
from jaxdem.engine.kernels import neighbor_kernel

pytestmark = pytest.mark.skipif(kb.available() is not None, reason=f"fused kernels unavailable: {kb.available()}")


def _both(spec, st, C=None, M=None, body=None, pos=None):
    """(XLA path, kernel) lists of st (at ``pos``, default st.pos): (Dense list, half list)."""
    lay = nb.layout(spec)
    nbrs = st.nbrs if M is None else st.nbrs.set(idx=st.nbrs.idx[:, :M], max_occupancy=M)
    pos = st.pos if pos is None else pos
    C = st.pairs.i.shape[0] if C is None else C

    def ref(pos, active, nbrs):
        new = nb.rebuild(lay, pos, active, nbrs)
        return new, nb.pairs_from_dense(new.idx, C, False, body)

    a = jax.jit(ref)(pos, st.active, nbrs)
    b = jax.jit(lambda p, act, n: neighbor_kernel.rebuild(lay, p, act, n, C, False, body))(pos, st.active, nbrs)
    return a, b


def _same(a, b):
    (na, pa), (nk, pk) = a, b
    np.testing.assert_array_equal(np.sort(np.asarray(na.idx), axis=1), np.asarray(nk.idx))
    np.testing.assert_array_equal(np.asarray(pa.i), np.asarray(pk.i))
    np.testing.assert_array_equal(np.asarray(pa.j), np.asarray(pk.j))
    np.testing.assert_array_equal(np.asarray(na.reference_position), np.asarray(nk.reference_position))
    assert int(na.error.code) == int(nk.error.code) and bool(pa.overflow) == bool(pk.overflow)


@pytest.fixture(scope="module")
def sorter():
    scenes = bench_scenes()

    spec, params, st = scenes.sorter(250, frequency_hz=10.0, dt=8e-4, log=lambda *a: None)
    return spec.replace(kernel="xla"), params, st


def test_sorter_lists_equal_the_xla_paths(sorter):
    spec, params, st = sorter
    a, b = _both(spec, st)
    _same(a, b)
    assert int(jnp.sum(a[1].i < spec.n)) > 300  # the poured bed: hundreds of pairs


@pytest.mark.slow
def test_sorter_lists_equal_the_xla_paths_when_flowing(sorter):
    spec, params, st = sorter
    roll = jax.jit(lambda s: jax.lax.scan(lambda q, _: (stp.step(spec, params, q), None), s, None, length=1500)[0])
    st = roll(st)
    assert not bool(st.pairs.overflow) and int(st.nbrs.error.code) == 0
    _same(*_both(spec, st))


def test_a_bed_and_a_box_too_small_for_cells():
    scenes = bench_scenes()

    spec, _, st = scenes.bed(2000, kernel="xla")
    _same(*_both(spec, st))
    spec, _, st = scenes.bed(12, layers=3, kernel="xla")  # fewer than 3 cells a side: every pair a candidate
    assert np.any(np.asarray(nb.layout(spec).box) < 3 * (nb.layout(spec).rc + nb.layout(spec).skin))
    _same(*_both(spec, st))


def test_clumps_leave_out_pairs_inside_a_clump():
    from test_clump_scenes import DISC, ROD, _cfg

    from jaxdem.scene.build import build, channel_state
    from jaxdem.scene.channel import resolve

    r = resolve(_cfg(ROD, DISC, N=60))
    spec, params, _, N, _ = build(r)
    spec = spec.replace(kernel="xla")
    rng = np.random.default_rng(3)
    pos = np.stack([rng.uniform(3, 25, N), rng.uniform(-4, 4, N), rng.uniform(1, 4, N)], 1)
    st = stp.prepare(spec, params, channel_state(r, spec, pos, vel=rng.normal(0, 0.2, (N, 3))))
    body = st.bodies.of
    a, b = _both(spec, st, body=body)
    _same(a, b)
    i, j = np.asarray(b[1].i), np.asarray(b[1].j)
    live = i < spec.n
    assert live.sum() > 0 and not np.any(np.asarray(body)[i[live]] == np.asarray(body)[j[live]])


def test_inactive_grains_have_no_neighbours(sorter):
    spec, params, st = sorter
    act = np.asarray(st.active).copy()
    act[::3] = False
    st = st.replace(active=jnp.asarray(act))
    a, b = _both(spec, st)
    _same(a, b)
    idx = np.asarray(b[0].idx)
    assert np.all(idx[~act] == spec.n)


def test_overflow_bits_as_jax_md_and_the_half_list(sorter):
    """A Dense width below the largest neighbour count sets jax-md's neighbour-list
    overflow bit on both paths; a half list too short sets the half list's; the rows of
    the overflowing Dense list keep their M lowest neighbours on the kernel's path."""
    spec, params, st = sorter
    a, b = _both(spec, st, M=3)
    assert int(a[0].error.code) == int(b[0].error.code) != 0
    a, b = _both(spec, st, C=50)
    assert bool(a[1].overflow) and bool(b[1].overflow)
    np.testing.assert_array_equal(np.asarray(a[1].i), np.asarray(b[1].i))


def test_vmap_over_a_batch_equals_each_copy_alone(sorter):
    spec, params, st = sorter
    lay = nb.layout(spec)
    C = st.pairs.i.shape[0]
    rng = np.random.default_rng(0)
    pos = jnp.stack([st.pos + 0.05 * k * jnp.asarray(rng.normal(size=st.pos.shape)) for k in range(3)])
    f = lambda p: neighbor_kernel.rebuild(lay, p, st.active, st.nbrs, C, False)  # noqa: E731
    out = jax.jit(jax.vmap(f))(pos)
    for k in range(3):
        one = jax.jit(f)(pos[k])
        np.testing.assert_array_equal(np.asarray(out[0].idx[k]), np.asarray(one[0].idx))
        np.testing.assert_array_equal(np.asarray(out[1].j[k]), np.asarray(one[1].j))
    assert not np.array_equal(np.asarray(out[1].j[0]), np.asarray(out[1].j[2]))


def test_float32(sorter):
    spec, _, st = sorter
    nbrs = st.nbrs.set(reference_position=st.nbrs.reference_position.astype(jnp.float32))
    a, b = _both(spec, st.replace(nbrs=nbrs), pos=st.pos.astype(jnp.float32))
    assert b[0].reference_position.dtype == jnp.float32
    _same(a, b)

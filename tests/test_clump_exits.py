"""Open ends with rigid clumps: whole bodies leave, are counted once, and come back at a
free spot in a random orientation; a scene of one-sphere clumps exits and re-inserts as
the sphere scene does; bodies are conserved."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import clump_step, rigid, run
from jaxdem.engine import walls as wl
from jaxdem.engine.spec import ExitSpec
from jaxdem.engine.state import replace
from jaxdem.scene.clumps import Template, line_template

RHO = 6.0 / math.pi
EXITS = ExitSpec(axis=0, lo=0.0, hi=30.0, insert_lo=(12.0, -2.0, 1.0), insert_hi=(18.0, 2.0, 3.0), n_candidates=16,
                 max_insert=2)


def _scene(n, n_bodies, seed=0):
    """Grains on a floor tilted 25 degrees down towards x < 0: they slide out of the low end
    and are fed back into the block above the middle."""
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    spec = jd.SceneSpec(n=n, n_bodies=n_bodies, normal="hertz", damping="dashpot", tangential="viscous", walls=(ws,),
                        exits=EXITS, max_overlap=0.2)
    p = jd.make_params(spec, dt=1e-3, gravity=jd.gravity_incline(math.radians(25.0)), hertz_k=1e5, gamma_n=20.0,
                       mu=0.3, gamma_t=5.0, walls=(wp,), seed=seed)
    return spec, p


def _sites(B, z=1.0, x1=26.0):
    x = np.linspace(2.0, x1, B)
    return np.stack([x, 0.3 * np.sin(x), np.full(B, z)], 1)


@pytest.mark.slow  # compile-bound; the slow run takes it
def test_one_sphere_clumps_exit_and_reinsert_as_spheres_do():
    """Twelve spheres and twelve one-sphere clumps: the same exit counts, insertions and
    positions (to round-off) over 6 000 steps with exits and re-insertion."""
    B = 12
    pos = _sites(B, 0.5, x1=16.0)
    spec_s, p = _scene(B, 0)
    spec_c, _ = _scene(B, B)
    one = Template.from_spheres([[0.0, 0.0, 0.0]], [0.5])
    st_c = clump_step.make_clump_state(spec_c, [one], [0] * B, pos, density=RHO)
    st_s = replace(jd.make_state(spec_s, pos, mass=np.asarray(st_c.mass)), radius=st_c.radius)
    a, _ = run.simulate(spec_s, p, st_s, 6000, record_every=6000, check_dt_first=False)
    b, _ = run.simulate(spec_c, p, st_c, 6000, record_every=6000, check_dt_first=False)
    assert int(a.flow.down) >= 3 and int(a.flow.inserted) >= 3  # the test exercises exits and insertion
    assert (int(b.flow.up), int(b.flow.down), int(b.flow.inserted)) == (int(a.flow.up), int(a.flow.down),
                                                                       int(a.flow.inserted))
    np.testing.assert_array_equal(np.asarray(b.active), np.asarray(a.active))
    on = np.asarray(a.active)
    np.testing.assert_allclose(np.asarray(b.pos)[on], np.asarray(a.pos)[on], rtol=0, atol=1e-9)


def _dumbbells(B, seed=0):
    tpl = line_template(2.0, n=2)
    spec, p = _scene(2 * B, B, seed)
    g = np.random.default_rng(seed).normal(size=(B, 4))
    st = clump_step.make_clump_state(spec, [tpl], [0] * B, _sites(B, 1.2, x1=17.5), q=g, density=RHO, seed=seed)
    return spec, p, st, tpl


def test_clumps_leave_whole_and_come_back_whole_at_a_free_spot():
    """Dumbbells sliding out of the low end: every body is counted once, its spheres share
    its active flag, bodies are conserved, and each re-inserted body sits in the block,
    rigid (its spheres at x + R(q) s) and clear of every other sphere."""
    B = 10
    spec, p, st, tpl = _dumbbells(B)
    seen_inserted = 0
    for _ in range(6):
        st, _ = run.simulate(spec, p, st, 1000, record_every=1000, check_dt_first=False)
        b = st.bodies
        of = np.asarray(b.of)
        act = np.asarray(st.active)
        on = act[np.asarray(b.members[:, 0])]
        np.testing.assert_array_equal(act, on[of])  # a body's spheres are all in or all out
        f = st.flow
        assert int(on.sum()) + int((~on).sum()) == B
        assert int(f.up) + int(f.down) == int(f.inserted) + int((~on).sum())  # conserved, bodies counted once
        # rigid: the spheres follow the body
        np.testing.assert_allclose(np.asarray(st.pos), np.asarray(rigid.component_positions(b.pos, b.q, b.offset, b.of)),
                                   atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(np.asarray(b.q), axis=1), 1.0, atol=1e-12)
        seen_inserted = int(f.inserted)
        # no two active spheres of different bodies overlap by more than the contacts allow
        x = np.asarray(st.pos)[act]
        ob = of[act]
        d = np.linalg.norm(x[:, None] - x[None], axis=-1)
        other = ob[:, None] != ob[None]
        r = np.asarray(st.radius)[act]
        assert np.all(d[other] > 0.9 * (r[:, None] + r[None])[other])
    assert seen_inserted >= 3 and int(st.guard.code) == 0


def test_a_clump_is_inserted_in_the_block_at_rest_clear_of_the_others():
    """One step's insertion on its own: a waiting dumbbell is placed with its centre in the
    block, at rest, in a new orientation, with no sphere overlapping an active one or the
    floor."""
    from jaxdem.engine import clump_exits

    B = 6
    spec, p, st, tpl = _dumbbells(B, seed=3)
    bo = st.bodies
    moved = bo.pos.at[0].set(jnp.asarray([-1.0, 0.0, 1.2]))  # body 0 past the low end
    st = replace(st, bodies=bo.replace(pos=moved), pos=rigid.component_positions(moved, bo.q, bo.offset, bo.of))
    st = clump_exits.count_exits(spec, st)
    assert int(st.flow.down) == 1 and not bool(st.active[0]) and not bool(st.active[1])
    q0 = np.asarray(st.bodies.q[0])
    st = clump_exits.insert(spec, p, st)
    b = st.bodies
    assert bool(st.active[0]) and bool(st.active[1]) and int(st.flow.inserted) == 1
    c = np.asarray(b.pos[0])
    assert np.all(c >= np.asarray(EXITS.insert_lo)) and np.all(c <= np.asarray(EXITS.insert_hi))
    np.testing.assert_allclose(np.asarray(b.vel[0]), 0.0, atol=0)
    np.testing.assert_allclose(np.asarray(b.L[0]), 0.0, atol=0)
    assert np.abs(np.abs(np.dot(np.asarray(b.q[0]), q0)) - 1.0) > 1e-6  # a new orientation
    x = np.asarray(st.pos)
    r = np.asarray(st.radius)
    mine = np.asarray(b.of) == 0
    d = np.linalg.norm(x[mine][:, None] - x[~mine][None], axis=-1)
    assert np.all(d >= (r[mine][:, None] + r[~mine][None]))
    assert np.all(x[mine][:, 2] >= r[mine])


def test_random_insertion_orientations_are_uniform():
    """The insertion's orientations are uniform on the rotation group: the long axis's
    z-component is uniform on [-1, 1] (Kolmogorov-Smirnov over 4 000 draws)."""
    import jax

    from jaxdem.engine.clump_exits import random_quaternions

    q = random_quaternions(jax.random.PRNGKey(0), (4000,), jnp.float64)
    u = np.asarray(rigid.rotate(q, jnp.asarray([1.0, 0.0, 0.0])))[:, 2]
    s = np.sort(u)
    ks = np.max(np.abs(np.arange(1, len(s) + 1) / len(s) - (s + 1) / 2))
    assert ks < 1.63 / math.sqrt(len(s))  # p = 0.01

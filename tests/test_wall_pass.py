"""The one-pass wall contact (jaxdem.engine.wall_pass._flat_walls_pass) against the pass that
runs each wall on its own: two implementations of the same forces.

Grains are scattered near every wall of a box (overlapping, touching, or within the
skin), with random velocities and spins.  The box mixes the kinds: planes, rectangles
(listed and unlisted) and a general convex polygon (a pentagon), which stays on its own
path.  Every output (force, torque, wall history, force on each wall, worst overlap)
must agree to round-off (8 ulps of each output's scale): the one pass keeps each wall's
formulas and the order in which the walls' forces are added to a grain (a grain in a
corner touches three walls, one of them without a near-wall list in the "mixed" case),
and on most cases here the two agree bit for bit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import step as stp
from jaxdem.engine import walls as wl
from jaxdem.engine.state import replace
from jaxdem.engine.wall_pass import wall_pass

L = 8.0  # box side


def _walls(move):
    m = (lambda k: wl.motion(A=0.05, nu=0.7, direction=(0.0, 1.0, 0.2), phase=0.3 * k)) if move else (lambda k: None)
    return [
        wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), move=m(0), name="base"),
        wl.rectangle((L / 2, 0.0, L / 2), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), L / 2, L / 2 - 1.5, move=m(1), name="y-"),
        wl.rectangle((L / 2, L, L / 2), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), L / 2, L / 2 - 1.5, move=m(2), name="y+"),
        wl.plane((L, 0.0, 0.0), (-1.0, 0.0, 0.0), move=m(3), name="x+", material=1),
        # a regular pentagon in the plane x = 0 (the general polygon path)
        wl.polygon([(0.0, L / 2 + 3.5 * np.cos(a), L / 2 + 3.5 * np.sin(a)) for a in 2 * np.pi * np.arange(5) / 5],
                   move=m(4), name="x-"),
    ]


def _scene(tangential, neighbor, move, dtype, onset):
    rng = np.random.default_rng(7)
    walls = _walls(move)
    N = 160
    # near a wall: one coordinate at 0.35..0.75 (R = 0.5: overlapping up to the skin),
    # the others inside the box
    pos = rng.uniform(1.2, L - 1.2, (N, 3))
    side = rng.integers(0, 5, N)
    gap = rng.uniform(0.35, 0.75, N)
    pos[side == 0, 2] = gap[side == 0]
    pos[side == 1, 1] = gap[side == 1]
    pos[side == 2, 1] = L - gap[side == 2]
    pos[side == 3, 0] = L - gap[side == 3]
    pos[side == 4, 0] = gap[side == 4]
    pos[0] = (L - 0.45, 0.47, 0.46)  # in a corner: on the base, y- and x+ at once
    spec = jd.SceneSpec(n=N, normal="hertz", damping="dashpot", tangential=tangential, neighbor=neighbor,
                        walls=tuple(w[0] for w in walls), domain_lo=(-1.0,) * 3, domain_hi=(L + 1.0,) * 3,
                        capacity_multiplier=2.0, dtype=dtype, onset=onset, n_materials=2)
    p = jd.make_params(spec, dt=5e-4, hertz_k=np.array([1e5, 2e5]), gamma_n=15.0, gamma_t=7.5, mu=0.5, k_t=2e4,
                       walls=tuple(w[1] for w in walls))
    st = jd.make_state(spec, pos=pos, vel=rng.normal(0, 0.5, (N, 3)), omega=rng.normal(0, 0.5, (N, 3)),
                       material=rng.integers(0, 2, N))
    st = stp.prepare(spec, p, st)
    if st.wall_history is not None:  # a spring already stretched in every slot
        st = replace(st, wall_history=jnp.asarray(rng.normal(0, 1e-3, st.wall_history.shape), st.pos.dtype))
    return spec, p, st


@pytest.mark.parametrize("tangential,neighbor,move,dtype,onset", [
    ("viscous", "cell", False, "float64", "touch"),   # static walls with near-wall lists
    ("viscous", "cell", False, "float64", "mixed"),   # the same, a wall without a list after two with one
    pytest.param("history", "cell", False, "float64", "touch", marks=pytest.mark.slow),  # history at every wall; compile-bound
    ("history", "all_pairs", True, "float64", "step"),  # moving walls, LAMMPS's onset
    pytest.param("viscous", "cell", False, "float32", "touch", marks=pytest.mark.slow),  # compile-bound
])
def test_one_pass_equals_each_wall_on_its_own(tangential, neighbor, move, dtype, onset):
    mixed = onset == "mixed"
    spec, p, st = _scene(tangential, neighbor, move, dtype, "touch" if mixed else onset)
    if mixed:  # wall 3 sees every grain (no list), after listed walls: the sum order must hold
        idx = list(st.wall_lists.idx)
        assert idx[0] is not None and idx[1] is not None
        idx[3] = None
        st = replace(st, wall_lists=st.wall_lists._replace(idx=tuple(idx)))
    if neighbor == "cell" and not spec.history and not move:
        lists = st.wall_lists.idx
        assert any(ix is not None and ix.shape[0] < spec.n for ix in lists), "the scene must exercise a near-wall list"
    t = jnp.asarray(0.37, st.pos.dtype)
    args = (spec, p, st, st.pos.T, st.vel.T, st.omega.T, t, st.wall_history)
    one = jax.jit(lambda *a: wall_pass(*a, one_pass=True), static_argnums=0)(*args)
    each = jax.jit(lambda *a: wall_pass(*a, one_pass=False), static_argnums=0)(*args)
    eps = float(jnp.finfo(st.pos.dtype).eps)
    names = ("force", "torque", "wall history", "force on each wall", "worst overlap")
    for name, a, b in zip(names, one, each):
        assert (a is None) == (b is None), name
        if a is None:
            continue
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
            # round-off: the same formulas and each grain's wall forces added in wall
            # order, but XLA may contract the two programs' arithmetic differently (an
            # ulp here and there: 7e-15 on forces of ~1e3 in the history case)
            x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
            scale = max(float(np.max(np.abs(y))), 1e-30)
            np.testing.assert_allclose(x, y, rtol=0, atol=8 * eps * scale, err_msg=name)
    F = np.asarray(each[0])
    assert np.count_nonzero(np.linalg.norm(F, axis=0)) > 40  # many grains touch a wall
    assert np.all(np.abs(np.asarray(each[3])).sum(axis=1) > 0)  # every wall, the pentagon included, is touched

"""The fused wall kernel (kernels/walls.cc: planes, rectangles and convex polygons) against
the XLA pass it replaces (wall_pass._flat_walls_pass, through wall_pass._fused_walls), which
stays the reference, and against the XLA path's wall pass (each general polygon on its own).

* Every law the kernel covers (normal x damping, with and without friction, the viscous
  and the history tangential law, onset "touch" and "step", with and without the clamp),
  both wall models and both friction levers, on
  grains pressed against a box of planes and rectangles, one plane moving, with two
  materials and unlike radii: forces, torques, each wall's force, the worst overlap and
  the history springs equal the XLA pass's to 1e-12 relative in float64.  The springs
  start from random ones (out of the tangent plane, some beyond the Coulomb cone), so the
  rotation, the growth and the slip all act.
* Convex polygons that are not rectangles (a moving pentagon, a triangle), grains beyond
  their edges and vertices included, for the laws and wall models above.
* Near-wall lists (padding slots included), the micro-sorter over 1 000 whole steps.
* ``vmap`` over a batch equals each copy alone; derivatives are the XLA pass's
  (jax.custom_jvp) and match central differences; no retrace when a parameter changes;
  a history-friction bed on walls steps alike on both paths; float32 smoke test.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from kernel_checks import bench_scenes, close, counting_traces

import jaxdem as jd
from jaxdem.engine import step as stp
from jaxdem.engine import wall_pass as wp
from jaxdem.engine import walls as wl
from jaxdem.engine.kernels import build as kb
from jaxdem.engine.kernels import wall_kernel

pytestmark = pytest.mark.skipif(kb.available() is not None, reason=f"fused kernels unavailable: {kb.available()}")

RTOL = 1e-12


def _close(a, b, rtol=RTOL):
    close(a, b, rtol)


def _box(normal="hertz", damping="dashpot", tangential="viscous", onset="touch", clamp=True, wall_model="flat",
         lever="contact", N=60, dtype="float64", seed=0, polygons=False):
    """N grains of two materials and unlike radii, each within reach of a wall of a box of
    five planes (x- moving along x) and a rectangle lid with one grain past its edge, with
    random velocities and spins: (spec, params, state).  ``polygons``: also a regular
    pentagon in the lid's plane (moving along x and z) with one grain beyond an edge and
    one beyond a vertex, and a triangle in the x+ plane."""
    L = 4.0
    walls = list(wl.box_walls((0, 0, 0), (L, L, L)))[:5]
    walls[0] = wl.plane((0, 0, 0), (1, 0, 0), move=wl.motion(A=0.05, nu=3.0, direction=(1, 0, 0), phase=0.3),
                        material=2, name="x-")
    walls.append(wl.rectangle((2.0, 2.0, L), (1, 0, 0), (0, 1, 0), 1.5, 1.5, material=2, name="lid"))
    ang = np.pi / 2 + 2 * np.pi * np.arange(5) / 5  # a pentagon of circumradius 1.8 about (2, 2, L), a vertex at +y
    penta = np.stack([2.0 + 1.8 * np.cos(ang), 2.0 + 1.8 * np.sin(ang), np.full(5, L)], axis=1)
    if polygons:
        walls.append(wl.polygon(penta, move=wl.motion(A=0.04, nu=2.0, direction=(0.6, 0, 0.8), phase=1.1), name="pentagon"))
        walls.append(wl.polygon([(L, 0.5, 0.5), (L, 3.5, 0.5), (L, 2.0, 3.5)], material=1, name="triangle"))
    spec = jd.SceneSpec(n=N, normal=normal, damping=damping, tangential=tangential, onset=onset, clamp_normal=clamp,
                        neighbor="all_pairs", n_materials=3, dtype=dtype, max_radius=0.55, wall_model=wall_model,
                        wall_lever=lever, walls=tuple(w[0] for w in walls))
    rng = np.random.default_rng(seed)
    R = rng.uniform(0.4, 0.55, N)
    pos = rng.uniform(0.6, L - 0.6, (N, 3))
    for k in range(N):  # each grain at an overlap of up to 0.04 R, or just out of reach, with one wall
        ax, side = k % 3, (k // 3) % 2
        gap = R[k] * rng.uniform(-0.04, 0.01)
        pos[k, ax] = R[k] + gap if side == 0 else L - R[k] - gap
    pos[-1] = (3.6, 3.6, L - 0.45)  # beyond the lid's edge (x, y > 3.5): its edge or corner is nearest
    if polygons:  # 0.15 beyond the pentagon's vertex at +y, and beyond the middle of the edge after it
        mid = np.pi / 2 + np.pi / 5
        pos[-2] = (2.0, 3.95, L - 0.3)
        pos[-3] = (2.0 + (1.8 * np.cos(np.pi / 5) + 0.15) * np.cos(mid), 2.0 + (1.8 * np.cos(np.pi / 5) + 0.15) * np.sin(mid),
                   L - 0.3)
    m3 = lambda a, b, c, d, e, f: np.array([[a, b, c], [b, d, e], [c, e, f]])
    params = jd.make_params(spec, dt=2e-4, Y=np.array([2.7e5, 1.5e5, 4e5]), poisson=np.array([0.3, 0.25, 0.2]),
                            k_n=m3(1e5, 8e4, 9e4, 6e4, 7e4, 5e4), gamma_n=m3(15.0, 10.0, 12.0, 5.0, 8.0, 6.0),
                            e=m3(0.7, 0.6, 0.65, 0.8, 0.75, 0.7), A_visc=m3(1e-3, 2e-3, 1.5e-3, 3e-3, 2.5e-3, 2e-3),
                            gamma_t=m3(7.5, 5.0, 6.0, 2.5, 4.0, 3.0), mu=m3(0.5, 0.3, 0.45, 0.4, 0.35, 0.6),
                            k_t=m3(4e4, 3e4, 3.5e4, 2e4, 2.5e4, 3e4), walls=tuple(w[1] for w in walls))
    st = jd.make_state(spec, pos=pos, vel=rng.normal(0, 1.0, (N, 3)), omega=rng.normal(0, 2.0, (N, 3)), radius=R,
                       material=np.arange(N) % 2, seed=seed, t=0.11)
    if spec.history:  # springs of up to 1e-4 (k_t z up to a few times the cap of a light contact)
        st = st.replace(wall_history=jnp.asarray(rng.normal(0, 3e-5, st.wall_history.shape), st.pos.dtype))
    return spec, params, st


def _passes(spec, params, st, lists=None):
    """(fused, XLA) wall passes at st: (force, torque, wall forces, worst overlap)."""
    flat = list(range(len(spec.walls)))
    sf = spec.replace(kernel="fused")
    args = (params, st, st.pos.T, st.vel.T, st.omega.T, st.t, lists, st.wall_history)
    a = jax.jit(lambda x: wp._fused_walls((sf, tuple(flat)), x))(args)
    b = jax.jit(lambda x: wp._fused_walls_reference((sf, tuple(flat)), x))(args)
    return a, b


def _check(a, b):
    _close(a[0], b[0])
    if b[1] is not None:
        _close(a[1], b[1])
        assert float(jnp.max(jnp.abs(b[1]))) > 0
    else:
        assert a[1] is None
    _close(a[2], b[2])
    _close(a[3][0], b[3][0])
    assert int(a[3][1]) == int(b[3][1])
    assert float(jnp.max(jnp.abs(b[0]))) > 0
    if b[4] is None:
        assert a[4] is None
    else:
        _close(a[4], b[4])
        assert float(jnp.max(jnp.abs(b[4]))) > 0


LAWS = [(n, d, "viscous", "touch", True) for n in ("hertz", "linear") for d in ("none", "dashpot", "tsuji", "brilliantov")]
LAWS += [("linear", "dashpot_e", "viscous", "touch", True), ("hertz", "dashpot", "none", "step", False),
         ("hertz", "dashpot", "viscous", "step", True), ("linear", "dashpot", "viscous", "touch", False)]
LAWS += [("hertz", "dashpot", "history", "touch", True), ("hertz", "dashpot", "history", "step", True),
         ("linear", "dashpot_e", "history", "touch", False), ("hertz", "tsuji", "history", "step", False)]
FAST = {("hertz", "dashpot", "viscous", "touch", True), ("linear", "dashpot_e", "viscous", "touch", True),
        ("hertz", "dashpot", "none", "step", False), ("hertz", "dashpot", "history", "touch", True),
        ("hertz", "dashpot", "history", "step", True)}


@pytest.mark.parametrize("wall_model,lever", [("flat", "contact"), ("virtual_grain", "contact"), ("virtual_grain", "radius")])
@pytest.mark.parametrize("normal,damping,tangential,onset,clamp",
                         [c if c in FAST else pytest.param(*c, marks=pytest.mark.slow) for c in LAWS])
def test_every_law_equals_the_xla_pass(normal, damping, tangential, onset, clamp, wall_model, lever):
    spec, params, st = _box(normal, damping, tangential, onset, clamp, wall_model, lever)
    a, b = _passes(spec, params, st)
    _check(a, b)
    assert int(jnp.sum(jnp.any(b[0] != 0, axis=0))) > 20  # most grains touch a wall


POLYGON_LAWS = [("hertz", "dashpot", "viscous", "touch", True), ("hertz", "dashpot", "history", "touch", True),
                ("linear", "dashpot_e", "history", "step", False), ("hertz", "dashpot", "none", "step", False)]


@pytest.mark.parametrize("wall_model,lever", [("flat", "contact"), ("virtual_grain", "contact"), ("virtual_grain", "radius")])
@pytest.mark.parametrize("normal,damping,tangential,onset,clamp",
                         [c if c[2] == "history" and c[3] == "touch" else pytest.param(*c, marks=pytest.mark.slow)
                          for c in POLYGON_LAWS])
def test_convex_polygons_equal_the_xla_pass_and_the_xla_path(normal, damping, tangential, onset, clamp, wall_model, lever):
    """The pentagon and the triangle in the kernel's one pass: the same as the XLA pass
    over them as its reference, and as the XLA path's wall pass, which runs each on its own
    (wall_pass.wall_pass with kernel "xla"); the grains beyond the pentagon's edge and
    vertex touch it."""
    spec, params, st = _box(normal, damping, tangential, onset, clamp, wall_model, lever, polygons=True)
    assert wp._one_pass_walls(spec.replace(kernel="fused")) == tuple(range(len(spec.walls)))
    assert wp._one_pass_walls(spec.replace(kernel="xla")) == tuple(range(len(spec.walls) - 2))
    a, b = _passes(spec, params, st)
    _check(a, b)
    run = lambda sp: jax.jit(lambda s: wp.wall_pass(sp, params, s, s.pos.T, s.vel.T, s.omega.T, s.t, s.wall_history))(st)
    f, x = run(spec.replace(kernel="fused")), run(spec.replace(kernel="xla"))
    for u, v in zip(jax.tree.leaves(f), jax.tree.leaves(x), strict=True):
        _close(u, v)
    pent, tri = len(spec.walls) - 2, len(spec.walls) - 1
    assert float(jnp.linalg.norm(x[3][pent])) > 0 and float(jnp.linalg.norm(x[3][tri])) > 0
    # the grains beyond the pentagon's vertex and edge: their foot points on its boundary
    for k in (spec.n - 2, spec.n - 3):
        foot, _, d = wl.foot_point(spec.walls[pent], params.walls[pent], st.pos[k][None],
                                   wl.offset(spec.walls[pent], params.walls[pent], st.t)[0])
        assert 0.15 < float(d[0]) < float(st.radius[k])
        assert float(jnp.max(jnp.abs(a[0][:, k] - b[0][:, k]))) <= RTOL * float(jnp.max(jnp.abs(b[0])))


@pytest.mark.parametrize("polygons", [False, True])
def test_near_wall_lists_with_padding(polygons):
    """Lists for some walls (the others every grain), padded with N: the same as the XLA
    pass over the same lists."""
    spec, params, st = _box(wall_model="virtual_grain", polygons=polygons)
    N = spec.n
    near = [np.flatnonzero(np.asarray(jax.jit(lambda s, k=k: wl.foot_point(spec.walls[k], params.walls[k], s.pos,
                                                                            jnp.zeros(3))[2])(st)) < 0.8)
            for k in range(len(spec.walls))]
    lists = tuple(None if k % 2 else jnp.asarray(np.concatenate([near[k], [N, N + 3]]), jnp.int32)
                  for k in range(len(spec.walls)))
    a, b = _passes(spec, params, st, lists)
    _check(a, b)


def test_sorter_steps_alike_on_both_paths():
    """The micro-sorter (virtual-grain rectangles and planes with near-wall lists, exits)
    for 1 000 steps: positions apart by round-off growth only, the same grains active."""
    scenes = bench_scenes()

    spec, params, st = scenes.sorter(120, dt=8e-4, log=lambda *a: None)
    assert spec.virtual_grain and st.wall_lists is not None
    roll = lambda sp: jax.jit(lambda s: jax.lax.scan(lambda q, _: (stp.step(sp, params, q), None), s, None, length=1000)[0])
    x, y = roll(spec.replace(kernel="xla"))(st), roll(spec.replace(kernel="fused"))(st)
    assert float(jnp.max(jnp.abs(x.pos - y.pos))) < 1e-10
    assert np.array_equal(np.asarray(x.active), np.asarray(y.active))
    _close(y.wall_force, x.wall_force, rtol=1e-9)


@pytest.mark.parametrize("tangential,polygons", [("viscous", False), ("history", False), ("viscous", True)])
def test_vmap_equals_each_copy_alone(tangential, polygons):
    spec, params, st = _box(wall_model="virtual_grain", tangential=tangential, polygons=polygons)
    sf = spec.replace(kernel="fused")
    scales = jnp.array([0.5, 1.0, 3.0])

    def f(s):
        p = params.replace(gamma_n=params.gamma_n * s, dt=params.dt * s)
        return wp.wall_pass(sf, p, st, st.pos.T, st.vel.T, st.omega.T, st.t * s, st.wall_history)

    out = jax.jit(jax.vmap(f))(scales)
    for k in range(3):
        one = jax.jit(f)(scales[k])
        for u, v in zip(jax.tree.leaves(out), jax.tree.leaves(one), strict=True):
            np.testing.assert_array_equal(np.asarray(u[k]), np.asarray(v))
    assert float(jnp.max(jnp.abs(out[0][0] - out[0][2]))) > 1e-3


@pytest.mark.parametrize("tangential,polygons", [("viscous", False), ("history", False), ("history", True)])
def test_derivatives_are_the_xla_passs_and_match_finite_differences(tangential, polygons):
    spec, params, st = _box(N=30, seed=2, tangential=tangential, polygons=polygons)
    rng = np.random.default_rng(5)
    dx = jnp.asarray(rng.normal(size=st.pos.shape)) * 1e-2
    dA = 1.0

    def f_of(sp):
        def f(x, A):
            p = params.replace(walls=(params.walls[0].replace(motion=params.walls[0].motion.replace(A=A)),)
                               + tuple(params.walls[1:]))
            s = st.replace(pos=x)
            out = wp.wall_pass(sp, p, s, x.T, s.vel.T, s.omega.T, s.t, s.wall_history)
            return (out[0], out[1], out[3]) + ((out[2],) if sp.history else ())
        return f

    f, f0 = f_of(spec.replace(kernel="fused")), f_of(spec.replace(kernel="xla"))
    A0 = params.walls[0].motion.A
    y, ty = jax.jit(lambda: jax.jvp(f, (st.pos, A0), (dx, dA)))()
    y0, ty0 = jax.jit(lambda: jax.jvp(f0, (st.pos, A0), (dx, dA)))()
    for u, v in zip(y + ty, y0 + ty0, strict=True):
        _close(u, v)
    h = 1e-6
    fd = [(p - m) / (2 * h) for p, m in zip(f(st.pos + h * dx, A0 + h * dA), f(st.pos - h * dx, A0 - h * dA), strict=True)]
    assert float(jnp.max(jnp.abs(ty[0]))) > 1.0
    for u, v in zip(ty, fd, strict=True):
        _close(u, v, rtol=1e-5)  # central differences: O(h^2) plus round-off / h
    w = jnp.asarray(rng.normal(size=y[0].shape))
    g = jax.jit(jax.grad(lambda x: jnp.sum(w * f(x, A0)[0])))(st.pos)
    g0 = jax.jit(jax.grad(lambda x: jnp.sum(w * f0(x, A0)[0])))(st.pos)
    _close(g, g0)


def test_a_new_parameter_value_does_not_retrace():
    spec, params, st = _box(N=16)
    sf = spec.replace(kernel="fused")
    f, traces = counting_traces(lambda p: wp.wall_pass(sf, p, st, st.pos.T, st.vel.T, st.omega.T, st.t, None)[0])
    a = f(params)
    b = f(params.replace(gamma_n=params.gamma_n * 2.0, dt=params.dt * 0.5, mu=params.mu * 0.5))
    assert len(traces) == 1 and float(jnp.max(jnp.abs(a - b))) > 0


def test_the_kernel_takes_every_tangential_law_on_the_fused_path_only():
    for tangential in ("none", "viscous", "history"):
        spec = _box(tangential=tangential, N=8)[0]
        assert wall_kernel.supports(spec.replace(kernel="fused"))
        assert not wall_kernel.supports(spec.replace(kernel="xla"))


@pytest.mark.parametrize("onset,polygons", [("touch", False), ("step", False), ("touch", True)])
def test_a_history_friction_bed_on_walls_steps_alike_on_both_paths(onset, polygons):
    """Grains in a box of planes and a rectangle lid (with ``polygons`` also a pentagon
    and a triangle, moving), one wall shaking, with the history spring at the walls and
    between the grains, 2 000 whole steps: positions apart by round-off growth only, the
    wall springs alike, and several of them loaded."""
    spec, params, st = _box(tangential="history", onset=onset, N=40, seed=3, polygons=polygons)
    params = params.replace(gravity=jnp.asarray([0.0, 0.0, -20.0]))  # a bed on the floor within the run
    st = stp.prepare(spec, params, st.replace(vel=0.1 * st.vel, omega=0.1 * st.omega))
    roll = lambda sp: jax.jit(lambda s: jax.lax.scan(lambda q, _: (stp.step(sp, params, q), None), s, None, length=2000)[0])
    x, y = roll(spec.replace(kernel="xla"))(st), roll(spec.replace(kernel="fused"))(st)
    assert float(jnp.max(jnp.abs(x.pos - y.pos))) < 1e-9
    _close(y.wall_history, x.wall_history, rtol=1e-7)
    assert int(jnp.sum(jnp.any(x.wall_history != 0, axis=-1))) >= 5


def test_float32_smoke():
    spec, params, st = _box(dtype="float32", wall_model="virtual_grain")
    a, b = _passes(spec, params, st)
    assert a[0].dtype == jnp.float32
    eps = float(np.finfo(np.float32).eps)
    for u, v in ((a[0], b[0]), (a[1], b[1]), (a[2], b[2])):
        _close(u, v, rtol=1e3 * eps)


def test_the_agreement_check_of_a_new_platform_passes_on_the_sorter():
    """wall_pass.fused_agreement, the check gpu_bench.py runs first on a GPU, on this
    backend's kernel: the sorter's walls (lists, virtual grains) agree to round-off."""
    scenes = bench_scenes()

    spec, params, st = scenes.sorter(120, dt=8e-4, log=lambda *a: None)
    r = wp.fused_agreement(spec, params, st, repeats=1)
    assert r["backend"] == "cpu" and r["walls"] == 4
    for k in ("force_rel_diff", "torque_rel_diff", "wall_force_rel_diff", "worst_overlap_rel_diff"):
        assert r[k] <= RTOL, (k, r[k])

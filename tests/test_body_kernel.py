"""The fused kernels of the clumps' body work (jaxdem.engine.kernels.bodies.cc) against
their XLA references (jaxdem.engine.rigid, the arithmetic of the XLA step): the torque
kick and the NO_SQUISH rotation on both of its cos/sin branches, the spheres placed and
moved with their bodies, and the wrench on the bodies with the second half kick, to
round-off in float64; each copy of a vmapped batch as it runs alone; jvp against the
reference's and central differences, grad through the kernels; float32; and a clump
sorter stepped 1 000 times on both paths.  The physics of the clump step on both paths:
tests/test_clump_dynamics.py."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from kernel_checks import counting_traces

from jaxdem.engine import rigid
from jaxdem.engine.kernels import body_kernel as bk
from jaxdem.engine.kernels import build as kb

pytestmark = pytest.mark.skipif(kb.available() is not None, reason=f"fused kernels unavailable: {kb.available()}")

EPS = float(jnp.finfo(jnp.float64).eps)
B, PER = 7, 3  # bodies, spheres per body


def _bodies(seed=0, dtype=jnp.float64):
    """Random bodies (unit q, L, torque, moments, pos, vel, force, mass) and their spheres
    (of, offsets, positions near R(q) s, active with two spheres of one body off)."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(B, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    of = np.repeat(np.arange(B), PER)
    off = rng.normal(scale=0.4, size=(B * PER, 3))
    pos = rng.normal(size=(B, 3))
    R = np.asarray(rigid.rotation_matrix(jnp.asarray(q)))
    active = np.ones(B * PER, bool)
    active[PER:2 * PER] = False  # body 1 has exited
    active[4 * PER + 1] = False
    d = dict(q=q, L=rng.normal(size=(B, 3)), torque=rng.normal(size=(B, 3)),
             I=rng.uniform(0.05, 0.3, size=(B, 3)), pos=pos, vel=rng.normal(size=(B, 3)), force=rng.normal(size=(B, 3)),
             mass=rng.uniform(0.5, 2.0, size=B), offset=off,
             pos_s=pos[of] + np.einsum("sij,sj->si", R[of], off) + 1e-3 * rng.normal(size=(B * PER, 3)),
             F=rng.normal(size=(B * PER, 3)), T=rng.normal(size=(B * PER, 3)))
    d = {k: jnp.asarray(v, dtype) for k, v in d.items()}
    d["mass_s"] = d["mass"][of]
    d.update(of=jnp.asarray(of, jnp.int32), active=jnp.asarray(active), first=jnp.asarray(np.arange(B) * PER, jnp.int32),
             a=jnp.asarray([0.3, -0.2, -1.0], dtype))
    return d


def _close(a, b, scale=None, tol=1e-13):
    a, b = np.asarray(a), np.asarray(b)
    s = np.max(np.abs(b)) if scale is None else scale
    assert np.max(np.abs(a - b)) <= tol * s, (np.max(np.abs(a - b)), s)


def _rot_args(d, dt):
    return (d["q"], d["L"], d["torque"], d["I"], jnp.asarray(dt, d["q"].dtype))


def _sph_args(d, h):
    return (d["pos"], d["vel"], d["q"], d["L"], d["I"], d["force"], d["torque"], d["mass"], d["of"], d["offset"],
            d["pos_s"], jnp.asarray(h, d["q"].dtype))


def _wr_args(d, dt, T=True):
    return (d["F"], d["T"] if T else None, d["pos_s"], d["active"], d["mass_s"], d["pos"], d["vel"], d["q"], d["L"],
            d["mass"], d["of"], d["first"], d["a"], jnp.asarray(dt, d["q"].dtype))


@pytest.mark.parametrize("dt", [1e-3, 0.15])
def test_rotation_equals_the_reference_on_both_branches(dt):
    """Small half angles (the short series) and half angles up to ~0.8 rad (the Taylor
    series of x/4 with two double-angle steps past 1/2): q' and L' as rigid's to
    round-off, and |q'| = 1."""
    d = _bodies()
    args = _rot_args(d, dt)
    L_half = rigid.torque_kick(d["q"], d["L"], d["torque"], 0.5 * dt)
    small = bool(rigid.small_angles(L_half, d["I"], dt))
    assert small == (dt == 1e-3)
    if not small:
        half = np.abs(np.asarray(L_half)) * dt / (2 * np.asarray(d["I"]))
        assert half.max() > 0.5  # the double-angle branch is taken
    q, L = bk._rotation(None, args)
    qr, Lr = bk._rotation_reference(None, args)
    _close(q, qr, tol=100 * EPS)
    _close(L, Lr, tol=100 * EPS)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(q), axis=1), 1.0, atol=4 * EPS)


@pytest.mark.parametrize("place,h", [(True, 0.0), (False, 0.0), (False, 5e-4), (True, 5e-4)])
def test_spheres_equal_the_reference(place, h):
    d = _bodies(1)
    args = _sph_args(d, h)
    out = bk._spheres(place, args)
    ref = bk._spheres_reference(place, args)
    for a, b in zip(out, ref, strict=True):
        _close(a, b, tol=20 * EPS)
    if not place:
        np.testing.assert_array_equal(np.asarray(out[0]), np.asarray(d["pos_s"]))


@pytest.mark.parametrize("with_torque", [True, False])
def test_wrench_equals_the_reference(with_torque):
    """The sums onto the bodies to round-off of their terms (|F| + m |a| per sphere): an
    exited body gets no body force, an inactive sphere no contact force."""
    d = _bodies(2)
    args = _wr_args(d, 4e-4, with_torque)
    out = bk._wrench(with_torque, args)
    ref = bk._wrench_reference(with_torque, args)
    scale = PER * (float(jnp.max(jnp.abs(d["F"]))) + float(jnp.max(d["mass"])) * float(jnp.max(jnp.abs(d["a"]))))
    for a, b in zip(out, ref, strict=True):
        _close(a, b, scale=scale, tol=50 * EPS)
    Fb = np.asarray(out[0])
    np.testing.assert_array_equal(Fb[1], 0.0)  # body 1 is out: no contact force, no body force


def test_a_vmapped_batch_equals_each_copy_alone():
    """Three copies in one call, one of them turning fast enough to take the other
    cos/sin branch: each equals its run alone (the branch is chosen per copy)."""
    ds = [_bodies(s) for s in (3, 4, 5)]
    dts = [1e-3, 5e-4, 0.05]
    stack = lambda trees: jax.tree.map(lambda *a: jnp.stack(a), *trees)  # noqa: E731
    rot = jax.vmap(lambda a: bk._rotation(None, a))(stack([_rot_args(d, t) for d, t in zip(ds, dts, strict=True)]))
    sph = jax.vmap(lambda a: bk._spheres(False, a))(stack([_sph_args(d, 0.5 * t) for d, t in zip(ds, dts, strict=True)]))
    wr = jax.vmap(lambda a: bk._wrench(True, a))(stack([_wr_args(d, t) for d, t in zip(ds, dts, strict=True)]))
    for k, (d, t) in enumerate(zip(ds, dts, strict=True)):
        for got, one in ((rot, bk._rotation(None, _rot_args(d, t))), (sph, bk._spheres(False, _sph_args(d, 0.5 * t))),
                         (wr, bk._wrench(True, _wr_args(d, t)))):
            for a, b in zip(got, one, strict=True):
                np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b))


def _chain(x, d, dt):
    """A step's body work through the kernels (rotation, placement, wrench) as a scalar of
    x = (a shift of L, a share of the spheres' velocities in their forces)."""
    q, L = bk._rotation(None, (d["q"], d["L"] + x[0], d["torque"], d["I"], dt))
    pos_s, vs, ws = bk._spheres(True, _sph_args({**d, "q": q, "L": L}, 0.0))
    Fb, Tb, vel, L = bk._wrench(True, _wr_args({**d, "q": q, "L": L, "pos_s": pos_s, "F": d["F"] + x[1] * vs}, dt))
    return jnp.sum(Fb * Tb) + jnp.sum(vel * L) + jnp.sum(ws * pos_s)


def test_derivatives_are_the_reference_and_finite_differences():
    """jvp of a chain of the three kernels equals central differences, and grad's
    contraction with a direction equals the jvp (reverse mode transposes the rule).  The
    data go in as arguments: closed over as constants, XLA's constant folding of the
    rotation's tangent expression takes minutes."""
    d = _bodies(6)
    dt = jnp.asarray(1e-2)
    f = jax.jit(_chain)
    x = (jnp.zeros((B, 3)), jnp.asarray(0.1))
    v = (jnp.asarray(np.random.default_rng(7).normal(size=(B, 3))), jnp.asarray(0.7))
    _, t = jax.jit(lambda x, v, d, dt: jax.jvp(lambda y: _chain(y, d, dt), (x,), (v,)))(x, v, d, dt)
    h = 1e-6
    plus = jax.tree.map(lambda a, b: a + h * b, x, v)
    minus = jax.tree.map(lambda a, b: a - h * b, x, v)
    fd = (f(plus, d, dt) - f(minus, d, dt)) / (2 * h)
    assert float(t) == pytest.approx(float(fd), rel=1e-6, abs=1e-8)
    g = jax.jit(jax.grad(_chain))(x, d, dt)
    assert float(jnp.sum(g[0] * v[0]) + g[1] * v[1]) == pytest.approx(float(t), rel=1e-12)


def test_float32_runs_and_is_close():
    d64, d32 = _bodies(8), _bodies(8, dtype=jnp.float32)
    for fn, a64, a32 in ((lambda a: bk._rotation(None, a), _rot_args(d64, 1e-3), _rot_args(d32, 1e-3)),
                         (lambda a: bk._spheres(True, a), _sph_args(d64, 0.0), _sph_args(d32, 0.0)),
                         (lambda a: bk._wrench(True, a), _wr_args(d64, 1e-3), _wr_args(d32, 1e-3))):
        for x, y in zip(fn(a32), fn(a64), strict=True):
            assert x.dtype == jnp.float32
            _close(x, y, scale=max(1.0, float(jnp.max(jnp.abs(y)))), tol=1e-5)


@pytest.mark.slow  # the pour and two compiles; the clump physics runs on both paths in tests/test_clump_dynamics.py
def test_a_clump_sorter_steps_alike_on_both_paths():
    """240 aspect-2 rods in the baseline chamber (walls, exits, the cell list), 1 000 steps
    from a pour: the bodies and the spheres on the fused path as on the XLA path, to the
    round-off that 1 000 steps of contacts grow (measured ~1e-12), with the same clumps in
    the scene."""
    from jax import lax

    from jaxdem.engine import step as stp
    from jaxdem.scene.build import build, channel_state
    from jaxdem.scene.channel import resolve
    from jaxdem.scene.pour import pour

    cfg = resolve({"channel": {"frequency_hz": 5.0, "N": 60}, "species": [{"name": "rod", "aspect": 2.0}],
                   "scene": {"dt": 5e-4}, "run": {"progress": False}})
    spec, params, ch, N, _ = build(cfg)
    assert spec.kernel == "fused" and spec.n_bodies == 60
    g = pour(cfg, spec, params, ch, N, log=lambda *a: None)
    st = channel_state(cfg, spec, g["pos"], g["vel"], g["omega"], q=g.get("q"), seed=0)
    st = stp.prepare(spec, params, st)

    def roll(sp):
        return jax.jit(lambda s: lax.scan(lambda c, _: (stp.step(sp, params, c), None), s, None, length=1000)[0])(st)

    a, b = roll(spec), roll(spec.replace(kernel="xla"))
    np.testing.assert_array_equal(np.asarray(a.active), np.asarray(b.active))
    assert float(jnp.max(jnp.abs(b.bodies.vel))) > 0.01  # the rods move
    for k in ("pos", "vel", "q", "L"):
        x, y = np.asarray(getattr(a.bodies, k)), np.asarray(getattr(b.bodies, k))
        assert np.max(np.abs(x - y)) <= 1e-9 * max(1.0, np.max(np.abs(y))), k
    np.testing.assert_allclose(np.asarray(a.pos), np.asarray(b.pos), rtol=0, atol=1e-9)


def test_a_new_parameter_value_does_not_retrace():
    """A clump gas on the fused path: stepping with another dt, stiffness and friction reuses the
    compiled step (the kernels take them as arrays, not attributes)."""
    import jaxdem as jd
    from jaxdem.engine import clump_step
    from jaxdem.engine import step as stp
    from jaxdem.scene.clumps import line_template

    spec = jd.SceneSpec(n=6, n_bodies=2, normal="hertz", damping="dashpot", tangential="viscous", kernel="fused",
                        max_overlap=None)
    p = jd.make_params(spec, dt=2e-4, gravity=(0.0, 0.0, 0.0), hertz_k=1e5, gamma_n=10.0, mu=0.5, gamma_t=5.0)
    st = clump_step.make_clump_state(spec, [line_template(2.0, n=3)], [0, 0], [[0.0, 0.0, 0.0], [0.0, 0.9, 0.0]],
                                     vel=[[0.0, 0.5, 0.0], [0.0, -0.5, 0.0]])
    st = stp.prepare(spec, p, st)
    go, traces = counting_traces(lambda p, s: jax.lax.scan(lambda c, _: (stp.step(spec, p, c), None), s, None,
                                                           length=50)[0])

    a = go(p, st)
    b = go(p.replace(dt=jnp.asarray(1e-4), Y=p.Y * 2, mu=jnp.asarray(p.mu) * 0.5), st)
    assert len(traces) == 1
    assert not np.allclose(np.asarray(a.bodies.pos), np.asarray(b.bodies.pos))

"""The fused pair kernel (``contact.kernel = "fused"``, jaxdem.engine.kernels) against the
XLA pass it replaces, which stays the reference.

* Every law the kernel covers (normal x damping, with and without friction, onset
  "touch" and "step", with and without the clamp) on a dense two-material gas with unlike
  radii: forces, torques and the worst overlap equal the XLA pass's to 1e-12 relative
  (float64; the two sum each grain's contacts in different orders, so they agree to
  round-off, not bit for bit).  Spheres of one clump do not touch on either path.
* The micro-sorter (walls, exits) and the two-species mixture as scenes build them:
  the pass to 1e-12, and 1 000 whole steps whose positions differ by round-off growth only.
* A batch flattened into one list (per-copy constants and dt) equals each copy alone;
  ``vmap`` over the single pass equals a loop.
* Derivatives are the XLA pass's (jax.custom_jvp): jvp equal to it, and to central
  finite differences; reverse mode works.  A parameter value changes without a retrace.
* float32 smoke test; bad choices are refused with the field named.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from kernel_checks import bench_scenes, close, counting_traces

import jaxdem as jd
from jaxdem.engine import pairs as pp
from jaxdem.engine import step as stp
from jaxdem.engine.contact.geometry import Constants
from jaxdem.engine.kernels import build as kb
from jaxdem.engine.kernels import laws
from jaxdem.scene.build import build
from jaxdem.scene.channel import resolve
from jaxdem.scene.reader import ConfigError

pytestmark = pytest.mark.skipif(kb.available() is not None, reason=f"fused kernels unavailable: {kb.available()}")

EPS64 = float(np.finfo(np.float64).eps)
RTOL = 1e-12  # about 5e3 eps: round-off of sums of ~10 contacts of forces ~1e2 that cancel


def _close(a, b, rtol=RTOL):
    close(a, b, rtol)


def _gas(normal="hertz", damping="dashpot", tangential="viscous", onset="touch", clamp=True, N=40, dtype="float64",
         seed=0):
    """A dense gas of N grains of two materials and unlike radii, all pairs, random
    velocities and spins: (spec, params, state)."""
    spec = jd.SceneSpec(n=N, normal=normal, damping=damping, tangential=tangential, onset=onset, clamp_normal=clamp,
                        neighbor="all_pairs", n_materials=2, dtype=dtype, max_radius=0.55)
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 3.2, (N, 3))
    mat = np.arange(N) % 2
    m2 = lambda a, b, c: np.array([[a, b], [b, c]])
    params = jd.make_params(spec, dt=2e-4, Y=np.array([2.7e5, 1.5e5]), poisson=np.array([0.3, 0.25]),
                            k_n=m2(1e5, 8e4, 6e4), gamma_n=m2(15.0, 10.0, 5.0), e=m2(0.7, 0.6, 0.8),
                            A_visc=m2(1e-3, 2e-3, 3e-3), gamma_t=m2(7.5, 5.0, 2.5), mu=m2(0.5, 0.3, 0.4),
                            k_t=m2(2e4, 1.5e4, 1e4))
    st = jd.make_state(spec, pos=pos, vel=rng.normal(0, 1.0, (N, 3)), omega=rng.normal(0, 2.0, (N, 3)),
                       radius=rng.uniform(0.4, 0.55, N), material=mat, seed=seed)
    return spec, params, st


def _args(spec, params, st, body=None, seed=0):
    """The fused pass's arguments; with a history law, random springs (some longer than
    the Coulomb cap allows) and half-step velocities apart from the predicted ones."""
    g = pp.Grains.of(st)._replace(body=body)
    pairs = pp.pair_list(spec, st)
    ps = pairs.static if pairs.static is not None else pp.PairStatic.of(pairs, g.radius, g.mass, spec.n)
    hist = half = None
    if spec.history:
        rng = np.random.default_rng(seed)
        hist = jnp.asarray(rng.normal(0, 3e-3, (ps.i.shape[0], 3)), st.pos.dtype)
        if spec.touch_onset:
            half = (st.vel.T * 0.9 + 0.05, st.omega.T * 1.1)
    return (params, g, st.pos.T, st.vel.T, st.omega.T, ps, hist, half)


def _both(spec, args, B=1, batched=False):
    key = (spec.replace(kernel="fused"), B, batched)
    fused = jax.jit(lambda a: pp._fused(key, a))(args)
    ref = jax.jit(lambda a: pp._fused_reference(key, a))(args)
    return fused, ref


LAWS = [(n, d, "viscous", "touch", True) for n in ("hertz", "linear") for d in ("none", "dashpot", "tsuji", "brilliantov")]
LAWS += [("linear", "dashpot_e", "viscous", "touch", True), ("hertz", "dashpot", "none", "step", False),
         ("hertz", "dashpot", "viscous", "step", True), ("linear", "dashpot", "viscous", "touch", False),
         ("hertz", "tsuji", "none", "touch", False)]
# the default run takes the production job's laws and one of each other kind; the slow run all
LAWS += [("hertz", "dashpot", "history", "touch", True), ("hertz", "dashpot", "history", "step", False),
         ("linear", "tsuji", "history", "touch", False)]
FAST = {("hertz", "dashpot", "viscous", "touch", True), ("linear", "dashpot_e", "viscous", "touch", True),
        ("hertz", "dashpot", "none", "step", False), ("hertz", "dashpot", "history", "touch", True)}
LAWS = [c if c in FAST else pytest.param(*c, marks=pytest.mark.slow) for c in LAWS]


@pytest.mark.parametrize("normal,damping,tangential,onset,clamp", LAWS)
def test_every_law_equals_the_xla_pass(normal, damping, tangential, onset, clamp):
    spec, params, st = _gas(normal, damping, tangential, onset, clamp)
    args = _args(spec, params, st)
    (F, T, top, pick, h), (F0, T0, top0, _, h0) = _both(spec, args)
    assert float(jnp.max(jnp.abs(F0))) > 1.0 and float(top0[0]) > 0.05  # real, overlapping contacts
    _close(F, F0)
    if tangential != "none":
        assert float(jnp.max(jnp.abs(T0))) > 1e-3
        _close(T, T0)
    else:
        assert float(jnp.max(jnp.abs(T))) == 0.0
    _close(top, top0)
    if spec.history:
        assert float(jnp.max(jnp.abs(h0))) > 1e-3 and h.shape == args[6].shape
        _close(h, h0)
    # the worst overlap's grain, as guard.worst finds it from the XLA pass
    rel = pp._pair_forces(spec, lambda *a: Constants(params, *a), params.dt, pp.Grains.of(st), st.pos.T, st.vel.T,
                          st.omega.T, pp.pair_list(spec, st), args[6], spec.n, True, args[7])[3]
    assert int(pick[0]) == int(pp.worst(rel, pp.pair_list(spec, st).i)[1])


def test_spheres_of_one_clump_do_not_touch():
    spec, params, st = _gas()
    body = jnp.arange(spec.n, dtype=jnp.int32) // 2  # grains 2k and 2k+1 one body
    (F, T, _, _, _), (F0, T0, _, _, _) = _both(spec, _args(spec, params, st, body))
    _close(F, F0)
    _close(T, T0)
    (Fa, _, _, _, _), _ = _both(spec, _args(spec, params, st))
    assert float(jnp.max(jnp.abs(Fa - F))) > 1.0  # the mask matters here


@pytest.fixture(scope="module")
def sorter():
    scenes = bench_scenes()

    spec, params, st = scenes.sorter(120, dt=8e-4, log=lambda *a: None)
    rng = np.random.default_rng(3)
    st = st.replace(vel=st.vel + 0.3 * rng.normal(size=st.vel.shape), omega=st.omega + 0.5 * rng.normal(size=st.vel.shape))
    return spec.replace(kernel="xla"), params, st


@pytest.mark.slow
def test_sorter_pass_and_steps_equal_the_xla_path(sorter):
    spec, params, st = sorter
    assert spec.exits is not None and spec.virtual_grain and spec.touch_onset
    sf = spec.replace(kernel="fused")
    run = lambda sp: jax.jit(lambda p, s: pp.pair_pass(sp, p, s, s.pos.T, s.vel.T, s.omega.T, pp.pair_list(sp, s), None))
    a, b = run(spec)(params, st), run(sf)(params, st)
    _close(b[0], a[0])
    _close(b[1], a[1])
    _close(b[3][0], a[3][0])
    assert int(b[3][1]) == int(a[3][1])
    n = 1000
    roll = lambda sp: jax.jit(lambda s: jax.lax.scan(lambda q, _: (stp.step(sp, params, q), None), s, None, length=n)[0])
    x, y = roll(spec)(st), roll(sf)(st)
    # chaotic growth of round-off over 0.8 time units (lambda_1 ~ 6): 1e-16 -> ~1e-14
    assert float(jnp.max(jnp.abs(x.pos - y.pos))) < 1e-10
    assert np.array_equal(np.asarray(x.active), np.asarray(y.active))


def test_mixture_pass_equals_the_xla_path():
    cfg = {"channel": {"N": 60, "frequency_hz": 9.2},
           "species": [{"name": "wheat", "fraction": 0.5, "diameter": 1.0, "density": 1.0},
                       {"name": "chaff", "fraction": 0.5, "diameter": 0.8, "density": 0.5, "mu": 0.3, "mu_wall": 0.4}]}
    spec, params, *_ = build(resolve(cfg))
    assert spec.kernel == "fused" and spec.n_materials == 3
    from jaxdem.scene import geometry as geo

    ch = build(resolve(cfg))[2]
    rng = np.random.default_rng(0)
    pos = geo.pour_lattice(ch, spec.n, z0=1.0, seed=0)
    pos = pos.mean(0) + 0.75 * (pos - pos.mean(0))  # squeezed: contacts
    mat = np.arange(spec.n) % 2
    st = jd.make_state(spec, pos=pos, vel=rng.normal(0, 1, (spec.n, 3)), omega=rng.normal(0, 1, (spec.n, 3)),
                       radius=np.where(mat == 0, 0.5, 0.4), material=mat, seed=0)
    st = stp.prepare(spec.replace(kernel="xla"), params, st)
    (F, T, top, _, _), (F0, T0, top0, _, _) = _both(spec, _args(spec, params, st))
    assert float(jnp.max(jnp.abs(F0))) > 1.0 and float(top0[0]) > 0.01
    _close(F, F0)
    _close(T, T0)
    _close(top, top0)


def _squeezed(cfg, seed=0):
    """(spec (XLA pass), params, prepared state) of a scene file's scene, its grains on
    the pour lattice squeezed toward their centre (contacts from the first step) and
    moving at random (experiments/bench/scenes.squeezed)."""
    scenes = bench_scenes()

    spec, params, st = scenes.squeezed(cfg, seed)
    assert spec.kernel == "fused"
    return spec.replace(kernel="xla"), params, st


MIX = [{"name": "wheat", "fraction": 0.5, "diameter": 1.0, "density": 1.0},
       {"name": "chaff", "fraction": 0.5, "diameter": 0.8, "density": 0.5}]


@pytest.mark.slow
@pytest.mark.parametrize("cfg", [
    {"channel": {"kind": "zigzag", "k": 2, "N": 160, "frequency_hz": 7.5, "feed_rate": 50.0}, "species": MIX,
     "scene": {"dt": 4e-4}},
    {"channel": {"N": 120, "frequency_hz": 8.0}, "contact": {"tangential": "history"}},
], ids=["zigzag_chain", "history_friction"])
def test_scenes_step_alike_on_both_paths(cfg):
    """A zigzag chain of two chambers with the mixture, and the sorter with history
    springs: 1 000 whole steps on the fused path end where the XLA path's do, to
    round-off growth, with the same grains active and the same exits."""
    spec, params, st = _squeezed(cfg)
    n = 1000
    roll = lambda sp: jax.jit(lambda s: jax.lax.scan(lambda q, _: (stp.step(sp, params, q), None), s, None, length=n)[0])
    x, y = roll(spec)(st), roll(spec.replace(kernel="fused"))(st)
    assert float(jnp.max(jnp.abs(x.pos - st.pos))) > 0.05  # the grains moved
    assert float(jnp.max(jnp.abs(x.pos - y.pos))) < 1e-9
    assert np.array_equal(np.asarray(x.active), np.asarray(y.active))
    if spec.history:
        assert float(jnp.max(jnp.abs(x.history))) > 1e-4
        assert float(jnp.max(jnp.abs(x.history - y.history))) < 1e-9
        assert float(jnp.max(jnp.abs(x.wall_history))) > 1e-4  # the walls' springs, by the wall kernel on the fused path
        assert float(jnp.max(jnp.abs(x.wall_history - y.wall_history))) < 1e-9


def _stack(trees):
    return jax.tree.map(lambda *a: jnp.stack(a), *trees)


def test_a_flattened_batch_equals_each_copy_alone():
    spec, params, st = _gas()
    sf = spec.replace(kernel="fused")
    ps = [params.replace(gamma_n=params.gamma_n * s, mu=params.mu * (2 - s), dt=params.dt * s) for s in (0.5, 1.0, 1.5)]
    sts = [st.replace(vel=st.vel * s) for s in (1.0, -0.5, 2.0)]
    pb, sb = _stack(ps), _stack(sts)
    F, T, _, (top, pick) = jax.jit(lambda p, s: pp.batched_pair_pass(sf, p, s, s.pos, s.vel, s.omega))(pb, sb)
    F0, T0, _, (top0, _) = jax.jit(lambda p, s: pp.batched_pair_pass(spec, p, s, s.pos, s.vel, s.omega))(pb, sb)
    _close(F, F0)
    _close(T, T0)
    _close(top, top0)
    one = jax.jit(lambda p, s: pp.pair_pass(sf, p, s, s.pos.T, s.vel.T, s.omega.T, pp.pair_list(sf, s), None))
    for b in range(3):
        f, t, _, (tp, pk) = one(ps[b], sts[b])
        _close(F[b], f.T)
        _close(T[b], t.T)
        assert float(top[b]) == float(tp) and int(pick[b]) == int(pk)


def test_vmap_over_the_single_pass_equals_a_loop():
    spec, params, st = _gas()
    sf = spec.replace(kernel="fused")
    scales = jnp.array([0.5, 1.0, 3.0])
    f = lambda s: pp.pair_pass(sf, params.replace(gamma_n=params.gamma_n * s), st, st.pos.T, st.vel.T, st.omega.T,
                               pp.pair_list(sf, st), None)[0]
    Fv = jax.jit(jax.vmap(f))(scales)
    for k in range(3):
        _close(Fv[k], jax.jit(f)(scales[k]))
    assert float(jnp.max(jnp.abs(Fv[0] - Fv[2]))) > 1e-3


def _pass_of(spec, params, st):
    def f(x, gamma_n):
        s = st.replace(pos=x)
        p = params.replace(gamma_n=gamma_n)
        return pp.pair_pass(spec, p, s, x.T, s.vel.T, s.omega.T, pp.pair_list(spec, s), None)[0]
    return f


def test_derivatives_are_the_xla_passs_and_match_finite_differences():
    spec, params, st = _gas(N=24, seed=2)
    sf = spec.replace(kernel="fused")
    rng = np.random.default_rng(5)
    dx = jnp.asarray(rng.normal(size=st.pos.shape))
    dg = jnp.ones_like(params.gamma_n)
    f, f0 = _pass_of(sf, params, st), _pass_of(spec, params, st)
    y, ty = jax.jit(lambda: jax.jvp(f, (st.pos, params.gamma_n), (dx, dg)))()
    y0, ty0 = jax.jit(lambda: jax.jvp(f0, (st.pos, params.gamma_n), (dx, dg)))()
    _close(y, y0)
    _close(ty, ty0)
    h = 1e-6
    fd = (f(st.pos + h * dx, params.gamma_n + h * dg) - f(st.pos - h * dx, params.gamma_n - h * dg)) / (2 * h)
    assert float(jnp.max(jnp.abs(ty))) > 1.0
    _close(ty, fd, rtol=1e-5)  # central differences: O(h^2) plus round-off / h
    w = jnp.asarray(rng.normal(size=y.shape))
    g = jax.jit(jax.grad(lambda x: jnp.sum(w * f(x, params.gamma_n))))(st.pos)
    g0 = jax.jit(jax.grad(lambda x: jnp.sum(w * f0(x, params.gamma_n))))(st.pos)
    _close(g, g0)


def test_a_new_parameter_value_does_not_retrace():
    spec, params, st = _gas(N=16)
    sf = spec.replace(kernel="fused")
    f, traces = counting_traces(lambda p: pp.pair_pass(sf, p, st, st.pos.T, st.vel.T, st.omega.T, pp.pair_list(sf, st),
                                                       None)[0])
    a = f(params)
    b = f(params.replace(gamma_n=params.gamma_n * 2.0, dt=params.dt * 0.5))
    assert len(traces) == 1 and float(jnp.max(jnp.abs(a - b))) > 0


def test_float32_smoke():
    spec, params, st = _gas(dtype="float32", N=24)
    (F, T, top, _, _), (F0, T0, top0, _, _) = _both(spec, _args(spec, params, st))
    assert F.dtype == jnp.float32 and T.dtype == jnp.float32
    eps = float(np.finfo(np.float32).eps)
    _close(F, F0, rtol=1e3 * eps)
    _close(T, T0, rtol=1e3 * eps)
    _close(top, top0, rtol=10 * eps)


def test_bad_choices_name_the_field(monkeypatch):
    base = {"channel": {"N": 30, "frequency_hz": 5.0}}
    with pytest.raises(ConfigError, match=r"contact.kernel = \"fused\".*contact.normal = 'wca'"):
        build(resolve(dict(base, contact={"kernel": "fused", "normal": "wca", "damping": "none"})))
    with pytest.raises(ConfigError, match="contact.kernel"):
        build(resolve(dict(base, contact={"kernel": "fast"})))
    assert build(resolve(dict(base, contact={"normal": "wca", "damping": "none"})))[0].kernel == "xla"  # auto falls back
    assert build(resolve(dict(base, contact={"kernel": "xla"})))[0].kernel == "xla"
    with pytest.raises(ValueError, match="spec.kernel = 'fused'.*normal = 'wca'"):
        jd.SceneSpec(n=4, normal="wca", kernel="fused")
    assert laws.unsupported(jd.SceneSpec(n=4)) is None
    # no compiler: auto takes the XLA pass, fused says why
    monkeypatch.setattr(kb, "available", lambda: "no C++ compiler: 'none' is not on PATH")
    assert kb.resolve("auto", jd.SceneSpec(n=4)) == "xla"
    with pytest.raises(ValueError, match="no C\\+\\+ compiler"):
        kb.resolve("fused", jd.SceneSpec(n=4))
    monkeypatch.setenv("CXX", "no-such-compiler-here")
    with pytest.raises(kb.KernelUnavailable, match="no-such-compiler-here"):
        kb.library_path()


def test_the_gpu_lowering_check_knows_the_pair_kernel_runs_on_both_platforms():
    """The fused pair pass is a jaxdem custom call that the CUDA library registers too
    (pairs.cu): the GPU lowering check does not flag it (tests/test_gpu_lowering.py shows
    it flagging the CPU-only rebuild kernel)."""
    from jaxdem.engine.backend import cpu_only_calls, custom_calls

    spec, params, st = _gas(N=8)
    f = lambda sp: jax.jit(lambda p, s: pp.pair_pass(sp, p, s, s.pos.T, s.vel.T, s.omega.T, pp.pair_list(sp, s), None)[0])
    low = f(spec.replace(kernel="fused")).trace(params, st).lower()
    assert "jaxdem_pair_pass_f64" in custom_calls(low) and cpu_only_calls(low) == []
    assert not any(c.startswith("jaxdem_") for c in custom_calls(f(spec).trace(params, st).lower()))


def test_the_kernel_choice_is_not_part_of_any_cache_key_or_fingerprint():
    """The two passes agree to round-off: a pour, a run checkpoint or a search made with one
    carries on with the other."""
    from jaxdem.scene.pour import pour_key
    from jaxdem.studies import sorter
    from jaxdem.studies.critical import search
    from jaxdem.studies.design import command as design

    base = {"channel": {"N": 30, "frequency_hz": 5.0}}
    a, b = resolve(base), resolve(dict(base, contact={"kernel": "xla"}))
    assert a["contact"]["kernel"] == "auto" and b["contact"]["kernel"] == "xla"
    assert pour_key(a, 30) == pour_key(b, 30)
    assert sorter._fingerprint(a) == sorter._fingerprint(b)
    assert search._fingerprint(a, {"bracket_hz": [4, 12]}) == search._fingerprint(b, {"bracket_hz": [4, 12]})
    assert design._fingerprint(a) == design._fingerprint(b)
    assert sorter._fingerprint(a) != sorter._fingerprint(resolve(dict(base, contact={"onset": "step"})))

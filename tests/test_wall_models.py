"""The two wall models (``contact.wall_model``, jaxdem.engine.wall_pass) against known answers.

A grain (d = m = 1, R = 1/2) meets the plane z = 0.

* ``flat``: R_eff = R, m_eff = m, so K_wall = hertz_k sqrt(2) and the dashpot takes m.
* ``virtual_grain`` (thesis Sec. 3.4.2): a copy of the grain touching the wall, R_eff = R/2,
  m_eff = m/2, so K_wall = hertz_k (the pair's) and the dashpot takes m/2.

In both the grain's inertia is its own m: the wall does not move back.  The impact is
then m xi'' = -K xi^{3/2} - gamma_n m_eff xi', integrated by scipy (tests/ode_reference.py),
and on an incline the grain rolls with the contact point at its lever arm l from the
centre: l = R - xi (flat, the foot point) or l = (d + R)/2 = R - xi/2 (virtual grain, the
pair's contact point R_i/(R_i + R_j) of the way to the virtual grain's centre):

    a = g sin(theta) / (1 + (2/5) (R / l)^2),   xi = (m g cos(theta) / K_wall)^{2/3}.

Tolerances: t_c, xi_max and e to 1e-3 at >= 400 steps per contact (velocity Verlet's
O(dt^2) error is ~1e-5 there); the rolling acceleration to 1e-4 relative (a constant force:
what is measured is the contact model).  float64 throughout, plus one float32 run.
"""

import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import run, timestep
from jaxdem.engine import walls as wl
from jaxdem.engine.contact.geometry import hertz_prefactor
from jaxdem.verify import analytic as an
from tests.ode_reference import impact

R = 0.5
HERTZ_K = 1e5
GAMMA_N = 20.0
MODELS = {"flat": (R, 1.0), "virtual_grain": (0.5 * R, 0.5)}  # R_eff, m_eff (m = 1)


def _crossings(t, y):
    s = y > 0
    ks = np.flatnonzero(np.diff(s.astype(int)))
    return np.array([t[k] - y[k] * (t[k + 1] - t[k]) / (y[k + 1] - y[k]) for k in ks])


def _impact(model, v0, damping, steps_per_contact=400, dtype="float64"):
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    # unclamped: the contact ends where xi returns to 0, where the records measure it
    spec = jd.SceneSpec(n=1, normal="hertz", damping=damping, tangential="none", walls=(ws,), wall_model=model,
                        clamp_normal=False, dtype=dtype)
    R_eff, m_eff = MODELS[model]
    p0 = jd.make_params(spec, dt=1.0, gravity=(0.0, 0.0, 0.0), hertz_k=HERTZ_K, gamma_n=GAMMA_N, walls=(wp,))
    K = float(hertz_prefactor(p0, 0, 0, R_eff))
    tc = float(an.hertz_contact_duration(1.0, K, v0))  # the grain's inertia: m = 1
    dt = tc / steps_per_contact
    p = jd.make_params(spec, dt=dt, gravity=(0.0, 0.0, 0.0), hertz_k=HERTZ_K, gamma_n=GAMMA_N, walls=(wp,))
    z0 = R + 0.3 * v0 * dt
    st0 = jd.make_state(spec, pos=[[0.0, 0.0, z0]], vel=[[0.0, 0.0, -v0]])
    n = int(1.4 * steps_per_contact)
    st, rec = run.simulate(spec, p, st0, n, record_every=1, observables=("pos",))
    t = np.arange(0, n + 1) * dt
    xi = R - np.r_[z0, rec["pos"][:, 0, 2].astype(np.float64)]
    return spec, p, st0, K, m_eff, st, t, xi


def _measured(t, xi, st, v0):
    c = _crossings(t, xi)
    assert len(c) == 2, c
    k = int(np.argmax(xi))
    y0, y1, y2 = xi[k - 1], xi[k], xi[k + 1]
    peak = y1 - 0.125 * (y0 - y2) ** 2 / (y0 - 2 * y1 + y2)
    return c[1] - c[0], peak, float(st.vel[0, 2]) / v0


@pytest.mark.parametrize("model", list(MODELS))
def test_elastic_impact_against_hertz_theory(model):
    """No damping: t_c, xi_max from the closed forms with the model's K_wall, m = 1; e = 1."""
    v0 = 1.0
    _, _, _, K, _, st, t, xi = _impact(model, v0, "none")
    np.testing.assert_allclose(K, HERTZ_K * (np.sqrt(2.0) if model == "flat" else 1.0), rtol=1e-12)
    tc, xm, e = _measured(t, xi, st, v0)
    np.testing.assert_allclose(tc, float(an.hertz_contact_duration(1.0, K, v0)), rtol=1e-3)
    np.testing.assert_allclose(xm, float(an.hertz_peak_overlap(1.0, K, v0)), rtol=1e-3)
    np.testing.assert_allclose(e, 1.0, rtol=1e-6)


@pytest.mark.parametrize("model", list(MODELS))
@pytest.mark.parametrize("v0", [0.3, 2.0])
def test_damped_impact_against_the_ode(model, v0):
    """Hertz + dashpot (unclamped): t_c, xi_max and e against scipy's integral of
    m xi'' = -K xi^{3/2} - gamma_n m_eff xi'; the two models differ by far more."""
    _, _, _, K, m_eff, st, t, xi = _impact(model, v0, "dashpot")
    tc, xm, e = _measured(t, xi, st, v0)
    ref = impact(lambda x, xd: K * x**1.5 + GAMMA_N * m_eff * xd, 1.0, v0)
    assert abs(tc / ref.t_c - 1.0) < 1e-3, (tc, ref.t_c)
    assert abs(xm / ref.xi_max - 1.0) < 1e-3, (xm, ref.xi_max)
    assert abs(e - ref.e) < 1e-3, (e, ref.e)
    other = "flat" if model == "virtual_grain" else "virtual_grain"
    K_o, m_o = HERTZ_K * (np.sqrt(2.0) if other == "flat" else 1.0), MODELS[other][1]
    ref_o = impact(lambda x, xd: K_o * x**1.5 + GAMMA_N * m_o * xd, 1.0, v0)
    assert abs(ref_o.e - ref.e) > 0.02  # the wall model is resolved by the test


def test_time_step_check_uses_the_wall_models_contact_time():
    """The dt check's shortest contact (engine.timestep.contact_time) is the measured one:
    with the virtual grain's softer K_wall the wall contact lasts 2^{1/5} longer."""
    v0 = 1.0
    tcs = {}
    for model in MODELS:
        spec, p, st0, K, _, st, t, xi = _impact(model, v0, "none")
        tcs[model] = timestep.contact_time(spec, p, st0, v0)
        np.testing.assert_allclose(tcs[model], _measured(t, xi, st, v0)[0], rtol=2e-3)
    np.testing.assert_allclose(tcs["virtual_grain"] / tcs["flat"], 2.0**0.2, rtol=1e-3)


def test_float32_smoke_virtual_grain_impact():
    v0 = 1.0
    _, _, _, K, _, st, t, xi = _impact("virtual_grain", v0, "none", dtype="float32")
    assert st.pos.dtype == np.float32 and np.all(np.isfinite(np.asarray(st.vel)))
    tc, xm, _ = _measured(t, xi, st, v0)
    np.testing.assert_allclose(tc, float(an.hertz_contact_duration(1.0, K, v0)), rtol=2e-3)


THETA = np.deg2rad(10.0)


@pytest.mark.parametrize("model", list(MODELS))
@pytest.mark.parametrize("tangential,kw", [("viscous", dict(gamma_t=100.0)), ("history", dict(gamma_t=50.0, k_t=1e4))])
def test_rolling_on_an_incline_with_the_models_lever_arm(model, tangential, kw):
    """a = g sin / (1 + 0.4 (R/l)^2) to 1e-4 with l = R - xi (flat) or R - xi/2 (virtual
    grain), and the contact point rolls: v_x = l omega_y up to the viscous law's slip."""
    dt, t_end, t_fit = 1e-4, 2.0, 1.0
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    spec = jd.SceneSpec(n=1, normal="hertz", damping="dashpot", tangential=tangential, walls=(ws,), wall_model=model)
    p = jd.make_params(spec, dt=dt, gravity=jd.gravity_incline(THETA), hertz_k=HERTZ_K, gamma_n=20.0, mu=0.5,
                       walls=(wp,), **kw)
    K = float(hertz_prefactor(p, 0, 0, MODELS[model][0]))
    xi = (np.cos(THETA) / K) ** (2.0 / 3.0)
    lever = R - (xi if model == "flat" else 0.5 * xi)
    st = jd.make_state(spec, pos=[[0.0, 0.0, R - xi]], vel=[[-0.3, 0.0, 0.0]])
    _, rec = run.simulate(spec, p, st, int(round(t_end / dt)), record_every=50,
                          observables=("t", "vel", "omega"), chunk_steps=20000)
    late = rec["t"] >= t_fit - 1e-12
    vx = rec["vel"][late, 0, 0]
    a = -np.polyfit(rec["t"][late], vx, 1)[0]
    a_ref = np.sin(THETA) / (1.0 + 0.4 * (R / lever) ** 2)
    assert abs(a / a_ref - 1.0) < 1e-4, (a, a_ref, a / a_ref - 1.0)
    slip = vx - lever * rec["omega"][late, 0, 1]
    if tangential == "viscous":
        np.testing.assert_allclose(-slip, (np.sin(THETA) - a_ref) / kw["gamma_t"], rtol=1e-3)
    else:
        assert np.max(np.abs(slip)) < 1e-6 * np.max(np.abs(vx))


def test_channel_scenes_default_to_the_virtual_grain_and_general_scenes_to_flat():
    """The default follows the scene kind; either may be chosen; a typo names the field."""
    import tomllib
    from pathlib import Path

    from jaxdem.scene import ConfigError, load_scene, resolve_channel
    from jaxdem.scene.build import build
    from jaxdem.studies.sorter import modelling_choices

    repo = Path(__file__).resolve().parents[1]
    cfg = tomllib.loads((repo / "configs" / "baseline.toml").read_text())
    for given, want in [(None, "virtual_grain"), ("flat", "flat"), ("virtual_grain", "virtual_grain")]:
        c = {k: dict(v) for k, v in cfg.items()}
        if given:
            c.setdefault("contact", {})["wall_model"] = given
        r = resolve_channel(c)
        spec, _, channel, _, _ = build(r)
        assert spec.wall_model == want and modelling_choices(r, channel)["wall_model"] == want
    c = {k: dict(v) for k, v in cfg.items()}
    c.setdefault("contact", {})["wall_model"] = "virtual"
    with pytest.raises(ConfigError, match=r"contact.wall_model.*'virtual_grain'"):
        resolve_channel(c)
    s = load_scene(repo / "configs" / "validation" / "hertz_impact_wall.toml")
    assert s.spec.wall_model == "flat"
    s = load_scene(repo / "configs" / "validation" / "hertz_impact_wall.toml", overrides=["contact.wall_model='virtual_grain'"])
    assert s.spec.wall_model == "virtual_grain"


@pytest.mark.parametrize("tangential", ["viscous", "history"])
def test_the_virtual_grain_is_the_pair_law_with_a_copy_behind_the_wall(tangential):
    """The thesis's construction, checked literally: a grain at d < R from a static plane
    feels the force and torque that the pair law gives with a resting, non-spinning copy of
    it centred R behind the foot point (to round-off, float64)."""
    from jaxdem.engine import step as stp

    d = R - 0.01
    x, v, w = [0.3, -0.2, d], [0.3, -0.2, -0.5], [1.0, 2.0, -0.5]
    kw = dict(normal="hertz", damping="dashpot", tangential=tangential)
    consts = dict(dt=1e-4, gravity=(0.0, 0.0, 0.0), hertz_k=HERTZ_K, gamma_n=15.0, gamma_t=7.5, mu=0.5, k_t=2e4)
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    spec_w = jd.SceneSpec(n=1, walls=(ws,), wall_model="virtual_grain", **kw)
    p_w = jd.make_params(spec_w, walls=(wp,), **consts)
    st_w = stp.prepare(spec_w, p_w, jd.make_state(spec_w, pos=[x], vel=[v], omega=[w]))
    spec_p = jd.SceneSpec(n=2, neighbor="all_pairs", **kw)
    p_p = jd.make_params(spec_p, **consts)
    copy = [x[0], x[1], -R]  # the foot point (x, y, 0) minus R along the normal
    st_p = stp.prepare(spec_p, p_p, jd.make_state(spec_p, pos=[x, copy], vel=[v, [0.0] * 3], omega=[w, [0.0] * 3]))
    F_w, F_p = np.asarray(st_w.force[0]), np.asarray(st_p.force[0])
    T_w, T_p = np.asarray(st_w.torque[0]), np.asarray(st_p.torque[0])
    assert np.linalg.norm(F_p[:2]) > 0.05 * abs(F_p[2]) > 0  # an oblique contact: friction is tested too
    np.testing.assert_allclose(F_w, F_p, rtol=0, atol=1e-12 * np.abs(F_p).max())
    np.testing.assert_allclose(T_w, T_p, rtol=0, atol=1e-12 * np.abs(T_p).max())
    # the flat wall differs by far more: sqrt(2) stiffer, twice the dashpot's mass
    spec_f = spec_w.replace(wall_model="flat")
    st_f = stp.prepare(spec_f, p_w, jd.make_state(spec_f, pos=[x], vel=[v], omega=[w]))
    assert abs(float(st_f.force[0, 2]) / F_p[2] - 1.0) > 0.1

"""Validation: elastic Hertz head-on impact, F = K xi^{3/2}.

Sphere-sphere (two unit grains, m_eff = 1/2, R_eff = 1/4, K = hertz_k) and sphere-wall
(m_eff = m = 1, R_eff = R = 1/2, K = hertz_k sqrt(2)), no gravity, no damping:

    t_c    = 3.2181 (m_eff^2 / (K^2 v0))^{1/5}       (jaxdem.verify.analytic.hertz_contact_duration)
    xi_max = (5 m_eff v0^2 / (4 K))^{2/5}             (jaxdem.verify.analytic.hertz_peak_overlap)

Measurement: the overlap is recorded at every step; the contact's start and end are the
zero crossings of xi(t), linearly interpolated between steps (near xi = 0 the motion is
uniform, xi ~ v0 t, so linear interpolation is exact to O((t/t_c)^{7/2})).  The peak
overlap / force is the largest sample refined by a parabola through its neighbours.

dt = t_c / 100 (>= 50 steps per contact, the acceptance figure).  Tolerance 1e-3 relative
on t_c, xi_max and F_max (float64); the measured errors are -6.1e-5, 4.2e-5 and 6.2e-5
(velocity Verlet's O(dt^2) error: -2.1e-4 / -6.3e-5 / -2.4e-5 on t_c at 50 / 100 / 200
steps, plus the rounded constant 3.2181 vs 3.2180655..., a 1.1e-5 shift).  The float32
smoke test (measured -5.9e-5 on t_c) uses 2e-3: the overlap xi_max ~ 0.01 is resolved on positions ~0.5 whose
float32 spacing is 6e-8, i.e. ~1e-5 relative per step, far below that.
"""

import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import run
from jaxdem.engine import walls as wl
from jaxdem.engine.contact.geometry import hertz_prefactor
from jaxdem.verify import analytic as an

R = 0.5
HERTZ_K = 1e5
STEPS_PER_CONTACT = 100
RTOL = 1e-3


def _crossings(t, y):
    """Times where y changes sign, linearly interpolated."""
    s = y > 0
    ks = np.flatnonzero(np.diff(s.astype(int)))
    return np.array([t[k] - y[k] * (t[k + 1] - t[k]) / (y[k + 1] - y[k]) for k in ks])


def _peak(y):
    k = int(np.argmax(y))
    y0, y1, y2 = y[k - 1], y[k], y[k + 1]
    d = y0 - 2 * y1 + y2
    return y1 - 0.125 * (y0 - y2) ** 2 / d if d < 0 else y1


def _n_steps():
    # fixed per test (so one compile serves every v0): approach + 1.2 contacts
    return int(1.3 * STEPS_PER_CONTACT) + 5


def _pair_impact(v0, dtype="float64", kernel="xla"):
    spec = jd.SceneSpec(n=2, normal="hertz", damping="none", tangential="none", neighbor="all_pairs", dtype=dtype,
                        kernel=kernel)
    p0 = jd.make_params(spec, dt=1.0, gravity=(0.0, 0.0, 0.0), hertz_k=HERTZ_K)
    K = float(hertz_prefactor(p0, 0, 0, 0.25))
    m_eff = 0.5
    tc = float(an.hertz_contact_duration(m_eff, K, v0))
    dt = tc / STEPS_PER_CONTACT
    p = jd.make_params(spec, dt=dt, gravity=(0.0, 0.0, 0.0), hertz_k=HERTZ_K)
    gap = 0.3 * v0 * dt  # first touch inside the first step
    x = R + 0.5 * gap
    st0 = jd.make_state(spec, pos=[[-x, 0, 0], [x, 0, 0]], vel=[[0.5 * v0, 0, 0], [-0.5 * v0, 0, 0]])
    n = _n_steps()
    st, rec = run.simulate(spec, p, st0, n, record_every=1, observables=("pos", "force"))
    pos = np.concatenate([np.asarray(st0.pos, np.float64)[None], rec["pos"].astype(np.float64)])
    t = np.arange(0, n + 1) * dt  # from the step count: exact in any dtype
    xi = 2 * R - np.linalg.norm(pos[:, 1] - pos[:, 0], axis=1)
    F = np.r_[0.0, np.linalg.norm(rec["force"][:, 0].astype(np.float64), axis=1)]
    return K, m_eff, st, t, xi, F


def _wall_impact(v0, dtype="float64"):
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    spec = jd.SceneSpec(n=1, normal="hertz", damping="none", tangential="none", walls=(ws,), dtype=dtype)
    p0 = jd.make_params(spec, dt=1.0, gravity=(0.0, 0.0, 0.0), hertz_k=HERTZ_K, walls=(wp,))
    K = float(hertz_prefactor(p0, 0, 0, R))
    m_eff = 1.0
    tc = float(an.hertz_contact_duration(m_eff, K, v0))
    dt = tc / STEPS_PER_CONTACT
    p = jd.make_params(spec, dt=dt, gravity=(0.0, 0.0, 0.0), hertz_k=HERTZ_K, walls=(wp,))
    z0 = R + 0.3 * v0 * dt  # first touch inside the first step
    st = jd.make_state(spec, pos=[[0.0, 0.0, z0]], vel=[[0.0, 0.0, -v0]])
    n = _n_steps()
    st, rec = run.simulate(spec, p, st, n, record_every=1, observables=("pos", "wall_force"))
    t = np.arange(0, n + 1) * dt  # from the step count: exact in any dtype
    xi = R - np.r_[z0, rec["pos"][:, 0, 2].astype(np.float64)]
    F = np.r_[0.0, -rec["wall_force"][:, 0, 2].astype(np.float64)]  # the force the grain exerts on the wall
    return K, m_eff, st, t, xi, F


def _check(K, m_eff, v0, t, xi, F, rtol):
    c = _crossings(t, xi)
    assert len(c) == 2, c  # one contact, fully inside the record
    tc_sim = c[1] - c[0]
    tc_ref = float(an.hertz_contact_duration(m_eff, K, v0))
    assert tc_ref / (t[1] - t[0]) >= 50
    xm_ref = float(an.hertz_peak_overlap(m_eff, K, v0))
    err = dict(
        tc=tc_sim / tc_ref - 1.0,
        xi_max=_peak(xi) / xm_ref - 1.0,
        F_max=_peak(F) / (K * xm_ref**1.5) - 1.0,
    )
    for k, v in err.items():
        assert abs(v) < rtol, (k, v, err)
    return err


def test_contact_constants_follow_the_documented_convention():
    """hertz_k is the pair prefactor (R_eff = 1/4); a wall contact (R_eff = R) has sqrt(2)x."""
    spec = jd.SceneSpec(n=1)
    p = jd.make_params(spec, hertz_k=HERTZ_K)
    np.testing.assert_allclose(float(hertz_prefactor(p, 0, 0, 0.25)), HERTZ_K, rtol=1e-13)
    np.testing.assert_allclose(float(hertz_prefactor(p, 0, 0, 0.5)), HERTZ_K * np.sqrt(2.0), rtol=1e-13)


@pytest.mark.parametrize("v0", [0.5, 2.0])
def test_sphere_sphere_hertz_impact(v0, kernel):
    """Head-on pair: t_c, xi_max and F_max = K xi_max^{3/2} to 1e-3; momentum stays zero."""
    K, m_eff, st, t, xi, F = _pair_impact(v0, kernel=kernel)
    _check(K, m_eff, v0, t, xi, F, RTOL)
    # elastic: the grains leave with their approach speeds reversed
    np.testing.assert_allclose(np.asarray(st.vel)[:, 0], [-0.5 * v0, 0.5 * v0], rtol=RTOL)


@pytest.mark.parametrize("v0", [0.5, 2.0])
def test_sphere_wall_hertz_impact(v0):
    """Grain on a plane: t_c, xi_max and the peak wall force to 1e-3."""
    K, m_eff, st, t, xi, F = _wall_impact(v0)
    _check(K, m_eff, v0, t, xi, F, RTOL)
    np.testing.assert_allclose(float(st.vel[0, 2]), v0, rtol=RTOL)


def test_float32_smoke_sphere_wall_impact():
    """A float32 scene runs, stays finite and float32, and gets t_c / xi_max / F_max to 2e-3."""
    v0 = 1.0
    K, m_eff, st, t, xi, F = _wall_impact(v0, dtype="float32")
    assert st.pos.dtype == np.float32 and st.vel.dtype == np.float32
    assert np.all(np.isfinite(np.asarray(st.pos))) and np.all(np.isfinite(np.asarray(st.vel)))
    assert np.all(np.isfinite(xi)) and np.all(np.isfinite(F))
    _check(K, m_eff, v0, t, xi, F, 2e-3)

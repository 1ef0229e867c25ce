"""Tests of the reference solutions in :mod:`jaxdem.verify.analytic` (pure numpy, float64).

The RK4 integrator is checked against the exact linear spring-dashpot (unclamped and
clamped) and the Hertz impact formulas; the wrappers against scale invariance
(Tsuji) and the small-damping series of Schwager & Poschel (Brilliantov).  The Tsuji
alpha(e) polynomial (the engine's, jaxdem.engine.contact.damping) is checked against an
independent scipy integral of the contact equation (tests/ode_reference.py)."""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import gamma

try:
    from jaxdem.verify import analytic as A
except ImportError:  # running without the package installed
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from jaxdem.verify import analytic as A
import jax.numpy as jnp
import ode_reference as ode

from jaxdem.engine.contact import damping
from jaxdem.engine.contact.geometry import Contact

# --------------------------------------------------------------------------- Hertz


def test_hertz_constant():
    # t_c = 2 (5/4)^{2/5} (m^2 / (K^2 v))^{1/5} int_0^1 du / sqrt(1 - u^{5/2}), by quadrature,
    # and the closed form sqrt(pi) Gamma(7/5) / Gamma(9/10) of the integral
    integral = quad(lambda u: 1.0 / np.sqrt(1.0 - u**2.5), 0.0, 1.0, limit=200, epsabs=1e-14)[0]
    assert integral == pytest.approx(np.sqrt(np.pi) * gamma(1.4) / gamma(0.9), rel=1e-10)
    assert A.HERTZ_TC_CONSTANT_EXACT == pytest.approx(2.0 * 1.25**0.4 * integral, rel=1e-10)
    # the rounded constant of the literature is consistent with it to its precision
    assert abs(A.HERTZ_TC_CONSTANT - A.HERTZ_TC_CONSTANT_EXACT) < 5e-5
    assert A.hertz_contact_duration(1.0, 1.0, 1.0) == pytest.approx(3.2181, rel=1e-12)


def test_hertz_elastic_rk4():
    v0 = np.array([0.01, 0.3, 1.0, 7.0])
    m_eff = np.array([0.5, 1.0, 0.5, 2.0])
    K = 2.0e5
    r = A.restitution_hertz_dashpot(v0, m_eff, K, 0.0, clamp=False)
    np.testing.assert_allclose(r.e, 1.0, rtol=0, atol=1e-10)
    # rounded constant: to the precision the constant allows
    np.testing.assert_allclose(r.t_contact, A.hertz_contact_duration(m_eff, K, v0), rtol=1e-4)
    # full-precision constant: to the integration accuracy
    np.testing.assert_allclose(r.t_contact, A.hertz_contact_duration(m_eff, K, v0, exact=True), rtol=1e-9)
    xm = A.hertz_peak_overlap(m_eff, K, v0)
    np.testing.assert_allclose(r.xi_max, xm, rtol=1e-8)
    np.testing.assert_allclose(r.F_max, K * xm**1.5, rtol=1e-8)
    assert not r.ended_by_force.any()
    # clamping changes nothing for a purely elastic force
    rc = A.restitution_hertz_dashpot(v0, m_eff, K, 0.0, clamp=True)
    np.testing.assert_allclose(rc.e, 1.0, atol=1e-9)
    np.testing.assert_allclose(rc.t_contact, r.t_contact, rtol=1e-9)


def test_scalar_in_scalar_out():
    r = A.restitution_hertz_dashpot(1.0, 0.5, 1e5, 0.0, clamp=False)
    assert isinstance(r.e, float) and isinstance(r.t_contact, float)
    assert isinstance(r.ended_by_force, bool)


# --------------------------------------------------------------------------- linear


def test_linear_beta_gamma_roundtrip():
    e = np.linspace(0.05, 0.99, 25)
    k, m = 3.0e4, 0.5
    g = A.linear_gamma_n_from_e(e, k, m)
    np.testing.assert_allclose(A.linear_restitution(g, k, m), e, rtol=1e-12)
    np.testing.assert_allclose(A.linear_beta(e), g / (2 * np.sqrt(k / m)), rtol=1e-12)
    assert A.linear_beta(1.0) == 0.0
    # overdamped: no return to xi = 0
    assert A.linear_restitution(3.0, 1.0, 1.0) == 0.0
    assert A.linear_contact_duration(3.0, 1.0, 1.0) == np.inf
    assert A.linear_contact_duration(0.0, 4.0, 1.0) == pytest.approx(np.pi / 2)


@pytest.mark.parametrize("e_target", [0.1, 0.5, 0.7, 0.95])
def test_linear_rk4_exact(e_target):
    k, m = 1.0e4, np.array([0.5, 1.0, 2.0])
    g = A.linear_gamma_n_from_e(e_target, k, m)
    v0 = np.array([0.1, 1.0, 3.0])
    r = A.restitution_linear_dashpot(v0, m, k, g, clamp=False)
    np.testing.assert_allclose(r.e, e_target, rtol=1e-8)
    np.testing.assert_allclose(r.t_contact, A.linear_contact_duration(g, k, m), rtol=1e-8)
    # the clamped contact against its exact solution
    rc = A.restitution_linear_dashpot(v0, m, k, g, clamp=True)
    np.testing.assert_allclose(rc.e, A.linear_restitution_clamped(g, k, m), rtol=1e-8)
    np.testing.assert_allclose(rc.t_contact, A.linear_contact_duration_clamped(g, k, m), rtol=1e-8)
    assert rc.ended_by_force.all()
    assert (rc.e > r.e).all() and (rc.t_contact < r.t_contact).all()
    # peak overlap: xi' = 0 at omega t = atan(2 omega / gamma)
    w = np.sqrt(k / m - g**2 / 4)
    tp = np.arctan2(2 * w, g) / w
    np.testing.assert_allclose(r.xi_max, v0 / w * np.exp(-g * tp / 2) * np.sin(w * tp), rtol=1e-8)


def test_linear_clamped_07():
    """The clamped contact against scipy's integral of the clamped equation: e rises from
    0.7 to 0.718 (the exact closed form is checked in test_linear_rk4_exact)."""
    k, m = 1.0e4, 1.0
    g = A.linear_gamma_n_from_e(0.7, k, m)
    rc = A.restitution_linear_dashpot(1.0, m, k, g, clamp=True)
    ref = ode.impact(lambda x, v: k * x + g * m * v, m, 1.0, clamp=True)
    print(f"clamped linear dashpot, target e = 0.7: e = {rc.e:.10f} (scipy {ref.e:.10f})")
    assert rc.e == pytest.approx(ref.e, abs=1e-10) and rc.t_contact == pytest.approx(ref.t_c, rel=1e-10)
    assert 0.71 < rc.e < 0.73


def test_user_dt_and_t_max():
    # explicit dt; and a contact that never ends (overdamped, unclamped) -> nan
    k, m = 1.0, 1.0
    g = A.linear_gamma_n_from_e(0.5, k, m)
    r = A.integrate_normal_impact(1.0, m, lambda x: k * x, lambda x, xd: g * xd, False, dt=np.pi / 2000)
    assert r.e == pytest.approx(0.5, rel=1e-9)
    r = A.restitution_linear_dashpot(1.0, m, k, 3.0, clamp=False, t_max=10.0)
    assert math.isnan(r.e) and math.isnan(r.t_contact)
    assert r.F_max == pytest.approx(3.0)  # gamma_n m v0 at t = 0


# --------------------------------------------------------------------------- Tsuji


def _engine_tsuji_coefficient(e):
    """c in the engine's Tsuji force F = -c xi^{1/4} v_n for m_eff = K = 1, read off the
    law itself (jaxdem.engine.contact.damping.tsuji) at an arbitrary overlap and speed."""
    xi, vn = 2.5e-3, -0.3
    one = jnp.ones(())
    c = Contact(xi=xi * one, r=one, sigma=one, R_eff=one, m_eff=one, n=jnp.zeros((3,)), vn=vn * one, mask=one > 0)
    k = type("K", (), {"e": jnp.asarray(e), "K": one})()
    return float(damping.tsuji(c, k)) / (-(xi**0.25) * vn)


def _tsuji_ode_e(c, clamp=False):
    """Restitution of m xi'' = -K xi^{3/2} - c sqrt(m K) xi^{1/4} xi' (scale-free: m = K =
    v0 = 1), from scipy's integral."""
    return ode.impact(lambda x, v: x**1.5 + c * x**0.25 * v, 1.0, 1.0, clamp=clamp).e


def test_tsuji_alpha_returns_the_target_restitution():
    """The engine's Tsuji law, F = -alpha(e) sqrt(2 m_eff K) xi^{1/4} v_n, integrated
    by scipy (independent of the engine and of jaxdem.verify.analytic), returns the target e:
    to 1.2e-3 over e in [0.1, 0.99] (the polynomial fit's accuracy; measured largest
    error 1.10e-3, at e = 0.81 and 0.95) and to 1e-4 at e = 0.7 (measured 5.6e-5), the
    value the validation scenes use.  alpha(1) = 0 to the fit's accuracy (no damping at
    e = 1)."""
    assert abs(float(damping.tsuji_alpha(1.0))) < 1e-3
    targets = np.array([0.1, 0.3, 0.5, 0.7, 0.81, 0.9, 0.95, 0.99])
    c = np.array([_engine_tsuji_coefficient(e) for e in targets])
    np.testing.assert_allclose(c, np.sqrt(2.0) * A.tsuji_alpha(targets), rtol=1e-12)
    e_out = np.array([_tsuji_ode_e(ci) for ci in c])
    print("target e:", targets, "\nachieved:", e_out)
    np.testing.assert_allclose(e_out, targets, rtol=0, atol=1.2e-3)
    assert abs(e_out[3] - 0.7) < 1e-4
    # jaxdem.verify.analytic's RK4 of the same equation agrees with scipy's integral
    np.testing.assert_allclose(A.restitution_hertz_tsuji(1.0, 1.0, 1.0, targets, clamp=False).e, e_out,
                               rtol=0, atol=1e-9)


def test_tsuji_velocity_independent():
    v0 = np.array([0.1, 1.0, 10.0])
    r = A.restitution_hertz_tsuji(v0, 0.5, 1e5, 0.7, clamp=False)
    assert np.ptp(r.e) < 1e-6
    # nor on m_eff and K
    r2 = A.restitution_hertz_tsuji(1.0, 2.0, 3e6, 0.7, clamp=False)
    assert abs(r2.e - r.e[0]) < 1e-6
    # the integration is converged far below that
    r3 = A.restitution_hertz_tsuji(1.0, 0.5, 1e5, 0.7, clamp=False, n_steps=8000)
    assert abs(r3.e - r.e[1]) < 1e-10


def test_tsuji_lammps_prefactor_returns_another_restitution():
    """With LAMMPS's prefactor sqrt(m_eff K) (no factor 2) the same polynomial damps
    less: scipy's integral gives e well above the target (0.616, 0.778, 0.928 for 0.5,
    0.7, 0.9 - at least 25x the fit's accuracy above it), jaxdem.verify.analytic's mass_factor=1
    agrees with that integral, and clamping the force raises e further (the contact ends
    when the total force returns to zero)."""
    targets = np.array([0.5, 0.7, 0.9])
    e_lammps = np.array([_tsuji_ode_e(A.tsuji_alpha(e)) for e in targets])
    e_lammps_clamped = np.array([_tsuji_ode_e(A.tsuji_alpha(e), clamp=True) for e in targets])
    e_engine = np.array([_tsuji_ode_e(np.sqrt(2.0) * A.tsuji_alpha(e)) for e in targets])
    for et, el, en in zip(targets, e_lammps, e_engine):
        print(f"tsuji target {et}: e = {en:.6f} with sqrt(2 m_eff K), {el:.6f} with sqrt(m_eff K)")
    assert (e_lammps - targets > 0.025).all(), e_lammps
    assert (np.abs(e_engine - targets) < 1e-3).all()
    ru = A.restitution_hertz_tsuji(1.0, 1.0, 1e5, targets, clamp=False, mass_factor=1.0)
    rc = A.restitution_hertz_tsuji(1.0, 1.0, 1e5, targets, clamp=True, mass_factor=1.0)
    np.testing.assert_allclose(ru.e, e_lammps, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rc.e, e_lammps_clamped, rtol=0, atol=1e-9)
    assert (rc.e > ru.e).all() and rc.ended_by_force.all()


# --------------------------------------------------------------------------- others


def test_brilliantov_series():
    K, m = 1e5, 1.0
    v0 = np.array([0.01, 0.1, 1.0])
    for Av in (1e-4, 1e-3):
        x = Av * (K / m) ** 0.4 * v0**0.2
        r = A.restitution_brilliantov(v0, m, K, Av, clamp=False)
        series = 1 - 1.15344 * x + 0.79826 * x**2
        assert (np.abs(r.e - series) < x**3 + 1e-5 * x).all()
        assert (np.diff(r.e) < 0).all()  # e decreases with v0
        rc = A.restitution_brilliantov(v0, m, K, Av, clamp=True)
        assert (rc.e >= r.e).all()


def test_hertz_dashpot_velocity_dependence():
    r = A.restitution_hertz_dashpot(np.array([0.1, 1.0, 10.0]), 1.0, 1e5, 20.0, clamp=False)
    assert (np.diff(r.e) > 0).all()  # constant gamma_n: e grows with v0
    assert (r.e < 1).all() and (r.e > 0).all()


def test_oblique_sliding():
    vn, mu, e, R = 1.0, 0.3, 0.8, 0.5
    limit = 3.5 * mu * (1 + e) * vn
    vt = np.array([0.5 * limit, 2.0 * limit, 5.0])
    reg = A.sliding_regime(vn, vt, mu, e)
    np.testing.assert_array_equal(reg, [False, True, True])
    vt2, w2 = A.oblique_sliding(vn, vt, mu, e, R)
    np.testing.assert_allclose(vt2, vt - mu * (1 + e) * vn)
    np.testing.assert_allclose(w2, 2.5 * mu * (1 + e) * vn / R)
    # slip after contact u' = vt' - R omega' = vt - (7/2) mu (1+e) vn: zero at the limit
    vt3, w3 = A.oblique_sliding(vn, limit, mu, e, R)
    assert vt3 - R * w3 == pytest.approx(0.0, abs=1e-14)
    # angular momentum about the contact point is conserved (friction acts there)
    m = 1.0
    L0 = m * R * vt
    L1 = m * R * vt2 + 0.4 * m * R**2 * w2
    np.testing.assert_allclose(L1, L0, rtol=1e-14)


def test_incline():
    th = np.radians(20.0)
    assert A.incline_acceleration(th, rolling=False) == pytest.approx(np.sin(th))
    assert A.incline_acceleration(th, rolling=True) == pytest.approx(5 / 7 * np.sin(th))
    assert A.incline_acceleration(th, True, g=9.81) == pytest.approx(9.81 * 5 / 7 * np.sin(th))

"""Validation: the coefficient of normal restitution of the dissipative normal laws.

Head-on impacts, no gravity, no friction.  A grain hits the plane z = 0 (m_eff = m = 1,
K_wall = hertz_k sqrt(2)); several grains, far apart (3 diameters) so that they never
touch each other, run in one scene to cover several impact speeds at one dt.  After the
contact the velocity is constant, so e = v_z(end) / v0 exactly as defined by the 1D
contact equation m_eff xi'' = -F(xi, xi') (jaxdem.verify.analytic).  One test uses a head-on
pair of unlike grains (R = 0.5 and 0.35) for an m_eff other than 1.

Accuracy of the engine, measured below (float64 round-off ~1e-15 is irrelevant).  The
figures on first-order errors are those of ``spec.onset = "step"`` (LAMMPS's scheme);
the default ``"touch"`` is second order (tests/test_onset.py), and the tolerances here
hold for both:

* Laws whose force jumps when the contact opens (linear dashpot: F(0+) = gamma_n m_eff
  v0) have a FIRST-order restitution error: velocity Verlet (a fixed-step trapezoid)
  misplaces the impulse of the jump by up to gamma_n m_eff v0 dt / 2, i.e.
  |de| <~ gamma_n dt / 2 (unclamped the exit jump adds the same).  For dashpot_e,
  gamma_n dt = 2 beta pi / N with N = t_c/dt steps per contact: at N = 100 and e = 0.7
  that is 3.0e-3 (measured; up to 4.5e-3 depending on where in a step the contact
  opens), so these tests use N = 2000 (bound 3.5e-4; measured 1e-5 .. 5e-5).
  Hertz + dashpot at >= 1000 steps per contact: measured 7e-5 clamped, <= 1.8e-4
  unclamped.
* Tsuji damping vanishes at xi = 0 (F ~ xi^{1/4} xi'): no jump, the error is small at
  200 - 317 steps per contact already (<= 2e-4).

Tolerances: 1e-3 absolute on e (the acceptance figure) everywhere.
"""

import jax.numpy as jnp
import numpy as np
import ode_reference as ode
import pytest

import jaxdem as jd
from jaxdem.engine import run
from jaxdem.engine import walls as wl
from jaxdem.engine.contact import damping as damping_laws
from jaxdem.engine.contact.geometry import Contact, hertz_prefactor
from jaxdem.verify import analytic as an

R = 0.5
K_N = 1e5  # linear spring
HERTZ_K = 1e5
ATOL = 1e-3
PHASE = 0.3  # first touch at 0.3 of the first step


def _wall_impacts(v0s, dt, n, normal, damping, clamp, **kw):
    """Grains at x = 0, 3, 6, ... fall onto z = 0 with speeds v0s; returns (e per grain, K_wall)."""
    v0s = np.asarray(v0s, dtype=float)
    N = len(v0s)
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    spec = jd.SceneSpec(n=N, normal=normal, damping=damping, tangential="none", clamp_normal=clamp, walls=(ws,))
    p = jd.make_params(spec, dt=dt, gravity=(0.0, 0.0, 0.0), walls=(wp,), **kw)
    pos = np.zeros((N, 3))
    pos[:, 0] = 3.0 * np.arange(N)
    pos[:, 2] = R + PHASE * v0s * dt
    vel = np.zeros((N, 3))
    vel[:, 2] = -v0s
    st = jd.make_state(spec, pos=pos, vel=vel)
    st, _ = run.simulate(spec, p, st, n, record_every=n, observables=("t",), check_dt_first=False)
    assert np.all(np.asarray(st.pos)[:, 2] > R), "a contact did not end within the run"
    return np.asarray(st.vel)[:, 2] / v0s, float(hertz_prefactor(p, 0, 0, R))


# ---------------------------------------------------------------------------------
# linear spring-dashpot, gamma_n from e (dashpot_e, eq. 3.13)
# ---------------------------------------------------------------------------------


def _engine_dashpot_e_rate(e, k_n, m_eff):
    """gamma_n of the engine's dashpot_e law, F = -gamma_n m_eff v_n, read off the law
    (jaxdem.engine.contact.damping.dashpot_e) at one contact."""
    one = jnp.ones(())
    vn = -0.7
    c = Contact(xi=1e-3 * one, r=one, sigma=one, R_eff=0.5 * one, m_eff=m_eff * one, n=jnp.zeros((3,)),
                vn=vn * one, mask=one > 0)
    k = type("K", (), {"e": jnp.asarray(e), "k_n": jnp.asarray(k_n)})()
    return float(damping_laws.dashpot_e(c, k)) / (-m_eff * vn)


N_LIN = 2000  # steps per (undamped) contact


def _lin_dt():
    return np.pi * np.sqrt(1.0 / K_N) / N_LIN


@pytest.mark.parametrize("e", [0.3, 0.7, 0.9])
def test_dashpot_e_unclamped_returns_e(e):
    """clamp_normal=False: the exact relation gamma_n = 2 beta sqrt(k/m_eff) gives e_out = e
    (1e-3), at any impact speed (the linear law is scale-free); the engine's gamma_n in
    scipy's integral of the contact equation gives e to 1e-9."""
    dt = _lin_dt()
    e_sim, _ = _wall_impacts([0.5, 2.0], dt, int(1.3 * N_LIN), "linear", "dashpot_e", False, k_n=K_N, e=e)
    np.testing.assert_allclose(e_sim, e, rtol=0, atol=ATOL)
    # the engine's dashpot constant, read off its law, is exact: scipy's integral of the
    # unclamped linear spring-dashpot with it returns e to 1e-9, at m_eff = 1 and 0.3
    for m_eff in (1.0, 0.3):
        g = _engine_dashpot_e_rate(e, K_N, m_eff)
        ref = ode.impact(lambda x, v, g=g, m=m_eff: K_N * x + g * m * v, m_eff, 1.0)
        assert abs(ref.e - e) < 1e-9, (m_eff, ref.e)


def test_dashpot_e_unclamped_pair_of_unlike_grains():
    """Same for a head-on pair with m_eff = m1 m2/(m1+m2) != 1: gamma_n uses the pair's
    m_eff, so e_out = e (1e-3)."""
    e, v0 = 0.7, 1.0
    R2 = 0.35
    m1, m2 = 1.0, (R2 / R) ** 3
    m_eff = m1 * m2 / (m1 + m2)
    tc = np.pi * np.sqrt(m_eff / K_N)
    dt = tc / N_LIN
    spec = jd.SceneSpec(n=2, normal="linear", damping="dashpot_e", tangential="none", clamp_normal=False, neighbor="all_pairs")
    p = jd.make_params(spec, dt=dt, gravity=(0.0, 0.0, 0.0), k_n=K_N, e=e)
    gap = PHASE * v0 * dt
    pos = [[-R - 0.5 * gap, 0, 0], [R2 + 0.5 * gap, 0, 0]]
    vel = np.array([[v0 * m2 / (m1 + m2), 0, 0], [-v0 * m1 / (m1 + m2), 0, 0]])  # zero momentum
    st = jd.make_state(spec, pos=pos, vel=vel, radius=[R, R2])
    np.testing.assert_allclose(np.asarray(st.mass), [m1, m2], rtol=1e-12)
    st, _ = run.simulate(spec, p, st, int(1.3 * N_LIN), record_every=int(1.3 * N_LIN), check_dt_first=False)
    v = np.asarray(st.vel)[:, 0]
    e_sim = (v[1] - v[0]) / v0
    assert abs(e_sim - e) < ATOL, e_sim


def test_dashpot_e_clamped_matches_clamped_solution():
    """clamp_normal=True: the contact ends when k xi + gamma_n m xi' returns to 0 at xi > 0,
    so e comes out higher than the target (0.7 -> 0.7182).  Checked against the exact
    clamped solution (Schwager & Poschel 2007) and the fine-dt RK4 of the clamped
    equation, 1e-3."""
    e = 0.7
    dt = _lin_dt()
    e_sim, _ = _wall_impacts([0.5, 2.0], dt, int(1.3 * N_LIN), "linear", "dashpot_e", True, k_n=K_N, e=e)
    g = an.linear_gamma_n_from_e(e, K_N, 1.0)
    e_exact = float(an.linear_restitution_clamped(g, K_N, 1.0))
    e_rk4 = an.restitution_linear_dashpot(1.0, 1.0, K_N, g, clamp=True).e
    assert abs(e_rk4 - e_exact) < 1e-9  # the two references agree
    np.testing.assert_allclose(e_sim, e_exact, rtol=0, atol=ATOL)
    assert np.all(e_sim > e + 0.01)  # higher than the target, as it must be (0.718 vs 0.7)


# ---------------------------------------------------------------------------------
# Hertz with a linear dashpot: velocity-dependent e
# ---------------------------------------------------------------------------------


@pytest.mark.parametrize("clamp", [True, False])
def test_hertz_dashpot_velocity_dependent_restitution(clamp):
    """Hertz + dashpot (gamma_n = 20): e(v0) at v0 = 0.3, 1, 3 matches the fine-dt RK4
    integral at each speed (1e-3), and grows with v0 (the dashpot weakens relative to the
    stiffening Hertz spring), by far more than the tolerance."""
    v0s = np.array([0.3, 1.0, 3.0])
    gamma_n = 20.0
    K = HERTZ_K * np.sqrt(2.0)
    dt = float(an.hertz_contact_duration(1.0, K, v0s.max())) / 1000  # >= 1000 steps per contact
    n = int(1.3 * 1000 * (v0s.max() / v0s.min()) ** 0.2)
    e_sim, K_eng = _wall_impacts(v0s, dt, n, "hertz", "dashpot", clamp, hertz_k=HERTZ_K, gamma_n=gamma_n)
    np.testing.assert_allclose(K_eng, K, rtol=1e-12)
    e_ref = np.asarray(an.restitution_hertz_dashpot(v0s, 1.0, K, gamma_n, clamp=clamp).e)
    np.testing.assert_allclose(e_sim, e_ref, rtol=0, atol=ATOL)
    assert np.all(np.diff(e_ref) > 0.03) and np.all(np.diff(e_sim) > 0.03)


# ---------------------------------------------------------------------------------
# Tsuji: e independent of the impact speed
# ---------------------------------------------------------------------------------

TSUJI_E = 0.7
V_TSUJI = np.array([0.3, 1.0, 3.0])  # spans 10x


def _tsuji(clamp):
    K = HERTZ_K * np.sqrt(2.0)
    # one dt for every speed (200 steps for the fastest, 317 for the slowest contact):
    # a speed dependence of the discretisation would show
    dt = float(an.hertz_contact_duration(1.0, K, V_TSUJI.max())) / 200
    n = int(1.3 * 200 * (V_TSUJI.max() / V_TSUJI.min()) ** 0.2)
    e_sim, _ = _wall_impacts(V_TSUJI, dt, n, "hertz", "tsuji", clamp, hertz_k=HERTZ_K, e=TSUJI_E)
    e_ref = np.asarray(an.restitution_hertz_tsuji(V_TSUJI, 1.0, K, TSUJI_E, clamp=clamp).e)
    return e_sim, e_ref


def test_tsuji_unclamped_restitution_is_speed_independent_and_near_target():
    """clamp_normal=False (as LAMMPS's default): e is the same at v0 = 0.3, 1, 3 (spread
    < 1e-3), matches the RK4 integral (1e-3), and is the target 0.7 to within the
    polynomial alpha(e)'s accuracy: the integral gives 0.69994 (|de| = 5.6e-5), so
    |e_sim - 0.7| < 1e-3.  Measured: e_sim = 0.69997 / 0.70014 / 0.70005 (spread 1.7e-4,
    all three the discretisation error against the integral)."""
    e_sim, e_ref = _tsuji(False)
    assert np.ptp(e_ref) < 1e-9  # the equation is scale-free
    assert np.ptp(e_sim) < 1e-3, e_sim
    np.testing.assert_allclose(e_sim, e_ref, rtol=0, atol=ATOL)
    assert abs(float(e_ref[0]) - TSUJI_E) < 1e-4  # the fit's accuracy at e = 0.7
    np.testing.assert_allclose(e_sim, TSUJI_E, rtol=0, atol=ATOL)


def test_tsuji_clamped_restitution_is_speed_independent():
    """clamp_normal=True: still speed independent (spread < 1e-3) and equal to the RK4
    integral of the clamped equation (1e-3), but the clamp raises e above the target:
    0.7182 for 0.7 (alpha(e) was fitted without a clamp).  Measured: spread 2.3e-5,
    e_sim - e_rk4 <= 5.9e-5."""
    e_sim, e_ref = _tsuji(True)
    assert np.ptp(e_ref) < 1e-9
    assert np.ptp(e_sim) < 1e-3, e_sim
    np.testing.assert_allclose(e_sim, e_ref, rtol=0, atol=ATOL)
    assert 0.71 < float(e_ref[0]) < 0.725

"""The contact laws the validation scenes do not cover, each against an independent
reference: scipy's adaptive integral (DOP853, rtol 1e-12) of the two-grain or
grain-wall contact equation written out here from the thesis, or a closed form.

* WCA (eq. 3.10): F = 48 eps / r [(sigma/r)^12 - 0.5 (sigma/r)^6] for r < 2^{1/6} sigma,
  sigma = (d_i + d_j)/2 for a pair (unlike radii here) and R for a wall.  Head-on,
  elastic: the separation r(t) follows the integral, the turning point is the closed
  form r_min = sigma ((1 + sqrt(E/eps)) / 2)^{-1/6} (energy balance, U(r_min) = E), and
  the grains leave at their approach speed.  Run with clamp_normal = false, so that an
  attractive force beyond a wrong cut-off would not be hidden by the clamp.
* Hertz between unlike materials (eq. 3.9): K = (4/3) sqrt(R_eff)
  [(1 - nu_i^2)/Y_i + (1 - nu_j^2)/Y_j]^{-1}, for a pair of unlike grains and for a grain
  on a wall of another material: xi(t) follows the integral with that K, and the peak
  overlap and contact time are Hertz's closed forms.
* Brilliantov damping (eqs. 3.14/3.15): F = K (xi^{3/2} + A sqrt(xi) xi'), A = (A_i +
  A_j)/2 for unlike materials (the pair matrix A_visc; K of eq. 3.9 - eq. 3.15 as
  printed lacks the modulus factor): restitution against the integral
  (clamped, as the engine by default, and unclamped), at three impact speeds (e falls
  with speed) and for an unlike pair.
* The Coulomb cap with clamp_normal = false: in gross sliding the friction force is
  mu |F_n| at every instant, including the attractive tail F_n < 0 that the unclamped
  normal force has as the grain leaves, so the tangential impulse is mu int |F_n| dt
  (and the spin mu int (R - xi) |F_n| dt / I, the lever being the distance to the foot
  point), not mu times the normal impulse.  Both integrals come from the scipy integral.

The engine runs at 400 - 2000 steps per contact (velocity Verlet, O(dt^2); the dashpot
of the Coulomb test is first order, cf. test_validation_restitution.py).
"""

import math

import numpy as np
import ode_reference as ode
import pytest

import jaxdem as jd
from jaxdem.engine import run
from jaxdem.engine import walls as wl
from jaxdem.verify import analytic as an

PHASE = 0.3  # first touch at 0.3 of a step
WCA_CUT = 2.0 ** (1.0 / 6.0)


def _mass(R):
    return (R / 0.5) ** 3  # density 6/pi: a unit grain has m = 1


def _contact_ode(force, m_eff, v0, t_max):
    """m_eff xi'' = -force(xi, xi'), xi(0) = 0, xi'(0) = v0, until xi returns to 0.
    Returns (dense solution, t_c, xi'(t_c))."""
    r = ode.impact(force, m_eff, v0, t_max=t_max, dense=True)
    return r.sol, r.t_c, r.v_end


def _pair_run(spec_kw, params_kw, R1, R2, v0, dt, n, contact_distance, material=(0, 0)):
    """Two grains approach head-on along x at relative speed v0 (zero momentum), first
    touching (centre distance = contact_distance) at PHASE of the first step.  Returns
    (t, separation r(t) every step, final relative velocity, m_eff)."""
    spec = jd.SceneSpec(n=2, tangential="none", neighbor="all_pairs", **spec_kw)
    p = jd.make_params(spec, dt=dt, gravity=(0.0, 0.0, 0.0), **params_kw)
    m1, m2 = _mass(R1), _mass(R2)
    r0 = contact_distance + PHASE * v0 * dt
    pos = [[-0.5 * r0, 0.0, 0.0], [0.5 * r0, 0.0, 0.0]]
    vel = [[v0 * m2 / (m1 + m2), 0.0, 0.0], [-v0 * m1 / (m1 + m2), 0.0, 0.0]]
    st = jd.make_state(spec, pos=pos, vel=vel, radius=[R1, R2], material=list(material))
    s, rec = run.simulate(spec, p, st, n, record_every=1, chunk_steps=n, observables=("t", "pos"),
                          check_dt_first=False)
    r = rec["pos"][:, 1, 0] - rec["pos"][:, 0, 0]
    v = np.asarray(s.vel)[:, 0]
    return rec["t"], r, v[1] - v[0], m1 * m2 / (m1 + m2)


def _wall_run(spec_kw, params_kw, R, v0s, dt, n, contact_distance, wall_material=0, vt=0.0):
    """Grains (x = 0, 3, 6, ...) fall onto the plane z = 0 at speeds v0s, first touching
    (distance = contact_distance) at PHASE of the first step, moving along x at vt.  Returns (t, z(t) (T, N),
    final velocities (N, 3), final omega (N, 3))."""
    v0s = np.atleast_1d(np.asarray(v0s, float))
    N = len(v0s)
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), material=wall_material)
    spec = jd.SceneSpec(n=N, walls=(ws,), **spec_kw)
    p = jd.make_params(spec, dt=dt, gravity=(0.0, 0.0, 0.0), walls=(wp,), **params_kw)
    pos = np.zeros((N, 3))
    pos[:, 0] = 3.0 * np.arange(N)
    pos[:, 2] = contact_distance + PHASE * v0s * dt
    vel = np.zeros((N, 3))
    vel[:, 2] = -v0s
    vel[:, 0] = vt
    st = jd.make_state(spec, pos=pos, vel=vel, radius=R)
    s, rec = run.simulate(spec, p, st, n, record_every=1, chunk_steps=n, observables=("t", "pos"),
                          check_dt_first=False)
    assert np.all(np.asarray(s.pos)[:, 2] > contact_distance), "a contact did not end within the run"
    return rec["t"], rec["pos"][:, :, 2], np.asarray(s.vel), np.asarray(s.omega)


def _compare_in_contact(t, xi_sim, t0, sol, t_c):
    """Largest |xi_sim - xi_ref| over the samples inside the reference contact."""
    tau = t - t0
    inside = (tau > 0) & (tau < t_c)
    assert inside.sum() > 100
    return float(np.max(np.abs(xi_sim[inside] - sol(tau[inside])[0])))


# ---------------------------------------------------------------------------------
# WCA, eq. 3.10
# ---------------------------------------------------------------------------------


def _wca_force(sigma, eps=1.0):
    def F(r):
        s6 = (sigma / r) ** 6
        return 48.0 * eps / r * (s6 * s6 - 0.5 * s6)

    return F


def _wca_r_min(sigma, E, eps=1.0):
    """Turning point of a head-on WCA collision with kinetic energy E (relative motion):
    4 eps (s12 - s6) + eps = E  <=>  (2 s6 - 1)^2 = E / eps, s6 = (sigma / r)^6."""
    return sigma * ((1.0 + math.sqrt(E / eps)) / 2.0) ** (-1.0 / 6.0)


@pytest.mark.parametrize("v0", [1.0, 4.0])
def test_wca_pair_of_unlike_grains(v0):
    """Grains of diameters 1 and 0.7 (sigma_ij = 0.85, cut 0.954) at relative speed v0:
    r(t) matches the integral to 1e-6 sigma, the closest approach the energy-balance
    closed form to 1e-6 sigma, and the grains leave at v0 (elastic) to 1e-6 (measured
    7e-8, 3e-9 and 1e-10 at 2000 steps per contact)."""
    R1, R2 = 0.5, 0.35
    sigma = R1 + R2
    m_eff = _mass(R1) * _mass(R2) / (_mass(R1) + _mass(R2))
    F = _wca_force(sigma)
    r_cut = WCA_CUT * sigma
    # the reference in xi = r_cut - r, which starts at 0 with xi' = v0
    sol, t_c, v_end = _contact_ode(lambda xi, xd: F(r_cut - xi), m_eff, v0, 10.0)
    r_min = _wca_r_min(sigma, 0.5 * m_eff * v0 * v0)
    assert r_cut - sol(0.5 * t_c)[0] == pytest.approx(r_min, abs=1e-9)  # the integral's turning point
    assert -v_end == pytest.approx(v0, rel=1e-9)
    dt = t_c / 2000
    n = int(1.5 * 2000)
    spec_kw = dict(normal="wca", damping="none", clamp_normal=False)
    t, r, v_rel_end, m_eff_engine = _pair_run(spec_kw, {}, R1, R2, v0, dt, n, r_cut)
    assert m_eff_engine == pytest.approx(m_eff, rel=1e-14)
    t0 = PHASE * dt
    err = _compare_in_contact(t, r_cut - r, t0, sol, t_c)
    assert err < 1e-6 * sigma, err
    assert r.min() == pytest.approx(r_min, abs=1e-6 * sigma)
    assert v_rel_end == pytest.approx(v0, rel=1e-6)
    assert r.min() < sigma if v0 > 2.0 else r.min() > sigma  # energetic enough to pass sigma or not


def test_wca_wall():
    """A grain on a wall: sigma = R, so the force acts below 2^{1/6} R from the plane;
    z(t) matches the integral (m_eff = m) to 1e-6 R and the rebound is elastic."""
    R, v0 = 0.5, 2.0
    F = _wca_force(R)
    z_cut = WCA_CUT * R
    sol, t_c, _ = _contact_ode(lambda xi, xd: F(z_cut - xi), 1.0, v0, 10.0)
    dt = t_c / 2000
    spec_kw = dict(normal="wca", damping="none", tangential="none", clamp_normal=False)
    t, z, vel, _ = _wall_run(spec_kw, {}, R, [v0], dt, 3000, z_cut)
    err = _compare_in_contact(t, z_cut - z[:, 0], PHASE * dt, sol, t_c)
    assert err < 1e-6 * R, err
    assert z.min() == pytest.approx(_wca_r_min(R, 0.5 * v0 * v0), abs=1e-6 * R)
    assert vel[0, 2] == pytest.approx(v0, rel=1e-6)


# ---------------------------------------------------------------------------------
# Hertz between unlike materials, eq. 3.9
# ---------------------------------------------------------------------------------

Y = (3.0e5, 2.0e6)
NU = (0.3, 0.45)


def _K_39(R_eff, i, j):
    return 4.0 / 3.0 * math.sqrt(R_eff) / ((1 - NU[i] ** 2) / Y[i] + (1 - NU[j] ** 2) / Y[j])


def test_hertz_unlike_materials_pair(kernel):
    """Grains of radius 0.5 (material 0) and 0.35 (material 1): xi(t) matches the
    integral of m_eff xi'' = -K xi^{3/2} with K from eq. 3.9 to 1e-4 of the peak overlap;
    the peak overlap and the contact time equal Hertz's closed forms to 1e-4 (measured
    9e-6, 3e-7 and 3e-6 at 400 steps per contact).  With either grain's own modulus in
    eq. 3.7, K would be 0.57x or 4.3x as large."""
    R1, R2, v0 = 0.5, 0.35, 1.0
    R_eff = R1 * R2 / (R1 + R2)
    m_eff = _mass(R1) * _mass(R2) / (_mass(R1) + _mass(R2))
    K = _K_39(R_eff, 0, 1)
    sol, t_c, v_end = _contact_ode(lambda xi, xd: K * xi**1.5, m_eff, v0, 1.0)
    assert t_c == pytest.approx(float(an.hertz_contact_duration(m_eff, K, v0, exact=True)), rel=1e-9)
    xi_max = float(an.hertz_peak_overlap(m_eff, K, v0))
    dt = t_c / 400
    spec_kw = dict(normal="hertz", damping="none", n_materials=2, kernel=kernel)
    t, r, v_rel_end, _ = _pair_run(spec_kw, dict(Y=Y, poisson=NU), R1, R2, v0, dt, 600, R1 + R2, material=(0, 1))
    xi = R1 + R2 - r
    err = _compare_in_contact(t, xi, PHASE * dt, sol, t_c)
    assert err < 1e-4 * xi_max, err / xi_max
    assert xi.max() == pytest.approx(xi_max, rel=1e-4)
    # contact time: first touch at PHASE dt (free flight is exact), the end at the zero
    # crossing of xi, interpolated linearly between steps
    b = np.flatnonzero(xi > 0)[-1]
    t_on = PHASE * dt
    t_off = t[b] + (t[b + 1] - t[b]) * xi[b] / (xi[b] - xi[b + 1])
    assert t_off - t_on == pytest.approx(t_c, rel=1e-4)
    assert v_rel_end == pytest.approx(v0, rel=1e-6)


def test_hertz_grain_on_a_wall_of_another_material():
    """A grain (material 0) on a wall of material 1: R_eff = R, m_eff = m, K from eq. 3.9;
    the peak overlap matches Hertz's closed form and xi(t) the integral to 1e-4."""
    R, v0 = 0.5, 1.0
    K = _K_39(R, 0, 1)
    sol, t_c, _ = _contact_ode(lambda xi, xd: K * xi**1.5, 1.0, v0, 1.0)
    xi_max = float(an.hertz_peak_overlap(1.0, K, v0))
    dt = t_c / 400
    spec_kw = dict(normal="hertz", damping="none", tangential="none", n_materials=2)
    t, z, vel, _ = _wall_run(spec_kw, dict(Y=Y, poisson=NU), R, [v0], dt, 600, R, wall_material=1)
    xi = R - z[:, 0]
    err = _compare_in_contact(t, xi, PHASE * dt, sol, t_c)
    assert err < 1e-4 * xi_max, err / xi_max
    assert xi.max() == pytest.approx(xi_max, rel=1e-4)
    assert vel[0, 2] == pytest.approx(v0, rel=1e-6)


# ---------------------------------------------------------------------------------
# Brilliantov, eqs. 3.14 / 3.15
# ---------------------------------------------------------------------------------

A_VISC = 2e-3


def _brilliantov_e(K, A, m_eff, v0, clamp):
    """Restitution of m_eff xi'' = -K (xi^{3/2} + A sqrt(xi) xi') [max(., 0) if clamp]:
    scipy's integral, ended where xi returns to 0 or (clamped) the force returns to 0."""
    return ode.impact(lambda xi, xd: K * (xi**1.5 + A * math.sqrt(xi) * xd), m_eff, v0, clamp=clamp).e


@pytest.mark.parametrize("clamp", [True, False])
def test_brilliantov_restitution_on_a_wall(clamp):
    """Grains hit a wall at v0 = 0.3, 1, 3: e matches the integral of the contact
    equation to 1e-4 at each speed (measured <= 8e-6 at >= 500 steps per contact) and
    falls with the impact speed, as for viscoelastic spheres (0.77, 0.72, 0.67)."""
    R = 0.5
    K = 2.0 * 1e5 * math.sqrt(2.0)  # hertz_k 2e5: K_wall = hertz_k sqrt(R / (1/4))
    v0s = np.array([0.3, 1.0, 3.0])
    e_ref = np.array([_brilliantov_e(K, A_VISC, 1.0, v, clamp) for v in v0s])
    dt = float(an.hertz_contact_duration(1.0, K, v0s.max())) / 500
    n = int(1.3 * 500 * (v0s.max() / v0s.min()) ** 0.2)
    spec_kw = dict(normal="hertz", damping="brilliantov", tangential="none", clamp_normal=clamp)
    _, _, vel, _ = _wall_run(spec_kw, dict(hertz_k=2e5, A_visc=A_VISC), R, v0s, dt, n, R)
    e_sim = vel[:, 2] / v0s
    print("Brilliantov e:", e_sim, "reference:", e_ref)
    np.testing.assert_allclose(e_sim, e_ref, rtol=0, atol=1e-4)
    assert np.all(np.diff(e_ref) < -0.02) and np.all(np.diff(e_sim) < -0.02)


def test_brilliantov_unlike_pair(kernel):
    """Eq. 3.15: grains of materials 0 and 1 (unlike Y, nu, A) with the pair matrix
    A_visc = [[A_0, (A_0 + A_1)/2], [., A_1]]: e equals the integral with K from eq. 3.9
    and A = (A_0 + A_1)/2 to 1e-4 (0.5732; measured 3e-6), and differs from the integral
    with A_0 or A_1 alone (0.787, 0.436) by far more."""
    R1, R2, v0 = 0.5, 0.35, 1.0
    A0, A1 = 1e-3, 4e-3
    A01 = 0.5 * (A0 + A1)
    R_eff = R1 * R2 / (R1 + R2)
    m_eff = _mass(R1) * _mass(R2) / (_mass(R1) + _mass(R2))
    K = _K_39(R_eff, 0, 1)
    e_ref = _brilliantov_e(K, A01, m_eff, v0, clamp=True)
    e_A0, e_A1 = (_brilliantov_e(K, A, m_eff, v0, clamp=True) for A in (A0, A1))
    assert min(abs(e_A0 - e_ref), abs(e_A1 - e_ref)) > 0.02
    dt = float(an.hertz_contact_duration(m_eff, K, v0)) / 500
    spec_kw = dict(normal="hertz", damping="brilliantov", n_materials=2, kernel=kernel)
    params = dict(Y=Y, poisson=NU, A_visc=[[A0, A01], [A01, A1]])
    _, r, v_rel_end, _ = _pair_run(spec_kw, params, R1, R2, v0, dt, 700, R1 + R2, material=(0, 1))
    assert r[-1] > R1 + R2, "the contact did not end within the run"
    assert v_rel_end / v0 == pytest.approx(e_ref, abs=1e-4)


# ---------------------------------------------------------------------------------
# the Coulomb cap with clamp_normal = false
# ---------------------------------------------------------------------------------

MU = 0.2
GAMMA_N = 20.0


def _normal_impulses(K, v0, R, clamp):
    """Integrals over one Hertz + dashpot wall contact (m = 1) of F_n, |F_n| and
    (R - xi)|F_n|, from scipy's integral of xi'' = -F_n, F_n = K xi^{3/2} + gamma_n xi'
    [max(F_n, 0) if clamp]."""
    r = ode.impact(lambda xi, xd: K * xi**1.5 + GAMMA_N * xd, 1.0, v0, clamp=clamp, lever=R)
    return r.J, r.J_abs, r.L


@pytest.mark.parametrize("tangential", ["viscous", "history"])
@pytest.mark.parametrize("clamp", [False, True])
def test_coulomb_cap_uses_the_magnitude_of_the_unclamped_normal_force(clamp, tangential):
    """Oblique impact in gross sliding (vt = 3, vn = 1, mu = 0.2), Hertz + dashpot:
    the tangential velocity drops by mu int |F_n| dt and the spin is mu int (R - xi)
    |F_n| dt / I, from the integral, to 2e-3 relative (the dashpot's force jump makes
    the engine first order; measured 5e-5).  Unclamped, int |F_n| exceeds the normal
    impulse int F_n by 3.1 % (the attractive tail), 15x the tolerance, so a cap on
    max(F_n, 0) or on F_n would fail; clamped the two integrals coincide.  The normal
    rebound is checked against the same integral.  Viscous law with gamma_t = 1e4 (on
    its cap throughout); history law with k_t = 1e5 and gamma_t = 0 (with a large
    gamma_t the reset spring -(F_t + gamma_t v_t)/k_t carries the damping term into the
    next step and the contact sticks part of the time, as in LAMMPS)."""
    R, vn, vt = 0.5, 1.0, 3.0
    K = 1e5 * math.sqrt(2.0)
    J, J_abs, L = _normal_impulses(K, vn, R, clamp)
    if clamp:
        assert J_abs == pytest.approx(J, rel=1e-10)
    else:
        assert J_abs > 1.02 * J, (J, J_abs)
    assert vt - 3.5 * MU * J_abs > 0.5  # the contact point slips throughout
    dt = float(an.hertz_contact_duration(1.0, K, vn)) / 2000
    spec_kw = dict(normal="hertz", damping="dashpot", tangential=tangential, clamp_normal=clamp)
    params = dict(hertz_k=1e5, gamma_n=GAMMA_N, mu=MU, gamma_t=1e4 if tangential == "viscous" else 0.0, k_t=1e5)
    _, _, vel, omega = _wall_run(spec_kw, params, R, [vn], dt, 2600, R, vt=vt)
    I = 0.4 * R * R
    assert vel[0, 2] == pytest.approx(J - vn, rel=2e-3)  # normal rebound: v' = -vn + int F_n
    assert vt - vel[0, 0] == pytest.approx(MU * J_abs, rel=2e-3)
    assert omega[0, 1] == pytest.approx(MU * L / I, rel=2e-3)  # about +y: rolling along +x
    assert abs(vel[0, 1]) < 1e-12 and abs(omega[0, 0]) < 1e-12 and abs(omega[0, 2]) < 1e-12

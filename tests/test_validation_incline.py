"""Validation, thesis Sec. 4.1: a sphere on an inclined plane.

A single grain (d = m = g = 1, R = 1/2) rests on the plane z = 0 of the incline frame,
gravity ``jd.gravity_incline(10 deg)`` = (-sin, 0, -cos): downhill is -x.

* mu = 0: no tangential force, the grain slides at a = g sin(theta)
  (:func:`jaxdem.verify.analytic.incline_acceleration` with rolling=False).
* Friction (viscous law, Cundall-Strack history law): after the slipping transient it
  rolls.  For a rigid sphere a = (5/7) g sin(theta).  The engine resolves the contact
  with a soft Hertz overlap: the contact point sits at distance R - xi from the centre
  (xi = (m g cos(theta) / K_wall)^{2/3} the static overlap), which is both the lever arm
  of the friction torque and the radius in the rolling condition v = (R - xi) omega, so

      a = g sin(theta) / (1 + (2/5) (R / (R - xi))^2).

  That differs from 5/7 g sin(theta) by ~4e-4 relative at hertz_k = 1e5, so the 5/7
  law is checked with a stiff contact (hertz_k = 1e7, xi/R = 3.4e-5, a 1.9e-5 shift)
  and the lever-corrected law with the soft one.

Tolerance: 1e-4 relative on the fitted acceleration (the acceptance figure).  With a
constant force velocity Verlet is exact, so what is measured here is the physics of the
contact model, not the integrator; float64 round-off (~1e-13 on the slope) is far below
the tolerance.  The fit is a least-squares line through v_x(t) over t in [1, 2], long
after the slip transient (which ends by t ~ 0.2 for the initial slip used here).
"""

import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import run
from jaxdem.engine import walls as wl
from jaxdem.engine.contact.geometry import hertz_prefactor
from jaxdem.verify import analytic as an

THETA = np.deg2rad(10.0)
R = 0.5
G = 1.0
RTOL = 1e-4  # relative, on the fitted acceleration
T_END = 2.0
T_FIT = 1.0  # fit window [T_FIT, T_END]: after the transient


def _incline(tangential, hertz_k, mu, gamma_t=0.0, k_t=0.0, slip0=0.3, dt=1e-4, wall_lever="contact"):
    """Run one grain on the incline; returns (K_wall, xi_static, records).

    The grain starts at its static normal equilibrium (no bounce) with a downhill
    velocity slip0 and no spin, i.e. slipping: friction must spin it up."""
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    spec = jd.SceneSpec(n=1, normal="hertz", damping="dashpot", tangential=tangential, walls=(ws,), wall_lever=wall_lever)
    p = jd.make_params(
        spec, dt=dt, gravity=jd.gravity_incline(THETA), hertz_k=hertz_k, gamma_n=20.0,
        mu=mu, gamma_t=gamma_t, k_t=k_t, walls=(wp,),
    )
    K_wall = float(hertz_prefactor(p, 0, 0, R))
    # the documented convention: a grain-wall contact has R_eff = R = 2 x the pair's 1/4
    np.testing.assert_allclose(K_wall, hertz_k * np.sqrt(2.0), rtol=1e-12)
    xi = (G * np.cos(THETA) / K_wall) ** (2.0 / 3.0)  # m = 1
    st = jd.make_state(spec, pos=[[0.0, 0.0, R - xi]], vel=[[-slip0, 0.0, 0.0]])
    n = int(round(T_END / dt))
    st, rec = run.simulate(
        spec, p, st, n, record_every=50, observables=("t", "pos", "vel", "omega"), chunk_steps=20000,
    )
    return K_wall, xi, rec


def _fitted_acceleration(rec):
    """Downhill acceleration: slope of -v_x(t) over the fit window."""
    t = rec["t"]
    vx = rec["vel"][:, 0, 0]
    m = (t >= T_FIT - 1e-12) & (t <= T_END + 1e-12)
    assert m.sum() > 100
    return -np.polyfit(t[m], vx[m], 1)[0]


def _lever_corrected(xi):
    return G * np.sin(THETA) / (1.0 + 0.4 * (R / (R - xi)) ** 2)


@pytest.mark.parametrize(
    "tangential,kw",
    [("none", {}), ("viscous", dict(gamma_t=100.0)), ("history", dict(gamma_t=50.0, k_t=1e4))],
)
def test_frictionless_slides_at_g_sin_theta(tangential, kw):
    """mu = 0 (or no tangential law): a = g sin(theta) to 1e-4, no spin, no normal drift."""
    _, xi, rec = _incline(tangential, 1e5, mu=0.0, **kw)
    a = _fitted_acceleration(rec)
    a_ref = an.incline_acceleration(THETA, rolling=False, g=G)
    assert abs(a / a_ref - 1.0) < RTOL, (a, a_ref)
    if "omega" in rec and tangential != "none":
        assert np.max(np.abs(rec["omega"])) == 0.0
    # the grain stays at its static overlap (it started there): no bounce, no sinking
    np.testing.assert_allclose(rec["pos"][:, 0, 2], R - xi, rtol=0, atol=1e-3 * xi)


@pytest.mark.parametrize(
    "tangential,kw",
    [("viscous", dict(gamma_t=100.0)), ("history", dict(gamma_t=50.0, k_t=1e4))],
)
def test_stiff_contact_rolls_at_five_sevenths(tangential, kw):
    """Stiff contact (hertz_k = 1e7): a = (5/7) g sin(theta) to 1e-4 relative."""
    _, xi, rec = _incline(tangential, 1e7, mu=0.5, **kw)
    assert xi / R < 1e-4  # the lever-arm shift 0.57 xi/R ~ 2e-5 is inside the tolerance
    a = _fitted_acceleration(rec)
    a_ref = an.incline_acceleration(THETA, rolling=True, g=G)
    assert abs(a / a_ref - 1.0) < RTOL, (a, a_ref, a / a_ref - 1.0)


@pytest.mark.parametrize(
    "tangential,kw",
    [("viscous", dict(gamma_t=100.0)), ("history", dict(gamma_t=50.0, k_t=1e4))],
)
def test_soft_contact_rolls_with_lever_arm_R_minus_xi(tangential, kw):
    """Soft contact (hertz_k = 1e5): a = g sin / (1 + 0.4 (R/(R - xi))^2) to 1e-4, and it
    is measurably (> 1e-4) off the rigid 5/7 law: the lever correction is resolved."""
    _, xi, rec = _incline(tangential, 1e5, mu=0.5, **kw)
    a = _fitted_acceleration(rec)
    a_lev = _lever_corrected(xi)
    a_57 = an.incline_acceleration(THETA, rolling=True, g=G)
    assert abs(a / a_lev - 1.0) < RTOL, (a, a_lev, a / a_lev - 1.0)
    assert abs(a_lev / a_57 - 1.0) > 3e-4  # the two laws are distinguishable here
    assert abs(a / a_57 - 1.0) > 2 * RTOL

    # the rolling condition at the contact point, v_x = (R - xi) omega_y, after the transient
    t = rec["t"]
    late = t >= T_FIT
    vx = rec["vel"][late, 0, 0]
    wy = rec["omega"][late, 0, 1]
    slip = vx - (R - xi) * wy
    f_t = 1.0 * (G * np.sin(THETA) - a_lev)  # friction needed: m (g sin - a)
    if tangential == "viscous":
        # the viscous law needs a steady slip u = F_t / gamma_t below the Coulomb cap
        np.testing.assert_allclose(-slip, f_t / kw["gamma_t"], rtol=1e-4)
    else:
        # the history spring holds the contact point: no slip at all
        assert np.max(np.abs(slip)) < 1e-6 * np.max(np.abs(vx))


@pytest.mark.parametrize("wall_model", ["flat", "virtual_grain"])
def test_the_radius_lever_rolls_at_five_sevenths_on_a_soft_contact(wall_model):
    """``wall_lever = "radius"`` (LAMMPS's wall/gran): the friction's torque and the rolling
    velocity both take R, whatever the overlap, so even the soft contact rolls at
    (5/7) g sin(theta), where the contact-point lever gives the corrected law above."""
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    spec = jd.SceneSpec(n=1, normal="hertz", damping="dashpot", tangential="viscous", walls=(ws,),
                        wall_model=wall_model, wall_lever="radius")
    p = jd.make_params(spec, dt=1e-4, gravity=jd.gravity_incline(THETA), hertz_k=1e5, gamma_n=20.0, mu=0.5,
                       gamma_t=100.0, walls=(wp,))
    st = jd.make_state(spec, pos=[[0.0, 0.0, R]], vel=[[-0.3, 0.0, 0.0]])  # touching; settles by T_FIT
    n = int(round(T_END / 1e-4))
    _, rec = run.simulate(spec, p, st, n, record_every=50, observables=("t", "pos", "vel", "omega"), chunk_steps=20000)
    a = _fitted_acceleration(rec)
    xi = R - float(np.mean(rec["pos"][rec["t"] >= T_FIT, 0, 2]))
    assert 0.57 * xi / R > 3 * RTOL  # soft: the contact-point lever would be off by this much
    assert abs(a / an.incline_acceleration(THETA, rolling=True, g=G) - 1.0) < RTOL

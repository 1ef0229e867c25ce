"""Validation: oblique impact of a sphere on a wall with Coulomb friction, gross sliding.

A non-spinning grain (R = 1/2, m = 1, I = 2/5 m R^2) hits the plane z = 0 with normal
speed vn = 1 and tangential speed vt = 3 along +x, no gravity, Hertz normal force,
mu = 0.2.  The contact point slips throughout (vt > (7/2) mu (1 + e) vn, Walton 1993),
so the friction force is mu F_n all along and its impulse is mu times the normal one:

    vt' = vt - mu (1 + e) vn,     omega' = (5/2) mu (1 + e) vn / R

(:func:`jaxdem.verify.analytic.oblique_sliding`), with e = vn'/vn the normal restitution
measured in the same run.  omega is about +y (rolling forward along +x over a floor).
Tangential laws: viscous with gamma_t = 1000, so that gamma_t |u| > mu F_n at every
step (the Coulomb cap is active throughout: asserted), and the Cundall-Strack history
law (k_t = 1e5, the spring saturates at the cap at every step).

Tolerances, and why:

* vt': 1e-10 relative.  In the discrete scheme the tangential force is exactly mu times
  the (clamped) normal force at every step, both enter the same velocity-Verlet kicks,
  so the tangential impulse is mu times the normal impulse to round-off (~1e-15
  measured); 1e-10 leaves room for accumulation over the ~300 steps.
* omega': the torque's lever arm is the distance from the centre to the contact point,
  R - xi(t) (the wall's foot point), not R.  The spin is therefore (5/2) mu (1+e) vn / R
  times (1 - <xi>/R), <xi> the force-weighted mean overlap over the contact.
  - Against the rigid formula (R): tolerance 1.2 <xi>/R-ish; we assert 2 xi_max/R
    (xi_max/R = 0.019 here; measured deficit 1.56%).
  - Against the lever-corrected formula.  Elastic Hertz contact: <xi> = (1/2)
    B(7/5, 1/2) xi_max = 0.8176 xi_max in closed form (F-weighted time average along
    the Hertz trajectory); tolerance 1e-5, measured 1.5e-7 at 200 steps per contact
    (5.8e-7 at 100: O(dt^2)).  With a dashpot the weighted mean comes from a local fine-step RK4 of the
    contact equation; tolerance 1e-4, measured 1.1e-5: the dashpot's force jump at
    first touch makes the engine's contact trajectory first-order accurate in dt
    (~gamma_n dt ~ 3e-3 relative on the impulse, cf. test_validation_restitution.py),
    and the lever correction (1.4% of omega') inherits that relative error.
"""

import math

import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import run
from jaxdem.engine import walls as wl
from jaxdem.engine.contact.geometry import hertz_prefactor
from jaxdem.verify import analytic as an

R = 0.5
VN, VT, MU = 1.0, 3.0, 0.2
HERTZ_K = 1e5
N_PER_CONTACT = 200


def _oblique(tangential, damping="none", gamma_n=0.0, gamma_t=0.0, k_t=0.0, hertz_k=HERTZ_K, onset="touch"):
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    spec = jd.SceneSpec(n=1, normal="hertz", damping=damping, tangential=tangential, walls=(ws,), onset=onset)
    p0 = jd.make_params(spec, dt=1.0, gravity=(0.0, 0.0, 0.0), hertz_k=hertz_k, walls=(wp,))
    K = float(hertz_prefactor(p0, 0, 0, R))
    dt = float(an.hertz_contact_duration(1.0, K, VN)) / N_PER_CONTACT
    p = jd.make_params(
        spec, dt=dt, gravity=(0.0, 0.0, 0.0), hertz_k=hertz_k, gamma_n=gamma_n,
        mu=MU, gamma_t=gamma_t, k_t=k_t, walls=(wp,),
    )
    # first touch 0.3 of a step into the third step: a contact that closes within the first
    # half step of a run is placed to first order (the first half kick uses the force at
    # t = 0 over [0, dt/2], not a whole step window; jaxdem.engine.contact.table.onset_weights)
    st = jd.make_state(spec, pos=[[0.0, 0.0, R + 2.3 * VN * dt]], vel=[[VT, 0.0, -VN]])
    n = int(1.5 * N_PER_CONTACT)
    st, rec = run.simulate(spec, p, st, n, record_every=1, observables=("vel", "omega", "pos", "wall_force"))
    assert float(st.pos[0, 2]) > R  # the contact is over
    return K, st, rec


def _lever_factor_elastic(xi_max):
    """1 - <xi>/R with <xi> = int F xi dt / int F dt = (1/2) B(7/5, 1/2) xi_max (elastic Hertz:
    on the trajectory xi' = v0 sqrt(1 - (xi/xi_max)^{5/2}); substitute w = (xi/xi_max)^{5/2})."""
    B = math.gamma(1.4) * math.gamma(0.5) / math.gamma(1.9)
    return 1.0 - 0.5 * B * xi_max / R


def _lever_factor_rk4(K, gamma_n, v0, n=20000):
    """1 - <xi>/R for the clamped Hertz + dashpot contact (m = 1), by a fine fixed-step RK4 of
    y = (xi, xi', J = int F dt, M = int F xi dt) up to the end of contact (F back to 0 or
    xi back to 0).  The last step is not cut at the event; that O(h) error is ~5e-8 here
    (checked: halving h changes the factor by 4.5e-8; at gamma_n = 0 it reproduces the
    closed form to 1e-14)."""

    def force(xi, xd):
        return max(K * max(xi, 0.0) ** 1.5 + gamma_n * xd, 0.0) if xi > 0 else 0.0

    def rhs(y):
        xi, xd = y[0], y[1]
        F = force(xi, xd)
        return np.array([xd, -F, F, F * xi])

    tc = float(an.hertz_contact_duration(1.0, K, v0))
    h = tc / n
    y = np.array([0.0, v0, 0.0, 0.0])
    for _ in range(4 * n):
        k1 = rhs(y)
        k2 = rhs(y + 0.5 * h * k1)
        k3 = rhs(y + 0.5 * h * k2)
        k4 = rhs(y + h * k3)
        yn = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        if yn[1] < 0 and (force(yn[0], yn[1]) <= 0.0 or yn[0] <= 0.0):
            break
        y = yn
    J, M = yn[2], yn[3]
    return 1.0 - (M / J) / R


def _check_sliding(K, st, rec, lever_factor, spin_rtol, gamma_t=None, vt_rtol=1e-10):
    v = np.asarray(st.vel)[0]
    w = np.asarray(st.omega)[0]
    e = v[2] / VN
    assert 0.0 < e <= 1.0 + 1e-9
    assert an.sliding_regime(VN, VT, MU, e)
    vt_ref, om_ref = an.oblique_sliding(VN, VT, MU, e, R)
    # tangential: exact in the discrete scheme (see the module docstring)
    np.testing.assert_allclose(v[0], vt_ref, rtol=vt_rtol)
    np.testing.assert_allclose(v[1], 0.0, atol=1e-14)
    # still slipping forward at the end (gross sliding): u = vt' - (R - xi) omega' > 0
    assert v[0] - R * w[1] > 0.5
    # spin: rigid formula within the lever-arm effect, corrected formula to spin_rtol
    xm = float(an.hertz_peak_overlap(1.0, K, VN))
    assert abs(w[1] / om_ref - 1.0) < 2 * xm / R
    np.testing.assert_allclose(w[1], om_ref * lever_factor, rtol=spin_rtol)
    np.testing.assert_allclose([w[0], w[2]], 0.0, atol=1e-12)
    if gamma_t is not None:
        # the Coulomb cap was active at every step: gamma_t |u| > mu F_n along the record
        F_n = -rec["wall_force"][:, 0, 2]
        z = rec["pos"][:, 0, 2]
        u = rec["vel"][:, 0, 0] - z * rec["omega"][:, 0, 1]
        on = F_n > 0
        assert np.all(gamma_t * np.abs(u[on]) > MU * F_n[on])
    return e


@pytest.mark.parametrize(
    "tangential,kw",
    [("viscous", dict(gamma_t=1000.0)), ("history", dict(k_t=1e5, gamma_t=0.0))],
)
def test_elastic_oblique_impact_gross_sliding(tangential, kw):
    """Elastic normal contact (e = 1 - O(dt^2), measured): vt' exact, omega' with the
    closed-form lever factor 1 - 0.8176 xi_max/R."""
    K, st, rec = _oblique(tangential, **kw)
    xm = float(an.hertz_peak_overlap(1.0, K, VN))
    e = _check_sliding(K, st, rec, _lever_factor_elastic(xm), 1e-5, gamma_t=kw["gamma_t"] if tangential == "viscous" else None)
    assert abs(e - 1.0) < 1e-4


@pytest.mark.parametrize(
    "tangential,kw,onset",
    [("viscous", dict(gamma_t=1000.0), "touch"), ("history", dict(k_t=1e5, gamma_t=0.0), "touch"),
     ("history", dict(k_t=1e5, gamma_t=0.0), "step")],
)
def test_damped_oblique_impact_gross_sliding(tangential, kw, onset):
    """Hertz + dashpot (gamma_n = 20, e ~ 0.75 measured in the run): vt' exact, omega' with
    the lever factor from a fine RK4 of the contact.

    The history spring starts at zero and stays below the cap mu F_n for its first
    ~mu F_n(0+) / (k_t v_t) = 1.3e-5 time units (0.7 of a step here): the tangential impulse
    is then not quite mu times the normal one.  With ``onset = "step"`` the first step's
    spring is v_t dt, which saturates at once, and the identity holds to round-off; with
    ``"touch"`` the spring grows over the part of the step in contact, as in the contact
    equation, and vt' falls short of it by a few 1e-6 of vt' (tolerance 1e-4)."""
    gamma_n = 20.0
    K, st, rec = _oblique(tangential, damping="dashpot", gamma_n=gamma_n, onset=onset, **kw)
    vt_rtol = 1e-4 if (tangential == "history" and onset == "touch") else 1e-10
    e = _check_sliding(K, st, rec, _lever_factor_rk4(K, gamma_n, VN), 1e-4,
                       gamma_t=kw["gamma_t"] if tangential == "viscous" else None, vt_rtol=vt_rtol)
    assert 0.7 < e < 0.8

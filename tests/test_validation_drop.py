"""Validation, thesis Sec. 4.2: a grain dropped on the channel's base.

One grain (d = m = g = 1, R = 1/2) falls from rest at height h = 2 (centre at R + h)
onto the plane z = 0 (Hertz, K_wall = hertz_k sqrt(2), m_eff = m) and bounces.

How the bounces are measured.  In free flight velocity Verlet is exact (the force is
constant), so every recorded point of a flight gives, to round-off, the apex height
z + v_z^2 / 2g - R and the speed at which the grain crosses the contact height z = R,
v_R = sqrt(v_z^2 + 2 g (z - R)).  A bounce's restitution is v_R(after) / v_R(before):
the ratio of rebound to impact speeds, both taken at the first-touch height.

* Zero damping (4.2.1): the grain rebounds to the same height and the peak wall force
  is the same at every bounce, to 1e-3 relative (the acceptance figure; measured: apex
  heights within 1.0e-5 of h after 3 bounces, peak forces within 8.7e-6 of the first).
  The peak force also matches the Hertz peak at that impact speed to 1e-3 (energy
  balance including gravity's work over the overlap, which shifts it by 0.4%; measured
  4.0e-5 .. 4.9e-5).
* Finite damping (4.2.2, linear dashpot, clamped at F >= 0): heights fall, and each
  bounce's restitution matches a fine-dt RK4 integral of the 1D contact equation at
  that bounce's impact speed,

      m xi'' = m g - max(K xi^{3/2} + gamma_n m xi', 0),   xi(0) = 0, xi'(0) = v_R,

  integrated until xi returns to 0 (same definition as in the simulation; gravity acts
  during the contact).  Tolerance 1e-3 absolute on e.  The engine's error here is FIRST
  order in dt: the dashpot force jumps from 0 to gamma_n m v_R when the contact opens,
  and a fixed-step trapezoid (velocity Verlet) misplaces that jump's impulse by up to
  gamma_n m v_R dt / 2, i.e. |de| <~ gamma_n dt / 2 = 2.5e-4 at the dt used (measured
  |de| = 1.0e-4 .. 2.4e-4 over the 4 bounces; 9.7e-4 at twice that dt).
"""

import numpy as np

import jaxdem as jd
from jaxdem.engine import run
from jaxdem.engine import walls as wl
from jaxdem.engine.contact.geometry import hertz_prefactor
from jaxdem.verify import analytic as an

R = 0.5
G = 1.0
H = 2.0  # drop height of the lowest point above the base
HERTZ_K = 1e5


def _drop(damping, gamma_n, dt, t_end):
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    spec = jd.SceneSpec(n=1, normal="hertz", damping=damping, tangential="none", walls=(ws,))
    p = jd.make_params(spec, dt=dt, gravity=(0.0, 0.0, -G), hertz_k=HERTZ_K, gamma_n=gamma_n, walls=(wp,))
    K = float(hertz_prefactor(p, 0, 0, R))
    np.testing.assert_allclose(K, HERTZ_K * np.sqrt(2.0), rtol=1e-12)
    st = jd.make_state(spec, pos=[[0.0, 0.0, R + H]])
    n = int(round(t_end / dt))
    _, rec = run.simulate(spec, p, st, n, record_every=1, observables=("t", "pos", "vel", "wall_force"), chunk_steps=20000)
    return K, rec


def _segments(rec):
    """Split the record into flights and contacts (by the wall force).

    Returns (flights, contacts): lists of index arrays, in time order."""
    F = rec["wall_force"][:, 0, 2]
    inc = F != 0.0
    lab = np.cumsum(np.r_[0, np.abs(np.diff(inc.astype(int)))])
    flights, contacts = [], []
    for s in np.unique(lab):
        idx = np.flatnonzero(lab == s)
        (contacts if inc[idx[0]] else flights).append(idx)
    return flights, contacts


def _flight_invariants(rec, idx):
    """(apex height above first touch, speed at z = R) of one flight, from its middle record."""
    i = idx[len(idx) // 2]
    z = rec["pos"][i, 0, 2]
    vz = rec["vel"][i, 0, 2]
    return z + vz * vz / (2 * G) - R, np.sqrt(vz * vz + 2 * G * (z - R))


def _peak(y):
    """Largest sample refined by the parabola through it and its neighbours."""
    k = int(np.argmax(y))
    y0, y1, y2 = y[k - 1], y[k], y[k + 1]
    d = y0 - 2 * y1 + y2
    return y1 - 0.125 * (y0 - y2) ** 2 / d if d < 0 else y1


def _hertz_peak_force_with_gravity(K, v):
    """F_max = K xi^{3/2} at the turning point: (2/5) K xi^{5/2} = m v^2/2 + m g xi (m = 1)."""
    xi = an.hertz_peak_overlap(1.0, K, v)
    for _ in range(50):  # Newton
        f = 0.4 * K * xi**2.5 - 0.5 * v * v - G * xi
        xi -= f / (K * xi**1.5 - G)
    return K * xi**1.5


def test_zero_damping_same_height_and_same_peak_force():
    """damping='none': every rebound reaches h and every bounce has the same peak force
    (1e-3 relative), equal to the Hertz peak at v = sqrt(2 g h) (1e-3 relative)."""
    dt = 2e-4  # ~120 steps per contact
    K, rec = _drop("none", 0.0, dt, 13.0)
    flights, contacts = _segments(rec)
    assert len(contacts) == 3 and len(flights) == 4
    apex = np.array([_flight_invariants(rec, f)[0] for f in flights])
    np.testing.assert_allclose(apex[0], H, rtol=1e-12)  # the initial condition
    np.testing.assert_allclose(apex[1:], H, rtol=1e-3)
    F = -rec["wall_force"][:, 0, 2]
    peaks = np.array([_peak(F[c]) for c in contacts])
    np.testing.assert_allclose(peaks, peaks[0], rtol=1e-3)
    F_ref = _hertz_peak_force_with_gravity(K, np.sqrt(2 * G * H))
    np.testing.assert_allclose(peaks, F_ref, rtol=1e-3)


def _restitution_with_gravity(v, K, gamma_n):
    """Fine-dt RK4 (jaxdem.verify.analytic.integrate_normal_impact) of the clamped Hertz-dashpot
    contact with gravity acting during the contact; xi from first touch back to xi = 0."""

    def el(xi):
        return K * np.maximum(xi, 0.0) ** 1.5

    def diss(xi, xd):
        contact = np.where(xi > 0, np.maximum(el(xi) + gamma_n * xd, 0.0), np.maximum(gamma_n * xd, 0.0))
        return contact - el(xi) - G  # total force = contact force - m g (m = 1)

    return an.integrate_normal_impact(v, 1.0, el, diss, clamp=False).e


def test_damped_heights_fall_and_restitution_matches_contact_integral():
    """damping='dashpot' (gamma_n = 5, clamped): rebound heights fall at every bounce, and
    each bounce's e = v_R(after)/v_R(before) matches the contact integral at that v_R to
    1e-3 (first-order error ~gamma_n dt/2 = 2.5e-4, see the module docstring)."""
    gamma_n, dt = 5.0, 1e-4
    K, rec = _drop("dashpot", gamma_n, dt, 13.0)
    flights, contacts = _segments(rec)
    assert len(contacts) >= 4
    inv = np.array([_flight_invariants(rec, f) for f in flights])
    apex, vR = inv[:, 0], inv[:, 1]
    assert np.all(np.diff(apex) < 0)  # every bounce loses height
    np.testing.assert_allclose(vR[0], np.sqrt(2 * G * H), rtol=1e-12)
    e_sim = vR[1:] / vR[:-1]
    e_ref = np.array([_restitution_with_gravity(v, K, gamma_n) for v in vR[:-1]])
    np.testing.assert_allclose(e_sim, e_ref, rtol=0, atol=1e-3)
    # Hertz + linear dashpot: e falls as the impacts slow (velocity-dependent e)
    assert np.all(np.diff(e_ref) < 0)
    assert np.all(e_ref < 1.0) and np.all(e_ref > 0.9)
    # the peak wall force falls with the impact speed (Fig. 4.5)
    F = -rec["wall_force"][:, 0, 2]
    peaks = np.array([_peak(F[c]) for c in contacts])
    assert np.all(np.diff(peaks) < 0)

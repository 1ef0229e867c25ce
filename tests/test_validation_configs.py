"""The shipped validation scenes (configs/validation/*.toml), each run as a user runs it
(``jaxdem.scene.load_scene(path).run()``) and asserted against its analytic answer, so
that a wrong constant in a file (or in the loader) shows.

* drop_elastic: the flight invariant z + v_z^2 / 2g equals the release height in every
  flight (rebound to the release height) and the total energy is conserved.
* drop_damped: each bounce's speed ratio at the contact height equals the restitution of
  the Tsuji contact equation with gravity acting during the contact (scipy's integral,
  tests/ode_reference.py), which is e = 0.7 up to the polynomial fit and gravity's
  impulse over the contact.
* gas_energy: the total energy is conserved (velocity Verlet's O(dt^2)), the initial
  momentum is zero, and the momentum changes only by the walls' impulse, step by step
  (the pair forces cancel: Newton's third law).
* hertz_impact_pair / hertz_impact_wall: contact duration and peak overlap from Hertz
  theory (t_c = 3.2181 (m_eff^2 / (K^2 v))^{1/5}, xi_max = (5 m_eff v^2 / 4K)^{2/5}),
  K = hertz_k for a pair of unit grains and hertz_k sqrt(2) for a wall; the speeds are
  exchanged (pair) or reversed (wall).
* incline_slide: v_x = -g sin(theta) t exactly (no tangential force) and the grain
  rests at the static Hertz overlap (m g cos(theta) / K)^{2/3}.
* incline_roll: rolling without slipping, a = (5/7) g sin(theta) (and the soft
  contact's lever-corrected value, see tests/test_validation_incline.py), omega_y = v_x / (R - xi).
* oblique_impact: gross sliding, unclamped Tsuji: the tangential velocity drops by
  mu int |F_n| dt, the spin is mu int (R - xi) |F_n| dt / I and the normal rebound is
  int F_n dt - vn, all three integrals from scipy's integral of the normal contact; the
  rigid-body result vt' = vt - mu (1 + e) vn, omega' = (5/2) mu (1 + e) vn / R holds to
  the size of the attractive tail and the lever.
* restitution_linear: e = 0.8 and t_c = pi / sqrt(k/m_eff - gamma_n^2/4) exactly for the
  unclamped linear spring-dashpot (eq. 3.13).

Runs are shortened with ``overrides`` only where the answer is unchanged.  The whole file
takes ~25 s (one core, busy host).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import ode_reference as ode
import pytest

from jaxdem.engine.contact.damping import tsuji_alpha
from jaxdem.scene import load_scene

VALIDATION = Path(__file__).resolve().parents[1] / "configs" / "validation"
R = 0.5
HERTZ_K = 1e5
K_WALL = HERTZ_K * math.sqrt(2.0)  # R_eff = R = 1/2 against the pair's 1/4
HERTZ_TC = 2.0 * 1.25**0.4 * math.sqrt(math.pi) * math.gamma(1.4) / math.gamma(0.9)  # 3.2180655


def _run(name, overrides=()):
    scene = load_scene(VALIDATION / f"{name}.toml", overrides=list(overrides))
    st, rec = scene.run()
    return scene, st, rec


def test_every_validation_config_is_asserted_here():
    me = "test_every_validation_config_is_asserted_here"
    tested = {n[len("test_"):] for n in globals() if n.startswith("test_") and n != me}
    assert {p.stem for p in VALIDATION.glob("*.toml")} == tested


def _flights(rec, eps=1e-9):
    """Index arrays of the records in free flight (z > R: no contact), in time order."""
    z = rec["pos"][:, 0, 2]
    free = z > R + eps
    lab = np.cumsum(np.r_[0, np.abs(np.diff(free.astype(int)))])
    return [np.flatnonzero(lab == s) for s in np.unique(lab) if free[lab == s][0]]


def _flight_energy(rec, idx, g=1.0):
    """z + v_z^2 / 2g over the records idx (constant in a flight, to round-off)."""
    z, vz = rec["pos"][idx, 0, 2], rec["vel"][idx, 0, 2]
    return z + vz * vz / (2 * g)


def test_drop_elastic():
    """Released from rest at z = 3: every flight has z + v_z^2/2 = 3 (the grain bounces
    back to its release height) to 1e-5 (measured 1.8e-6 after the bounce), and the
    total energy stays 3 to 3e-4 through the contact too (measured 9.1e-5, velocity
    Verlet's O(dt^2) inside the contact)."""
    scene, st, rec = _run("drop_elastic")
    z0 = float(np.asarray(scene.state.pos)[0, 2])
    assert z0 == 3.0
    fl = _flights(rec)
    assert len(fl) >= 2, "no bounce in the run"
    for idx in fl:
        np.testing.assert_allclose(_flight_energy(rec, idx), z0, rtol=0, atol=1e-5)
    np.testing.assert_allclose(rec["energy"], z0, rtol=3e-4)
    # the bounce: v_z changes sign once, the first contact at the free-fall time sqrt(2 (z0 - R))
    t_hit = math.sqrt(2 * (z0 - R))
    assert rec["t"][fl[0][-1]] < t_hit < rec["t"][fl[1][0]]


def test_drop_damped():
    """Tsuji e = 0.7, unclamped: the speed at the contact height falls by the same factor
    at every bounce, the restitution of m xi'' = m g - K xi^{3/2} - alpha(0.7)
    sqrt(2 m K) xi^{1/4} xi' at that speed (scipy), to 1e-3 (measured 3.2e-4); that is
    0.7 to within the fit's 5.6e-5 and gravity's push over the contact (0.6984 and
    0.6976 at the two bounces, against 0.69994 without gravity), and the heights fall by
    e^2 = 0.49 to 2 % per bounce (measured 0.488, 0.486)."""
    scene, st, rec = _run("drop_damped")
    assert float(scene.params.e) == 0.7
    fl = _flights(rec)
    assert len(fl) >= 3, "fewer than two bounces in the run"
    v_R = [math.sqrt(2 * (float(np.mean(_flight_energy(rec, idx))) - R)) for idx in fl]
    c = float(tsuji_alpha(0.7)) * math.sqrt(2.0 * K_WALL)
    for v_in, v_out in zip(v_R[:-1], v_R[1:]):
        ref = ode.impact(lambda x, xd: K_WALL * x**1.5 + c * x**0.25 * xd, 1.0, v_in, g=1.0)
        assert v_out / v_in == pytest.approx(ref.e, abs=1e-3), (v_in, v_out, ref.e)
        assert abs(ref.e - 0.7) < 1e-2
        assert (v_out / v_in) ** 2 == pytest.approx(0.49, rel=0.02)


def test_gas_energy():
    """27 elastic grains in a box, no gravity, 2 of the file's 5 time units, every step
    recorded: the total energy is conserved to 5e-5 relative (measured 1.8e-5), and to
    second order in dt (at dt/4 the error is 8x or more smaller; measured 14x); the
    initial momentum is zero, and the momentum changes by exactly the walls' impulse of
    each velocity-Verlet step, P_k - P_{k-1} = -(dt/2) (W_k + W_{k-1}), W the total force
    on the walls (the grain pairs' forces cancel), to round-off."""
    scene, st, rec = _run("gas_energy", ["scene.duration=2.0", "output.every=1",
                                         "output.observables=['t','energy','momentum','wall_force']"])
    st0 = scene.state
    P0 = np.sum(np.asarray(st0.mass)[:, None] * np.asarray(st0.vel), axis=0)
    np.testing.assert_allclose(P0, 0.0, atol=1e-12)
    E = rec["energy"]
    err = np.max(np.abs(E - E[0])) / E[0]
    assert err < 5e-5, err
    _, _, fine = _run("gas_energy", [f"scene.dt={scene.dt / 4}", "scene.duration=2.0", "output.interval=0.01",
                                     "output.observables=['t','energy']"])
    coarse = rec["energy"][49::50]  # the same instants, every 0.01
    err_coarse = np.max(np.abs(coarse - coarse[0])) / coarse[0]
    err_fine = np.max(np.abs(fine["energy"] - fine["energy"][0])) / fine["energy"][0]
    assert err_coarse > 8 * err_fine, (err_coarse, err_fine)
    P = rec["momentum"]
    W = rec["wall_force"].sum(axis=1)
    dt = scene.dt
    jump = P[1:] - P[:-1]
    impulse = -0.5 * dt * (W[1:] + W[:-1])
    assert np.max(np.abs(impulse)) > 1e-3  # grains did hit the walls
    np.testing.assert_allclose(jump, impulse, rtol=0, atol=1e-11)
    assert np.max(np.abs(P)) > 1.0  # so the walls did change it, and the balance above saw that


def _contact_window(t, xi):
    """(first touch, separation) from the zero crossings of xi, linearly interpolated."""
    idx = np.flatnonzero(xi > 0)
    a, b = idx[0], idx[-1]
    t_on = t[a - 1] + (t[a] - t[a - 1]) * (-xi[a - 1]) / (xi[a] - xi[a - 1])
    t_off = t[b] + (t[b + 1] - t[b]) * xi[b] / (xi[b] - xi[b + 1])
    return t_on, t_off


def _peak(t, y):
    """The largest sample refined by a parabola through its neighbours."""
    k = int(np.argmax(y))
    y0, y1, y2 = y[k - 1], y[k], y[k + 1]
    return y1 + 0.125 * (y2 - y0) ** 2 / (2 * y1 - y0 - y2)


def _hertz_checks(t, xi, m_eff, K, v0):
    t_on, t_off = _contact_window(t, xi)
    t_c = HERTZ_TC * (m_eff**2 / (K**2 * v0)) ** 0.2
    xi_max = (5 * m_eff * v0**2 / (4 * K)) ** 0.4
    assert t_off - t_on == pytest.approx(t_c, rel=1e-4)
    assert t_off - t_on == pytest.approx(3.2181 * (m_eff**2 / (K**2 * v0)) ** 0.2, rel=1e-4)  # the literature's
    assert _peak(t, xi) == pytest.approx(xi_max, rel=1e-4)
    return t_on


def test_hertz_impact_pair():
    """Two unit grains (m_eff = 1/2, K = hertz_k) at relative speed 1: t_c = 0.0244 and
    xi_max from Hertz to 1e-4 (measured 2.2e-6, 2.0e-6), first touch at gap / speed =
    0.04, speeds exchanged to 1e-6 (8e-8), energy conserved to 3e-5 (6e-6)."""
    scene, st, rec = _run("hertz_impact_pair")
    x = rec["pos"][:, :, 0]
    xi = 2 * R - (x[:, 1] - x[:, 0])
    t_on = _hertz_checks(rec["t"], xi, 0.5, HERTZ_K, 1.0)
    assert t_on == pytest.approx(0.04, abs=1e-9)
    np.testing.assert_allclose(np.asarray(st.vel)[:, 0], [-0.5, 0.5], rtol=1e-6)
    np.testing.assert_allclose(rec["energy"], 0.25, rtol=3e-5)


def test_hertz_impact_wall():
    """One grain on a wall (m_eff = m = 1, K = hertz_k sqrt(2)) at speed 1: t_c and xi_max
    from Hertz to 1e-4 (measured 1.6e-6, 1.5e-6), touch at 0.04, leaves at speed 1 to
    1e-6 (4e-8), energy conserved to 3e-5 (4.6e-6)."""
    scene, st, rec = _run("hertz_impact_wall")
    xi = R - rec["pos"][:, 0, 2]
    t_on = _hertz_checks(rec["t"], xi, 1.0, K_WALL, 1.0)
    assert t_on == pytest.approx(0.04, abs=1e-9)
    assert float(np.asarray(st.vel)[0, 2]) == pytest.approx(1.0, rel=1e-6)
    np.testing.assert_allclose(rec["energy"], 0.5, rtol=3e-5)


THETA = math.radians(10.0)


def test_incline_slide():
    """Frictionless on a 10 deg incline: v_x = -g sin(theta) t and x = -g sin(theta) t^2/2
    to round-off (the contact force is normal to the plane; measured 4e-13 relative after
    10^4 steps), and the grain comes to rest on the plane at the static Hertz overlap
    (m g cos(theta) / K)^{2/3} (to 1e-9; measured 1e-16)."""
    scene, st, rec = _run("incline_slide")
    t = rec["t"]
    a = math.sin(THETA)
    np.testing.assert_allclose(rec["vel"][:, 0, 0], -a * t, rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(rec["pos"][:, 0, 0], -0.5 * a * t * t, rtol=1e-11, atol=1e-14)
    xi_static = (math.cos(THETA) / K_WALL) ** (2.0 / 3.0)
    assert R - float(np.asarray(st.pos)[0, 2]) == pytest.approx(xi_static, abs=1e-9)
    assert abs(float(np.asarray(st.vel)[0, 2])) < 1e-9


def test_incline_roll():
    """With friction (mu = 0.5 > (2/7) tan 10 deg) it rolls: the fitted acceleration over
    t in [1, 5] is (5/7) g sin(theta) = 0.1240 to 1e-3 (measured 4.2e-4 below it), and
    the soft contact's lever-corrected g sin(theta) / (1 + (2/5) (R / (R - xi))^2), xi the
    static overlap, to 1e-9 (measured 4e-13: the spring holds a constant static friction
    force); the rolling condition v_x = (R - xi) omega_y holds to 1e-9 of the speed
    (with R instead of R - xi it would be off by 7e-4)."""
    scene, st, rec = _run("incline_roll")
    t, vx, wy = rec["t"], rec["vel"][:, 0, 0], rec["omega"][:, 0, 1]
    win = t >= 1.0
    a_fit = np.polyfit(t[win], vx[win], 1)[0]
    assert -a_fit == pytest.approx(5.0 / 7.0 * math.sin(THETA), rel=1e-3)
    xi = (math.cos(THETA) / K_WALL) ** (2.0 / 3.0)
    a_soft = math.sin(THETA) / (1.0 + 0.4 * (R / (R - xi)) ** 2)
    assert -a_fit == pytest.approx(a_soft, rel=1e-9)
    np.testing.assert_allclose(vx[win], (R - xi) * wy[win], rtol=0, atol=1e-9 * np.max(np.abs(vx)))
    assert vx[-1] < -0.5  # it did roll downhill


def test_oblique_impact():
    """vn = 1, vt = 2, mu = 0.2, Tsuji e = 0.8 unclamped, viscous friction on its Coulomb
    cap throughout: the normal rebound, the tangential velocity and the spin against
    scipy's integral of the normal contact to 5e-4 relative (measured 4e-5, 5e-5, 5e-5).
    The attractive tail makes int |F_n| 0.9 % larger than int F_n (so a cap on F_n or
    on max(F_n, 0) would fail by 9x the tolerance), and the rigid-body formula (vt' = 1.64,
    omega' = 1.8 at e = 0.8) holds to 1 % (measured 0.19 %, 0.57 %)."""
    scene, st, rec = _run("oblique_impact")
    vn, vt, mu = 1.0, 2.0, 0.2
    I = 0.4 * R * R
    c = float(tsuji_alpha(0.8)) * math.sqrt(2.0 * K_WALL)
    ref = ode.impact(lambda x, xd: K_WALL * x**1.5 + c * x**0.25 * xd, 1.0, vn, lever=R)
    v, w = np.asarray(st.vel)[0], np.asarray(st.omega)[0]
    assert v[2] == pytest.approx(ref.J - vn, rel=5e-4)  # the normal rebound, e = J - 1
    assert vt - v[0] == pytest.approx(mu * ref.J_abs, rel=5e-4)
    assert w[1] == pytest.approx(mu * ref.L / I, rel=5e-4)
    assert abs(v[1]) < 1e-12 and abs(w[0]) < 1e-12 and abs(w[2]) < 1e-12
    assert vt - 3.5 * mu * ref.J_abs > 0  # the contact point slipped throughout
    assert v[0] == pytest.approx(vt - mu * (1 + 0.8) * vn, rel=0.01)
    assert w[1] == pytest.approx(2.5 * mu * (1 + 0.8) * vn / R, rel=0.01)


def test_restitution_linear():
    """Linear spring-dashpot, gamma_n from e = 0.8 (eq. 3.13), unclamped, head-on pair
    (m_eff = 1/2) at relative speed 1: the grains leave at relative speed 0.8 to 1e-3
    (measured 3.8e-4: the dashpot's force jumps make the engine first order in dt) and
    the contact lasts t_c = pi / sqrt(k/m_eff - gamma_n^2/4) to 1e-5 (measured 6e-7)."""
    scene, st, rec = _run("restitution_linear", ["output.every=1"])
    k_n, m_eff, e = 1e5, 0.5, 0.8
    v = np.asarray(st.vel)[:, 0]
    assert v[1] - v[0] == pytest.approx(e, abs=1e-3)
    beta = -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2)  # eq. 3.13
    gamma_n = 2.0 * beta * math.sqrt(k_n / m_eff)
    t_c = math.pi / math.sqrt(k_n / m_eff - 0.25 * gamma_n**2)
    x = rec["pos"][:, :, 0]
    t_on, t_off = _contact_window(rec["t"], 2 * R - (x[:, 1] - x[:, 0]))
    assert t_off - t_on == pytest.approx(t_c, rel=1e-5)
    assert t_on == pytest.approx(0.04, abs=1e-9)
    np.testing.assert_allclose(v, [-0.4, 0.4], rtol=0, atol=1e-3)  # momentum zero, split evenly

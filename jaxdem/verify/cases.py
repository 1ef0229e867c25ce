"""The validation cases of ``jaxdem verify``: each runs one shipped scene file of
``configs/validation/`` as a user runs it (:func:`jaxdem.scene.load_scene`), measures
what its analytic answer predicts, and returns the checks and the series to plot.

The measurements are those of tests/test_validation_*.py (which assert them with the
same tolerances); the answers come from :mod:`jaxdem.verify.analytic`.  Overrides only record
more (every step, the wall force) or run longer (more bounces): the physics is the file's.
"""

from __future__ import annotations

import math

import numpy as np

R = 0.5
G = 1.0
THETA = math.radians(10.0)


def check(quantity, measured, expected, tol, relative=True, note=""):
    """One row of the table: |measured - expected| (relative to |expected| if
    ``relative``) against tol."""
    err = abs(measured - expected) / (abs(expected) if relative else 1.0)
    return {"quantity": quantity, "measured": float(measured), "expected": float(expected),
            "error": float(err), "error_kind": "relative" if relative else "absolute", "tolerance": tol,
            "passed": bool(err <= tol), "note": note}


def _contacts(F):
    """(flights, contacts): index arrays of the records without / with a wall force."""
    inc = F != 0.0
    lab = np.cumsum(np.r_[0, np.abs(np.diff(inc.astype(int)))])
    flights, contacts = [], []
    for s in np.unique(lab):
        idx = np.flatnonzero(lab == s)
        (contacts if inc[idx[0]] else flights).append(idx)
    return flights, contacts


def _flight(rec, idx):
    """(apex height of the lowest point above the base, speed at the contact height z = R)
    of one flight, from its middle record (velocity Verlet is exact in free flight)."""
    i = idx[len(idx) // 2]
    z, vz = rec["pos"][i, 0, 2], rec["vel"][i, 0, 2]
    return z + vz * vz / (2 * G) - R, math.sqrt(vz * vz + 2 * G * (z - R))


def _peak(y):
    """The largest sample refined by a parabola through it and its neighbours."""
    k = int(np.argmax(y))
    y0, y1, y2 = y[k - 1], y[k], y[k + 1]
    d = y0 - 2 * y1 + y2
    return y1 - 0.125 * (y0 - y2) ** 2 / d if d < 0 else y1


def _window(t, xi):
    """(first touch, separation): the zero crossings of the overlap xi, interpolated."""
    idx = np.flatnonzero(xi > 0)
    a, b = idx[0], idx[-1]
    t_on = t[a - 1] + (t[a] - t[a - 1]) * (-xi[a - 1]) / (xi[a] - xi[a - 1])
    t_off = t[b] + (t[b + 1] - t[b]) * xi[b] / (xi[b] - xi[b + 1])
    return t_on, t_off


def _k_wall(scene, r_eff=R):
    """The Hertz K of a contact with R_eff (a wall: R; a pair of unit grains: 1/4)."""
    from jaxdem.engine.contact.geometry import hertz_prefactor

    return float(hertz_prefactor(scene.params, 0, 0, r_eff))


def _drop_series(scene, rec):
    K = _k_wall(scene)
    xi = np.maximum(R - rec["pos"][:, 0, 2], 0.0)
    F_total = -rec["wall_force"][:, 0, 2]
    F_el = K * xi**1.5
    return K, {"t": rec["t"], "height": rec["pos"][:, 0, 2] - R, "F_elastic": F_el, "F_damping": F_total - F_el}


def drop_elastic(run):
    """Sec. 4.2.1, Figs. 4.2-4.3: no damping; every rebound reaches the release height
    and every bounce has the Hertz peak force at the impact speed sqrt(2 g h)."""
    scene, st, rec = run("drop_elastic", ["scene.duration=13.5", "output.every=1",
                                          "output.observables=['t','pos','vel','wall_force']"])
    K, s = _drop_series(scene, rec)
    flights, contacts = _contacts(s["F_elastic"])
    h0 = float(np.asarray(scene.state.pos)[0, 2]) - R
    rows = [check(f"apex height after bounce {k}", _flight(rec, f)[0], h0, 1e-3) for k, f in enumerate(flights[1:], 1)]
    v = math.sqrt(2 * G * h0)
    xi = (1.25 * v * v / K) ** 0.4  # energy balance with gravity's work over the overlap (Newton)
    for _ in range(50):
        xi -= (0.4 * K * xi**2.5 - 0.5 * v * v - G * xi) / (K * xi**1.5 - G)
    rows += [check(f"peak normal force, bounce {k}", _peak(s["F_elastic"][c]), K * xi**1.5, 1e-3)
             for k, c in enumerate(contacts, 1)]
    return rows, s


def drop_damped(run):
    """Sec. 4.2.2, Figs. 4.4-4.6: Tsuji damping, e = 0.7 (unclamped): each bounce's
    restitution is that of the contact equation with gravity during the contact
    (jaxdem.verify.analytic.integrate_normal_impact), and the heights fall by e^2 per bounce."""
    from jaxdem.engine.contact.damping import tsuji_alpha
    from jaxdem.verify import analytic as an

    scene, st, rec = run("drop_damped", ["scene.duration=9.0", "output.every=1",
                                         "output.observables=['t','pos','vel','wall_force']"])
    K, s = _drop_series(scene, rec)
    e = float(scene.params.e)
    c = float(tsuji_alpha(e)) * math.sqrt(2.0 * K)
    flights, _ = _contacts(-rec["wall_force"][:, 0, 2])
    inv = [_flight(rec, f) for f in flights]

    def el(x):
        return K * np.maximum(x, 0.0) ** 1.5

    def diss(x, xd):
        return c * np.maximum(x, 0.0) ** 0.25 * xd - G  # gravity pushes in during the contact

    rows = []
    for k in range(1, len(inv)):
        e_ref = float(an.integrate_normal_impact(inv[k - 1][1], 1.0, el, diss, clamp=False).e)
        rows.append(check(f"restitution, bounce {k}", inv[k][1] / inv[k - 1][1], e_ref, 1e-3, relative=False,
                          note=f"contact integral with gravity (e = {e:g} without)"))
        rows.append(check(f"height ratio, bounce {k}", inv[k][0] / inv[k - 1][0], e * e, 0.02))
    return rows, s


def _incline(run, name, expected, what):
    scene, st, rec = run(name, [])
    t, vx = rec["t"], rec["vel"][:, 0, 0]
    win = t >= 1.0
    a = -np.polyfit(t[win], vx[win], 1)[0]
    s = {"t": t, "distance": -rec["pos"][:, 0, 0], "expected": 0.5 * expected * t * t, "a": a}
    return [check(f"acceleration ({what})", a, expected, 1e-3)], s, rec


def incline_slide(run):
    """Sec. 4.1, Fig. 4.1a: frictionless, it slides at a = g sin(theta)."""
    rows, s, _ = _incline(run, "incline_slide", G * math.sin(THETA), "g sin theta")
    return rows, s


def incline_roll(run):
    """Sec. 4.1, Fig. 4.1b: with friction it rolls at a = (5/7) g sin(theta) (the soft
    contact's lever shifts it by 4e-4), with v = R omega."""
    rows, s, rec = _incline(run, "incline_roll", 5.0 / 7.0 * G * math.sin(THETA), "5/7 g sin theta")
    win = rec["t"] >= 1.0
    ratio = float(np.mean(rec["vel"][win, 0, 0] / (R * rec["omega"][win, 0, 1])))
    rows.append(check("v_x / (R omega_y), rolling", ratio, 1.0, 1e-3, note="(R - xi) / R = 0.99927 for the soft contact"))
    return rows, s


def _hertz(run, name, m_eff, pair, overrides=(), R_eff=None):
    from jaxdem.verify import analytic as an

    scene, st, rec = run(name, list(overrides))
    K = _k_wall(scene, R_eff or (R / 2 if pair else R))
    x = rec["pos"]
    xi = 2 * R - (x[:, 1, 0] - x[:, 0, 0]) if pair else R - x[:, 0, 2]
    t_on, t_off = _window(rec["t"], xi)
    return [check("contact duration t_c", t_off - t_on, an.hertz_contact_duration(m_eff, K, 1.0), 1e-4),
            check("peak overlap xi_max", _peak(xi), an.hertz_peak_overlap(m_eff, K, 1.0), 1e-4)], None


def hertz_impact_wall(run):
    """Hertz impact on a wall at speed 1: t_c and xi_max of Hertz theory."""
    return _hertz(run, "hertz_impact_wall", 1.0, pair=False)


def hertz_virtual_wall(run):
    """The same impact on the thesis's wall, a virtual grain (contact.wall_model =
    "virtual_grain"): R_eff = R/2, so K_wall is the pair's, against the grain's own mass."""
    return _hertz(run, "hertz_impact_wall", 1.0, pair=False, overrides=["contact.wall_model=virtual_grain"], R_eff=R / 2)


def hertz_impact_pair(run):
    """Head-on Hertz impact of two grains: t_c and xi_max of Hertz theory."""
    return _hertz(run, "hertz_impact_pair", 0.5, pair=True)


def restitution_linear(run):
    """Linear spring-dashpot from e = 0.8 (eq. 3.13), unclamped: e and t_c exactly."""
    from jaxdem.verify import analytic as an

    scene, st, rec = run("restitution_linear", ["output.every=1"])
    v = np.asarray(st.vel)[:, 0]
    x = rec["pos"][:, :, 0]
    t_on, t_off = _window(rec["t"], 2 * R - (x[:, 1] - x[:, 0]))
    gamma_n = float(an.linear_gamma_n_from_e(0.8, 1e5, 0.5))
    return [check("restitution e", v[1] - v[0], 0.8, 1e-3, relative=False),
            check("contact duration t_c", t_off - t_on, float(an.linear_contact_duration(gamma_n, 1e5, 0.5)), 1e-5)], None


def oblique_impact(run):
    """Oblique impact in gross sliding (mu = 0.2, e = 0.8): the rigid-body impulse answer
    vt' = vt - mu (1 + e) vn, omega' = (5/2) mu (1 + e) vn / R (analytic.oblique_sliding);
    the soft contact's attractive tail and lever shift it by < 1 %."""
    scene, st, rec = run("oblique_impact", [])
    v, w = np.asarray(st.vel)[0], np.asarray(st.omega)[0]
    vn, vt, mu, e = 1.0, 2.0, 0.2, 0.8
    return [check("tangential velocity after", v[0], vt - mu * (1 + e) * vn, 0.01),
            check("spin after", w[1], 2.5 * mu * (1 + e) * vn / R, 0.01)], None


def gas_energy(run):
    """27 elastic grains in a box: the total energy is conserved (velocity Verlet)."""
    scene, st, rec = run("gas_energy", ["scene.duration=2.0", "output.every=10", "output.observables=['t','energy']"])
    E = rec["energy"]
    return [check("largest energy drift / E0", float(np.max(np.abs(E - E[0])) / E[0]), 0.0, 5e-5, relative=False)], None


#: name -> (function, figure(s) of the thesis it draws, one-line description)
CASES = {
    "incline_slide": (incline_slide, "4.1a", "sliding down a 10 deg incline"),
    "incline_roll": (incline_roll, "4.1b", "rolling down a 10 deg incline"),
    "drop_elastic": (drop_elastic, "4.2, 4.3", "elastic bounces: height and normal force"),
    "drop_damped": (drop_damped, "4.4, 4.5, 4.6", "damped bounces: height, elastic and damping force"),
    "hertz_impact_wall": (hertz_impact_wall, "-", "Hertz impact on a wall"),
    "hertz_virtual_wall": (hertz_virtual_wall, "-", "Hertz impact on the thesis's virtual-grain wall"),
    "hertz_impact_pair": (hertz_impact_pair, "-", "Hertz impact of two grains"),
    "restitution_linear": (restitution_linear, "-", "linear spring-dashpot restitution"),
    "oblique_impact": (oblique_impact, "-", "oblique impact with sliding friction"),
    "gas_energy": (gas_energy, "-", "energy conservation of an elastic gas"),
}

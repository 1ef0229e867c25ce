"""An independent reference for the contact tests: scipy's adaptive DOP853 integral of the
1D normal-contact equation, sharing no code with jaxdem (neither the engine nor
jaxdem.verify.analytic's RK4).

    m_eff xi'' = m_eff g - F(xi, xi'),   xi(0) = 0,  xi'(0) = v0 > 0   (approach)

F is the total normal force along the normal, positive = repulsive; xi is the overlap
(for a law with a range beyond touching, such as WCA, the caller shifts xi so that the
contact starts at xi = 0); g is a body acceleration pushing into the contact (gravity
for a grain on a base; 0 by default).  With ``clamp`` the force is max(F, 0) and the
contact ends when F returns to 0 while the grains separate (the engine's
clamp_normal = true); without it, when xi returns to 0.  The restitution is
e = -xi'(t_c) / v0.  Along the way it integrates the normal impulse int F dt, int |F| dt
(the Coulomb cap's impulse in gross sliding) and int (lever - xi) |F| dt (its moment
about a sphere's centre, lever = R for a grain on a wall).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

from scipy.integrate import solve_ivp

RTOL = 1e-12


class Impact(NamedTuple):
    e: float  # -xi'(t_c) / v0
    t_c: float  # contact duration
    xi_max: float  # peak overlap
    v_end: float  # xi'(t_c), negative
    J: float  # int F dt over the contact (F clamped when clamp)
    J_abs: float  # int |F| dt
    L: float  # int (lever - xi) |F| dt
    sol: Any  # dense solution (y = [xi, xi', J, J_abs, L]) when dense=True, else None


def impact(force: Callable, m_eff: float, v0: float, clamp: bool = False, g: float = 0.0, lever: float = 0.0,
           t_max: float | None = None, dense: bool = False, rtol: float = RTOL) -> Impact:
    """Integrate one contact (see the module docstring).  ``force(xi, xidot)`` gets xi >= 0.

    t_max defaults to 100 times a crude contact time from the elastic energy balance."""
    if t_max is None:
        # crude time scale: the overlap where the elastic force's work reaches m v0^2 / 2
        x = 1e-12
        while x * force(x, 0.0) < m_eff * v0 * v0 and x < 1e6:
            x *= 2.0
        t_max = 100.0 * x / v0

    def F(xi, v):
        f = force(max(xi, 0.0), v)
        return max(f, 0.0) if clamp else f

    def rhs(t, y):
        f = F(y[0], y[1])
        return [y[1], g - f / m_eff, f, abs(f), (lever - y[0]) * abs(f)]

    def back_to_zero(t, y):
        return y[0]

    back_to_zero.terminal, back_to_zero.direction = True, -1

    def force_zero(t, y):  # only while separating; during the approach F > 0 anyway
        return force(max(y[0], 0.0), y[1]) if y[1] < 0 else 1.0

    force_zero.terminal, force_zero.direction = True, -1

    def peak(t, y):
        return y[1]

    peak.terminal, peak.direction = False, -1

    events = [back_to_zero, peak] + ([force_zero] if clamp else [])
    s = solve_ivp(rhs, (0.0, t_max), [0.0, v0, 0.0, 0.0, 0.0], method="DOP853", rtol=rtol,
                  atol=rtol * 1e-3 * v0 * t_max, events=events, dense_output=dense)
    ends = [(s.t_events[k][0], s.y_events[k][0]) for k in ([0, 2] if clamp else [0]) if len(s.t_events[k])]
    if not ends:
        raise RuntimeError("the contact did not end within t_max")
    t_c, y = min(ends, key=lambda a: a[0])
    xi_max = float(s.y_events[1][0][0]) if len(s.t_events[1]) else float("nan")
    return Impact(e=float(-y[1] / v0), t_c=float(t_c), xi_max=xi_max, v_end=float(y[1]), J=float(y[2]),
                  J_abs=float(y[3]), L=float(y[4]), sol=s.sol if dense else None)

"""Closed forms: the Hertz impact, the linear spring-dashpot (free and clamped), the
oblique sliding impact and the incline (see :mod:`jaxdem.verify.analytic`)."""

from __future__ import annotations

import math

import numpy as np

from jaxdem.engine.contact.damping import linear_beta

# ---------------------------------------------------------------------------------
# Hertz impact
# ---------------------------------------------------------------------------------

#: The rounded constant of the Hertz contact duration (Johnson 1985; Poschel &
#: Schwager 2005).
HERTZ_TC_CONSTANT = 3.2181

#: The same constant to full precision:
#: 2 (5/4)^{2/5} * int_0^1 du / sqrt(1 - u^{5/2})
#: = 2 (5/4)^{2/5} sqrt(pi) Gamma(7/5) / Gamma(9/10)  (= 3.2180655...).
HERTZ_TC_CONSTANT_EXACT = (
    2.0 * (5.0 / 4.0) ** 0.4 * math.sqrt(math.pi) * math.gamma(1.4) / math.gamma(0.9)
)


def hertz_contact_duration(m_eff, K, v0, exact=False):
    """Duration of an elastic Hertz impact, F = K xi^{3/2}, at normal speed v0:

        t_c = 3.2181 (m_eff^2 / (K^2 v0))^{1/5}

    (Hertz 1882; e.g. Johnson, *Contact Mechanics* (1985) Ch. 11; Poschel &
    Schwager, *Computational Granular Dynamics* (2005) Ch. 3).  With
    ``exact=True`` the constant is :data:`HERTZ_TC_CONSTANT_EXACT` = 3.2180655...
    instead of the rounded 3.2181.
    """
    c = HERTZ_TC_CONSTANT_EXACT if exact else HERTZ_TC_CONSTANT
    m_eff, K, v0 = (np.asarray(a, dtype=float) for a in (m_eff, K, v0))
    return c * (m_eff**2 / (K**2 * v0)) ** 0.2


def hertz_peak_overlap(m_eff, K, v0):
    """Peak overlap of an elastic Hertz impact, F = K xi^{3/2}, from the energy
    balance m_eff v0^2 / 2 = (2/5) K xi_max^{5/2}:

        xi_max = (5 m_eff v0^2 / (4 K))^{2/5}

    (Johnson 1985, Ch. 11; Poschel & Schwager 2005, Ch. 3).
    """
    m_eff, K, v0 = (np.asarray(a, dtype=float) for a in (m_eff, K, v0))
    return (5.0 * m_eff * v0**2 / (4.0 * K)) ** 0.4


# ---------------------------------------------------------------------------------
# Linear spring-dashpot:  m_eff xi'' = -k xi - gamma_n m_eff xi'
# ---------------------------------------------------------------------------------


def linear_gamma_n_from_e(e, k, m_eff):
    """Dashpot rate gamma_n giving restitution e for the (unclamped) linear law
    m_eff xi'' = -k xi - gamma_n m_eff xi' (dashpot force -gamma_n m_eff v_n, thesis
    eq. 3.11; beta from eq. 3.13):

        gamma_n = 2 beta(e) sqrt(k / m_eff)
    """
    k, m_eff = np.asarray(k, dtype=float), np.asarray(m_eff, dtype=float)
    return 2.0 * linear_beta(e) * np.sqrt(k / m_eff)


def _linear_omegas(gamma_n, k, m_eff):
    gamma_n, k, m_eff = (np.asarray(a, dtype=float) for a in (gamma_n, k, m_eff))
    w0sq = k / m_eff
    wsq = w0sq - 0.25 * gamma_n**2
    return gamma_n, w0sq, wsq


def linear_restitution(gamma_n, k, m_eff):
    """Exact restitution of the unclamped linear spring-dashpot (inverse of
    :func:`linear_gamma_n_from_e`, cf. thesis eq. 3.13):

        e = exp(-zeta pi / sqrt(1 - zeta^2)),   zeta = gamma_n / (2 sqrt(k / m_eff)).

    The solution is xi = (v0/omega) exp(-gamma_n t / 2) sin(omega t), omega =
    sqrt(k/m_eff - gamma_n^2/4); e is its velocity ratio at the return to xi = 0,
    t_c = pi / omega.  Overdamped (zeta >= 1): xi never returns to 0 and e = 0.
    """
    gamma_n, w0sq, wsq = _linear_omegas(gamma_n, k, m_eff)
    zeta = gamma_n / (2.0 * np.sqrt(w0sq))
    under = zeta < 1.0
    zs = np.where(under, zeta, 0.0)
    return np.where(under, np.exp(-zs * np.pi / np.sqrt(1.0 - zs * zs)), 0.0)


def linear_contact_duration(gamma_n, k, m_eff):
    """Contact duration of the unclamped linear spring-dashpot, the time until xi
    returns to 0 (the solution quoted in :func:`linear_restitution`; thesis eqs.
    3.11/3.13; Poschel & Schwager 2005, Ch. 3):

        t_c = pi / sqrt(k / m_eff - gamma_n^2 / 4)

    (inf when overdamped).
    """
    gamma_n, w0sq, wsq = _linear_omegas(gamma_n, k, m_eff)
    return np.where(wsq > 0.0, np.pi / np.sqrt(np.where(wsq > 0.0, wsq, 1.0)), np.inf)


def _linear_clamped(gamma_n, k, m_eff):
    gamma_n, w0sq, wsq = _linear_omegas(gamma_n, k, m_eff)
    under = wsq > 0.0
    w = np.sqrt(np.where(under, wsq, 1.0))
    a = (w0sq - 0.5 * gamma_n**2) / w
    t = (np.pi - np.arctan2(gamma_n, a)) / w
    phase = w * t
    vel = np.exp(-0.5 * gamma_n * t) * (np.cos(phase) - 0.5 * gamma_n / w * np.sin(phase))
    return np.where(under, t, np.nan), np.where(under, -vel, np.nan)


def linear_contact_duration_clamped(gamma_n, k, m_eff):
    """Contact duration of the *clamped* linear spring-dashpot, F = max(k xi +
    gamma_n m_eff xi', 0): the grains separate when the total force returns to zero,
    at xi > 0, before xi itself returns to 0 (Schwager & Poschel, PRE 75, 051304,
    2007).  From the exact solution above, F / (m_eff v0) = exp(-gamma_n t/2)
    [a sin(omega t) + gamma_n cos(omega t)] with a = (k/m_eff - gamma_n^2/2)/omega, so

        t_c = (pi - atan2(gamma_n, a)) / omega

    (underdamped only; nan otherwise).
    """
    return _linear_clamped(gamma_n, k, m_eff)[0]


def linear_restitution_clamped(gamma_n, k, m_eff):
    """Restitution of the *clamped* linear spring-dashpot: e = -xi'(t_c)/v0 at the
    separation time of :func:`linear_contact_duration_clamped`, with xi'(t) =
    v0 exp(-gamma_n t/2) [cos(omega t) - gamma_n/(2 omega) sin(omega t)] (Schwager &
    Poschel 2007).  Always larger than :func:`linear_restitution`.
    """
    return _linear_clamped(gamma_n, k, m_eff)[1]



# ---------------------------------------------------------------------------------
# Oblique impact, incline
# ---------------------------------------------------------------------------------


def oblique_sliding(vn, vt, mu, e, R):
    """Oblique impact of a solid sphere (radius R, I = 2/5 m R^2, not spinning) on a
    flat wall with Coulomb friction mu, in the gross-sliding regime (the contact point
    slips during the whole contact; see :func:`sliding_regime`).  The normal impulse is
    m (1 + e) vn, the friction impulse mu times that (Walton 1993; Brilliantov &
    Poschel, *Kinetic Theory of Granular Gases* (2004); Maw, Barber & Fawcett 1976):

        vt' = vt - mu (1 + e) vn,     omega' = (5/2) mu (1 + e) vn / R.

    vn > 0 is the approach speed, vt > 0 the tangential velocity of the centre
    along the unit tangent t.  Sign convention for omega: the contact-point slip
    velocity is u = vt - R omega, so omega > 0 is the sense of rolling forward
    along +t and reduces the slip (wall below the sphere, t = +x, n = +y pointing
    into the sphere: omega > 0 is a rotation about -z, i.e. omega_z = -omega).
    The slip after contact is u' = vt' - R omega' = vt - (7/2) mu (1 + e) vn.
    Returns (vt_after, omega_after).
    """
    vn, vt, mu, e, R = (np.asarray(a, dtype=float) for a in (vn, vt, mu, e, R))
    J = mu * (1.0 + e) * vn
    return vt - J, 2.5 * J / R


def sliding_regime(vn, vt, mu, e):
    """True where the contact point still slips at the end of contact, i.e. where
    :func:`oblique_sliding` applies: vt > (7/2) mu (1 + e) vn (solid sphere, no
    initial spin; Walton 1993).  Otherwise the slip stops during the contact and the
    sphere leaves rolling, vt' = R omega' = 5/7 vt (without tangential elasticity).
    """
    vn, vt, mu, e = (np.asarray(a, dtype=float) for a in (vn, vt, mu, e))
    return vt > 3.5 * mu * (1.0 + e) * vn


def incline_acceleration(theta, rolling, g=1.0):
    """Acceleration along an incline of angle theta (radians): g sin(theta) when
    sliding without friction (mu = 0), and (5/7) g sin(theta) for a solid sphere
    rolling without slipping (a = g sin(theta) / (1 + I/(m R^2)), I = 2/5 m R^2).
    """
    a = g * np.sin(np.asarray(theta, dtype=float))
    return a * (5.0 / 7.0) if rolling else a

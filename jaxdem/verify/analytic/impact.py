"""A fine-step RK4 integration of a 1D normal contact law, and the engine's laws through
it (see :mod:`jaxdem.verify.analytic` for the sign conventions)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from jaxdem.engine.contact.damping import tsuji_alpha

# ---------------------------------------------------------------------------------
# RK4 integration of a general normal contact
# ---------------------------------------------------------------------------------


@dataclass
class ImpactResult:
    """Outcome of :func:`integrate_normal_impact` (floats for scalar input, else arrays
    of the broadcast shape).

    e:          restitution -xi'(t_contact) / v0 (nan if the contact did not end by t_max)
    t_contact:  contact duration (nan if it did not end)
    xi_max:     peak overlap (at xi' = 0)
    F_max:      peak total force (after clamping when clamp=True)
    ended_by_force: True where the contact ended because the clamped force returned to
                zero at xi > 0 (clamp=True only), False where xi returned to 0.
    """

    e: np.ndarray | float
    t_contact: np.ndarray | float
    xi_max: np.ndarray | float
    F_max: np.ndarray | float
    ended_by_force: np.ndarray | bool


def _gauss01(n=24):
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


def _contact_time_estimate(v0, m_eff, elastic, shape):
    """pi xi_e / v0, with xi_e the elastic energy-balance overlap
    int_0^xi_e elastic = m_eff v0^2 / 2.  Exact t_c for a linear spring, 1.07 t_c for
    Hertz; only used to size the steps."""
    u, w = _gauss01()
    u = u.reshape((-1,) + (1,) * len(shape))
    w = w.reshape(u.shape)
    E = 0.5 * m_eff * v0**2

    def work(x):
        return x * np.sum(w * np.broadcast_to(elastic(x * u), u.shape[:1] + shape), axis=0)

    lo = np.zeros(shape)
    hi = np.ones(shape)
    for _ in range(400):
        below = work(hi) < E
        if not below.any():
            break
        lo = np.where(below, hi, lo)
        hi = np.where(below, hi * 4.0, hi)
    else:
        raise ValueError("cannot estimate the contact time from `elastic`; pass dt and t_max")
    # shrink hi from above as well, so that lo > 0 everywhere
    for _ in range(400):
        above = (lo == 0.0) & (work(0.25 * hi) >= E)
        if not above.any():
            break
        hi = np.where(above, 0.25 * hi, hi)
    lo = np.where(lo == 0.0, 0.25 * hi, lo)
    for _ in range(40):  # bisection in log space; 2^-40 is plenty for a step size
        mid = np.sqrt(lo * hi)
        below = work(mid) < E
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return np.pi * np.sqrt(lo * hi) / v0


def integrate_normal_impact(
    v0,
    m_eff,
    elastic: Callable,
    dissipative: Callable,
    clamp: bool,
    dt=None,
    t_max=None,
    n_steps: int = 2000,
) -> ImpactResult:
    """Integrate the 1D normal contact m_eff xi'' = -F(xi, xi'), xi(0) = 0,
    xi'(0) = v0 > 0, with F = elastic(xi) + dissipative(xi, xi') (repulsive
    positive), or F = max(F, 0) when ``clamp`` (no attractive contact force, cf.
    LAMMPS ``limit_damping``), by classical RK4 (float64).

    End of contact
      * unclamped: the first return of xi to 0; e = -xi'/v0 there.
      * clamped: the first time the total force returns to 0 while xi > 0 and
        xi' < 0 (after that the force stays zero and the relative velocity is
        constant: the grains have separated), or the return of xi to 0 if that comes
        first; e = -xi'/v0 and t_contact is that time.

    Accuracy.  The steps are fixed in count but graded: h = h_max min(1,
    (tau/t_g)^{3/4}) with tau = xi/|xi'| (the time from the last/next xi = 0) and
    t_g = t_est/16, so the steps shrink near xi = 0 where power-law forces
    (xi^{3/2}, xi^{1/4} xi', ...) are not smooth; this keeps RK4's fourth order
    (about 3000 steps in all; measured errors ~1e-13 relative on e, t_c and xi_max
    against the exact linear and Hertz results at the default n_steps, and the same
    size change on doubling n_steps for the Tsuji and Brilliantov laws).  Both
    the end of contact and the peak overlap (xi' = 0) are located by solving for a
    partial RK4 step from the step before the event (Illinois root finding), so they
    carry the integration accuracy, not the step size.  F_max is the largest grid
    value refined by a parabola through its neighbours (error ~ h^3).

    Parameters
    ----------
    v0, m_eff : float or array (broadcast together and with the parameters the
        callables close over); v0 > 0 is the approach speed.
    elastic : callable(xi) -> force.  dissipative : callable(xi, xidot) -> force.
        Both get arrays of the broadcast shape (leading extra axes during the
        contact-time estimate) and must accept slightly negative xi (stage values
        of the final step): use np.maximum(xi, 0) inside power laws.
    clamp : bool.
    dt : the largest step h_max (default t_est / n_steps, with t_est = pi xi_e / v0
        from the elastic energy balance int_0^xi_e elastic = m_eff v0^2 / 2 -- exact
        for the linear spring, 1.07 t_c for Hertz).
    t_max : give up (e = t_contact = nan) after this time (default 20 t_est).
    n_steps : steps per t_est when dt is not given.
    """
    v0 = np.asarray(v0, dtype=float)
    m_eff = np.asarray(m_eff, dtype=float)
    probe = np.full(np.broadcast_shapes(v0.shape, m_eff.shape), 1e-3)
    shape = np.broadcast_shapes(
        v0.shape, m_eff.shape, np.shape(elastic(probe)), np.shape(dissipative(probe, probe))
    )
    scalar = shape == ()
    v0 = np.broadcast_to(v0, shape).astype(float)
    m = np.broadcast_to(m_eff, shape).astype(float)
    if np.any(v0 <= 0.0):
        raise ValueError("v0 must be > 0 (approach speed)")

    if dt is None:
        t_est = _contact_time_estimate(v0, m, elastic, shape)
        h_max = t_est / n_steps
    else:
        h_max = np.broadcast_to(np.asarray(dt, dtype=float), shape).astype(float)
        t_est = h_max * n_steps
    t_g = t_est / 16.0
    h_min = h_max * 1e-6
    t_lim = 20.0 * t_est if t_max is None else np.broadcast_to(np.asarray(t_max, float), shape)

    def f_raw(xi, v):
        return np.broadcast_to(elastic(xi) + dissipative(xi, v), shape)

    def f_stage(xi, v):
        F = f_raw(xi, v)
        if clamp:
            # clamp only during compression; on the way out the unclamped force is its
            # smooth continuation up to the separation event, where we stop anyway.
            F = np.where(v > 0.0, np.maximum(F, 0.0), F)
        return F

    def rk4(xi, v, a1, h):
        x2 = xi + 0.5 * h * v
        u2 = v + 0.5 * h * a1
        a2 = -f_stage(x2, u2) / m
        x3 = xi + 0.5 * h * u2
        u3 = v + 0.5 * h * a2
        a3 = -f_stage(x3, u3) / m
        x4 = xi + h * u3
        u4 = v + h * a3
        a4 = -f_stage(x4, u4) / m
        xn = xi + h / 6.0 * (v + 2.0 * u2 + 2.0 * u3 + u4)
        vn = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        return xn, vn

    # --- main loop ---------------------------------------------------------------
    xi = np.zeros(shape)
    v = v0.copy()
    t = np.zeros(shape)
    F = f_raw(xi, v)
    Fst = f_stage(xi, v)
    F_max = np.maximum(F, 0.0) if clamp else F.copy()
    # history for the parabolic refinement of F_max
    tp, Fp = t.copy(), F.copy()
    tpp, Fpp = t.copy(), np.full(shape, -np.inf)

    active = np.ones(shape, dtype=bool)
    # state before the peak-overlap and end events: (xi, v, F_stage, t, h)
    pk = [np.zeros(shape) for _ in range(5)]
    pk_found = np.zeros(shape, dtype=bool)
    en = [np.zeros(shape) for _ in range(5)]
    end_xi = np.zeros(shape, dtype=bool)
    end_F = np.zeros(shape, dtype=bool)

    max_iter = int(1000 * n_steps) if dt is None else 10**8
    for _ in range(max_iter):
        tau = np.where(v != 0.0, xi / np.maximum(np.abs(v), 1e-300), np.inf)
        h = h_max * np.clip((tau / t_g) ** 0.75, h_min / h_max, 1.0)
        h = np.where(active, h, 0.0)
        xn, vn = rk4(xi, v, -Fst / m, h)
        Fn = f_raw(xn, vn)

        new_pk = active & ~pk_found & (v > 0.0) & (vn <= 0.0)
        if new_pk.any():
            for buf, val in zip(pk, (xi, v, Fst, t, h)):
                buf[new_pk] = val[new_pk]
            pk_found |= new_pk
        cross = active & (xn <= 0.0)
        fzero = active & (vn < 0.0) & (Fn <= 0.0) & clamp
        ended = cross | fzero
        if ended.any():
            for buf, val in zip(en, (xi, v, Fst, t, h)):
                buf[ended] = val[ended]
            end_xi |= cross
            end_F |= fzero
        go = active & ~ended
        tn = t + h
        # F_max: grid values and a parabola through a local maximum at the previous point
        Fc = np.maximum(Fn, 0.0) if clamp else Fn
        is_peak = go & (Fp >= Fpp) & (Fp >= Fc) & (Fpp > -np.inf)
        if is_peak.any():
            F_max = np.where(is_peak, np.maximum(F_max, _parabola_max(tpp, Fpp, tp, Fp, tn, Fc)), F_max)
        F_max = np.where(go, np.maximum(F_max, Fc), F_max)
        tpp, Fpp = np.where(go, tp, tpp), np.where(go, Fp, Fpp)
        tp, Fp = np.where(go, tn, tp), np.where(go, Fc, Fp)

        xi = np.where(go, xn, xi)
        v = np.where(go, vn, v)
        t = np.where(go, tn, t)
        F = np.where(go, Fn, F)
        Fst = np.where(go, f_stage(xn, vn), Fst) if clamp else F
        active = go & (t < t_lim)
        if not active.any():
            break

    # --- events: partial RK4 steps ------------------------------------------------
    def step_from(buf, tau):
        x0, u0, Fs0 = buf[0], buf[1], buf[2]
        return rk4(x0, u0, -Fs0 / m, tau)

    # peak overlap: xi' = 0
    tau_pk = _illinois(lambda s: step_from(pk, s)[1], pk[4], pk_found)
    xi_max = np.where(pk_found, step_from(pk, tau_pk)[0], np.nan)

    # end of contact
    done = end_xi | end_F
    tau_x = np.full(shape, np.inf)
    tau_f = np.full(shape, np.inf)
    if end_xi.any():
        tau_x = np.where(end_xi, _illinois(lambda s: step_from(en, s)[0], en[4], end_xi), np.inf)
    if end_F.any():
        tau_f = np.where(end_F, _illinois(lambda s: f_raw(*step_from(en, s)), en[4], end_F), np.inf)
    tau_end = np.where(done, np.minimum(tau_x, tau_f), 0.0)
    by_force = done & (tau_f < tau_x)
    xe, ve = step_from(en, tau_end)
    Fe = f_raw(xe, ve)
    F_max = np.where(done, np.maximum(F_max, np.maximum(Fe, 0.0) if clamp else Fe), F_max)
    e = np.where(done, -ve / v0, np.nan)
    t_c = np.where(done, en[3] + tau_end, np.nan)

    if scalar:
        return ImpactResult(float(e), float(t_c), float(xi_max), float(F_max), bool(by_force))
    return ImpactResult(e, t_c, xi_max, F_max, by_force)


def _parabola_max(t0, f0, t1, f1, t2, f2):
    """Vertex value of the parabola through three points (f1 >= f0, f2); falls back to
    f1 where it is degenerate."""
    with np.errstate(all="ignore"):
        d01 = (f1 - f0) / (t1 - t0)
        d12 = (f2 - f1) / (t2 - t1)
        c2 = (d12 - d01) / (t2 - t0)  # second divided difference (<= 0 at a max)
        c1 = d01 - c2 * (t0 + t1)  # f = c2 t^2 + c1 t + c0
        tv = -c1 / (2.0 * c2)
        fv = f1 + d01 * (tv - t1) + c2 * (tv - t1) * (tv - t0)
        ok = np.isfinite(fv) & (c2 < 0.0) & (tv >= t0) & (tv <= t2)
    return np.where(ok, fv, f1)


def _illinois(g, h, mask, max_iter=200):
    """Root in [0, h] of g(s) with g(0) > 0 >= g(h), elementwise where mask (Illinois
    variant of regula falsi, bisection safeguard).  Returns s (0 where not mask)."""
    h = np.where(mask, h, 0.0)
    lo = np.zeros_like(h)
    hi = h.copy()
    glo = np.where(mask, g(lo), 1.0)
    ghi = np.where(mask, g(hi), -1.0)
    side = np.zeros(h.shape, dtype=int)
    c = hi.copy()
    tol = 4.0 * np.finfo(float).eps * np.maximum(h, np.finfo(float).tiny)
    todo = mask & (hi - lo > tol)
    for _ in range(max_iter):
        if not todo.any():
            break
        with np.errstate(all="ignore"):
            cc = hi - ghi * (hi - lo) / (ghi - glo)
        bad = ~np.isfinite(cc) | (cc <= lo) | (cc >= hi)
        cc = np.where(bad, 0.5 * (lo + hi), cc)
        c = np.where(todo, cc, c)
        gc = np.where(todo, g(c), 0.0)
        pos = todo & (gc > 0.0)
        neg = todo & ~(gc > 0.0)
        # Illinois: halve the retained end's value when the same end moves twice
        ghi = np.where(pos & (side == 1), 0.5 * ghi, ghi)
        glo = np.where(neg & (side == -1), 0.5 * glo, glo)
        lo, glo = np.where(pos, c, lo), np.where(pos, gc, glo)
        hi, ghi = np.where(neg, c, hi), np.where(neg, gc, ghi)
        side = np.where(pos, 1, np.where(neg, -1, side))
        todo = todo & (hi - lo > tol)
    return np.where(mask, c, 0.0)


def _hertz_elastic(K):
    K = np.asarray(K, dtype=float)
    return lambda xi: K * np.maximum(xi, 0.0) ** 1.5


def restitution_hertz_dashpot(v0, m_eff, K, gamma_n, clamp, **kw) -> ImpactResult:
    """Hertz spring (thesis eq. 3.7/3.9) with a linear dashpot (eq. 3.11):

        m_eff xi'' = -K xi^{3/2} - gamma_n m_eff xi'     [max(., 0) when clamp]

    The dashpot force gamma_n m_eff xi' is repulsive while the grains approach
    (xi' > 0) and attractive while they separate.  e depends on v0.
    Keyword arguments go to :func:`integrate_normal_impact`.
    """
    g = np.asarray(gamma_n, dtype=float) * np.asarray(m_eff, dtype=float)
    return integrate_normal_impact(v0, m_eff, _hertz_elastic(K), lambda xi, xd: g * xd, clamp, **kw)


def restitution_linear_dashpot(v0, m_eff, k, gamma_n, clamp, **kw) -> ImpactResult:
    """Linear spring (thesis eq. 3.6) with a linear dashpot (eq. 3.11):

        m_eff xi'' = -k xi - gamma_n m_eff xi'     [max(., 0) when clamp]

    Unclamped, the exact result is :func:`linear_restitution`; clamped,
    :func:`linear_restitution_clamped`.
    """
    k = np.asarray(k, dtype=float)
    g = np.asarray(gamma_n, dtype=float) * np.asarray(m_eff, dtype=float)
    return integrate_normal_impact(v0, m_eff, lambda xi: k * xi, lambda xi, xd: g * xd, clamp, **kw)


def restitution_hertz_tsuji(v0, m_eff, K, e_target, clamp, mass_factor=2.0, **kw) -> ImpactResult:
    """Hertz spring with Tsuji damping (Tsuji, Tanaka & Ishida 1992), as the engine's
    ``tsuji`` law:

        m_eff xi'' = -K xi^{3/2} - alpha(e_target) sqrt(mass_factor m_eff K) xi^{1/4} xi'

    with alpha from :func:`tsuji_alpha`.  mass_factor = 2 is the engine's choice, with
    which the polynomial returns e_target to ~5e-4; mass_factor = 1 is LAMMPS's
    ``damping tsuji``, which returns a higher e (both derived from an independent ODE
    integral in tests/test_analytic.py).  Unclamped the equation is scale-free, so e
    does not depend on v0 (nor on m_eff, K).
    """
    K = np.asarray(K, dtype=float)
    c = tsuji_alpha(e_target) * np.sqrt(mass_factor * np.asarray(m_eff, dtype=float) * K)
    return integrate_normal_impact(
        v0, m_eff, _hertz_elastic(K), lambda xi, xd: c * np.maximum(xi, 0.0) ** 0.25 * xd, clamp, **kw
    )


def restitution_brilliantov(v0, m_eff, K, A, clamp, **kw) -> ImpactResult:
    """Hertz spring with viscoelastic damping (Brilliantov, Spahn, Hertzsch & Poschel,
    PRE 53, 5382 (1996); thesis eqs. 3.14/3.15):

        m_eff xi'' = -K xi^{3/2} - K A sqrt(xi) xi'

    i.e. F = K (xi^{3/2} + A sqrt(xi) xi') as in Brilliantov et al. (1996) and the
    engine's ``brilliantov`` law.  e decreases with v0; for small damping it follows
    the series of Schwager & Poschel, PRE 57, 650 (1998),
    e = 1 - 1.15344 x + 0.79826 x^2 - ..., x = A (K/m_eff)^{2/5} v0^{1/5}
    (checked in the tests).
    """
    K = np.asarray(K, dtype=float)
    c = K * np.asarray(A, dtype=float)
    return integrate_normal_impact(
        v0, m_eff, _hertz_elastic(K), lambda xi, xd: c * np.sqrt(np.maximum(xi, 0.0)) * xd, clamp, **kw
    )

"""The time-step check: the shortest contact a scene can have, against dt.

The contact time of every kind of grain against every other and against every wall (by
the wall model, :mod:`jaxdem.engine.wall_pass`), at the fastest impact the scene can give
(:func:`expected_impact_speed`); :func:`check_dt` refuses a dt that resolves it with too
few steps."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from jaxdem.engine.contact.geometry import hertz_prefactor
from jaxdem.engine.spec import Params, SceneSpec
from jaxdem.engine.state import State


class TimeStepError(ValueError):
    """dt is too large for the fastest expected contact."""


def contact_time(spec: SceneSpec, params: Params, st: State, v_impact: float) -> float:
    """Shortest contact duration in the scene at relative impact speed v_impact.

    Hertz: t_c = 3.2181 (m_eff^2 / (K^2 v))^{1/5}; linear: pi sqrt(m_eff / k_n); WCA:
    pi sqrt(m_eff / k) with k the WCA stiffness at the mean overlap of the impact.
    Takes every kind of grain (radius, mass, material; waiting grains included: they
    will be inserted), every pair of kinds, and each kind against every wall."""
    kinds = np.unique(np.stack([np.asarray(st.radius, np.float64), np.asarray(st.mass, np.float64),
                                np.asarray(st.material, np.float64)], axis=1), axis=0)
    if len(kinds) > 16:  # polydisperse: the lightest and the smallest grain of each material
        keep = []
        for mt in np.unique(kinds[:, 2]):
            kk = kinds[kinds[:, 2] == mt]
            keep += [kk[np.argmin(kk[:, 1])], kk[np.argmin(kk[:, 0])]]
        kinds = np.unique(np.array(keep), axis=0)
    cases = []  # (m_eff, R_eff, mat_i, mat_j, the material of j's elastic constants)
    for a, (Ra, ma, mta) in enumerate(kinds):
        if spec.has_pairs:
            for Rb, mb, mtb in kinds[a:]:
                cases.append((ma * mb / (ma + mb), Ra * Rb / (Ra + Rb), int(mta), int(mtb), int(mtb)))
        for w in spec.walls:  # the wall models of jaxdem.engine.wall_pass; the wall does not move back,
            if spec.virtual_grain:  # so the inertia is the grain's m in both (the dashpot's m_eff aside)
                cases.append((ma, 0.5 * Ra, int(mta), w.material, int(mta)))
            else:
                cases.append((ma, Ra, int(mta), w.material, w.material))
    v = max(float(v_impact), 1e-12)
    best = math.inf
    # the material constants on the host: numpy, not one small XLA program per operation
    host = SimpleNamespace(Y=np.asarray(params.Y, np.float64), poisson=np.asarray(params.poisson, np.float64))
    for m_eff, R_eff, mi, mj, ej in cases:
        if spec.normal == "hertz":
            K = float(hertz_prefactor(host, mi, ej, R_eff, sqrt_R_eff=math.sqrt(R_eff)))
            tc = 3.2181 * (m_eff**2 / (K**2 * v)) ** 0.2
        elif spec.normal == "linear":
            k = float(params.k_n if np.ndim(params.k_n) == 0 else params.k_n[mi, mj])
            tc = math.pi * math.sqrt(m_eff / k)
        else:  # wca: harmonic estimate at the turning point of a head-on impact
            eps = float(params.epsilon if np.ndim(params.epsilon) == 0 else params.epsilon[mi, mj])
            sigma = 2 * R_eff * 2  # ~ R_i + R_j
            kk = 57.15 * eps / sigma**2 * max(1.0, (m_eff * v * v / eps) ** (7.0 / 6.0))
            tc = math.pi * math.sqrt(m_eff / kk)
        best = min(best, tc)
    return best


def expected_impact_speed(spec: SceneSpec, params: Params, st: State) -> float:
    """A conservative estimate of the fastest impact: twice the fastest grain now, or
    the free-fall speed across the domain's extent along gravity, or the fastest
    wall/drive speed, plus 1."""
    v = 2.0 * float(np.max(np.linalg.norm(np.asarray(st.vel), axis=1), initial=0.0))
    g = float(np.linalg.norm(np.asarray(params.gravity)))
    if spec.domain_lo is not None:
        ext = np.asarray(spec.domain_hi) - np.asarray(spec.domain_lo)
    else:  # the extent of the grains and the walls' reference points
        pts = [np.asarray(st.pos)] + [np.asarray(wp.origin)[None] for wp in params.walls]
        pts = np.concatenate(pts)
        ext = pts.max(axis=0) - pts.min(axis=0)
    # the largest drop along gravity within the box (a long, slightly inclined channel
    # drops by its length times sin(theta), not by its length)
    gh = np.abs(np.asarray(params.gravity, np.float64)) / g if g > 0 else np.ones(3)
    h = float(np.sum(gh * ext)) if g > 0 else float(np.max(ext))
    v = max(v, math.sqrt(2 * g * h))
    drives = [params.drive] if spec.frame == "drive" else []
    drives += [wp.motion for ws, wp in zip(spec.walls, params.walls) if ws.moving]
    for mo in drives:
        v = max(v, 2.0 * abs(float(mo.A)) * 2 * math.pi * abs(float(mo.nu)))
    return v + 1.0


def floor_digits(x: float, digits: int) -> float:
    """x > 0 rounded down to ``digits`` significant digits (a bound that must still hold)."""
    e = math.floor(math.log10(x)) - digits + 1
    return math.floor(x / 10.0**e) * 10.0**e


def check_dt(spec: SceneSpec, params: Params, st: State, v_impact: float | None = None, min_steps: float = 20) -> tuple:
    """Raise TimeStepError if dt resolves the fastest expected contact with fewer than
    ``min_steps`` steps.  Returns (t_c, steps per contact)."""
    if v_impact is None:
        v_impact = expected_impact_speed(spec, params, st)
    tc = contact_time(spec, params, st, v_impact)
    dt = float(params.dt)
    if not dt > 0:
        raise TimeStepError(f"dt must be > 0, got {dt}")
    if tc / dt < min_steps:
        # both figures rounded down, so that the dt named passes and 19.96 steps never reads as 20.0
        raise TimeStepError(
            f"dt = {dt:.4g} is too large: the contact time at the fastest expected impact "
            f"(v = {v_impact:.3g}) is t_c = {tc:.4g}, only {math.floor(10 * tc / dt) / 10:.1f} steps per contact "
            f"(need >= {min_steps}).  Use dt <= {floor_digits(tc / min_steps, 3):.3g}, or override with "
            "guard.check_dt = false (scene file) / check_dt=False."
        )
    return tc, tc / dt

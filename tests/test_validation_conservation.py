"""Validation: conservation of energy and momentum.

Energy.  An elastic, frictionless gas of 27 Hertz grains (hertz_k = 1e5, damping
'none', tangential 'none') in a closed box of 6 planes, without gravity and with gravity
(then the observable 'energy' = kinetic + rotational + gravitational + elastic must
include -m g.x).  Velocity Verlet is symplectic: E(t) does not drift, it oscillates
about the conserved shadow energy with an amplitude O(dt^2) (largest during contacts).
The test measures max_t |E(t) - E0| over a fixed window for dt = t_c/25 ... t_c/200
(t_c the pair contact time at v = 3) and fits the log-log slope: 2 +- 0.3 (the acceptance
figure; measured 2.06 without gravity over 4 dt, 1.91 with gravity over 3 dt; the
relative error at t_c/100 is 1.8e-5 and 9.6e-6).  A gas is chaotic, so the runs at
different dt diverge after a few collisions; the window (t = 3, ~ 2-3 collisions per
grain) is short enough that the collision sequence, hence the error's prefactor, is
comparable between the runs.

Momentum.  Few grains (unlike radii), no walls, no gravity, colliding pairwise: the pair
forces are computed antisymmetrically (f_ji = -f_ij bit for bit), so the total momentum
changes only by the rounding of the velocity updates: |P - P0| <= 100 eps sum|m v|
(float64; measured ~2 eps).  With friction (viscous and history laws), the torque arms
-(R_i/(R_i+R_j)) r_ij put the tangential force at one contact point for both grains, so
angular momentum L = sum m x × v + I omega is conserved too; velocity Verlet conserves
it exactly in exact arithmetic, and the test allows 1e-9 relative to sum|m x × v| + |I
omega| (round-off of 4e4 steps; measured 3e-13 .. 1e-12), far below the O(xi/R) ~ 1e-2 an
inconsistent lever arm would give.
"""

import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import run
from jaxdem.engine import step as stp
from jaxdem.engine import walls as wl
from jaxdem.engine.energy import energy
from jaxdem.engine.kernels.build import available
from jaxdem.verify import analytic as an

HERTZ_K = 1e5
L_BOX = 4.5
T_GAS = 3.0
TC = float(an.hertz_contact_duration(0.5, HERTZ_K, 3.0))  # pair, v_rel = 3


def _gas(dt, gravity, seed=0, kernel="xla"):
    rng = np.random.default_rng(seed)
    g = np.arange(3) * 1.5 + 0.75
    pos = np.array([[x, y, z] for x in g for y in g for z in g])
    pos = pos + rng.uniform(-0.2, 0.2, pos.shape)
    vel = rng.normal(0.0, 0.7, pos.shape)
    vel -= vel.mean(axis=0)
    walls = wl.box_walls((0, 0, 0), (L_BOX,) * 3)
    spec = jd.SceneSpec(
        n=len(pos), normal="hertz", damping="none", tangential="none", neighbor="all_pairs",
        walls=tuple(w[0] for w in walls), domain_lo=(0.0,) * 3, domain_hi=(L_BOX,) * 3, kernel=kernel,
    )
    p = jd.make_params(spec, dt=dt, gravity=(0, 0, -1.0) if gravity else (0, 0, 0), hertz_k=HERTZ_K,
                       walls=tuple(w[1] for w in walls))
    st = jd.make_state(spec, pos=pos, vel=vel)
    E0 = float(energy(spec, p, stp.prepare(spec, p, st))["total"])
    n = int(round(T_GAS / dt))
    _, rec = run.simulate(spec, p, st, n, record_every=1, observables=("energy", "energies"),
                          chunk_steps=n, check_dt_first=False)
    return E0, rec


@pytest.mark.parametrize(
    "gravity,divisors",
    # the four-step ladder without gravity is compile-bound: in the slow run
    [pytest.param(False, (25, 50, 100, 200), marks=pytest.mark.slow), (True, (25, 50, 100))],
)
@pytest.mark.parametrize("kernel", ["xla", pytest.param("fused", marks=[pytest.mark.slow, pytest.mark.skipif(  # compile-bound
    available() is not None, reason="the fused kernels do not build or run here")])])
def test_elastic_gas_energy_error_is_second_order(gravity, divisors, kernel):
    """max |E(t) - E0| ~ dt^2: fitted log-log slope within 2 +- 0.3; the error at the
    finest dt is below 1e-4 relative."""
    dts = np.array([TC / d for d in divisors])
    errs = []
    for dt in dts:
        E0, rec = _gas(dt, gravity, kernel=kernel)
        E = rec["energy"]
        assert np.all(np.isfinite(E))
        errs.append(np.max(np.abs(E - E0)))
        parts = rec["energies"]
        assert np.max(parts["elastic"]) > 1e-3 * E0  # there were contacts
        if gravity:
            # the grains fell: kinetic and gravitational energy traded a lot, total did not
            ke = parts["kinetic"]
            assert np.ptp(ke) > 0.1 * E0
            assert np.ptp(parts["gravity"]) > 0.1 * E0
    errs = np.array(errs)
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert abs(slope - 2.0) < 0.3, (slope, errs)
    assert errs[-1] / abs(E0) < 1e-4


def _collide(tangential, damping, kernel="xla"):
    """Four grains of unlike radii thrown at each other, with spin; no walls, no gravity."""
    rng = np.random.default_rng(0)
    pos = np.array([[0.0, 0.0, 0.0], [1.5, 0.3, 0.1], [0.2, 1.6, -0.2], [1.4, 1.5, 0.4]])
    vel = -(pos - pos.mean(axis=0)) * 0.8 + rng.normal(0.0, 0.2, pos.shape)
    om = rng.normal(0.0, 1.0, pos.shape)
    radius = rng.uniform(0.4, 0.6, len(pos))
    spec = jd.SceneSpec(n=len(pos), normal="hertz", damping=damping, tangential=tangential, neighbor="all_pairs",
                        kernel=kernel)
    p = jd.make_params(spec, dt=5e-5, gravity=(0, 0, 0), hertz_k=HERTZ_K, gamma_n=10.0, mu=0.3,
                       gamma_t=20.0, k_t=2e4)
    st = jd.make_state(spec, pos=pos, vel=vel, omega=om, radius=radius)
    m = np.asarray(st.mass)
    I = 0.4 * m * radius**2
    st, rec = run.simulate(spec, p, st, 40000, record_every=50,
                           observables=("momentum", "pos", "vel", "omega", "force"))
    return pos, vel, om, m, I, rec


@pytest.mark.parametrize(
    "tangential,damping",
    [("none", "none"), ("viscous", "dashpot"), ("history", "dashpot")],
)
def test_pair_collisions_conserve_momentum_to_roundoff(tangential, damping, kernel):
    eps = np.finfo(np.float64).eps
    pos, vel, om, m, I, rec = _collide(tangential, damping, kernel=kernel)
    # grains did collide, several times (force recorded on most grains at some point)
    hit = np.any(np.linalg.norm(rec["force"], axis=-1) > 0, axis=0)
    assert hit.sum() >= 3
    P0 = (m[:, None] * vel).sum(axis=0)
    scale = np.sum(m[:, None] * np.abs(vel))
    dP = np.max(np.abs(rec["momentum"] - P0))
    assert dP <= 100 * eps * scale, dP / (eps * scale)
    if tangential != "none":
        # the spins changed (friction acted), yet L is conserved
        assert np.max(np.abs(rec["omega"][-1] - om)) > 1e-2
    L0 = (m[:, None] * np.cross(pos, vel)).sum(axis=0) + (I[:, None] * om).sum(axis=0)
    x, v, w = rec["pos"], rec["vel"], rec["omega"]
    L = (m[None, :, None] * np.cross(x, v)).sum(axis=1) + (I[None, :, None] * w).sum(axis=1)
    Lscale = np.max(np.sum(m[None, :, None] * np.abs(np.cross(x, v)), axis=1) + np.sum(I[None, :, None] * np.abs(w), axis=1))
    dL = np.max(np.abs(L - L0))
    assert dL <= 1e-9 * Lscale, dL / Lscale

"""Second-order contact onset (``spec.onset = "touch"``, jaxdem.engine.contact.table.onset_weights).

A linear dashpot jumps to -gamma_n m_eff v_n when a contact closes, and the friction to
-gamma_t v_t.  Velocity Verlet applies the force at t over the window [t - dt/2, t + dt/2];
applied over whole steps from the first step with an overlap (``onset = "step"``, as
LAMMPS does) the jump's impulse is misplaced by up to dt/2 and the restitution error is
first order in dt.  Weighted by the share of the window in contact it is second order.

Known answers: the restitution of a head-on Hertz + dashpot impact from the fine RK4
integral of the contact equation (jaxdem.verify.analytic), at several impact speeds and touch
phases; for oblique impacts with friction, the run at 3200 steps per contact (the
convergence order is what is tested).  Measured (this file's scenes, max over speeds and
phases): Hertz + dashpot on a wall, clamped, at 50 / 100 / 200 steps per contact:
"touch" 4.5e-4 / 1.2e-4 / 3.0e-5 (ratio 4.0), "step" 2.8e-3 / 1.4e-3 / 6.7e-4 (ratio 2.0).
"""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import run
from jaxdem.engine import walls as wl
from jaxdem.engine.contact.geometry import hertz_prefactor
from jaxdem.scene import ConfigError
from jaxdem.verify import analytic as an

R = 0.5
HERTZ_K = 1e5
GAMMA_N = 15.0
V0S = (0.3, 1.0, 3.0)
PHASES = np.linspace(0.05, 0.95, 5)
N_STEPS = 2600  # the slowest contact (v0 = 0.3) at 200 steps per fastest contact ends in ~330


def _tc_fastest(m_eff, K):
    return float(an.hertz_contact_duration(m_eff, K, max(V0S)))


def _wall_restitution(onset, clamp, steps_per_contact, dtype="float64"):
    """e of grains hitting the plane z = 0 at V0S, each at the touch PHASES (first touch
    2 + phase steps into the run), as an array (speeds, phases); and K_wall."""
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    N = len(V0S) * len(PHASES)
    spec = jd.SceneSpec(n=N, normal="hertz", damping="dashpot", tangential="none", clamp_normal=clamp, walls=(ws,),
                        onset=onset, dtype=dtype)
    p0 = jd.make_params(spec, dt=1.0, gravity=(0.0, 0.0, 0.0), walls=(wp,), hertz_k=HERTZ_K, gamma_n=GAMMA_N)
    K = float(hertz_prefactor(p0, 0, 0, R))
    dt = _tc_fastest(1.0, K) / steps_per_contact
    p = p0.replace(dt=jnp.asarray(dt, spec.float_dtype))
    v = np.repeat(V0S, len(PHASES))
    ph = np.tile(PHASES, len(V0S))
    pos = np.zeros((N, 3))
    pos[:, 0] = 3.0 * np.arange(N)
    pos[:, 2] = R + (2.0 + ph) * v * dt
    vel = np.zeros((N, 3))
    vel[:, 2] = -v
    st = jd.make_state(spec, pos=pos, vel=vel)
    st, _ = run.simulate(spec, p, st, N_STEPS, record_every=N_STEPS, check_dt_first=False)
    assert np.all(np.asarray(st.pos)[:, 2] > R), "a contact did not end within the run"
    return (np.asarray(st.vel)[:, 2] / v).reshape(len(V0S), len(PHASES)), K


def _ref(K, clamp, m_eff=1.0):
    return np.array([an.restitution_hertz_dashpot(v, m_eff, K, GAMMA_N, clamp).e for v in V0S])


@pytest.mark.parametrize("clamp", [True, False])
def test_touch_onset_restitution_is_second_order(clamp):
    """Hertz + dashpot on a wall: with "touch" the worst error over 3 speeds x 5 touch
    phases falls 4x per halving of dt (between 3.2x and 5x) and is < 6e-5 at 200 steps per
    contact; with "step" it falls 2x (1.6x to 2.5x) and is > 3e-4 there."""
    errs = {}
    for onset in ("touch", "step"):
        ref = None
        for spc in (100, 200):
            e, K = _wall_restitution(onset, clamp, spc)
            ref = _ref(K, clamp) if ref is None else ref
            errs[onset, spc] = float(np.max(np.abs(e - ref[:, None])))
    rt = errs["touch", 100] / errs["touch", 200]
    rs = errs["step", 100] / errs["step", 200]
    assert errs["touch", 200] < 6e-5, errs
    assert 3.2 < rt < 5.0, errs
    assert errs["step", 200] > 3e-4, errs
    assert 1.6 < rs < 2.5, errs


def test_touch_onset_unlike_pair_is_second_order(kernel):
    """A head-on pair of unlike grains (R 0.5 and 0.35, unclamped): e within 6e-5 of the
    RK4 integral at m_eff at 200 steps per contact, 4x closer than at 100."""
    R2, v0 = 0.35, 1.0
    m1, m2 = 1.0, (R2 / R) ** 3
    m_eff = m1 * m2 / (m1 + m2)
    spec = jd.SceneSpec(n=2, normal="hertz", damping="dashpot", tangential="none", clamp_normal=False,
                        neighbor="all_pairs", kernel=kernel)
    p0 = jd.make_params(spec, dt=1.0, gravity=(0.0, 0.0, 0.0), hertz_k=HERTZ_K, gamma_n=GAMMA_N)
    K = float(hertz_prefactor(p0, 0, 0, R * R2 / (R + R2)))
    e_ref = an.restitution_hertz_dashpot(v0, m_eff, K, GAMMA_N, False).e
    tc = float(an.hertz_contact_duration(m_eff, K, v0))
    errs = []
    for spc in (100, 200):
        dt = tc / spc
        gap = 2.4 * v0 * dt
        pos = [[-R - 0.5 * gap, 0, 0], [R2 + 0.5 * gap, 0, 0]]
        vel = [[v0 * m2 / (m1 + m2), 0, 0], [-v0 * m1 / (m1 + m2), 0, 0]]
        st = jd.make_state(spec, pos=pos, vel=vel, radius=[R, R2])
        st, _ = run.simulate(spec, p0.replace(dt=jnp.asarray(dt)), st, 400, record_every=400, check_dt_first=False)
        v = np.asarray(st.vel)[:, 0]
        errs.append(abs((v[1] - v[0]) / v0 - e_ref))
    assert errs[1] < 6e-5, errs
    assert 3.2 < errs[0] / errs[1] < 5.0, errs


def _oblique(onset, tangential, spc, k_t=2e4):
    """Grains hitting z = 0 with v = (0.3, 0.05, -1) at 5 touch phases, Hertz + dashpot with
    friction (mu 0.5, gamma_t 7.5): (v, omega) after the contact, (5, 6)."""
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    N = len(PHASES)
    spec = jd.SceneSpec(n=N, normal="hertz", damping="dashpot", tangential=tangential, walls=(ws,), onset=onset)
    p0 = jd.make_params(spec, dt=1.0, gravity=(0.0, 0.0, 0.0), walls=(wp,), hertz_k=HERTZ_K, gamma_n=GAMMA_N,
                        gamma_t=7.5, mu=0.5, k_t=k_t)
    dt = float(an.hertz_contact_duration(1.0, float(hertz_prefactor(p0, 0, 0, R)), 1.0)) / spc
    pos = np.zeros((N, 3))
    pos[:, 0] = 3.0 * np.arange(N)
    pos[:, 2] = R + (2.0 + PHASES) * dt
    vel = np.tile([0.3, 0.05, -1.0], (N, 1))
    st = jd.make_state(spec, pos=pos, vel=vel)
    n = 2 * spc
    st, _ = run.simulate(spec, p0.replace(dt=jnp.asarray(dt)), st, n, record_every=n, check_dt_first=False)
    assert np.all(np.asarray(st.pos)[:, 2] > R)
    return np.concatenate([np.asarray(st.vel), np.asarray(st.omega)], axis=1)


@pytest.mark.parametrize("tangential", ["viscous", pytest.param("history", marks=pytest.mark.slow)])
def test_friction_onset_converges_faster(tangential):
    """Oblique impacts with friction, error of (v, omega) against the same scheme at 3200
    steps per contact.  "touch": v_z falls >= 3x per halving of dt from 100 to 200 steps
    per contact (4.6x measured), omega_y >= 2x (viscous 2.3x, history 5.7x: the viscous
    law's switch between its Coulomb and viscous branches inside the contact is a kink,
    whose error is not quite second order); at 200 steps per contact the spin error is
    >= 10x below "step"'s (measured 18x viscous, 240x history)."""
    ref = _oblique("touch", tangential, 3200)
    e100 = np.max(np.abs(_oblique("touch", tangential, 100) - ref), axis=0)
    e200 = np.max(np.abs(_oblique("touch", tangential, 200) - ref), axis=0)
    assert e100[2] / e200[2] > 3.0, (e100, e200)
    assert e100[4] / e200[4] > 2.0, (e100, e200)
    ref_s = _oblique("step", tangential, 3200)
    s200 = np.max(np.abs(_oblique("step", tangential, 200) - ref_s), axis=0)
    assert s200[4] > 10 * e200[4], (s200, e200)
    assert s200[2] > 10 * e200[2], (s200, e200)


def test_touch_onset_float32_smoke():
    """float32: the restitution still within 1e-3 of the RK4 integral at 100 steps per
    contact (float32 round-off on e ~ 1e-6 per step)."""
    e, K = _wall_restitution("touch", True, 100, dtype="float32")
    assert np.all(np.isfinite(e))
    np.testing.assert_allclose(e, _ref(K, True)[:, None] + 0 * e, atol=1e-3)


def test_onset_is_validated():
    """A bad onset names the field and the choices, in the spec and in a scene file."""
    with pytest.raises(ValueError, match="spec.onset"):
        jd.SceneSpec(n=2, onset="midpoint")
    from jaxdem.scene.channel import resolve

    ch = {"N": 250, "frequency_hz": 5.0}
    with pytest.raises(ConfigError, match=r"contact\.onset.*'touch', 'step'"):
        resolve({"channel": ch, "contact": {"onset": "lammps"}})
    assert resolve({"channel": ch})["contact"]["onset"] == "touch"
    assert resolve({"channel": ch, "contact": {"onset": "step"}})["contact"]["onset"] == "step"

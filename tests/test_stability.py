"""Stability stress tests: every case either runs stable, with the physics intact, or
stops with the engine's clear error - never a silent NaN, never a grain outside the walls.

What "stable" is checked against:

* a dissipative scene (Hertz + dashpot + viscous friction, gravity, no drive) never gains
  energy: E(t) <= min_{s<=t} E(s) up to round-off at a resolved dt;
* an elastic scene conserves energy, with velocity Verlet's second-order error
  (halving dt divides the energy error by ~4);
* a shaken scene keeps every overlap below the Hertz peak overlap at the engine's
  conservative impact speed (the speed its dt check uses).

"Past the limit" means the runtime guard's SimulationError with its code and message.
Hertz is scale-free, so the stable limit is the same fraction of t_c (~t_c/2) at every
stiffness (experiments/bench/stability.py sweeps it); the tests check t_c/2.5 runs and
t_c does not, for soft and for steel-like grains.  ``_box_scene`` and ``outcome`` are
also used by that benchmark."""

import math
import re

import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import run, timestep
from jaxdem.engine import step as stp
from jaxdem.engine import walls as wl
from jaxdem.engine.contact.geometry import hertz_prefactor
from jaxdem.engine.energy import energy
from jaxdem.engine.state import ERR_OVERLAP
from jaxdem.verify import analytic as an

BOX = (6.0, 6.0, 6.0)
R = 0.5


def _box_scene(n_side=3, spacing=1.2, hertz_k=1e5, dt=5e-4, A=0.0, nu=0.0, overlap=None, seed=0, dense=False,
               elastic=False, max_overlap=0.05):
    lo, hi = (0.0, 0.0, 0.0), BOX
    walls = wl.box_walls(lo, hi)
    rng = np.random.default_rng(seed)
    if dense:
        spacing = 1.0
    if overlap is not None:
        spacing = 1.0 - overlap
    g = np.stack(np.meshgrid(*[np.arange(n_side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    pos = 0.6 + g * spacing + rng.normal(0, 0.01, g.shape)
    N = len(pos)
    laws = dict(damping="none", tangential="none") if elastic else {}
    spec = jd.SceneSpec(n=N, walls=tuple(w[0] for w in walls), neighbor="all_pairs", domain_lo=lo, domain_hi=hi,
                        frame="drive" if A else "lab", max_overlap=max_overlap, **laws)
    drive = jd.Motion(A=A, nu=nu, phase=0.0, direction=(0.0, 0.0, 1.0)) if A else None
    p = jd.make_params(spec, dt=dt, hertz_k=hertz_k, gamma_n=15.0, gamma_t=7.5, mu=0.5,
                       walls=tuple(w[1] for w in walls), drive=drive)
    st = jd.make_state(spec, pos=pos, vel=rng.normal(0, 0.5, pos.shape))
    return spec, p, st


def outcome(spec, p, st, n_steps, check_dt=False):
    """'stable', 'SimulationError' or 'TimeStepError'; asserts the invariants (no NaN,
    every grain inside the walls, the guard's message)."""
    try:
        s, rec = run.simulate(spec, p, st, n_steps, chunk_steps=min(n_steps, 1000), record_every=min(n_steps, 100),
                              observables=("pos",), check_dt_first=check_dt)
    except timestep.TimeStepError as e:
        assert "dt" in str(e)
        return "TimeStepError"
    except run.SimulationError as e:
        assert e.code in (1, 2, 3) and "simulation stopped" in str(e)
        if e.records:
            _inside(e.records["pos"], spec)
        return "SimulationError"
    pos = np.asarray(s.pos)
    assert np.isfinite(pos).all() and np.isfinite(np.asarray(s.vel)).all(), "silent NaN"
    _inside(rec["pos"], spec)
    return "stable"


def _inside(pos, spec):
    lo, hi = np.asarray(spec.domain_lo), np.asarray(spec.domain_hi)
    assert np.isfinite(pos).all(), "silent NaN in the records"
    assert (pos >= lo - 1e-9).all() and (pos <= hi + 1e-9).all(), "a grain is outside the walls"


def _t_c(spec, p, st):
    return timestep.contact_time(spec, p, st, timestep.expected_impact_speed(spec, p, st))


CHUNK = 100  # every run below uses chunks of this many steps, so that runs of one scene
# at other dt or lengths reuse one compiled chunk


def _energy(spec, p, st, dt, T):
    """Run for time T at a step of at most dt (T / dt rounded up to whole chunks), the
    total energy recorded every step; returns E (n + 1,) from t = 0."""
    n = CHUNK * math.ceil(T / dt / CHUNK)
    s, rec = run.simulate(spec, p.replace(dt=T / n), st, n, chunk_steps=CHUNK, record_every=1,
                          observables=("energy", "pos"), check_dt_first=False)
    assert np.isfinite(np.asarray(s.vel)).all(), "silent NaN"
    _inside(rec["pos"], spec)
    return np.concatenate([[float(energy(spec, p, stp.prepare(spec, p, st))["total"])], rec["energy"]])


def _energy_rise(E):
    """The largest gain of energy over any earlier minimum, relative to E(0):
    max_t [E(t) - min_{s<=t} E(s)] / |E(0)| (0 for a dissipative system)."""
    return float(np.max(E - np.minimum.accumulate(E)) / abs(E[0]))


def _expect_guard_stop(spec, p, st, n_steps=2 * CHUNK):
    """The run is stopped by the overlap guard, with its message; returns the error."""
    with pytest.raises(run.SimulationError) as ei:
        run.simulate(spec, p, st, n_steps, chunk_steps=CHUNK, record_every=100, observables=("pos",),
                     check_dt_first=False)
    e = ei.value
    assert e.code == ERR_OVERLAP, str(e)
    assert e.value > spec.max_overlap
    msg = str(e)
    assert msg.startswith(f"simulation stopped at step {e.step} ")
    assert f"exceeds spec.max_overlap = {spec.max_overlap}" in msg and "reduce dt" in msg
    # the last good state is intact and every record before the failure is inside the box
    assert np.isfinite(np.asarray(e.state.pos)).all()
    if e.records:
        _inside(e.records["pos"], spec)
    return e


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_dt_sweep_to_failure_baseline():
    """Dissipative box at t_c/dt = 200, 40, 10: energy never rises (measured 4e-15 of
    E0) and the energy left after one time unit converges with dt (measured 0.87967,
    0.87957, 0.87953 of E0); at t_c/dt = 1 and 0.3 the overlap guard stops the run."""
    spec, p, st = _box_scene()
    tc = _t_c(spec, p, st)
    E_end = {}
    for ratio in (200, 40, 10):
        E = _energy(spec, p, st, tc / ratio, 1.0)
        assert _energy_rise(E) < 1e-12, (ratio, _energy_rise(E))
        E_end[ratio] = E[-1] / E[0]
    assert E_end[200] < 0.95  # the grains collided and dissipated: the check above saw contacts
    assert abs(E_end[40] - E_end[200]) < 1e-3 and abs(E_end[10] - E_end[200]) < 1e-3, E_end
    for ratio in (1, 0.3):
        _expect_guard_stop(spec, p.replace(dt=tc / ratio), st)


def test_elastic_box_conserves_energy_to_second_order():
    """The same box with no damping and no friction: |E - E0| stays below 1e-4 E0 at
    t_c/40 (measured 2.4e-5 over two time units), and halving dt divides the error by
    ~4 (velocity Verlet; measured 4.03)."""
    spec, p, st = _box_scene(elastic=True)
    tc = _t_c(spec, p, st)
    err = {}
    for ratio in (40, 80):
        E = _energy(spec, p, st, tc / ratio, 2.0)
        err[ratio] = float(np.max(np.abs(E - E[0])) / E[0])
    assert err[40] < 1e-4, err
    assert 3.0 < err[40] / err[80] < 5.5, err


def test_dt_check_refuses_a_coarse_dt():
    """At dt = t_c/5 check_dt raises, naming dt, t_c and the largest passing dt t_c/20,
    which then passes."""
    spec, p, st = _box_scene()
    tc = _t_c(spec, p, st)
    assert outcome(spec, p.replace(dt=tc / 5), st, 100, check_dt=True) == "TimeStepError"
    with pytest.raises(timestep.TimeStepError) as ei:
        timestep.check_dt(spec, p.replace(dt=tc / 5), st)
    msg = str(ei.value)
    assert f"dt = {tc / 5:.4g} is too large" in msg and f"t_c = {tc:.4g}" in msg and "5.0 steps per contact" in msg
    named = float(re.search(r"Use dt <= ([0-9.e-]+),", msg).group(1))
    assert tc / 20 * (1 - 1e-3) <= named <= tc / 20  # t_c / 20 rounded down to 3 digits
    t_c, steps = timestep.check_dt(spec, p.replace(dt=named), st)
    assert t_c == pytest.approx(tc, rel=1e-12) and steps >= 20


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_dense_packing_dt_sweep():
    """125 grains touching: at t_c/100 no energy gain (the packing only dissipates); at
    2 t_c the guard stops it."""
    spec, p, st = _box_scene(n_side=5, dense=True)
    tc = _t_c(spec, p, st)
    E = _energy(spec, p, st, tc / 100, 600 * tc / 100)
    assert _energy_rise(E) < 1e-12, _energy_rise(E)
    assert E[-1] < E[0]
    _expect_guard_stop(spec, p.replace(dt=2 * tc), st)


def _max_overlap(pos):
    """Largest grain-grain and grain-wall overlap (R = 0.5, box [0, 6]^3) in records (T, N, 3)."""
    N = pos.shape[1]
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)
    d[:, np.arange(N), np.arange(N)] = np.inf
    wall = np.max(np.maximum(R - pos, R - (np.asarray(BOX) - pos)))
    return float(np.max(2 * R - d)), float(wall)


def test_grains_started_overlapping():
    """0.5 % overlap (plus 1 % jitter): the grains are pushed apart with no energy gain
    and the largest overlap shrinks; 20 %: the overlap guard stops it at the first step."""
    spec, p, st = _box_scene(overlap=0.005)
    pair0, _ = _max_overlap(np.asarray(st.pos)[None])
    assert pair0 > 0.005
    n = 1000
    s, rec = run.simulate(spec, p, st, n, chunk_steps=CHUNK, record_every=1, observables=("energy", "pos"),
                          check_dt_first=False)
    _inside(rec["pos"], spec)
    assert _energy_rise(rec["energy"]) < 1e-12
    pair_end, _ = _max_overlap(np.asarray(s.pos)[None])
    assert pair_end < 0.5 * pair0, (pair0, pair_end)
    spec, p, st = _box_scene(overlap=0.2)
    e = _expect_guard_stop(spec, p, st)
    assert e.step == 1 and e.value == pytest.approx(0.2, abs=0.05)  # the initial overlap, at once


@pytest.mark.parametrize("hertz_k", [1e5, 1e8], ids=["soft", "steel"])
def test_stable_limit_is_a_fixed_fraction_of_t_c(hertz_k):
    """Hertz is scale-free: at t_c/2.5 (inside the ~t_c/2 limit) the box runs a time unit
    with its energy gain below 1 % of E0 (measured 1.4e-4 soft, 2.7e-3 steel); at t_c the guard
    stops it - for soft (t_c = 0.018) and for steel-like grains (t_c = 1.1e-3) alike."""
    spec, p, st = _box_scene(hertz_k=hertz_k)
    tc = _t_c(spec, p, st)
    E = _energy(spec, p, st, tc / 2.5, 1.0)
    assert _energy_rise(E) < 1e-2, _energy_rise(E)
    assert E[-1] < E[0]
    _expect_guard_stop(spec, p.replace(dt=tc), st)


def test_steel_like_grains():
    """Stiff grains (hertz_k 1e8, t_c = 1.1e-3): the default dt 5e-4 (t_c/2.3) is refused
    by the start-up check; at the resolved dt t_c/40 the scene is strictly dissipative
    (energy gain < 1e-12 E0, measured 1.3e-15)."""
    spec, p, st = _box_scene(hertz_k=1e8)
    tc = _t_c(spec, p, st)
    # the shortest contact is a grain pair's: m_eff = 1/2, K = hertz_k (R_eff = 1/4)
    assert tc == pytest.approx(float(an.hertz_contact_duration(0.5, 1e8, timestep.expected_impact_speed(spec, p, st))),
                               rel=1e-12)
    assert tc == pytest.approx(1.14e-3, rel=1e-2)
    with pytest.raises(timestep.TimeStepError, match="dt = 0.0005 is too large"):
        timestep.check_dt(spec, p, st)
    E = _energy(spec, p, st, tc / 40, 0.3)
    assert _energy_rise(E) < 1e-12, _energy_rise(E)


@pytest.mark.parametrize("A,nu_hz", [(3.0, 20.0), (1.0, 10.0)])
def test_large_amplitude_and_frequency(A, nu_hz):
    """A box shaken along z at A = 3, 20 Hz and A = 1, 10 Hz (0.018 s time unit), at
    t_c/30 of the engine's expected impact speed v_exp (>= 2 A omega + 1; both pass the dt
    check).  Every overlap stays below the Hertz peak overlap of a wall impact at v_exp,
    which is the speed the dt check sizes t_c from.  At A = 3, 20 Hz the walls move at
    A omega = 6.8, whose Hertz peak overlap alone is 4.4 % of d: the default 5 % guard
    stops the run (measured 5.4 %) and with the guard at 10 % it runs."""
    spec, p, st = _box_scene(A=A, nu=nu_hz * 0.018, max_overlap=0.1)
    v_exp = timestep.expected_impact_speed(spec, p, st)
    w = 2 * np.pi * nu_hz * 0.018
    assert v_exp >= 2 * A * w + 1 - 1e-12
    tc = _t_c(spec, p, st)
    K_wall = float(hertz_prefactor(p, 0, 0, R))
    bound = float(an.hertz_peak_overlap(1.0, K_wall, v_exp))
    n = 2000
    s, rec = run.simulate(spec, p.replace(dt=tc / 30), st, n, chunk_steps=CHUNK, record_every=1,
                          observables=("pos",), check_dt_first=True)
    _inside(rec["pos"], spec)
    pair, wall = _max_overlap(rec["pos"])
    assert 0 < pair < bound and 0 < wall < bound, (pair, wall, bound)
    xi_wall_speed = float(an.hertz_peak_overlap(1.0, K_wall, A * w))
    if xi_wall_speed > 0.04:  # the A = 3, 20 Hz case: hard wall impacts
        assert wall > xi_wall_speed
        e = _expect_guard_stop(spec.replace(max_overlap=0.05), p.replace(dt=tc / 30), st, n)
        assert e.value < bound
    else:
        assert max(pair, wall) < 0.05  # far from the guard


def test_the_dt_named_passes_where_rounding_up_would_not():
    """At a dt just over t_c / 20 (19.996 steps), the message says 19.9 steps, not 20.0,
    and names a dt that passes (t_c / 20 rounded down, not to the nearest)."""
    spec, p, st = _box_scene()
    tc = _t_c(spec, p, st)
    dt = tc / 19.996
    with pytest.raises(timestep.TimeStepError) as ei:
        timestep.check_dt(spec, p.replace(dt=dt), st)
    msg = str(ei.value)
    assert "19.9 steps per contact" in msg
    named = float(re.search(r"Use dt <= ([0-9.e-]+),", msg).group(1))
    timestep.check_dt(spec, p.replace(dt=named), st)
    assert timestep.floor_digits(4.9996e-4, 3) == pytest.approx(4.99e-4, rel=1e-12)
    assert timestep.floor_digits(5.0e-4, 3) == pytest.approx(5.0e-4, rel=1e-12)

"""Stability stress tests: every case either runs stable or stops with the engine's
clear error (SimulationError / TimeStepError) - never a silent NaN, never a grain
outside the walls.  The full sweeps are in experiments/bench/stability.py."""

import numpy as np
import pytest

import jaxdem as jd
from jaxdem import run, walls as wl

BOX = (6.0, 6.0, 6.0)


def _box_scene(n_side=3, spacing=1.2, hertz_k=1e5, dt=5e-4, A=0.0, nu=0.0, overlap=None, seed=0, dense=False):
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
    spec = jd.SceneSpec(n=N, walls=tuple(w[0] for w in walls), neighbor="all_pairs", domain_lo=lo, domain_hi=hi,
                        frame="drive" if A else "lab")
    drive = jd.Motion(A=A, nu=nu, phase=0.0, direction=(0.0, 0.0, 1.0)) if A else None
    p = jd.make_params(spec, dt=dt, hertz_k=hertz_k, gamma_n=15.0, gamma_t=7.5, mu=0.5,
                       walls=tuple(w[1] for w in walls), drive=drive)
    st = jd.make_state(spec, pos=pos, vel=rng.normal(0, 0.5, pos.shape))
    return spec, p, st


def outcome(spec, p, st, n_steps, check_dt=False):
    """'stable', 'SimulationError' or 'TimeStepError'; asserts the invariants."""
    try:
        s, rec = run.simulate(spec, p, st, n_steps, chunk_steps=min(n_steps, 1000), record_every=min(n_steps, 100),
                              observables=("pos",), check_dt_first=check_dt)
    except run.TimeStepError as e:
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


def test_dt_sweep_to_failure_baseline():
    """dt up to far past the contact time: stable first, then the guard's error."""
    spec, p, st = _box_scene()
    tc = run.contact_time(spec, p, st, run.expected_impact_speed(spec, p, st))
    results = {}
    for ratio in (200, 40, 10, 3, 1, 0.3):
        dt = tc / ratio
        results[ratio] = outcome(spec, p.replace(dt=dt), st, 1000)
    assert results[200] == results[40] == "stable"
    assert results[0.3] == "SimulationError"
    assert set(results.values()) <= {"stable", "SimulationError"}


def test_dt_check_refuses_a_coarse_dt():
    spec, p, st = _box_scene()
    tc = run.contact_time(spec, p, st, run.expected_impact_speed(spec, p, st))
    assert outcome(spec, p.replace(dt=tc / 5), st, 100, check_dt=True) == "TimeStepError"


def test_dense_packing_dt_sweep():
    spec, p, st = _box_scene(n_side=5, dense=True)
    tc = run.contact_time(spec, p, st, run.expected_impact_speed(spec, p, st))
    res = [outcome(spec, p.replace(dt=tc / r), st, 600) for r in (100, 5, 0.5)]
    assert res[0] == "stable"
    assert res[-1] == "SimulationError"


def test_grains_started_overlapping():
    # 0.5 % overlap (plus 1 % jitter): pushed apart, stable; 20 %: the overlap guard stops it at once
    spec, p, st = _box_scene(overlap=0.005)
    assert outcome(spec, p, st, 1000) == "stable"
    spec, p, st = _box_scene(overlap=0.2)
    assert outcome(spec, p, st, 200) == "SimulationError"


def test_steel_like_grains():
    """Stiff grains (hertz_k 1e8): the default dt is refused; at a resolved dt stable."""
    spec, p, st = _box_scene(hertz_k=1e8)
    assert outcome(spec, p, st, 100, check_dt=True) == "TimeStepError"
    tc = run.contact_time(spec, p, st, run.expected_impact_speed(spec, p, st))
    assert outcome(spec, p.replace(dt=tc / 40), st, 1000, check_dt=True) == "stable"
    assert outcome(spec, p, st, 400) in ("stable", "SimulationError")


@pytest.mark.parametrize("A,nu_hz", [(3.0, 20.0), (1.0, 10.0)])
def test_large_amplitude_and_frequency(A, nu_hz):
    """A box shaken along z at up to A = 3, 20 Hz (0.018 s time unit)."""
    spec, p, st = _box_scene(A=A, nu=nu_hz * 0.018)
    res = outcome(spec, p, st, 2000, check_dt=True)
    assert res in ("stable", "TimeStepError", "SimulationError")
    if res == "TimeStepError":  # then at the suggested dt it must run
        tc = run.contact_time(spec, p, st, run.expected_impact_speed(spec, p, st))
        assert outcome(spec, p.replace(dt=tc / 30), st, 2000, check_dt=True) == "stable"

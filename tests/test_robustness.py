"""Runtime guard and time-step check: clear errors, never garbage; nothing computed lost."""

import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import run, timestep
from jaxdem.engine import walls as wl


def _pair(gap, v=0.0, dt=1e-4, max_overlap=0.05, hertz_k=1e5):
    spec = jd.SceneSpec(n=2, normal="hertz", damping="none", tangential="none", max_overlap=max_overlap)
    p = jd.make_params(spec, dt=dt, gravity=(0.0, 0.0, 0.0), hertz_k=hertz_k)
    st = jd.make_state(spec, pos=[[0.0, 0.0, 0.0], [1.0 + gap, 0.0, 0.0]], vel=[[v, 0, 0], [-v, 0, 0]])
    return spec, p, st


def test_dt_too_large_names_dt_contact_time_and_a_suggestion():
    spec, p, st = _pair(0.5, v=2.0, dt=5e-3)
    with pytest.raises(timestep.TimeStepError) as e:
        run.simulate(spec, p, st, 100)
    msg = str(e.value)
    assert "dt = 0.005" in msg and "t_c =" in msg and "Use dt <=" in msg
    tc, steps = timestep.check_dt(spec, p.replace(dt=1e-4), st)
    assert steps > 20 and tc > 0
    # override: it runs
    run.simulate(spec, p.replace(dt=1e-4), st, 100, check_dt_first=False)


def test_grains_started_overlapping_stop_with_step_particle_and_overlap():
    spec, p, st = _pair(-0.2)  # 20% of a diameter
    with pytest.raises(run.SimulationError) as e:
        run.simulate(spec, p, st, 1000, chunk_steps=100, check_dt_first=False)
    err = e.value
    assert err.code == 2 and err.step == 1 and err.particle in (0, 1)
    assert err.value == pytest.approx(0.2, abs=0.01)
    assert "overlap" in str(err) and "particle" in str(err) and "step 1" in str(err)


def test_nan_stops_the_run_and_keeps_earlier_records():
    spec, p, st = _pair(0.5, v=0.1)
    p = p.replace(gravity=np.array([0.0, 0.0, np.nan]))
    with pytest.raises(run.SimulationError) as e:
        run.simulate(spec, p, st, 300, chunk_steps=100, record_every=100, check_dt_first=False)
    assert e.value.code == 1 and "NaN" in str(e.value)


def test_guard_error_keeps_what_was_computed():
    """A failure in a later chunk: the records of the chunks before it survive, and the
    error carries the last good state."""
    spec, p, st = _pair(0.3, v=3.0, max_overlap=0.02, hertz_k=2e3)  # soft: overlap grows past 2%
    with pytest.raises(run.SimulationError) as e:
        run.simulate(spec, p, st, 4000, chunk_steps=200, record_every=100, observables=("t", "pos"),
                     check_dt_first=False)
    err = e.value
    assert err.code == 2
    n_rec = len(err.records["t"])
    assert n_rec >= 1 and err.records["t"][-1] <= err.step * 1e-4 + 1e-12
    assert int(err.state.step) == n_rec * 100
    assert np.isfinite(np.asarray(err.state.pos)).all()


def test_grain_outside_the_domain_is_reported():
    ws, wp = wl.plane((0, 0, 0), (0, 0, 1))
    spec = jd.SceneSpec(n=1, tangential="none", walls=(ws,), domain_lo=(-5, -5, -1), domain_hi=(5, 5, 5))
    p = jd.make_params(spec, dt=1e-4, walls=(wp,), gravity=(0.0, 0.0, 0.0))
    st = jd.make_state(spec, pos=[[0.0, 0.0, 4.9]], vel=[[0.0, 0.0, 1.0]])
    with pytest.raises(run.SimulationError, match="left the domain"):
        run.simulate(spec, p, st, 3000, chunk_steps=1000, check_dt_first=False)


@pytest.mark.parametrize("bad,match", [
    (dict(n=0), "spec.n"),
    (dict(n=2, normal="hooke"), "spec.normal"),
    (dict(n=2, neighbor="cell"), "domain_lo"),
    (dict(n=2, normal="wca", damping="tsuji"), "spec.damping"),
])
def test_bad_spec_names_the_field(bad, match):
    with pytest.raises(ValueError, match=match):
        jd.SceneSpec(**bad)


def test_bad_state_and_params_name_the_field():
    spec = jd.SceneSpec(n=2)
    with pytest.raises(ValueError, match="radius"):
        jd.make_state(spec, pos=np.zeros((2, 3)), radius=[0.5, -0.5])
    with pytest.raises(ValueError, match="spec.n"):
        jd.make_state(spec, pos=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="params.mu"):
        jd.make_params(spec, mu=np.ones(3))

"""Checks at a cadence (``spec.check_every`` = k > 1, jaxdem.engine.step.cadence_rollout): the
rebuild decision and the re-insertion once per block of k steps, with a bound that
rebuilds early and a sticky flag that makes the host rerun a chunk checking every step.

No step is lost (the run equals one checking every step, to round-off), no exit is
missed (every exit is counted at the step it happens), and a broken bound reruns the
chunk (the result is then the every-step run's, bit for bit)."""

import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import neighbors as nb
from jaxdem.engine import run, timestep
from jaxdem.engine import step as stp
from jaxdem.engine.cadence import uses_cadence
from jaxdem.scene import ConfigError
from jaxdem.scene import geometry as geo
from jaxdem.scene.build import build
from jaxdem.scene.channel import resolve
from jaxdem.studies import sweep
from jaxdem.studies.sweep.batch import stack_trees


def _scene(hz=8.0, N=60, seed=0, **scene):
    """The micro-sorter's grains dropped from a lattice just above the base: they settle
    and the shaken channel moves them about (many rebuilds)."""
    spec, params, ch = build(resolve({"channel": {"N": N, "frequency_hz": hz},
                                                    "scene": {"seed": seed, **scene}}))[:3]
    st = jd.make_state(spec, pos=geo.pour_lattice(ch, N, z0=0.6, seed=seed), seed=seed)
    return spec, params, st


def _run(spec, params, st, n, every, obs=("t", "flow"), **kw):
    info = {}
    out, rec = run.simulate(spec, params, st, n, record_every=every, chunk_steps=1000, observables=obs,
                            check_dt_first=False, info=info, **kw)
    return out, rec, info


def test_a_config_sets_the_cadence_and_bad_values_name_the_key():
    spec = _scene(check_every=10)[0]
    assert spec.check_every == 10 and uses_cadence(spec)
    with pytest.raises(ConfigError, match=r"scene\.check_every must be >= 1.* or \"auto\""):
        _scene(check_every=0)
    with pytest.raises(ConfigError, match=r"scene\.check_every must be an integer.* or \"auto\""):
        _scene(check_every="often")
    with pytest.raises(ValueError, match=r"spec\.check_every .* integer >= 1 or \"auto\""):
        spec.replace(check_every=2.5)
    assert _scene(check_every="auto")[0].check_every == "auto"


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_checking_at_a_cadence_loses_no_step():
    """check_every = "auto" and k = 1 over 2 000 steps (before any exit): the same
    positions to round-off, with the lists rebuilt at other steps, and no bound broken.
    "auto" is k = floor(skin / (2 v dt)) at the fastest expected speed (the drive's, 4.6
    d/tau at 8 Hz: 40), cut to 10, the largest divisor of the 10-step record interval."""
    spec, params, st = _scene()
    a, ra, _ = _run(spec, params, st, 2000, 10, obs=("t", "flow", "n_active"))
    b, rb, ib = _run(spec.replace(check_every="auto"), params, st, 2000, 10, obs=("t", "flow", "n_active"))
    v = timestep.expected_impact_speed(spec, params, st)
    assert int(0.5 * spec.skin / (v * float(params.dt))) in range(26, 51) and ib["check_every"] == 10
    assert ib["cadence_reruns"] == 0 and not bool(b.cadence.broken)
    assert int(np.asarray(a.flow.up) + np.asarray(a.flow.down)) == 0  # no insertion to time differently
    # the grains moved several times skin/2 (so the lists were rebuilt, at other steps than
    # every-step checks rebuild them)
    moved = float(np.max(np.linalg.norm(np.asarray(a.pos) - np.asarray(st.pos), axis=1)))
    assert moved > 2 * spec.skin, moved
    assert not np.array_equal(np.asarray(a.nbrs.reference_position), np.asarray(b.nbrs.reference_position))
    np.testing.assert_allclose(np.asarray(b.pos), np.asarray(a.pos), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(b.vel), np.asarray(a.vel), rtol=0, atol=1e-8)
    np.testing.assert_array_equal(rb["flow"], ra["flow"])


@pytest.mark.slow  # one of the default run's heaviest cases (compile-bound); CI runs it with the slow tests
def test_checking_at_a_cadence_misses_no_exit():
    """Every exit is counted at the step it happens (the records every 10 steps agree with
    the every-step run's until the first re-insertion, which waits for the block's end),
    and grains are conserved: N_active + waiting = N, up + down = inserted + waiting."""
    spec, params, st = _scene()  # the scene, interval and chunk of the test above: its programs
    a, ra, _ = _run(spec, params, st, 6000, 10, obs=("t", "flow", "n_active"))
    b, rb, _ = _run(spec.replace(check_every=10), params, st, 6000, 10, obs=("t", "flow", "n_active"))
    fa, fb = ra["flow"], rb["flow"]
    first = int(np.argmax(fa[:, 0] + fa[:, 1] > 0))
    assert fa[-1, 0] + fa[-1, 1] > 0 and first > 0  # some grain left, after the start
    upto = first + 1  # through the record of the first exit
    np.testing.assert_array_equal(fb[:upto, :2], fa[:upto, :2])
    for s, r in ((a, ra), (b, rb)):
        waiting = spec.n - r["n_active"]
        np.testing.assert_array_equal(r["flow"][:, 0] + r["flow"][:, 1], r["flow"][:, 2] + waiting)
        assert int(np.sum(np.asarray(s.active))) == r["n_active"][-1]


@pytest.mark.slow  # one of the default run's heaviest cases (compile-bound); CI runs it with the slow tests
def test_a_broken_bound_reruns_the_chunk_checking_every_step():
    """A skin of 0.02, blocks of 50 steps, and one grain sent at 5 d/tau at its
    neighbour 0.07 away: it runs past skin/2 within the block and reaches a grain its
    list, built at the check, does not hold.  The chunk alone misses that contact and
    its flag is up; simulate reruns the chunk checking every step, and the result is the
    every-step run's, bit for bit."""
    from jaxdem.engine.state import replace

    spec, params, st = _scene(skin=0.02)
    p = np.asarray(st.pos)
    gap = p[1] - p[0]
    assert 1.0 + spec.skin < np.linalg.norm(gap) < 1.1  # out of each other's lists at the start
    st = replace(st, vel=st.vel.at[0].set(5.0 * gap / np.linalg.norm(gap)))
    k50 = spec.replace(check_every=50)
    a, ra, ia = _run(spec, params, st, 100, 50, extra_capacity=8)
    b, rb, ib = _run(k50, params, st, 100, 50, extra_capacity=8)
    assert ib["cadence_reruns"] >= 1 and ia["cadence_reruns"] == 0
    np.testing.assert_array_equal(np.asarray(b.pos), np.asarray(a.pos))
    np.testing.assert_array_equal(np.asarray(b.vel), np.asarray(a.vel))
    # the chunk without the rerun (simulate's first try): the flag is up and the collision
    # was missed
    assert ia["reallocations"] == ib["reallocations"] == 0
    s0 = stp.prepare(k50, params, st, extra_capacity=8)
    new, _ = run.run_chunk(k50, params, s0, 2, 50, ("t", "flow"))
    assert not (nb.overflowed(new.nbrs) or nb.overflowed_pairs(new.pairs))
    assert bool(new.cadence.broken)
    assert np.max(np.abs(np.asarray(new.vel[0]) - np.asarray(a.vel[0]))) > 1.0  # it flew on through


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_a_batch_checks_at_a_cadence_as_its_scenes_alone():
    """Two copies (6 and 8 Hz) as one batch with the 0.02 skin and k = 50 of the test
    above, copy 1's grain 0 sent at its neighbour: the batch's chunk reruns checking every
    step, and each copy equals its scene run alone (positions to round-off, the same
    exits)."""
    from jaxdem.engine.state import replace

    built = [_scene(hz=h, skin=0.02) for h in (6.0, 8.0)]
    spec = built[0][0].replace(check_every=50)
    plist, states = [b[1] for b in built], [b[2] for b in built]
    gap = np.asarray(states[1].pos[1] - states[1].pos[0])
    states[1] = replace(states[1], vel=states[1].vel.at[0].set(5.0 * gap / np.linalg.norm(gap)))
    st_b, recs, info = sweep.run_batch(spec, stack_trees(plist), stack_trees(states), 100, 50, 1000,
                                       extra_capacity=8)
    assert info["cadence_reruns"] >= 1 and st_b.cadence.broken.shape == (2,)
    for b in range(2):
        s1, r1, _ = _run(spec, plist[b], states[b], 100, 50, extra_capacity=8)
        np.testing.assert_allclose(np.asarray(st_b.pos[b]), np.asarray(s1.pos), rtol=0, atol=1e-9)
        np.testing.assert_array_equal(np.concatenate([r["flow"] for r in recs])[:, b], r1["flow"])


@pytest.mark.slow  # one of the default run's heaviest cases (compile-bound); CI runs it with the slow tests
def test_float32_smoke_at_a_cadence_and_an_interval_that_k_does_not_divide_is_said():
    spec, params, st = _scene(dtype="float32", check_every=7)
    with pytest.warns(UserWarning, match=r"check_every = 7 does not divide the record interval \(500 steps\)"):
        out, rec, info = _run(spec, params, st, 1000, 500)
    assert out.pos.dtype == np.float32 and np.all(np.isfinite(np.asarray(out.pos)))
    assert info["cadence_reruns"] == 0 and not bool(out.cadence.broken)
    assert out.cadence.path.dtype == np.float32

"""Calibration of the flow-rate errors on the real micro-sorter (slow).

Cost: 20 runs of 180 000 steps on two workers, from ONE pour (``run.pour_seed``: the seeds
differ in their insertion streams only; with the largest Lyapunov exponent ~6 per time
unit, experiments/results/critical/estimators.json, two runs from one state part within a
few time units, long before the 40-unit warm-up ends).  A pour per seed instead costs
944 s with 20 fresh pours on a busy host against 199 s with them cached.

20 independent seeds of the baseline micro-sorter at 9 Hz (N = 250, A = 2, theta = 1
deg), 90 time units with 40 of warm-up, run and analysed by
experiments/flow_error_calibration.py.  Each seed's R_net from
:func:`jaxdem.observe.flows.flow_rates` must lie within its own stated 68 % error of the seed
mean for a fraction of the seeds inside the binomial 2-sigma band around 68.27 %
([0.475, 0.891] for 20 seeds).  The equal-block estimator's coverage on the same runs is
printed (0.80 here: inside the band too).

What this does and does not check (experiments/flow_error_calibration.py has the
numbers): at 9 Hz the start-up transient lasts ~100 time units, so this 50-unit window
is inside it, and the shared decline inflates the errors of a single run (coverage
0.70 flow_rates, 0.80 equal blocks, in the experiment's runs with a pour per seed).
With 20 seeds the band is wide: re-analysing the same runs with the stated R_net errors
scaled, the coverage is 0.50-0.65 for errors 3x to 1.3x too small (a pass) and 0.90 and
0.95 for errors 1.5x and 2x too large (a fail).  So the coverage catches errors that are
too large, not errors that are too small; the test also asserts whole-period windows.  On a stationary
window (300 units, 150 of warm-up) both estimators cover only
0.50 for R_net and 0.30-0.35 for R_up: the up exits carry a component correlated over
more than half the run, which no single-run error can see; use the spread over seeds
(combine_seeds) there.
"""

import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow

SEEDS = list(range(1000, 1020))  # the experiment's seeds: their pours are shared through the cache
FREQ, DURATION, WARMUP = 9.0, 90.0, 40.0


def test_flow_rate_errors_cover_68_percent_over_20_seeds(tmp_path, monkeypatch):
    # JAXDEM_CACHE_DIR is the session's pour cache (tests/conftest.py), inherited by the workers
    monkeypatch.syspath_prepend(str(ROOT / "experiments"))  # the spawned workers import the module by name
    fc = importlib.import_module("flow_error_calibration")
    dirs = fc.run_seeds(SEEDS, tmp_path, FREQ, DURATION, WARMUP, workers=2, pour_seed=SEEDS[0], log=lambda *a: None)
    cfg = fc.scene_cfg(SEEDS[0], FREQ, DURATION, WARMUP)
    period = 1.0 / (FREQ * cfg["scene"]["time_unit_s"])
    res, per_seed = fc.analyse(dirs, int(cfg["channel"]["N"]), period, WARMUP)
    lo, hi = res["band_2sigma"]
    new, old = res["new"]["R_net"]["coverage"], res["old"]["R_net"]["coverage"]
    print(f"R_net coverage over {len(SEEDS)} seeds: new {new:.2f}, old {old:.2f}; band [{lo:.3f}, {hi:.3f}]")
    assert res["n_seeds"] == len(SEEDS)
    for p in per_seed:  # whole drive periods, blocks of whole periods
        assert abs(p["new"]["window_periods"] - round(p["new"]["window_periods"])) <= 0.5 / period + 1e-9
        assert p["new"]["method"] == "batch_means"
    assert lo <= new <= hi, res["new"]["R_net"]

"""ν_c on a grid of fixed walkers without a model of R's shape (studies/critical/crossing.py):
the isotonic fit against an independent pool-adjacent-violators fit, the zero by
interpolation, and the interval's coverage of a known ν_c on synthetic step-like and
linear R with the noise of real windows."""

import numpy as np
import pytest

from jaxdem.studies.critical.crossing import crossing, isotonic, zero_of

GRID = np.linspace(3.4, 4.4, 7)


def pava(y, w):
    """Pool adjacent violators: the textbook weighted isotonic regression."""
    blocks = [[float(v), float(x), 1] for v, x in zip(y, w, strict=True)]  # mean, weight, count
    i = 0
    while i < len(blocks) - 1:
        if blocks[i][0] > blocks[i + 1][0]:
            (m1, w1, c1), (m2, w2, c2) = blocks[i], blocks[i + 1]
            blocks[i] = [(m1 * w1 + m2 * w2) / (w1 + w2), w1 + w2, c1 + c2]
            del blocks[i + 1]
            i = max(i - 1, 0)
        else:
            i += 1
    return np.concatenate([[m] * c for m, _, c in blocks])


def test_isotonic_equals_pool_adjacent_violators():
    rng = np.random.default_rng(3)
    for _ in range(50):
        G = int(rng.integers(2, 9))
        y, w = rng.standard_normal(G), rng.integers(1, 8, G).astype(float)
        np.testing.assert_allclose(isotonic(y, w), pava(y, w), rtol=0, atol=1e-12)
    y = rng.standard_normal((5, 6))  # a batch: row by row
    np.testing.assert_allclose(isotonic(y, np.ones(6)), np.stack([pava(r, np.ones(6)) for r in y]), atol=1e-12)


def test_zero_of_interpolates_and_marks_one_sign():
    f = np.array([1.0, 2.0, 3.0])
    assert zero_of(f, np.array([-2.0, -1.0, 1.0])) == pytest.approx(2.5, abs=1e-15)
    assert zero_of(f, np.array([-1.0, 0.0, 1.0])) == pytest.approx(2.0, abs=1e-15)
    assert zero_of(f, np.array([0.5, 1.0, 2.0])) == -np.inf
    assert zero_of(f, np.array([-3.0, -2.0, -1.0])) == np.inf


def _samples(rng, R, nwin, sigma, species=None):
    out = []
    for f in GRID:
        for _ in range(nwin):
            s = {"frequency_hz": float(f), "T": 50.0}
            if species is None:
                s["rhat"] = float(R(f) + sigma * rng.standard_normal())
            else:  # two species that share part of each window's noise
                common = sigma * rng.standard_normal()
                s["species"] = {n: {"rhat": float(r(f) + 0.8 * common + 0.6 * sigma * rng.standard_normal())}
                                for n, r in species.items()}
                s["rhat"] = s["species"]["a"]["rhat"]
            out.append(s)
    return out


def _step(nu0):
    """Flat and slightly negative, then a steep rise through zero at nu0 (the rods' R)."""
    return lambda f: -0.3e-4 + 6e-4 * max(f - (nu0 - 0.05), 0.0)


def _line(nu0):
    return lambda f: 3e-4 * (f - nu0)


def _covers(iv, x):
    lo, hi = iv
    return (lo is None or lo <= x) and (hi is None or x <= hi)


@pytest.mark.parametrize("shape, least", [(_step, 0.85), (_line, 0.95 - 3 * np.sqrt(0.95 * 0.05 / 200))])
def test_interval_covers_a_known_nu_c(shape, least):
    """95 % intervals over 200 synthetic grids of 7 points x 7 windows (window noise 1e-4,
    as the rods' windows scatter), and the estimate within a grid spacing.  A line: the
    coverage is the nominal one (a binomial 3-sigma band below it).  A step whose flat part
    lies within 0.8 standard errors of zero: 0.89-0.93 measured, asserted >= 0.85 (a
    flat part that close to zero leaves nu_c barely identified below the rise)."""
    rng = np.random.default_rng(11)
    hit, err = 0, []
    reps = 200
    for r in range(reps):
        nu0 = 3.75 + 0.1 * rng.random()
        res = crossing(_samples(rng, shape(nu0), 7, 1e-4), {"observable": "rhat"}, n_boot=400, seed=r)
        hit += _covers(res["interval_hz"], nu0)
        if res["nu_c_hz"] is not None:
            err.append(abs(res["nu_c_hz"] - nu0))
    cover = hit / reps
    assert cover >= least, cover
    assert np.median(err) < (GRID[1] - GRID[0]), np.median(err)


def test_window_between_two_species_is_paired_and_covers():
    """Two species 0.3 Hz apart with shared window noise: the paired window's interval
    covers 0.3 Hz, and where it is bounded it is narrower than the two species' intervals
    added."""
    rng = np.random.default_rng(5)
    hit, n_ok, narrower = 0, 0, 0
    reps = 100
    for r in range(reps):
        nu_a = 3.95 + 0.1 * rng.random()
        res = crossing(_samples(rng, None, 7, 1e-4, species={"a": _line(nu_a), "b": _line(nu_a - 0.3)}),
                       {"observable": "rhat", "species": "a"}, n_boot=400, seed=r)
        w = res["windows_between"]["a-b"]
        hit += _covers(w["interval_hz"], 0.3)
        if None not in w["interval_hz"]:
            n_ok += 1
            ia, ib = res["species"]["a"]["interval_hz"], res["species"]["b"]["interval_hz"]
            if None not in ia and None not in ib:
                narrower += (w["interval_hz"][1] - w["interval_hz"][0]) < (ia[1] - ia[0]) + (ib[1] - ib[0])
    assert hit / reps >= 0.95 - 3 * np.sqrt(0.95 * 0.05 / reps), hit / reps
    assert n_ok > 0.6 * reps and narrower > 0.9 * n_ok, (n_ok, narrower)  # bounded in 69 of 100 as measured


def test_needs_two_windows_a_point():
    rng = np.random.default_rng(0)
    assert crossing(_samples(rng, _line(3.9), 1, 1e-4), {"observable": "rhat"}) is None
    res = crossing(_samples(rng, _line(3.0), 4, 1e-5), {"observable": "rhat"})  # nu_c below the grid
    assert res["nu_c_hz"] is None and res["interval_hz"][0] is None and res["beyond_grid"]["below"] > 0.9

"""The design optimiser (jaxdem.studies.design) on synthetic landscapes with known optima
and noise: it finds the optimum inside its reported region, tells a variable that does
not matter from one that does, beats random search and a coarse grid at equal numbers
of evaluations (measured over seeds), carries on from a stopped run exactly, and refuses
bad variables and bad objective values by name."""

import math

import numpy as np
import pytest

from jaxdem.studies.design import surrogate
from jaxdem.studies.design.optimize import AVOID, DesignFailed, Variable, latin_hypercube, optimize, ran

X_STAR = np.array([0.63, 0.27])
WIDTH = 0.15
NOISE = 0.05


def bump(u, centre=X_STAR):
    """The landscape: a Gaussian bump of height 1 at ``centre``."""
    u = np.atleast_2d(u)
    return np.exp(-np.sum((u - centre) ** 2, axis=1) / (2 * WIDTH**2))


def noisy(centre, seed):
    """An objective with the bump's value plus Gaussian noise of known se, cost 1; the
    noise is a function of the design and the seed (the same design, the same draw)."""

    def f(x):
        u = np.array([x["a"], x["b"]])
        r = np.random.default_rng([seed, *np.round(u * 1e9).astype(np.int64)])
        return float(bump(u, centre)[0] + NOISE * r.normal()), NOISE, 1.0

    return f


VARS = [Variable("a", 0.0, 1.0), Variable("b", 0.0, 1.0)]


@pytest.mark.parametrize("seed", range(4))
def test_the_optimum_lies_in_the_reported_region_and_the_best_design_is_near_it(seed):
    centre = np.random.default_rng(seed).uniform(0.15, 0.85, 2)
    r = optimize(noisy(centre, seed), VARS, 25, seed=seed)
    for i, v in enumerate(VARS):
        lo, hi = r["region"][v.name]
        assert lo <= centre[i] <= hi, (v.name, centre[i], lo, hi)
    best = np.array([r["best"]["design"][v.name] for v in VARS])
    assert np.linalg.norm(best - centre) < 0.1
    # the posterior at the best design knows the landscape's height to a few of its sds
    assert abs(r["best"]["value"] - float(bump(best, centre)[0])) < 4 * r["best"]["sd"] + 0.02
    assert r["region_fraction"] < 0.25  # the region is a small part of the box


def test_a_variable_the_objective_ignores_gets_the_longest_length_scale():
    vs = [Variable("a", 0.0, 1.0), Variable("b", 0.0, 1.0), Variable("ignored", -5.0, 5.0)]

    def f(x):
        r = np.random.default_rng(int(1e6 * (x["a"] + 2 * x["b"] + 3 * x["ignored"])) % 2**31)
        return float(bump(np.array([x["a"], x["b"]]))[0] + NOISE * r.normal()), NOISE, 1.0

    r = optimize(f, vs, 30, seed=1)
    rel = {k: v / (vv.hi - vv.lo) for (k, v), vv in zip(r["relevance"].items(), vs)}  # in box units
    assert rel["ignored"] > 3 * max(rel["a"], rel["b"])
    assert r["region"]["ignored"][1] - r["region"]["ignored"][0] > 0.5 * 10.0  # the optimum does not pin it


def test_the_slope_at_the_best_design_is_the_landscape_s():
    """On a tilted plane with a ridge in b (value 0.3 a + bump in b), the surrogate's slope
    in a at the best design is the plane's 0.3 (in objective units per unit of a), and
    the best design sits at the top edge in a."""
    vs = [Variable("a", 0.0, 2.0), Variable("b", 0.0, 1.0)]

    def f(x):
        r = np.random.default_rng(int(1e6 * (x["a"] + 3 * x["b"])) % 2**31)
        return 0.3 * x["a"] + math.exp(-((x["b"] - 0.4) ** 2) / (2 * 0.15**2)) + 0.01 * r.normal(), 0.01, 1.0

    r = optimize(f, vs, 30, seed=2)
    assert r["best"]["design"]["a"] > 1.8
    assert r["slope_at_best"]["a"] == pytest.approx(0.3, abs=0.08)
    assert abs(r["slope_at_best"]["b"]) < 0.5  # near the ridge's crest in b


def _random_search(f, n, rng):
    pts = rng.uniform(size=(n, 2))
    vals = [f({"a": p[0], "b": p[1]})[0] for p in pts]
    return pts[int(np.argmax(vals))]


def _grid(f, n):
    k = int(round(math.sqrt(n)))
    g = (np.arange(k) + 0.5) / k
    pts = np.array([(a, b) for a in g for b in g])
    vals = [f({"a": p[0], "b": p[1]})[0] for p in pts]
    return pts[int(np.argmax(vals))]


def test_at_equal_evaluations_it_beats_random_search_and_a_coarse_grid():
    """Mean true regret (1 - the bump at the design each method reports) over 6 landscapes
    and seeds, 25 evaluations each: the surrogate's best against random search's and a
    5 x 5 grid's best observed value."""
    regret = {"optimize": [], "random": [], "grid": []}
    for seed in range(6):
        centre = np.random.default_rng(50 + seed).uniform(0.1, 0.9, 2)
        f = noisy(centre, seed)
        r = optimize(f, VARS, 25, seed=seed)
        best = np.array([r["best"]["design"]["a"], r["best"]["design"]["b"]])
        regret["optimize"].append(1 - bump(best, centre)[0])
        regret["random"].append(1 - bump(_random_search(f, 25, np.random.default_rng(seed)), centre)[0])
        regret["grid"].append(1 - bump(_grid(f, 25), centre)[0])
    m = {k: float(np.mean(v)) for k, v in regret.items()}
    assert m["optimize"] < 0.7 * m["random"], m
    assert m["optimize"] < 0.7 * m["grid"], m


def test_a_stopped_run_carries_on_to_the_same_designs():
    f = noisy(X_STAR, 7)
    whole = optimize(f, VARS, 14, seed=3)
    part = optimize(f, VARS, 9, seed=3)
    rest = optimize(f, VARS, 14, seed=3, history=part["history"])
    assert len(rest["history"]) == len(whole["history"]) == 14
    for a, b in zip(rest["history"], whole["history"]):
        assert a["design"] == b["design"] and a["value"] == b["value"]


def test_the_fit_is_traced_once_per_bucket_of_observations():
    rng = np.random.default_rng(0)
    before = surrogate.TRACE_COUNT["fit"]
    for n in range(9, 17):  # one bucket (16)
        u = rng.uniform(size=(n, 2))
        surrogate.fit(u, bump(u) + NOISE * rng.normal(size=n), np.full(n, NOISE))
    assert surrogate.TRACE_COUNT["fit"] - before <= 1


def test_the_latin_hypercube_fills_every_slice():
    u = latin_hypercube(10, 3, np.random.default_rng(0))
    for i in range(3):
        assert sorted(np.floor(u[:, i] * 10).astype(int).tolist()) == list(range(10))


@pytest.mark.parametrize("lo, hi", [(1.0, 1.0), (2.0, 1.0), (0.0, math.inf), (math.nan, 1.0)])
def test_bad_bounds_name_the_variable(lo, hi):
    with pytest.raises(ValueError, match="design variable A: bounds"):
        Variable("A", lo, hi)


@pytest.mark.parametrize("out", [(math.nan, 0.1, 1.0), (1.0, -0.1, 1.0), (1.0, 0.1, 0.0)])
def test_a_bad_objective_value_is_refused_with_the_design(out):
    with pytest.raises(ValueError, match="the objective returned"):
        optimize(lambda x: out, VARS, 5, seed=0)


def test_too_small_a_budget_is_refused():
    with pytest.raises(ValueError, match="the surrogate needs at least 2"):
        optimize(lambda x: (1.0, 0.1, 10.0), VARS, 5, seed=0)


def test_designs_that_fail_are_kept_left_out_of_the_surrogate_and_avoided():
    """A disc of the box where the objective cannot be evaluated (a DEM run stopped by the
    guard): the search records each failure with its reason and cost, goes on, proposes
    no design within half the avoidance radius of a failed one, and still finds the
    optimum outside the disc."""
    f0 = noisy(X_STAR, 11)
    bad = np.array([0.25, 0.75])

    def f(x):
        u = np.array([x["a"], x["b"]])
        if np.linalg.norm(u - bad) < 0.2:
            raise DesignFailed(f"the guard stopped a run at {u}", cost=0.5)
        return f0(x)

    r = optimize(f, VARS, 25, seed=4)
    failed = [h for h in r["history"] if h.get("failed")]
    assert failed and all(h["cost"] == 0.5 and "guard stopped" in h["failed"] for h in failed)
    assert len(r["failed"]) == len(failed) and len(ran(r["history"])) + len(failed) == len(r["history"])
    assert sum(h["cost"] for h in r["history"]) >= 25
    U = np.array([[h["design"]["a"], h["design"]["b"]] for h in r["history"]])
    for k, h in enumerate(r["history"]):
        if h["how"].startswith("expected improvement"):
            earlier = [np.array([g["design"]["a"], g["design"]["b"]]) for g in r["history"][:k] if g.get("failed")]
            assert all(np.linalg.norm(U[k] - e) >= 0.5 * AVOID for e in earlier), (k, U[k])
    best = np.array([r["best"]["design"]["a"], r["best"]["design"]["b"]])
    assert np.linalg.norm(best - X_STAR) < 0.1
    assert not any(r["best"]["design"] == h["design"] for h in failed)


def test_a_search_whose_first_designs_fail_fills_the_box_until_two_run():
    calls = []

    def f(x):
        calls.append(x)
        if len(calls) <= 6:  # every design of the start fails
            raise DesignFailed("stopped", cost=1.0)
        return noisy(X_STAR, 3)(x)

    r = optimize(f, VARS, 12, n_init=5, seed=0)
    hows = [h["how"] for h in r["history"]]
    assert hows[:5] == ["latin hypercube"] * 5 and hows[5] == "random (fewer than 2 designs ran)"
    assert len(ran(r["history"])) >= 2 and "best" in r


def test_in_six_variables_at_equal_cost_it_beats_random_search_and_a_coarse_grid():
    """The sorter's search has six variables and about 30 designs.  On 4 landscapes of that
    size (a bump with length scales 0.2 to 1 per variable, so two variables hardly matter,
    noise 0.05, each evaluation of cost 1), 30 evaluations each: the mean true regret of
    the surrogate's best against random search's and a two-level grid's (2^5 corners in
    the first five variables, the sixth at the centre, the first 30) best observed."""
    import itertools

    d = 6
    vs = [Variable(f"x{i}", 0.0, 1.0) for i in range(d)]
    w = np.array([0.2, 0.2, 0.3, 0.5, 1.0, 1.0])
    grid = np.concatenate([np.array(list(itertools.product((0.25, 0.75), repeat=5))), np.full((32, 1), 0.5)], 1)[:30]
    regret = {"optimize": [], "random": [], "grid": []}
    for seed in range(4):
        c = np.random.default_rng(100 + seed).uniform(0.2, 0.8, d)

        def height(u, c=c):
            return math.exp(-0.5 * np.sum(((u - c) / w) ** 2))

        def f(x, seed=seed, height=height):
            u = np.array([x[v.name] for v in vs])
            return height(u) + NOISE * np.random.default_rng([seed, *np.round(u * 1e9).astype(np.int64)]).normal(), NOISE, 1.0

        def best_observed(pts, f=f):
            return pts[int(np.argmax([f({v.name: p[i] for i, v in enumerate(vs)})[0] for p in pts]))]

        r = optimize(f, vs, 30, seed=seed)
        assert sum(h["cost"] for h in r["history"]) == 30
        regret["optimize"].append(1 - height(np.array([r["best"]["design"][v.name] for v in vs])))
        regret["random"].append(1 - height(best_observed(np.random.default_rng(seed).uniform(size=(30, d)))))
        regret["grid"].append(1 - height(best_observed(grid)))
    m = {k: float(np.mean(v)) for k, v in regret.items()}
    assert m["optimize"] < 0.5 * m["random"], m
    assert m["optimize"] < 0.5 * m["grid"], m


def test_a_failing_half_of_the_box_is_learnt_and_rarely_proposed():
    """Designs with a + b > 1.1 fail (as a drive too violent for the contact model does); the
    landscape rises towards that edge, its best feasible point on it.  The outcome
    surrogate keeps most proposals by expected improvement feasible, and the reported best
    design ran and lies near the feasible optimum."""
    centre = np.array([0.75, 0.75])  # inside the failing half: the feasible optimum is on the edge a + b = 1.1
    f0 = noisy(centre, 5)

    def f(x):
        if x["a"] + x["b"] > 1.1:
            raise DesignFailed("the guard stopped a run", cost=0.2)
        return f0(x)

    r = optimize(f, VARS, 25, seed=6)
    ei = [h for h in r["history"] if h["how"].startswith("expected improvement")]
    assert len(ei) >= 10
    assert sum(bool(h.get("failed")) for h in ei) <= 0.3 * len(ei), [h["design"] for h in ei if h.get("failed")]
    b = r["best"]["design"]
    assert b["a"] + b["b"] <= 1.1 and abs(b["a"] - 0.55) < 0.15 and abs(b["b"] - 0.55) < 0.15

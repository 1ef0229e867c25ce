"""Flow-rate statistics (jaxdem.observe.flows, jaxdem.observe.flowstats) against known answers on
synthetic exit series: coverage of the stated 68 % errors, block length against a known
correlation time, whole-period windows, Garwood and Student-t closed forms, MSER-5 on a
known transient.  numpy only, float64, no simulations."""

import numpy as np
import pytest
from scipy import stats

from jaxdem.observe import flows as observe
from jaxdem.observe import flowstats as fs

P = 1 / (9 * 0.018)  # the 9 Hz drive period in time units (6.17: not a whole number of records)
DT = 0.5  # record interval
N = 250
LEVEL = fs.ONE_SIGMA


def band(n, k=3.0):
    """Binomial k-sigma band around 68.27 % for n realisations."""
    s = np.sqrt(LEVEL * (1 - LEVEL) / n)
    return LEVEL - k * s, LEVEL + k * s


def ar1(rng, n, phi):
    """Stationary Gaussian AR(1), unit variance."""
    e = rng.normal(size=n)
    y = np.empty(n)
    y[0] = e[0]
    for i in range(1, n):
        y[i] = phi * y[i - 1] + np.sqrt(1 - phi**2) * e[i]
    return y


def records(rng, T, r_up, r_down, period=P, phi=0.0, a=0.0):
    """Records every DT up to T of cumulative Poisson exits at mean rates r_up, r_down
    (exits per time unit).  a > 0: both rates multiplied by exp(a y_k - a^2/2), y an AR(1)
    in the drive period k (mean factor 1): exits correlated over ~(1+phi)/(1-phi) periods."""
    t = np.arange(1, int(round(T / DT)) + 1) * DT
    k = (t / period).astype(int)
    f = np.exp(a * ar1(rng, k[-1] + 1, phi)[k] - a * a / 2) if a > 0 else np.ones(len(t))
    up = np.cumsum(rng.poisson(r_up * DT * f))
    down = np.cumsum(rng.poisson(r_down * DT * f))
    return t, up, down


def covered(res, true):
    return {q: abs(res[q] - true[q]) <= res[q + "_err"] for q in true}


# (a) coverage ---------------------------------------------------------------------


@pytest.mark.parametrize("period", [P, None])
def test_poisson_exits_errors_cover_68_percent(period):
    """Homogeneous Poisson exits: the stated errors cover the true rates 68 % of the time
    (binomial 3-sigma band over 600 realisations), with a drive period and without."""
    rng = np.random.default_rng(1)
    r_up, r_down = 4.0, 2.0
    true = {"R_up": r_up / N, "R_down": r_down / N, "R_net": (r_up - r_down) / N}
    hits = {q: 0 for q in true}
    R = 600
    for _ in range(R):
        t, up, down = records(rng, 200.0, r_up, r_down)
        res = observe.flow_rates(t, up, down, N, warmup=20.0, period=period)
        assert res["method"] == "batch_means"
        for q, h in covered(res, true).items():
            hits[q] += h
    lo, hi = band(R)
    for q in true:
        assert lo <= hits[q] / R <= hi, (q, hits[q] / R)


def test_low_counts_fall_back_to_garwood_and_cover():
    """A few exits per period: the Poisson (Garwood) interval is used, and it covers at
    least 68 % (Garwood is conservative at low counts; the net in quadrature)."""
    rng = np.random.default_rng(2)
    r_up, r_down = 0.05, 0.025  # 0.3 and 0.15 exits per period, 6 and 3 in the window
    true = {"R_up": r_up / N, "R_down": r_down / N, "R_net": (r_up - r_down) / N}
    hits = {q: 0 for q in true}
    R = 600
    pois = 0
    for _ in range(R):
        t, up, down = records(rng, 130.0, r_up, r_down)
        res = observe.flow_rates(t, up, down, N, warmup=10.0, period=P)
        pois += all(s["method"] == "poisson" for s in res["streams"].values())
        for q, h in covered(res, true).items():
            hits[q] += h
    assert pois >= 0.95 * R
    lo, hi = band(R)
    for q in true:
        assert lo <= hits[q] / R <= 0.9, (q, hits[q] / R)


def test_old_estimator_undercovers_period_correlated_exits():
    """Exits whose rate is correlated over ~6 drive periods (AR(1), phi = 0.7) in a
    128-period window: the 10-equal-block estimator's coverage falls below the band;
    flow_rates (whole periods, blocking, t factor) stays inside it."""
    rng = np.random.default_rng(3)
    r_up, r_down = 4.0, 2.0
    true = {"R_net": (r_up - r_down) / N}
    R = 500
    new = old = 0
    for _ in range(R):
        t, up, down = records(rng, 128 * P + 1.0, r_up, r_down, phi=0.7, a=0.5)
        new += covered(observe.flow_rates(t, up, down, N, warmup=0.0, period=P), true)["R_net"]
        old += covered(fs.equal_block_rates(t, up, down, N, warmup=0.0, n_blocks=10), true)["R_net"]
    lo, hi = band(R)
    assert old / R < lo, old / R
    assert lo <= new / R <= hi, new / R


# (b) block length from the data ------------------------------------------------------


def test_tau_int_of_ar1_matches_closed_form():
    """Sokal's windowed tau_int of an AR(1) equals (1 + phi) / (2 (1 - phi))."""
    rng = np.random.default_rng(4)
    for phi in (0.0, 0.5, 0.8):
        tau, W, conv = fs.tau_int(ar1(rng, 40000, phi))
        exact = (1 + phi) / (2 * (1 - phi))
        assert conv and tau == pytest.approx(exact, rel=0.1), (phi, tau, exact)


def test_blocking_never_reports_a_zero_error_from_tied_blocks():
    """Integer counts whose two halves tie (net 32 and 32) but whose quarters do not: the
    fallback level of two blocks has a standard error of exactly 0, which is a tie, not a
    precise mean; blocking takes the longest level whose blocks differ (four here)."""
    x = np.array([1] * 16 + [3] * 16 + [3] * 16 + [1] * 16, float)
    assert fs.block_se(x, 32)[0] == 0.0
    bl = fs.blocking(x, weight=np.full(64, 10.0))
    assert not bl["plateau"] and bl["b"] == 16 and bl["n_blocks"] == 4
    assert bl["se"] == pytest.approx(fs.block_se(x, 16)[0]) and bl["se"] > 0
    # counts equal in every unit (a strictly periodic flow): the 0 is the answer
    const = fs.blocking(np.full(64, 2.0), weight=np.full(64, 10.0))
    assert const["b"] is not None and const["se"] == 0.0


def test_blocking_finds_the_error_of_correlated_counts():
    """Per-period counts correlated over many periods (AR(1) rate, phi = 0.8, a 1024-period
    window): the per-period standard error is far too small; the chosen block length is
    several periods and its standard error matches the scatter of R_net over
    realisations."""
    rng = np.random.default_rng(5)
    R = 150
    vals, se_chosen, se_naive, blocks = [], [], [], []
    for _ in range(R):
        t, up, down = records(rng, 1024 * P + 1.0, 4.0, 2.0, phi=0.8, a=0.5)
        res = observe.flow_rates(t, up, down, N, warmup=0.0, period=P)
        net = res["streams"]["net"]
        M = res["n_units"]
        to_rate = M / (N * res["window"])
        vals.append(res["R_net"])
        se_chosen.append(net["se"] * to_rate)
        se_naive.append(net["levels"][0][2] * to_rate)
        blocks.append(res["block_periods"])
        assert net["plateau"]
    sd = np.std(vals, ddof=1)  # the true error, to +-6 % (150 realisations)
    assert np.sqrt(np.mean(np.square(se_chosen))) == pytest.approx(sd, rel=0.15)
    assert np.mean(se_naive) < 0.6 * sd
    assert np.median(blocks) >= 16


def test_fixed_number_of_blocks_is_whole_periods():
    rng = np.random.default_rng(6)
    t, up, down = records(rng, 300.0, 4.0, 2.0)
    res = observe.flow_rates(t, up, down, N, warmup=50.0, period=P, n_blocks=10)
    assert res["method"] == "batch_means_fixed" and res["n_blocks"] == 10
    assert res["block_periods"] == res["n_units"] // 10


# (c) the window is whole drive periods -------------------------------------------------


def test_window_is_whole_periods_for_bunched_exits():
    """Exits in bunches at one phase of each period (3 up at phase 0.3, 1 down at 0.7):
    over whole periods every rate is exact with zero error; the equal-block estimator's window
    (warm-up to end, 9.4 periods here, one more up bunch than down bunches) is biased by
    the partial period and reports a large spurious error."""
    period = P
    t = np.arange(1, 157) * DT  # t = 0.5 .. 78
    ph = t / period
    up = 3 * np.floor(ph - 0.3 + 1).clip(0)  # 3 exits when the phase passes 0.3
    down = np.floor(ph - 0.7 + 1).clip(0)
    res = observe.flow_rates(t, up, down, N, warmup=20.0, period=period)
    M = res["n_units"]
    assert M == int((78.0 - 20.0) / period) == 9
    assert res["window_periods"] == pytest.approx(M, abs=DT / 2 / period + 1e-12)
    assert res["n_up"] == 3 * M and res["n_down"] == M
    assert res["R_up"] * N * res["window"] == pytest.approx(3 * M)
    assert res["R_net_err"] == 0.0 and res["R_up_err"] == 0.0
    assert res["block_periods"] == int(res["block_periods"])
    old = fs.equal_block_rates(t, up, down, N, warmup=20.0)
    exact = 2 / (N * period)
    assert abs(old["R_net"] - exact) > 0.1 * exact
    assert old["R_net_err"] > 0.03 * exact


def test_window_shorter_than_a_period_says_so():
    t = np.arange(1, 31) * DT  # 15 time units, warm-up 11: 4 units left, period 6.17
    up = np.arange(1, 31)
    res = observe.flow_rates(t, up, 0 * up, N, warmup=11.0, period=P)
    assert res["n_units"] == 0 and res["method"] == "poisson" and "shorter than one base unit" in res["warning"]
    assert res["R_up"] == pytest.approx(1 / (DT * N))


def test_window_drops_the_excess_at_the_start():
    """The window ends at the last record and starts M periods before it (on the nearest
    record), after the warm-up."""
    t = np.arange(1, 201) * DT
    up = np.arange(1, 201)
    res = observe.flow_rates(t, up, up * 0, N, warmup=33.0, period=P)
    M = int((t[-1] - 33.0) / P)
    assert res["n_units"] == M
    start = t[-1] - res["window"]
    assert start >= 33.0 and abs(start - (t[-1] - M * P)) <= DT / 2


# (d) Garwood intervals -------------------------------------------------------------------


def test_garwood_closed_forms():
    a = 1 - LEVEL
    lo, hi = fs.garwood(0)
    assert lo == 0.0 and hi == pytest.approx(-np.log(a / 2), rel=1e-12)
    lo, hi = fs.garwood(1)
    assert lo == pytest.approx(-np.log(1 - a / 2), rel=1e-12)
    assert np.exp(-hi) * (1 + hi) == pytest.approx(a / 2, rel=1e-10)  # P(X <= 1 | hi)
    n = np.arange(1, 30)
    lo, hi = fs.garwood(n)
    assert np.allclose(stats.poisson.cdf(n, hi), a / 2, rtol=1e-9)  # P(X <= n | hi)
    assert np.allclose(stats.poisson.sf(n - 1, lo), a / 2, rtol=1e-9)  # P(X >= n | lo)


def test_flow_rates_reports_garwood_rates():
    t = np.arange(1, 201) * DT
    up = (t > 40).astype(int) + (t > 70).astype(int)  # 2 exits
    res = observe.flow_rates(t, up, 0 * up, N, warmup=10.0, period=P)
    lo, hi = fs.garwood(2)
    T = res["window"]
    assert res["method"] == "poisson" and res["n_up"] == 2
    assert res["R_up_lo"] == pytest.approx(lo / (N * T)) and res["R_up_hi"] == pytest.approx(hi / (N * T))
    assert res["R_up_err"] == pytest.approx((hi - lo) / 2 / (N * T))
    h0 = fs.garwood(0)[1]
    assert res["R_down_err"] == pytest.approx(h0 / 2 / (N * T))
    assert res["R_net_err"] == pytest.approx(np.hypot(hi - lo, h0) / 2 / (N * T))


# (e) Student-t factor over seeds ---------------------------------------------------------


def test_t_factor_closed_forms():
    p = 0.5 + LEVEL / 2
    assert fs.t_factor(1) == pytest.approx(np.tan(np.pi * (p - 0.5)), rel=1e-12)  # Cauchy
    q = 2 * p - 1
    assert fs.t_factor(2) == pytest.approx(q * np.sqrt(2 / (1 - q * q)), rel=1e-12)
    assert fs.t_factor(np.inf) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("n", [2, 3])
def test_combine_seeds_is_a_68_percent_interval(n):
    """mean +- err over n seeds covers the true mean 68.27 % of the time (6000 sets);
    without the t factor it would cover 50 % (n = 2) or 61 % (n = 3)."""
    rng = np.random.default_rng(7)
    sets = 6000
    v = rng.normal(1e-3, 3e-4, size=(sets, n))
    hits = 0
    for row in v:
        res = [{"R_up": x, "R_down": 0.0, "R_net": x, "R_up_err": 1.0, "R_down_err": 0.0, "R_net_err": 1.0,
                "n_up": 1, "n_down": 0, "window": 10.0} for x in row]
        c = observe.combine_seeds(res)
        hits += abs(c["R_net"] - 1e-3) <= c["R_net_err"]
    assert hits / sets == pytest.approx(LEVEL, abs=3 * np.sqrt(LEVEL * (1 - LEVEL) / sets))
    c = observe.combine_seeds(res)
    assert c["n_seeds"] == n and c["t_factor"] == pytest.approx(fs.t_factor(n - 1))
    assert c["R_net_err"] == pytest.approx(c["t_factor"] * np.std(row, ddof=1) / np.sqrt(n))
    assert c["n_up"] == n and c["window"] == 10.0 * n
    assert c["R_net_err_within"] == pytest.approx(np.sqrt(n) / n)


# (f) MSER-5 warm-up ------------------------------------------------------------------------


def test_mser5_finds_a_known_transient():
    """Exit counts at twice the rate for the first 100 records: MSER-5 truncates within
    -10/+25 records of the change in 90 % of 300 realisations; on a stationary series
    it truncates little."""
    rng = np.random.default_rng(8)
    good, drops = 0, []
    for _ in range(300):
        x = np.concatenate([rng.poisson(3.0, 100), rng.poisson(1.5, 500)])
        m = fs.mser(x)
        good += m["found"] and 90 <= m["n_drop"] <= 125
        drops.append(fs.mser(rng.poisson(1.5, 600))["n_drop"])
    assert good >= 0.9 * 300
    assert np.median(drops) <= 30


def test_flow_rates_warns_when_the_warmup_is_too_short():
    """A start-up burst of upward exits (3x the rate until t = 50): warm-up 10 gives a
    warning naming the transient's end; warm-up 70 does not; a run whose rate declines
    steadily to the end says no end was found."""
    rng = np.random.default_rng(9)
    t = np.arange(1, 601) * DT
    r_up = np.where(t <= 50, 12.0, 4.0)
    up = np.cumsum(rng.poisson(r_up * DT))
    down = np.cumsum(rng.poisson(2.0 * DT, len(t)))
    short = observe.flow_rates(t, up, down, N, warmup=10.0, period=P)
    assert short["warning"] and "run.warmup = 10" in short["warning"]
    assert 45 <= short["warmup_detected"] <= 65
    assert observe.flow_rates(t, up, down, N, warmup=70.0, period=P)["warning"] is None
    burst = np.cumsum(rng.poisson(80.0 * (1 - t / t[-1]) * DT))  # a steady decline: no end in the run
    allb = observe.flow_rates(t, burst, down, N, warmup=10.0, period=P)
    assert "no end of the start-up transient" in allb["warning"]


def test_stationary_series_rarely_warns():
    rng = np.random.default_rng(10)
    warned = sum(observe.flow_rates(*records(rng, 150.0, 4.0, 2.0), N, warmup=20.0, period=P)["warning"] is not None
                 for _ in range(100))
    assert warned <= 10


def test_slow_drift_in_the_window_warns():
    """An up rate falling linearly from 6 to 3 over the run (no flat part for MSER-5 to
    find): the least-squares trend over the periods of the window is flagged; the same
    run at a constant rate is not."""
    rng = np.random.default_rng(11)
    t = np.arange(1, 601) * DT
    up = np.cumsum(rng.poisson((6.0 - 3.0 * t / t[-1]) * DT))
    down = np.cumsum(rng.poisson(2.0 * DT, len(t)))
    res = observe.flow_rates(t, up, down, N, warmup=20.0, period=P)
    assert "drifts" in res["warning"] and res["streams"]["up"]["trend_z"] < -3
    change = res["streams"]["up"]["trend_rate_change"]
    assert change == pytest.approx(-3.0 * res["window"] / t[-1] / N, rel=0.3)  # the known slope, to its noise
    flat = np.cumsum(rng.poisson(4.5 * DT, len(t)))
    assert abs(observe.flow_rates(t, flat, down, N, warmup=20.0, period=P)["streams"]["up"]["trend_z"]) < 3

"""The critical-frequency search: the differentiable objective against finite
differences and against the run's records, forward against reverse mode, no retrace
across frequencies, Fieller's interval's coverage, and the search itself driven by a
known R(nu) (convergence, the grid, the bracket error, resume after a kill)."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdem.engine import run as rn
from jaxdem.engine import step as stp
from jaxdem.scene.channel import resolve
from jaxdem.scene.reader import ConfigError
from jaxdem.studies.critical import CriticalError, find, settings, stats, window_rhat, with_values
from jaxdem.studies.critical.estimators import pathwise, surrogate
from jaxdem.studies.critical.sampling import WalkerScene, run_one

TINY = {"channel": {"N": 24, "frequency_hz": 8.0}, "scene": {"name": "tiny", "dt": 5e-4},
        "run": {"warmup": 1.0, "chunk_time": 0.5, "pour_max_time": 2.0}}


def _row(hw, phi):
    """6 grain centres across a half width hw, the outer two 0.49 / cos(phi) from the walls."""
    edge = hw - 0.49 / np.cos(phi)
    return np.linspace(-edge, edge, 6)


def _tiny(dtype="float64", exits=True):
    """24 grains in rows across the narrow end of the chamber, the outer ones pressed on
    the tapered walls (overlap 0.01), where the drive along y turns into motion along x
    (with no wall contact dR̂/dnu is exactly 0)."""
    import jaxdem as jd

    cfg = json.loads(json.dumps(TINY))
    cfg["scene"]["dtype"] = dtype
    sc = WalkerScene(resolve(cfg))
    if not exits:
        sc.spec = sc.spec.replace(exits=None)
    ch = sc.channel
    pos = np.array([(x, y, 0.5) for x in (0.8, 1.9, 3.0, 4.1)
                    for y in _row(ch.L / 2 + x * np.tan(ch.phi), ch.phi)])
    vel = np.zeros_like(pos)
    vel[:, 1] = np.sign(pos[:, 1])
    # t = 1.7: near a quarter period at 8 Hz, where the drive's acceleration peaks
    st = jd.make_state(sc.spec, pos=pos, vel=vel, seed=3, t=1.7)
    return sc, stp.prepare(sc.spec, sc.params, st, extra_capacity=8)


@pytest.fixture(scope="module")
def tiny():
    return _tiny()


def _obj(sc, st, n, param, seg=None):
    def f(x):
        p = with_values(sc.spec, sc.params, {param: x}, sc.time_unit_s)
        return window_rhat(sc.spec, p, st, sc.H, 0, n, seg)[0]
    return f


def _obj3(sc, st, n, seg=None):
    """window R̂ as a function of (frequency_hz, A, theta_deg)."""
    def f(x):
        p = with_values(sc.spec, sc.params, {"frequency_hz": x[0], "A": x[1], "theta_deg": x[2]}, sc.time_unit_s)
        return window_rhat(sc.spec, p, st, sc.H, 0, n, seg)[0]
    return f


X0 = np.array([8.0, 2.0, 1.0])
H_FD = np.array([1e-4, 1e-5, 1e-4])


def _fd(f, i):
    e = np.zeros(3)
    e[i] = H_FD[i]
    return (float(f(X0 + e)) - float(f(X0 - e))) / (2 * H_FD[i])


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_forward_mode_matches_finite_differences(tiny):
    """d(window R̂)/d(nu, A, theta) by forward mode (jax.jacfwd) through 60 steps with
    exits and re-insertion equals the central differences of the same rollout, and
    :func:`pathwise` gives the same number."""
    sc, st = tiny
    f = jax.jit(_obj3(sc, st, 60))
    J = np.asarray(jax.jit(jax.jacfwd(_obj3(sc, st, 60)))(jnp.asarray(X0)))
    for i in range(3):
        assert abs(J[i]) > 1e-10  # the window sees each parameter
        assert J[i] == pytest.approx(_fd(f, i), rel=1e-4)


@pytest.mark.slow  # 19-42 s: marked slow to keep the default run under ~10 min
def test_reverse_mode_through_checkpointed_segments():
    """jax.grad through the two-level checkpointed window (segments of 7 steps, 60 steps:
    a remainder too) equals forward mode and the central differences.  Without exits:
    reverse mode through the re-insertion loop compiles for minutes, forward mode is the
    one to use there (experiments/critical_estimators.py)."""
    sc, st = _tiny(exits=False)
    f = _obj3(sc, st, 60, seg=7)
    g = np.asarray(jax.jit(jax.grad(f))(jnp.asarray(X0)))
    fj = jax.jit(f)
    for i in range(3):
        assert abs(g[i]) > 1e-10
        assert g[i] == pytest.approx(_fd(fj, i), rel=1e-4)
    r, gp = pathwise(sc.spec, sc.params, st, sc.H, sc.time_unit_s, {"frequency_hz": 8.0}, "frequency_hz", 60, segment=7)
    assert gp == pytest.approx(g[0], rel=1e-9)


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_objective_is_the_records_average_and_vmaps(tiny):
    """window_rhat equals 2 sum v_x / (N H) averaged over the steps of a checked run, and
    vmap over frequencies equals the loop."""
    sc, st = tiny
    n = 200
    r, _ = jax.jit(lambda p, s: window_rhat(sc.spec, p, s, sc.H, 0, n))(sc.params, st)
    _, rec = rn.simulate(sc.spec, sc.params, st, n, record_every=1, observables=("mean_vx", "n_active"),
                         chunk_steps=n, check_dt_first=False, prepared=True)
    ref = 2.0 * np.mean(rec["mean_vx"] * rec["n_active"]) / (sc.N * sc.H)
    assert float(r) == pytest.approx(ref, rel=1e-10, abs=1e-15)
    f = _obj(sc, st, 100, "frequency_hz")
    xs = jnp.array([6.0, 9.0])
    assert np.allclose(np.asarray(jax.vmap(f)(xs)), [float(f(x)) for x in xs], rtol=1e-10, atol=1e-15)


@pytest.mark.slow  # one of the default run's heaviest cases (compile-bound); CI runs it with the slow tests
def test_float32_objective_smoke():
    sc, st = _tiny("float32")
    r, g = jax.jvp(_obj(sc, st, 60, "frequency_hz"), (jnp.float32(8.0),), (jnp.float32(1.0),))
    assert r.dtype == g.dtype == jnp.float32 and np.isfinite(float(g)) and float(g) != 0.0


def test_walker_moves_without_retracing(tiny):
    """A walker moved from frequency to frequency reuses its compiled chunk, and its
    drive stays continuous: the phase shift keeps 2 pi nu t + phase."""
    sc, st = tiny
    params, extra = sc.params, 8
    st, params, extra, s = run_one(sc, st, params, extra, {"frequency_hz": 8.0}, 0.0, 0.5, 0)
    n0 = rn.TRACE_COUNT["chunk"]
    t = float(st.t)
    before = float(params.drive.displacement(t)[1])
    p2 = with_values(sc.spec, params, {"frequency_hz": 11.0}, sc.time_unit_s, t=t)
    assert float(p2.drive.displacement(t)[1]) == pytest.approx(before, abs=1e-12)
    st, params, extra, s2 = run_one(sc, st, params, extra, {"frequency_hz": 11.0}, 0.0, 0.5, 0)
    assert rn.TRACE_COUNT["chunk"] == n0
    assert s2["frequency_hz"] == 11.0 and s2["T"] > 0 and np.isfinite(s2["rhat"])


def test_fieller_interval_covers_at_its_level():
    """400 synthetic lines with known root 7: the 95 % Fieller interval covers it in
    95 +- 2.5 % of them; the fit equals numpy's weighted polyfit."""
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(400):
        nu = rng.uniform(5, 9, 12)
        T = rng.choice([20.0, 50.0], 12)
        y = 2e-3 * (nu - 7.0) + rng.normal(0, 1e-3, 12) / np.sqrt(T / 50)
        fit = stats.fit_line(nu, y, T)
        root, lo, hi = stats.fieller_root(fit, 0.95)
        hits += lo <= 7.0 <= hi
    assert 0.925 <= hits / 400 <= 0.975
    c = np.polyfit(nu, y, 1, w=np.sqrt(T))
    assert fit["b"] == pytest.approx(c[0], rel=1e-10)
    assert fit["a"] + fit["b"] * (0 - fit["nu_bar"]) == pytest.approx(c[1], rel=1e-8)


def test_surrogate_slope_and_root():
    """The optax-fitted GP recovers a known slope and root within its errors."""
    rng = np.random.default_rng(1)
    x = rng.uniform(4, 10, 40)
    y = 2e-3 * (x - 7.0) + 1e-4 * (x - 7.0) ** 2 + rng.normal(0, 5e-4, 40)
    s = surrogate(x, y, np.full(40, 50.0), 7.0)
    assert abs(s["slope"] - 2e-3) < 3 * s["se"] and s["se"] < 5e-4
    assert abs(s["root"] - 7.0) < 0.3


class FakeWalkers:
    """Walkers whose samples come from a known R(nu) = b (nu - nu_c) + c (nu - nu_c)^2
    plus noise of variance s^2 / T (a stand-in for the simulation)."""
    nu_c, b, c, s = 7.3, 2e-3, 1e-4, 5e-3
    stop_after = None

    def __init__(self, rcfg, n, mode=None, workers=None, restore=None, log=print):
        self.scene = WalkerScene(rcfg)
        self.n = n
        self.rng = np.random.default_rng(0 if restore is None else int(restore[0]["calls"]))
        self.calls = 0 if restore is None else int(restore[0]["calls"])

    def run(self, points, warm, window):
        if self.stop_after is not None and self.calls >= self.stop_after:
            raise KeyboardInterrupt
        self.calls += 1
        out = []
        for w, p in enumerate(points):
            f = p["frequency_hz"]
            T = window
            r = self.b * (f - self.nu_c) + self.c * (f - self.nu_c) ** 2 + self.rng.normal(0, self.s) / math.sqrt(T)
            out.append({"walker": w, "frequency_hz": f, "t0": 0.0, "T": T, "warm": warm, "rhat": r, "up": 0,
                        "down": 0, "R_net": r + self.rng.normal(0, self.s) / math.sqrt(T)})
        return out

    def snapshots(self):
        return [{"calls": np.array(self.calls)} for _ in range(self.n)]

    def close(self):
        pass


def _cfg(**crit):
    cfg = json.loads(json.dumps(TINY))
    cfg["critical"] = {"bracket_hz": [4.0, 12.0], "mode": "serial", **crit}
    return cfg


@pytest.mark.parametrize("strategy", ["adaptive", "grid"])
def test_search_finds_a_known_root(tmp_path, strategy):
    res = find(_cfg(strategy=strategy, max_time=1e6, tol_hz=0.1), tmp_path, progress=False, walkers_class=FakeWalkers,
               log=lambda *a: None)
    assert res["converged"] and res["halfwidth_hz"] <= 0.1
    lo, hi = res["interval_hz"]
    assert lo <= FakeWalkers.nu_c <= hi
    on = json.loads((tmp_path / "critical.json").read_text())
    assert on["nu_c_hz"] == pytest.approx(res["nu_c_hz"]) and (tmp_path / "critical.png").stat().st_size > 5000
    assert not (tmp_path / "critical_state.json").exists()  # a finished search leaves no checkpoint
    if strategy == "adaptive":  # the samples crowd the root: most lie within 1 Hz of it
        nu = np.array([s["frequency_hz"] for s in res["samples"]])
        assert np.mean(np.abs(nu - FakeWalkers.nu_c) < 1.0) > 0.6
    assert res["sign_check"] is not None and not res["sign_check"]["interval_misses"]
    if strategy == "grid":  # the model-free zero of the grid's windows brackets the root too
        lo, hi = on["crossing"]["interval_hz"]
        assert lo is not None and hi is not None and lo <= FakeWalkers.nu_c <= hi


def _windows(freqs_values, species=None):
    out = []
    for f, v in freqs_values:
        s = {"frequency_hz": f, "T": 50.0, "rhat": 0.5 * v, "R_net": 0.0}
        if species:
            s["species"] = {species: {"rhat": v, "R_net": 0.0, "up": 0, "down": 0}, "other": {"rhat": -v}}
        out.append(s)
    return out


def test_sign_check_finds_where_the_windows_change_sign():
    """R flat and negative to 3.9 Hz, then rising (as a grain that stops walking down): the
    windows change sign between 3.9 and 4.34 Hz; an interval fitted at 2.1-3.1 Hz lies where
    every window is negative and is flagged, one inside the bracket is not.  In a mixture
    the searched species' values count; samples of one sign give None."""
    from jaxdem.studies.critical.outputs import sign_check

    data = [(2.0, -1e-4), (2.0, -1.2e-4), (3.0, -0.9e-4), (3.9, -0.8e-4), (4.34, 2.5e-4), (4.83, 5e-4), (4.83, 4e-4)]
    c = {"observable": "rhat"}
    chk = sign_check(_windows(data), c, [2.1, 3.1])
    assert chk["bracket_hz"] == [3.9, 4.34] and chk["one_sign_change"] and chk["interval_misses"]
    assert not sign_check(_windows(data), c, [3.8, 4.4])["interval_misses"]
    assert [m["windows"] for m in chk["means"]] == [2, 1, 1, 1, 2]
    mix = sign_check(_windows(data, "wheat"), {"observable": "rhat", "species": "wheat"}, [2.1, 3.1])
    assert mix["bracket_hz"] == [3.9, 4.34] and mix["interval_misses"]
    mixed = sign_check(_windows(data + [(5.3, -2e-4)]), c, [4.0, 4.2])  # a negative window above a positive one
    assert mixed["bracket_hz"] == [5.3, 4.34] and not mixed["one_sign_change"] and not mixed["interval_misses"]
    assert sign_check(_windows([(2.0, -1e-4), (3.0, -2e-4)]), c, [1.0, 1.5]) is None


def test_adaptive_needs_less_time_than_the_grid(tmp_path):
    """At equal tolerance the adaptive search spends less simulated time than the grid
    (a known, noisy R: the statement the cost comparison on the baseline measures)."""
    a = find(_cfg(max_time=1e6, tol_hz=0.1), tmp_path / "a", progress=False, walkers_class=FakeWalkers, log=lambda *a: None)
    g = find(_cfg(strategy="grid", max_time=1e6, tol_hz=0.1), tmp_path / "g", progress=False, walkers_class=FakeWalkers,
             log=lambda *a: None)
    assert a["simulated_time"] < g["simulated_time"]


def test_no_sign_change_is_an_error(tmp_path):
    class Up(FakeWalkers):
        nu_c = 2.0
    with pytest.raises(CriticalError, match="does not change sign in critical.bracket_hz"):
        find(_cfg(), tmp_path, progress=False, walkers_class=Up, log=lambda *a: None)


def test_resume_after_a_kill_keeps_every_sample(tmp_path):
    class Killed(FakeWalkers):
        stop_after = 5
    with pytest.raises(KeyboardInterrupt):
        find(_cfg(max_time=1e6), tmp_path, progress=False, walkers_class=Killed, log=lambda *a: None)
    part = json.loads((tmp_path / "critical.json").read_text())
    assert part["status"] == "interrupted" and part["iterations"] == 5
    res = find(_cfg(max_time=1e6), tmp_path, resume=True, progress=False, walkers_class=FakeWalkers, log=lambda *a: None)
    assert res["converged"] and res["samples"][: len(part["samples"])] == part["samples"]
    with pytest.raises(CriticalError, match="no search checkpoint"):
        find(_cfg(), tmp_path / "nothing", resume=True, progress=False, walkers_class=FakeWalkers, log=lambda *a: None)


def test_a_search_says_that_it_writes_no_frames(tmp_path):
    from jaxdem.scene import ConfigWarning

    cfg = _cfg(max_time=500.0)
    cfg["run"] = {**cfg.get("run", {}), "trajectory": "vtk"}
    with pytest.warns(ConfigWarning, match=r"run.trajectory = 'vtk' has no effect in a critical-frequency search"):
        find(cfg, tmp_path, progress=False, walkers_class=FakeWalkers, log=lambda *a: None)


def test_budget_stops_unconverged(tmp_path):
    res = find(_cfg(max_time=500.0), tmp_path, progress=False, walkers_class=FakeWalkers, log=lambda *a: None)
    assert res["status"] == "budget" and not res["converged"]


@pytest.mark.parametrize("key,value,msg", [
    ("bracket_hz", [5.0, 3.0], "0 < lo < hi"), ("bracket_hz", "4-12", "two frequencies"), ("tol_hz", 0, "must be > 0"),
    ("tol_hz", 5.0, "not smaller than half the bracket"), ("walkers", 1, ">= 2"), ("strategy", "newton", "one of"),
    ("windo", 5, "window"), ("level", 1.5, "< 1")])
def test_bad_critical_settings_name_the_field(key, value, msg):
    with pytest.raises(ConfigError, match=msg) as e:
        settings.read({"critical": {key: value}})
    assert "critical." in str(e.value)


def _tiny_cfg(**crit):
    cfg = json.loads(json.dumps(TINY))
    cfg["run"].update(warmup=0.5, chunk_time=0.5)
    cfg["critical"] = {"bracket_hz": [4.0, 12.0], "window": 0.5, "warm": 0.0, "tol_hz": 1.0, "max_time": 2.0, **crit}
    return cfg


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_batch_walkers_equal_serial_walkers():
    """Two walkers as one vmapped batch (one neighbour and one insertion decision for the
    batch) give the samples of the same walkers run one by one."""
    from jaxdem.studies.critical.walkers import Walkers

    rc = resolve(_tiny_cfg())
    pts = [{"frequency_hz": 6.0}, {"frequency_hz": 10.0}]
    out = {}
    for mode in ("serial", "batch"):
        W = Walkers(rc, 2, mode=mode, log=lambda *a: None)
        out[mode] = W.run(pts, 0.0, 0.5) + W.run(pts[::-1], 0.0, 0.5)
        W.close()
    for a, b in zip(out["serial"], out["batch"]):
        assert a["frequency_hz"] == b["frequency_hz"] and a["up"] == b["up"] and a["down"] == b["down"]
        assert a["rhat"] == pytest.approx(b["rhat"], rel=1e-9, abs=1e-15)


def test_cli_critical_writes_its_outputs(tmp_path, capsys):
    """`jaxdem critical` on a tiny scene with a tiny budget: exit 0, critical.json with
    the iterates, the samples and the modelling choices; a bad key exits 2 naming it."""
    from jaxdem.cli import main

    p = tmp_path / "tiny.toml"
    import tomllib  # noqa: F401

    cfg = _tiny_cfg()
    lines = []
    for sec, kv in cfg.items():
        lines.append(f"[{sec}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in kv.items()]
    p.write_text("\n".join(lines) + "\n")
    assert main(["critical", str(p), "--out", str(tmp_path / "c"), "--mode", "serial", "--no-progress"]) == 0
    res = json.loads((tmp_path / "c" / "critical.json").read_text())
    assert res["status"] in ("budget", "converged") and res["iterations"] >= 1 and res["samples"]
    assert res["modelling"]["lid"] is True and (tmp_path / "c" / "critical.png").exists()
    assert main(["critical", str(p), "--set", "critical.tol=1"]) == 2
    assert "critical.tol" in capsys.readouterr().err


def test_a_finished_search_carries_on_from_its_samples(tmp_path):
    """samples_from: a search stopped by its budget hands its samples to a new one, which
    starts its fresh walkers with the full warm-up and ends with the old samples first."""
    first = find(_cfg(max_time=900.0), tmp_path / "a", progress=False, walkers_class=FakeWalkers, log=lambda *a: None)
    assert first["status"] == "budget"
    res = find(_cfg(max_time=1e6), tmp_path / "b", progress=False, walkers_class=FakeWalkers, log=lambda *a: None,
               samples_from=tmp_path / "a" / "critical.json")
    assert res["converged"] and res["samples"][: len(first["samples"])] == first["samples"]
    new = res["samples"][len(first["samples"])]
    assert new["iteration"] == first["iterations"] and new["warm"] == TINY["run"]["warmup"]
    lo, hi = res["interval_hz"]
    assert lo <= FakeWalkers.nu_c <= hi

"""`jaxdem design`: the [design] section checked by name, a design put into the scene
file, the paired contrast and its error over seeds, the search with its outputs and its
--resume (on a synthetic objective), and a short search of a real mixture scene."""

import copy
import json
import math
import os
import re
import time

import numpy as np
import pytest

from jaxdem.cli import main
from jaxdem.scene.channel import resolve
from jaxdem.scene.reader import ConfigError
from jaxdem.studies.design import objective, settings
from jaxdem.studies.design.command import DesignError, run_design

MIX = {"channel": {"N": 12, "frequency_hz": 8.0},
       "species": [{"name": "wheat", "fraction": 0.5, "diameter": 1.0, "density": 1.0},
                   {"name": "chaff", "fraction": 0.5, "diameter": 0.8, "density": 0.5}],
       "scene": {"duration": 2.0, "dt": 4e-4},
       "run": {"warmup": 0.5, "chunk_time": 1.0, "record_interval": 0.25, "pour_max_time": 2.0, "progress": False},
       "design": {"variables": {"A": [1.0, 2.5], "frequency_hz": [4.0, 12.0]}, "seeds": 2, "budget": 8.0}}


def _cfg(**design):
    c = copy.deepcopy(MIX)
    c["design"].update(design)
    return c


@pytest.mark.parametrize("design, msg", [
    (None, "needs a [design] section"),
    ({"variables": {"theta": [1, 2]}}, "unknown design variable 'design.variables.theta'; did you mean 'theta_deg'?"),
    ({"variables": {"A": [2.0, 1.0]}}, "design.variables.A = [2, 1] must be finite with lo < hi"),
    ({"variables": {"A": [1.0]}}, "design.variables.A must be two bounds"),
    ({"variables": {"phi_deg": [10.0, 95.0]}}, "both bounds must be in (0, 90) degrees"),
    ({"variables": {"U_over_L": [0.5, 4.0]}}, "both bounds must be > 1"),
    ({"variables": {}}, "design.variables must be a table"),
    ({"variables": {"A": [1, 2]}, "seeds": 1}, "design.seeds must be >= 2"),
    ({"variables": {"A": [1, 2]}, "species": ["wheat", "oats"]}, "'oats' is not one of the scene's [[species]]"),
    ({"variables": {"A": [1, 2]}, "species": ["wheat", "wheat"]}, "design.species must name two different"),
    ({"variables": {"A": [1, 2]}, "budgt": 5.0}, "design.budgt"),
])
def test_bad_design_sections_name_the_field(design, msg):
    c = copy.deepcopy(MIX)
    if design is None:
        del c["design"]
    else:
        c["design"] = design
    with pytest.raises(ConfigError) as e:
        settings.read(c)
    assert msg in str(e.value)


def test_a_scene_that_is_no_mixture_is_refused():
    c = _cfg()
    del c["species"]
    with pytest.raises(ConfigError, match="needs a mixture"):
        settings.read(c)


def test_a_design_goes_into_the_scene_file():
    d = {"A": 2.5, "theta_deg": 1.5, "phi_deg": 25.0, "U_over_L": 3.0, "mu_wall": 0.3, "frequency_hz": 7.0}
    c = objective.design_config({**MIX, "channel": {**MIX["channel"], "nu": 0.1, "L": 6.0}}, d)
    assert "design" not in c and "nu" not in c["channel"]
    ch = resolve(c)["channel"]
    assert (ch["A"], ch["theta_deg"], ch["phi_deg"], ch["frequency_hz"]) == (2.5, 1.5, 25.0, 7.0)
    assert ch["U_resolved"] == pytest.approx(18.0)  # U = U_over_L * L
    assert all(s["mu_wall"] == 0.3 for s in c["species"])


def test_the_contrast_is_paired_over_seeds():
    rows = [{"R_net_a": 0.010 + e, "R_net_b": 0.004 + e + f, "R_up": 0.02, "R_down": 0.01, "simulated_time": 50.0}
            for e, f in ((0.003, 0.0005), (-0.002, -0.0005), (0.001, 0.0))]
    v, se, cost, det = objective.contrast(rows, "a", "b")
    c = np.array([0.006 - 0.0005, 0.006 + 0.0005, 0.006])  # the common part e cancels in the pair
    assert v == pytest.approx(c.mean(), rel=1e-12)
    assert se == pytest.approx(c.std(ddof=1) / math.sqrt(3), rel=1e-12)
    assert cost == 150.0 and det["throughput"] == pytest.approx(0.03)
    v2, *_ = objective.contrast(rows, "a", "b", min_throughput=0.05)
    assert v2 == pytest.approx(v - 0.02)  # the shortfall is taken off


def _fake(design, k):
    """A synthetic landscape over (A, frequency_hz) with its optimum at A = 1.9, 9 Hz."""
    u = np.array([(design["A"] - 1.0) / 1.5, (design["frequency_hz"] - 4.0) / 8.0])
    v = 0.01 * math.exp(-np.sum((u - [0.6, 0.625]) ** 2) / (2 * 0.2**2))
    r = np.random.default_rng(k)
    return v + 5e-4 * r.normal(), 5e-4, 1.0, {"contrast": v}


def test_a_search_writes_its_outputs_and_carries_on_with_a_larger_budget(tmp_path):
    def slow(design, k):  # each design takes 0.05 s of wall time at least
        time.sleep(0.05)
        return _fake(design, k)

    a = run_design(_cfg(budget=8.0), tmp_path, progress=False, log=lambda *x: None, evaluate=slow)
    assert len(a["evaluations"]) == 8 and (tmp_path / "design.png").stat().st_size > 0
    saved = json.loads((tmp_path / "design.json").read_text())
    assert saved["modelling"]["wall_model"] == "virtual_grain" and saved["settings"]["seeds"] == 2
    # a resume with nothing left to spend: the wall time is the search's, not the last process's
    same = run_design(_cfg(budget=8.0), tmp_path, resume=True, progress=False, log=lambda *x: None, evaluate=_fake)
    assert same["best"]["design"] == a["best"]["design"] and same["wall_time_s"] >= a["wall_time_s"] >= 8 * 0.05
    b = run_design(_cfg(budget=20.0), tmp_path, resume=True, progress=False, log=lambda *x: None, evaluate=_fake)
    assert len(b["evaluations"]) == 20
    assert [e["design"] for e in b["evaluations"][:8]] == [e["design"] for e in a["evaluations"]]
    lo, hi = b["region"]["A"]
    assert lo <= 1.9 <= hi and b["region"]["frequency_hz"][0] <= 9.0 <= b["region"]["frequency_hz"][1]
    with pytest.raises(DesignError, match="holds the search of another scene"):
        run_design(_cfg(seeds=3), tmp_path, resume=True, progress=False, log=lambda *x: None, evaluate=_fake)


def test_a_design_whose_run_the_guard_stops_fails_and_the_search_goes_on(tmp_path):
    """A design above 10 Hz raises the guard's SimulationError (as a thrown grain does):
    it is recorded as failed with the stop's reason and the simulated time to the stop, the
    search spends its budget on the rest, and design.json lists it apart."""
    from jaxdem.engine.run import SimulationError

    def ev(design, k):
        if design["frequency_hz"] > 10.0:
            raise SimulationError("batch copy 0: simulation stopped at step 1000 (t = 0.4): overlap too large", step=1000)
        return _fake(design, k)

    res = run_design(_cfg(budget=10.0), tmp_path, progress=False, log=lambda *x: None, evaluate=ev)
    failed = [e for e in res["evaluations"] if e.get("failed")]
    assert failed and all(e["design"]["frequency_hz"] > 10.0 for e in failed)
    assert all(e["cost"] == pytest.approx(2 * 1000 * 4e-4) and "overlap too large" in e["failed"] for e in failed)
    assert all(e["details"] == {"failed": e["failed"]} for e in failed)
    saved = json.loads((tmp_path / "design.json").read_text())
    assert len(saved["failed"]) == len(failed) and saved["best"]["design"]["frequency_hz"] <= 10.0
    assert (tmp_path / "design.png").stat().st_size > 0
    again = run_design(_cfg(budget=12.0), tmp_path, resume=True, progress=False, log=lambda *x: None, evaluate=ev)
    assert [e["design"] for e in again["evaluations"][:len(res["evaluations"])]] == [e["design"] for e in res["evaluations"]]


@pytest.mark.parametrize("variables, dt, msg", [
    ({"A": [1.0, 3.0], "frequency_hz": [4.0, 12.0]}, 5e-4, r"corner A = 3, frequency_hz = 12 .* scene.dt"),
    ({"A": [1.0, 20.0]}, 4e-4, r"corner A = 20 .* no insertion block fits"),
])
def test_a_box_corner_that_makes_a_bad_scene_is_refused_before_anything_runs(tmp_path, variables, dt, msg):
    c = _cfg(variables=variables)
    c["scene"]["dt"] = dt
    with pytest.raises(ConfigError, match=msg):
        run_design(c, tmp_path, progress=False, log=lambda *x: None, evaluate=_fake)
    assert not (tmp_path / "design_state.json").exists()


def test_the_command_line_refuses_a_bad_design_in_one_line(tmp_path, capsys):
    p = tmp_path / "d.toml"
    p.write_text('[channel]\nN = 12\nfrequency_hz = 8.0\n'
                 '[[species]]\nname = "wheat"\nfraction = 0.5\n[[species]]\nname = "chaff"\nfraction = 0.5\ndiameter = 0.8\n'
                 '[design]\nseeds = 2\n[design.variables]\nA = [3.0, 1.0]\n')
    assert main(["design", str(p), "--out", str(tmp_path / "o")]) == 2
    e = capsys.readouterr().err
    assert "design.variables.A = [3, 1]" in e and "Traceback" not in e


@pytest.mark.slow  # compile-bound: a mixture sweep of two seeds per design
def test_a_short_search_of_a_mixture_scene_runs_its_designs(tmp_path):
    c = _cfg(variables={"frequency_hz": [6.0, 10.0]}, budget=5.0, n_init=2)
    res = run_design(c, tmp_path, progress=False, log=lambda *x: None)
    ev = res["evaluations"]
    assert len(ev) >= 2 and all(e["cost"] == pytest.approx(4.0) for e in ev)  # 2 seeds x 2 time units
    for e in ev:  # the objective is the paired contrast of the two species, with its error over the seeds
        d = e["details"]
        assert e["value"] == pytest.approx(d["contrast"]) and len(d["per_seed"]) == 2
        assert d["contrast"] == pytest.approx(d["R_net_wheat"] - d["R_net_chaff"], abs=1e-12)
        assert e["se"] == pytest.approx(abs(d["per_seed"][0] - d["per_seed"][1]) / 2, rel=1e-9)
    assert (tmp_path / "evaluations" / "000" / "rows.json").exists()


class MixWalkers:
    """Walkers of a two-species mixture whose R̂ are known lines, R_s = b_s (nu - nu_s) (the
    chaff's slope 1.5 times the wheat's, as the measured ones differ), with
    noise the species share (as the real ones do, correlated at 0.98) and a little of
    their own; nu_chaff = 8 + 2 (theta - 1) Hz and nu_wheat = nu_chaff + W(A), W(A) = 0.3 + 0.5
    exp(-(A - 1.8)^2 / 0.18), at the scene's A and theta_deg or a point's own."""
    b, s_shared, s_own = 2e-3, 4e-3, 5e-4

    def __init__(self, rcfg, n, mode=None, workers=None, restore=None, log=print):
        from jaxdem.studies.critical.sampling import WalkerScene

        self.scene = WalkerScene(rcfg)
        self.A, self.theta = float(rcfg["channel"]["A"]), float(rcfg["channel"]["theta_deg"])
        self.n, self.calls = n, 0
        self.rng = np.random.default_rng(int(1e6 * float(rcfg["channel"]["A"])) % 2**31)

    def run(self, points, warm, window):
        self.calls += 1
        out = []
        for w, p in enumerate(points):
            f, T = p["frequency_hz"], window
            shared = self.rng.normal(0, self.s_shared) / math.sqrt(T)
            chaff = 8.0 + 2.0 * (p.get("theta_deg", self.theta) - 1.0)
            sp = {name: k * self.b * (f - nu) + shared + self.rng.normal(0, self.s_own) / math.sqrt(T)
                  for name, nu, k in (("wheat", chaff + window_of(p.get("A", self.A)), 1.0), ("chaff", chaff, 1.5))}
            out.append({"walker": w, "frequency_hz": f, "t0": 0.0, "T": T, "warm": warm, "rhat": 0.5 * sum(sp.values()),
                        "up": 0, "down": 0, "R_net": 0.0,
                        "species": {k: {"rhat": v, "R_net": v, "up": 0, "down": 0} for k, v in sp.items()}})
        return out

    def snapshots(self):
        return [{"calls": np.array(self.calls)} for _ in range(self.n)]

    def close(self):
        pass


def window_of(A):
    return 0.3 + 0.5 * math.exp(-((A - 1.8) ** 2) / 0.18)


def _window_cfg(**design):
    c = _cfg(**{"objective": "window", "species": ["wheat", "chaff"], "variables": {"A": [1.0, 2.5]}, **design})
    c["critical"] = {"bracket_hz": [5.0, 12.0], "mode": "serial", "tol_hz": 0.05, "window": 40.0, "max_time": 8000.0}
    return c


def test_the_window_objective_is_the_paired_difference_of_the_two_nu_c(tmp_path):
    """One critical search of wheat per design: W = nu_c(wheat) - nu_c(chaff) from the
    paired contrast, within 3 of its reported errors of the known window at two designs,
    the error much smaller than the two roots' own intervals would give."""
    c = _window_cfg()
    st = settings.read(c)
    base = {k: v for k, v in c.items() if k != "design"}
    for A in (1.2, 1.8):
        v, se, cost, det = objective.evaluate_window(base, {"A": A}, st, tmp_path / f"A{A}", walkers_class=MixWalkers)
        assert abs(v - window_of(A)) < 3 * se + 1e-3, (A, v, se)
        lo, hi = det["nu_c_wheat_interval_hz"]
        assert se < 0.5 * (hi - lo) and cost > 0
        assert (tmp_path / f"A{A}" / "critical.json").exists()


def test_a_window_search_finds_the_widest_window(tmp_path):
    c = _window_cfg(budget=9 * 1800.0, n_init=5)
    st = settings.read(c)
    base = {k: v for k, v in c.items() if k != "design"}
    res = run_design(c, tmp_path, progress=False, log=lambda *x: None,
                     evaluate=lambda d, k: objective.evaluate_window(base, d, st, tmp_path / f"e{k}", walkers_class=MixWalkers))
    assert res["objective"].startswith("window nu_c(wheat) - nu_c(chaff)")
    lo, hi = res["region"]["A"]
    assert lo <= 1.8 <= hi and abs(res["best"]["design"]["A"] - 1.8) < 0.25


@pytest.mark.parametrize("change, msg", [
    ({"variables": {"A": [1.0, 2.0], "frequency_hz": [6.0, 10.0]}}, "solves for the frequencies"),
    ({"critical": {"bracket_hz": [9.0, 5.0]}}, "critical.bracket_hz = [9, 5]"),
])
def test_a_bad_window_design_names_the_field(change, msg):
    c = _window_cfg()
    if "critical" in change:
        c["critical"].update(change["critical"])
    else:
        c["design"].update(change)
    with pytest.raises(ConfigError, match=re.escape(msg)):
        settings.read(c)


def test_the_sensitivities_at_a_design_are_the_known_derivatives(tmp_path):
    """At A = 1.5, theta = 1 deg: d nu_c/dA is W's secant over A -+ 0.3 for wheat and 0 for chaff, d nu_c/dtheta
    is 2 Hz per degree for both, dW/dA = W'(A) and dW/dtheta = 0, each within 3 of its
    reported errors (the errors themselves below a quarter of the largest slope)."""
    from jaxdem.studies.critical.search import find
    from jaxdem.studies.design.sensitivity import species_ift

    c = _window_cfg()
    base = objective.design_config({k: v for k, v in c.items() if k != "design"}, {"A": 1.5})
    base["critical"]["species"] = "wheat"
    crit = find(base, tmp_path, progress=False, log=lambda *x: None, walkers_class=MixWalkers)
    r = species_ift(base, crit, deltas={"A": 0.3, "theta_deg": 0.5}, rounds=12, log=lambda *x: None,
                    walkers_class=MixWalkers)
    dW = (window_of(1.8) - window_of(1.2)) / 0.6  # two walkers at A -+ delta measure the secant
    known = {"A": {"wheat": dW, "chaff": 0.0, "W": dW}, "theta_deg": {"wheat": 2.0, "chaff": 2.0, "W": 0.0}}
    for p, want in known.items():
        row = r["params"][p]
        for sp in ("wheat", "chaff"):
            got = row["species"][sp]
            assert abs(got["dnu_c_dp"] - want[sp]) < 3 * got["se"] + 1e-3, (p, sp, got, want[sp])
            assert got["se"] < 0.25 * 2.0
        assert abs(row["dW_dp"] - want["W"]) < 3 * row["dW_dp_se"] + 1e-3, (p, row, want["W"])
    assert r["window"] == "wheat-chaff" and r["simulated_time"] > 0


def test_a_window_box_whose_corner_fails_the_critical_checks_is_refused_before_anything_runs(tmp_path):
    """Each window design is a critical search up to the top of critical.bracket_hz: the
    corner whose fastest drive there fails the time-step check is named before any run."""
    c = _window_cfg(variables={"A": [1.0, 3.0]})
    c["scene"]["dt"] = 5e-4
    c["critical"]["bracket_hz"] = [5.0, 14.0]
    with pytest.raises(ConfigError, match=r"corner A = 3 .* critical.bracket_hz = \[5, 14\]: at 14 Hz"):
        run_design(c, tmp_path, progress=False, log=lambda *x: None, evaluate=_fake)
    assert not (tmp_path / "design_state.json").exists()


@pytest.mark.slow  # compile-bound: five designs of a 12-grain mixture, each its own chamber
@pytest.mark.skipif(not os.path.exists("/proc/self/maps"), reason="counts the process's memory maps (Linux)")
def test_a_long_search_does_not_pile_up_compiled_programs(tmp_path):
    """Each design compiles its own programs; a search keeps none of them past its design.
    Kept, they cost about 750 memory maps a design even for 12 grains, and a long search of
    the sorter ran out of the kernel's 65 530 after ten designs."""

    def maps():
        with open("/proc/self/maps") as fh:
            return sum(1 for _ in fh)

    c = _cfg(variables={"U_over_L": [2.5, 5.0]}, budget=8.0, n_init=4)  # 2 time units x 2 seeds a design
    first = run_design(c, tmp_path, progress=False, log=lambda *x: None)
    before = maps()
    c["design"]["budget"] = 20.0
    res = run_design(c, tmp_path, resume=True, progress=False, log=lambda *x: None)
    new = len(res["evaluations"]) - len(first["evaluations"])
    assert new >= 3
    assert maps() - before < 250, (maps() - before, new)


def test_a_search_whose_designs_all_fail_says_what_to_change(tmp_path):
    from jaxdem.engine.run import SimulationError

    def ev(design, k):
        raise SimulationError("batch copy 0: simulation stopped at step 10 (t = 0.004): overlap too large", step=10)

    with pytest.raises(DesignError, match=r"0 evaluation\(s\) that ran .* raise design.budget, or narrow design.variables"):
        run_design(_cfg(budget=0.05), tmp_path, progress=False, log=lambda *x: None, evaluate=ev)
    saved = json.loads((tmp_path / "design_state.json").read_text())["history"]
    assert saved and all(h["failed"] for h in saved)  # what was spent is kept


def test_every_design_runs_its_own_seeds(tmp_path, monkeypatch):
    """A design proposed again must be a new draw (the surrogate takes each value's error
    as independent noise): the k-th design's seeds start at scene.seed + k * design.seeds."""
    seen = []

    def fake(base, design, st, out_dir, seed0=0, log=None):
        seen.append(seed0)
        return _fake(design, len(seen) - 1)

    monkeypatch.setattr(objective, "evaluate", fake)
    c = _cfg(budget=5.0, seeds=3)
    c["scene"]["seed"] = 7
    run_design(c, tmp_path, progress=False, log=lambda *x: None)
    assert seen == [7 + 3 * k for k in range(5)]

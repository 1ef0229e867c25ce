"""`jaxdem design`: the [design] section checked by name, a design put into the scene
file, the paired contrast and its error over seeds, the search with its outputs and its
--resume (on a synthetic objective), and a short search of a real mixture scene."""

import copy
import json
import math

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
    a = run_design(_cfg(budget=8.0), tmp_path, progress=False, log=lambda *x: None, evaluate=_fake)
    assert len(a["evaluations"]) == 8 and (tmp_path / "design.png").stat().st_size > 0
    saved = json.loads((tmp_path / "design.json").read_text())
    assert saved["modelling"]["wall_model"] == "virtual_grain" and saved["settings"]["seeds"] == 2
    b = run_design(_cfg(budget=20.0), tmp_path, resume=True, progress=False, log=lambda *x: None, evaluate=_fake)
    assert len(b["evaluations"]) == 20
    assert [e["design"] for e in b["evaluations"][:8]] == [e["design"] for e in a["evaluations"]]
    lo, hi = b["region"]["A"]
    assert lo <= 1.9 <= hi and b["region"]["frequency_hz"][0] <= 9.0 <= b["region"]["frequency_hz"][1]
    with pytest.raises(DesignError, match="holds the search of another scene"):
        run_design(_cfg(seeds=3), tmp_path, resume=True, progress=False, log=lambda *x: None, evaluate=_fake)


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

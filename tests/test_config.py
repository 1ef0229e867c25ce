"""Scene files (jaxdem.scene): every validation scene loads and runs; every error names
its key path and the fix; defaults, conversions and generators do what the key
reference (configs/README.md) says."""

from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

import jaxdem
from jaxdem import scene as C
from jaxdem.engine.timestep import TimeStepError
from jaxdem.scene import ConfigError, ConfigWarning, load_scene

REPO = Path(__file__).resolve().parents[1]
VALIDATION = REPO / "configs" / "validation"
EXPECTED = [
    "drop_damped", "drop_elastic", "gas_energy", "hertz_impact_pair", "hertz_impact_wall",
    "incline_roll", "incline_slide", "oblique_impact", "restitution_linear",
]
CONFIGS = sorted(VALIDATION.glob("*.toml"))

# a small valid scene to mutate in the error tests
BASE = {
    "scene": {"dt": 1e-4, "duration": 0.01},
    "contact": {"normal": "hertz", "damping": "none", "tangential": "none"},
    "walls": [{"kind": "plane", "origin": [0, 0, 0], "normal": [0, 0, 1]}],
    "particles": {"pos": [[0, 0, 0.6], [0, 0, 1.7]], "radius": 0.5},
}


def cfg(**sections):
    d = copy.deepcopy(BASE)
    for k, v in sections.items():
        if v is None:
            d.pop(k, None)
        elif isinstance(v, dict) and isinstance(d.get(k), dict):
            d[k].update(v)
        else:
            d[k] = v
    return d


def error(d, **kw) -> str:
    with pytest.raises(ConfigError) as ei:
        load_scene(d, **kw)
    return str(ei.value)


# ---------------------------------------------------------------------------------
# the validation scenes
# ---------------------------------------------------------------------------------


def test_every_validation_case_has_a_config():
    assert [p.stem for p in CONFIGS] == EXPECTED


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_validation_config_loads_and_runs(path):
    with_warnings = []
    with _no_config_warnings(with_warnings):
        scene = load_scene(path)
    assert not with_warnings, with_warnings
    assert scene.name == path.stem
    assert scene.n_steps * scene.record_every and scene.n_steps % scene.record_every == 0
    json.dumps(scene.config)  # the resolved config is JSON-serialisable
    n = 300
    st, rec = scene.run(n_steps=n)
    assert int(st.step) == n
    assert float(st.t) == pytest.approx(n * scene.dt)
    assert np.all(np.isfinite(np.asarray(st.pos))) and np.all(np.isfinite(np.asarray(st.vel)))
    assert rec["t"][-1] == pytest.approx(n * scene.dt)


class _no_config_warnings:
    def __init__(self, sink):
        self.sink = sink

    def __enter__(self):
        import warnings

        self.cm = warnings.catch_warnings(record=True)
        self.log = self.cm.__enter__()
        warnings.simplefilter("always")

    def __exit__(self, *exc):
        self.sink.extend(str(w.message) for w in self.log if issubclass(w.category, ConfigWarning))
        return self.cm.__exit__(*exc)


def test_resolved_config_fills_defaults():
    s = load_scene(VALIDATION / "hertz_impact_pair.toml")
    c = s.config
    assert c["scene"]["time_unit_s"] == 0.018 and c["scene"]["n_steps"] == 2000
    assert c["scene"]["neighbor_resolved"] == "all_pairs"
    assert c["contact"]["hertz_k"] == pytest.approx(1e5) and c["contact"]["poisson"] == 0.3
    assert c["contact"]["Y"] == pytest.approx(3e5 * (1 - 0.09))
    assert c["guard"]["max_overlap"] == 0.05 and c["guard"]["check_dt"] is True
    assert c["output"]["observables"][0] == "t"
    assert c["particles"]["n"] == 2 and c["particles"]["density"] == pytest.approx(6 / math.pi)
    assert float(s.state.mass[0]) == pytest.approx(1.0)
    assert c["guard"]["t_c"] > 0 and c["guard"]["steps_per_contact"] >= 20


# ---------------------------------------------------------------------------------
# unknown keys, types, ranges, missing fields
# ---------------------------------------------------------------------------------


def test_unknown_key_names_path_and_closest():
    msg = error(cfg(contact={"gama_n": 1.0}))
    assert "contact.gama_n" in msg and "contact.gamma_n" in msg


def test_unknown_key_nested_and_top_level():
    d = cfg()
    d["walls"][0]["motion"] = {"A": 0.1, "nu": 1.0, "direction": [0, 0, 1], "phse": 0.0}
    msg = error(d)
    assert "walls[0].motion.phse" in msg and "walls[0].motion.phase" in msg
    msg = error(cfg(contakt={"normal": "hertz"}))
    assert "contakt" in msg and "contact" in msg
    d = cfg(particles={"generate": {"n": 2, "lo": [0, 0, 0], "hi": [3, 3, 3], "velocty_std": 1.0}})
    del d["particles"]["pos"], d["particles"]["radius"]
    msg = error(d)
    assert "particles.generate.velocty_std" in msg and "velocity_std" in msg


def test_key_in_wrong_section_points_to_the_right_one():
    msg = error(cfg(contact={"dt": 1e-4}))
    assert "contact.dt" in msg and "[scene]" in msg


def test_wall_key_of_another_kind():
    d = cfg()
    d["walls"][0]["vertices"] = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    msg = error(d)
    assert "walls[0].vertices" in msg and "origin" in msg


def test_negative_radius():
    assert "particles.radius" in error(cfg(particles={"radius": -0.5}))
    msg = error(cfg(particles={"radius": [0.5, -0.5]}))
    assert "particles.radius[1]" in msg and "> 0" in msg


def test_negative_density_dt_and_wrong_lengths():
    assert "particles.density" in error(cfg(particles={"density": -1.0}))
    assert "scene.dt" in error(cfg(scene={"dt": -1e-4}))
    msg = error(cfg(particles={"radius": [0.5, 0.5, 0.5]}))
    assert "particles.radius" in msg and "3 entries" in msg and "2 grains" in msg


def test_wrong_types():
    msg = error(cfg(scene={"dt": "1e-4"}))
    assert "scene.dt" in msg and "number" in msg and "quotes" in msg
    assert "contact.clamp_normal" in error(cfg(contact={"clamp_normal": 1}))
    msg = error(cfg(contact={"normal": "hertzian"}))
    assert "contact.normal" in msg and "'hertz'" in msg
    assert "scene.domain_lo" in error(cfg(scene={"domain_lo": [0, 0], "domain_hi": [1, 1, 1]}))
    d = cfg()
    d["walls"] = {"kind": "plane"}
    assert "[[walls]]" in error(d)


def test_missing_fields():
    msg = error(cfg(particles=None))
    assert "[particles]" in msg and "pos" in msg and "generate" in msg
    d = cfg()
    del d["walls"][0]["normal"]
    msg = error(d)
    assert "walls[0].normal" in msg and "required" in msg and "normal = [0, 0, 1]" in msg
    d = cfg()
    del d["scene"]["dt"]
    assert "scene.dt is required" in error(d)
    d = cfg()
    del d["scene"]["duration"]
    assert "scene.duration is required" in error(d)
    assert "[scene]" in error(cfg(scene=None))
    d = cfg()
    del d["walls"][0]["kind"]
    assert "walls[0].kind" in error(d)
    assert "[drive]" in error(cfg(scene={"frame": "drive"}))


def test_exclusive_alternatives():
    assert "scene.duration" in error(cfg(scene={"n_steps": 10}))
    assert "contact.Y" in error(cfg(contact={"Y": 1e5, "hertz_k": 1e5}))
    assert "gravity.g" in error(cfg(gravity={"g": [0, 0, -1], "theta_deg": 10}))
    assert "output.every" in error(cfg(output={"every": 10, "interval": 0.001}))


def test_law_combinations():
    assert "dashpot_e" in error(cfg(contact={"damping": "dashpot_e"}))
    assert "wca" in error(cfg(contact={"normal": "wca", "damping": "tsuji"}))


def test_every_must_divide_n_steps():
    msg = error(cfg(output={"every": 7}))
    assert "output.every" in msg and "n_steps = 100" in msg


def test_bad_observable():
    msg = error(cfg(output={"observables": ["t", "momentun"]}))
    assert "output.observables[1]" in msg and "'momentum'" in msg


def test_initial_overlap_and_domain():
    msg = error(cfg(particles={"pos": [[0, 0, 0.6], [0, 0, 1.3]]}))
    assert "particles 0 and 1 overlap" in msg and "guard.max_overlap" in msg
    msg = error(cfg(particles={"pos": [[0, 0, 0.3], [0, 0, 1.7]]}))
    assert "particle 0" in msg and "wall" in msg
    load_scene(cfg(particles={"pos": [[0, 0, 0.3], [0, 0, 1.7]]}, guard={"max_overlap": False}))
    msg = error(cfg(scene={"domain_lo": [-1, -1, 0], "domain_hi": [1, 1, 1.5]}))
    assert "particle 1" in msg and "outside the domain" in msg


def test_unused_keys_warn_and_strict_errors():
    with pytest.warns(ConfigWarning, match="contact.k_n has no effect"):
        s = load_scene(cfg(contact={"k_n": 1e4}))
    assert any("contact.k_n" in w for w in s.warnings)
    assert "contact.k_n" in error(cfg(contact={"k_n": 1e4}), strict=True)
    with pytest.warns(ConfigWarning, match=r"\[drive\] has no effect"):
        load_scene(cfg(drive={"A": 0.1, "nu": 1.0, "direction": [0, 0, 1]}))


# ---------------------------------------------------------------------------------
# conversions, generators, walls, materials
# ---------------------------------------------------------------------------------


def test_frequency_hz_conversion():
    d = cfg(scene={"time_unit_s": 0.02, "frame": "drive"},
            drive={"A": 0.1, "frequency_hz": 50.0, "direction": [0, 1, 0]})
    d["walls"][0]["motion"] = {"A": 0.05, "frequency_hz": 25.0, "direction": [0, 0, 1]}
    s = load_scene(d)
    assert float(s.params.drive.nu) == pytest.approx(50.0 * 0.02)
    assert float(s.params.walls[0].motion.nu) == pytest.approx(25.0 * 0.02)
    assert s.spec.walls[0].moving and s.spec.frame == "drive"
    assert s.config["drive"]["nu"] == pytest.approx(1.0)
    assert s.config["walls"][0]["motion"]["nu"] == pytest.approx(0.5)
    assert C.hz_to_nu(50.0) == pytest.approx(50.0 * C.DEFAULT_TIME_UNIT_S)
    # nu given directly: Hz reported back
    d["drive"] = {"A": 0.1, "nu": 0.9, "direction": [0, 1, 0]}
    assert load_scene(d).config["drive"]["frequency_hz"] == pytest.approx(45.0)
    assert "frequency_hz" in error(cfg(drive={"A": 0.1, "nu": 1.0, "frequency_hz": 1.0, "direction": [0, 1, 0]}))


def test_gravity_theta_deg():
    s = load_scene(cfg(gravity={"theta_deg": 10.0, "g0": 2.0}))
    expect = np.asarray(jaxdem.gravity_incline(math.radians(10.0), 2.0))
    np.testing.assert_allclose(np.asarray(s.params.gravity), expect)


def test_lattice_generator():
    gen = {"kind": "lattice", "n": 27, "lo": [0, 0, 0], "hi": [5, 5, 5], "spacing": 1.6, "jitter": 0.2,
           "velocity_std": 1.0, "seed": 3}
    d = cfg(particles={"generate": gen})
    del d["particles"]["pos"], d["particles"]["radius"]
    d["walls"] = [{"kind": "box", "lo": [0, 0, 0], "hi": [5, 5, 5]}]
    s = load_scene(d)
    pos, vel = np.asarray(s.state.pos), np.asarray(s.state.vel)
    assert s.spec.n == 27 and pos.shape == (27, 3)
    assert np.all(pos > 0.5 - 1e-12) and np.all(pos < 4.5 + 1e-12)
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.eye(27) * 9
    assert dist.min() >= 1.0 - 1e-12
    np.testing.assert_allclose(vel.mean(axis=0), 0.0, atol=1e-12)
    assert 0.5 < vel.std() < 1.5
    assert len(s.spec.walls) == 6 and [w.name for w in s.spec.walls][0] == "box.x-"
    # same seed, same grains
    np.testing.assert_array_equal(np.asarray(load_scene(d).state.pos), pos)
    # too many grains
    d2 = copy.deepcopy(d)
    d2["particles"]["generate"]["n"] = 28
    msg = error(d2)
    assert "particles.generate.n" in msg and "27 sites" in msg
    d2["particles"]["generate"].update(n=27, jitter=0.5)
    assert "particles.generate.jitter" in error(d2)
    d2 = copy.deepcopy(d)
    d2["particles"]["pos"] = [[1, 1, 1]]
    assert "exclusive" in error(d2)


def test_walls_kinds_and_box_omit():
    walls = [
        {"kind": "box", "lo": [-3, -3, 0], "hi": [3, 3, 5], "omit": ["z+"], "name": "bin"},
        {"kind": "polygon", "vertices": [[-1, -1, 4], [1, -1, 4], [1, 1, 4], [-1, 1, 4]]},
        {"kind": "rectangle", "center": [0, 0, 4.5], "u": [1, 0, 0], "v": [0, 1, 0], "half_u": 1, "half_v": 1},
    ]
    s = load_scene(cfg(walls=walls))
    names = [w.name for w in s.spec.walls]
    assert names == ["bin.x-", "bin.x+", "bin.y-", "bin.y+", "bin.z-", "wall1", "wall2"]
    assert [w.kind for w in s.spec.walls][-2:] == ["polygon", "polygon"]
    msg = error(cfg(walls=[{"kind": "box", "lo": [0, 0, 0], "hi": [1, 1, 1], "omit": ["top"]}]))
    assert "walls[0].omit" in msg
    msg = error(cfg(walls=[{"kind": "polygon", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1]]}]))
    assert "walls[0]" in msg and "coplanar" in msg


def test_materials_and_pair_matrices():
    d = cfg(
        materials=[{"name": "glass", "hertz_k": 1e5}, {"name": "steel", "Y": 1e6, "poisson": 0.25}],
        contact={"tangential": "viscous", "mu": [[0.1, 0.3], [0.3, 0.5]]},
        particles={"material": ["glass", "steel"]},
    )
    d["walls"][0]["material"] = "steel"
    s = load_scene(d)
    assert s.spec.n_materials == 2 and s.spec.walls[0].material == 1
    assert np.asarray(s.state.material).tolist() == [0, 1]
    np.testing.assert_allclose(np.asarray(s.params.mu), [[0.1, 0.3], [0.3, 0.5]])
    np.testing.assert_allclose(np.asarray(s.params.Y), [3e5 * (1 - 0.09), 1e6])
    d["contact"]["mu"] = [[0.1, 0.3], [0.2, 0.5]]
    assert "contact.mu" in error(d) and "symmetric" in error(d)
    d["contact"]["mu"] = [[0.1]]
    assert "2x2" in error(d)
    d["contact"]["mu"] = 0.2
    d["particles"]["material"] = ["glass", "stel"]
    assert "particles.material[1]" in error(d) and "'steel'" in error(d)


def test_overrides():
    s = load_scene(VALIDATION / "drop_elastic.toml",
                   overrides=["scene.duration=0.5", "output.every=10", "walls.0.origin=[0,0,-0.1]"])
    assert s.n_steps == 2500 and s.record_every == 10
    assert float(s.params.walls[0].origin[2]) == pytest.approx(-0.1)


def test_readme_documents_every_key():
    text = (REPO / "configs" / "README.md").read_text()
    m = re.search(r"<!-- keys:begin -->\n(.*)\n<!-- keys:end -->", text, re.S)
    assert m and m.group(1).strip() == C.key_reference().strip(), "regenerate configs/README.md from config.key_reference()"
    for sec, keys in C.SCHEMA.items():
        for k in keys:
            top = sec in ("", "channel file")  # top-level sections are shown bare
            assert f"`{'' if top else sec + '.'}{k}`" in text
    # the README's example loads
    import tomllib

    ex = re.search(r"## Example\n\n```toml\n(.*?)```", text, re.S).group(1)
    s = load_scene(tomllib.loads(ex))
    assert s.spec.n == 27 and float(s.params.walls[0].motion.nu) == pytest.approx(0.9)


# ---------------------------------------------------------------------------------
# the time-step check
# ---------------------------------------------------------------------------------


def test_dt_too_large_raises_time_step_error():
    d = cfg(scene={"dt": 5e-3, "duration": 0.05})
    with pytest.raises(TimeStepError) as ei:
        load_scene(d)
    msg = str(ei.value)
    assert "dt = 0.005" in msg and "t_c" in msg and re.search(r"Use dt <= [0-9.e-]+", msg)
    assert "guard.check_dt = false" in msg
    # the suggested dt passes
    dt_ok = float(re.search(r"Use dt <= ([0-9.e-]+)", msg).group(1))
    load_scene(cfg(scene={"dt": dt_ok, "duration": 0.05}))
    # guard.check_dt = false overrides, at load and at run
    s = load_scene(cfg(scene={"dt": 5e-3, "duration": 0.05}, guard={"check_dt": False}))
    st, _ = s.run()
    assert int(st.step) == 10
    # and a faster expected impact makes a passing dt fail
    with pytest.raises(TimeStepError):
        load_scene(cfg(guard={"impact_velocity": 1e6}))


def test_exits_section():
    pytest.importorskip("jaxdem.engine.exits")
    ex = {"axis": "x", "lo": -3.0, "hi": 3.0, "insert_lo": [-1, -1, 2], "insert_hi": [1, 1, 3], "max_insert": 2}
    s = load_scene(cfg(exits=ex))
    assert s.spec.exits.axis == 0 and s.spec.exits.hi == 3.0 and s.spec.exits.max_insert == 2
    assert s.config["exits"]["n_candidates"] == 16
    assert "exits.hi" in error(cfg(exits=dict(ex, hi=-4.0)))
    assert "exits.insert_lo" in error(cfg(exits={k: v for k, v in ex.items() if k != "insert_lo"}))
    assert "exits.axis" in error(cfg(exits=dict(ex, axis="w")))

"""Clumps in channel scenes: ``[[species]] shape = "clump"`` through the schema, the build,
the pour and a run, with whole clumps leaving and coming back."""

import copy
import json
import math

import numpy as np
import pytest

from jaxdem.scene.build import build, channel_state, grain_arrays
from jaxdem.scene.channel import resolve
from jaxdem.scene.clumps import line_template
from jaxdem.scene.reader import ConfigError

BASE = {
    "channel": {"kind": "micro_sorter", "U": 30.0, "L": 8.0, "phi_deg": 30.0, "theta_deg": 1.0, "N": 30, "A": 2.0,
                "frequency_hz": 10.0},
    "scene": {"name": "clumps", "dt": 5e-4, "duration": 4.0, "time_unit_s": 0.018},
    "run": {"warmup": 1.0, "chunk_time": 2.0, "pour_max_time": 3.0, "progress": False},
}
ROD = {"name": "rod", "fraction": 0.5, "aspect": 2.0}
DISC = {"name": "disc", "fraction": 0.5, "diameter": 0.8, "density": 0.5, "flat": 2.0}


def _cfg(*species, **channel):
    c = copy.deepcopy(BASE)
    c["channel"].update(channel)
    c["species"] = [copy.deepcopy(s) for s in species]
    return c


@pytest.mark.parametrize("sp, msg", [
    ({"name": "a", "shape": "sphere", "aspect": 2.0}, "species[0].aspect is for shape = 'clump'"),
    ({"name": "a", "shape": "clump"}, "needs exactly one of spheres"),
    ({"name": "a", "aspect": 2.0, "flat": 2.0}, "got aspect and flat"),
    ({"name": "a", "aspect": 0.5}, "species[0].aspect = 0.5 must be >= 1"),
    ({"name": "a", "aspect": 20.0}, "species[0].aspect = 20 must be <= 10"),
    ({"name": "a", "flat": 2.0, "n_spheres": 4}, "species[0].n_spheres is for aspect"),
    ({"name": "a", "spheres": [[0, 0, 0]]}, "species[0].spheres must be a non-empty list of [x, y, z, r]"),
    ({"name": "a", "spheres": [[0, 0, 0, 0.5], [1, 0, 0, -0.5]]}, "species[0].spheres[1] has radius -0.5"),
    ({"name": "a", "shape": "cube"}, "species[0].shape"),
])
def test_bad_clump_species_name_the_field(sp, msg):
    with pytest.raises(ConfigError) as e:
        resolve(_cfg({**sp, "fraction": 1.0}))
    assert msg in str(e.value)


def test_a_clump_species_builds_bodies_of_its_template():
    """N bodies of the species' template: spec.n counts their spheres, the mass is density
    d^3 whatever the shape, the dt check sees the components (t_c from the smaller spheres
    with the bodies' mass), and each body's spheres sit at x + R(q) s."""
    r = resolve(_cfg(ROD, DISC))
    spec, params, ch, N, _ = build(r)
    n_rod, n_disc = r["channel"]["N_species"]
    tpl = [s["template"] for s in r["species"]]
    assert len(tpl[0]) == 3 and len(tpl[1]) == 8
    assert N == 30 and spec.n_bodies == 30 and spec.n == 3 * n_rod + 8 * n_disc
    assert r["species"][0]["min_radius"] == pytest.approx(line_template(2.0).radii[0], rel=1e-12)
    pos = np.stack([np.linspace(2, 10, N), np.zeros(N), np.full(N, 2.0)], 1)
    st = channel_state(r, spec, pos)
    b = st.bodies
    kind = np.asarray(st.material)[np.asarray(b.members[:, 0])]
    mass = np.asarray(b.mass)
    np.testing.assert_allclose(mass[kind == 0], 1.0, rtol=1e-12)
    np.testing.assert_allclose(mass[kind == 1], 0.5 * 0.8**3, rtol=2e-4)  # the disc's union by quadrature
    np.testing.assert_allclose(np.asarray(st.mass), mass[np.asarray(b.of)])  # each sphere carries its body's mass
    g = grain_arrays(st)
    assert g["pos"].shape == (N, 3) and g["q"].shape == (N, 4) and g["active"].all()
    back = channel_state(r, spec, **g)
    np.testing.assert_allclose(np.asarray(back.pos), np.asarray(st.pos), atol=1e-12)


def test_a_sphere_species_in_a_clump_scene_is_a_one_sphere_body():
    r = resolve(_cfg({"name": "rod", "fraction": 0.5, "aspect": 1.5}, {"name": "ball", "fraction": 0.5}))
    spec, _, _, N, _ = build(r)
    n_rod, n_ball = r["channel"]["N_species"]
    assert spec.n == 3 * n_rod + n_ball and spec.n_bodies == N
    st = channel_state(r, spec, np.zeros((N, 3)))
    I = np.asarray(st.bodies.moments)[np.asarray(st.material)[np.asarray(st.bodies.members[:, 0])] == 1]
    np.testing.assert_allclose(I, 0.4 * 1.0 * 0.25, rtol=1e-12)  # 2/5 m R^2 of the unit grain


@pytest.mark.slow  # compile-bound
def test_a_clump_mixture_runs_with_whole_clumps_fed_counted_and_restored(tmp_path):
    """An empty chamber fed with rods and discs: bodies are fed, leave and are counted whole
    (per species, summing to the totals), the thermo counts bodies, and the final state
    restores its orientations (--from)."""
    from jaxdem.studies.sorter import run_sorter

    c = _cfg(ROD, DISC, start="empty", feed_rate=30.0)
    s = run_sorter(c, tmp_path / "a", log=lambda *a: None)
    assert s["status"] == "completed"
    sp = s["species"]
    for k in ("up", "down", "inserted"):
        assert sum(d["counts"][k] for d in sp.values()) == s["counts"][k]
    assert s["counts"]["inserted"] == 30  # the feed placed every body (4 time units at 30 per time unit)
    assert sum(d["N"] for d in sp.values()) == 30
    d = np.load(tmp_path / "a" / "state.npz")
    assert d["pos"].shape == (30, 3) and d["q"].shape == (30, 4)
    np.testing.assert_allclose(np.linalg.norm(d["q"], axis=1), 1.0, atol=1e-12)
    s2 = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s2["thermo"]["active"] == int(d["active"].sum()) <= 30  # bodies, not spheres
    c2 = copy.deepcopy(c)
    c2["scene"]["duration"] = 1.0
    c2["run"]["warmup"] = 0.2
    s3 = run_sorter(c2, tmp_path / "b", log=lambda *a: None, from_dir=tmp_path / "a")
    assert s3["status"] == "completed" and math.isfinite(s3["flow"]["R_net"])


def test_the_half_list_holds_no_pair_inside_one_clump_and_the_forces_are_the_masked_ones():
    """Pairs of two spheres of one clump get no slot of the pair pass (they never touch);
    the forces equal those of the full list with the pair pass's own mask, to round-off."""
    import dataclasses

    from jaxdem.engine import neighbors as nb
    from jaxdem.engine import step as stp

    r = resolve(_cfg(ROD, DISC, N=60))
    spec, params, _, N, _ = build(r)
    rng = np.random.default_rng(3)
    pos = np.stack([rng.uniform(3, 25, N), rng.uniform(-4, 4, N), rng.uniform(1, 4, N)], 1)
    st = stp.prepare(spec, params, channel_state(r, spec, pos, vel=rng.normal(0, 0.2, (N, 3))))
    of = np.asarray(st.bodies.of)
    i, j = np.asarray(st.pairs.i), np.asarray(st.pairs.j)
    live = i < spec.n
    assert live.sum() > 0 and not np.any(of[i[live]] == of[j[live]])
    full = nb.allocate_pairs(st.nbrs.idx, spec.capacity_multiplier, 0)  # the same list, clumps' own pairs kept
    fi, fj = np.asarray(full.i), np.asarray(full.j)
    fl = fi < spec.n
    n_inner = int(np.sum(of[fi[fl]] == of[fj[fl]]))
    assert n_inner >= 3 * r["channel"]["N_species"][0]  # each rod's 3 pairs, each disc's more
    assert live.sum() == fl.sum() - n_inner
    a = stp.init_forces(spec, params, st)
    b = stp.init_forces(spec, params, dataclasses.replace(st, pairs=stp.with_static(full, st.radius, st.mass)))
    scale = float(np.max(np.abs(np.asarray(a.force)))) + 1e-300
    np.testing.assert_allclose(np.asarray(a.force), np.asarray(b.force), rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(np.asarray(a.bodies.force), np.asarray(b.bodies.force), rtol=0, atol=1e-12 * scale)

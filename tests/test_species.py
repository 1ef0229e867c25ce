"""Binary mixtures: [[species]] in a channel scene, the mixing rules (eqs. 3.9, 3.15),
per-species exit counts and flows, and the neighbour list at a size ratio of 2.

Known answers:
* an elastic head-on impact of unlike grains (radii 0.5 and 0.75, masses 1 and 0.3375,
  Hertz prefactors 1e5 and 3e5) against the closed forms t_c = 3.2181 (m_eff^2 / (K^2
  v0))^{1/5}, xi_max = (5 m_eff v0^2 / (4 K))^{2/5} with K from eq. 3.9 and m_eff from
  eq. 3.15, and the two-body exit velocities; with the dashpot, the restitution against
  the fine-step ODE integral of the same law;
* momentum conserved to round-off in a gas of unlike grains with friction;
* a mixture of two species identical in every property runs exactly as one species does;
* a channel of density-4 grains with 4x stiffer contacts and 4x the friction's gamma_t
  runs as the unit grains do (the dashpot scales with m_eff, so F/m is unchanged);
* cell-list forces equal all-pairs forces for a dense packing at a size ratio of 2.
"""

import copy
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import run as rn
from jaxdem.engine import step as stp
from jaxdem.scene.build import build, channel_state, grains
from jaxdem.scene.channel import resolve
from jaxdem.scene.reader import ConfigError
from jaxdem.verify import analytic as an

BASE = {
    "channel": {"kind": "micro_sorter", "U": 30.0, "L": 8.0, "phi_deg": 30.0, "theta_deg": 1.0, "N": 40, "A": 2.0,
                "frequency_hz": 10.0},
    "scene": {"name": "mix", "dt": 5e-4, "duration": 6.0, "time_unit_s": 0.018},
    "run": {"warmup": 1.0, "chunk_time": 2.0, "pour_max_time": 3.0, "progress": False},
}
MIX = [{"name": "wheat", "fraction": 0.5, "diameter": 1.0, "density": 1.0, "mu": 0.5, "mu_wall": 0.4},
       {"name": "chaff", "diameter": 1.5, "density": 0.1, "mu": 0.3, "hertz_k": 3e5}]


def _cfg(species=MIX, **channel):
    c = copy.deepcopy(BASE)
    c["channel"].update(channel)
    if species is not None:
        c["species"] = copy.deepcopy(species)
    return c


# -- the schema ---------------------------------------------------------------------


def test_species_resolve_counts_materials_and_mixing_rules():
    r = resolve(_cfg(N=41))
    sp = r["species"]
    assert [s["name"] for s in sp] == ["wheat", "chaff"]
    assert sp[1]["fraction"] == pytest.approx(0.5) and sp[1]["mass"] == pytest.approx(0.1 * 1.5**3)
    assert sum(r["channel"]["N_species"]) == 41 and min(r["channel"]["N_species"]) == 20
    # eta counts each grain's own area: (N_w 1 + N_c 1.5^2) pi / 4 per base area
    mono = resolve(_cfg(species=None, N=41))
    assert r["channel"]["eta_resolved"] == pytest.approx(mono["channel"]["eta_resolved"] * (0.5 + 0.5 * 2.25))
    spec, params, ch, N, _ = build(r)
    assert (spec.n_species, spec.n_materials, spec.max_radius) == (2, 3, 0.75)
    assert all(w.material == 2 for w in spec.walls)
    mu = np.asarray(params.mu)
    np.testing.assert_allclose(mu[:2, :2], [[0.5, 0.4], [0.4, 0.3]])  # unlike pair: the mean
    np.testing.assert_allclose(mu[:2, 2], [0.4, 0.5])  # mu_wall; chaff's defaults to contact.mu
    g = grains(r)
    assert np.bincount(g["material"]).tolist() == r["channel"]["N_species"]
    np.testing.assert_allclose(g["radius"][g["material"] == 1], 0.75)
    np.testing.assert_allclose(g["mass"][g["material"] == 1], 0.3375)


@pytest.mark.parametrize("species, msg", [
    ([{"name": "a", "fraction": 0.5}, {"name": "b", "fraction": 0.3}], "sum to 0.8"),
    ([{"fraction": 0.5}, {"name": "b"}], "species[0].name is required"),
    ([{"name": "a", "fraction": 0.5}, {"name": "a"}], "already used"),
    ([{"name": "a"}, {"name": "b"}], "species[1].fraction is missing"),
    ([{"name": "a", "fraction": 0.5}, {"name": "b", "diameter": 2.5}], "ratio of 2.5"),
    ([{"name": "a", "fraction": 0.5, "densty": 2}, {"name": "b"}], "did you mean 'species[0].density'"),
    ([{"name": "a", "fraction": 0.5, "diameter": -1}, {"name": "b"}], "species[0].diameter"),
    ([{"name": "a", "fraction": 0.99}, {"name": "b"}], "gets no grain"),
    ({"name": "a"}, "array of tables"),
])
def test_bad_species_name_the_field(species, msg):
    with pytest.raises(ConfigError) as e:
        resolve(_cfg(species=species))
    assert msg in str(e.value)


def test_critical_species_must_name_a_species(tmp_path):
    from jaxdem.studies.critical import find

    for c, msg in [(_cfg(), "is not a species of the scene (wheat, chaff); did you mean 'wheat'"),
                   (_cfg(species=None), "the scene is no mixture")]:
        c["critical"] = {"species": "whaet" if c.get("species") else "wheat"}
        with pytest.raises(ConfigError) as e:
            find(c, tmp_path, progress=False, log=lambda *a: None)
        assert msg in str(e.value)


# -- unlike pairs against closed forms -------------------------------------------------


def _unlike_pair(v0, damping, steps_per_contact):
    """Two grains of the mixture (wheat, chaff) head on; constants from the schema."""
    r = resolve(_cfg())
    _, p_ch, _, _, _ = build(r)
    spec = jd.SceneSpec(n=2, normal="hertz", damping=damping, tangential="none", neighbor="all_pairs", n_materials=3)
    R1, R2, m1, m2 = 0.5, 0.75, 1.0, 0.3375
    Y, nu = np.asarray(p_ch.Y), np.asarray(p_ch.poisson)
    # eq. 3.9 written out (not through the engine's hertz_prefactor), eq. 3.15
    R_eff, m_eff = R1 * R2 / (R1 + R2), m1 * m2 / (m1 + m2)
    K = 4.0 / 3.0 * np.sqrt(R_eff) / ((1 - nu[0] ** 2) / Y[0] + (1 - nu[1] ** 2) / Y[1])
    tc = float(an.hertz_contact_duration(m_eff, K, v0))
    dt = tc / steps_per_contact
    gamma_n = 15.0
    p = jd.make_params(spec, dt=dt, gravity=(0.0, 0.0, 0.0), Y=Y, poisson=nu, gamma_n=gamma_n)
    gap = 0.3 * v0 * dt
    x1, x2 = -(R1 + 0.5 * gap), R2 + 0.5 * gap
    v1, v2 = m2 / (m1 + m2) * v0, -m1 / (m1 + m2) * v0  # zero total momentum
    st0 = jd.make_state(spec, pos=[[x1, 0, 0], [x2, 0, 0]], vel=[[v1, 0, 0], [v2, 0, 0]],
                        radius=[R1, R2], mass=[m1, m2], material=[0, 1])
    n = int(1.4 * steps_per_contact) + 5
    st, rec = rn.simulate(spec, p, st0, n, record_every=1, observables=("pos",))
    pos = np.concatenate([np.asarray(st0.pos)[None], rec["pos"]])
    xi = R1 + R2 - np.linalg.norm(pos[:, 1] - pos[:, 0], axis=1)
    t = np.arange(n + 1) * dt
    return dict(K=K, m_eff=m_eff, m=(m1, m2), v=(v1, v2), t=t, xi=xi, st=st, gamma_n=gamma_n, tc=tc)


def test_unlike_pair_elastic_impact_matches_closed_forms():
    from test_validation_impact import _crossings, _peak

    v0 = 1.0
    r = _unlike_pair(v0, "none", 200)
    c = _crossings(r["t"], r["xi"])
    assert len(c) == 2
    assert (c[1] - c[0]) / r["tc"] - 1 == pytest.approx(0, abs=1e-3)
    assert _peak(r["xi"]) / float(an.hertz_peak_overlap(r["m_eff"], r["K"], v0)) - 1 == pytest.approx(0, abs=1e-3)
    (m1, m2), (v1, v2) = r["m"], r["v"]
    out = np.asarray(r["st"].vel)[:, 0]
    # elastic two-body collision: v1' = ((m1 - m2) v1 + 2 m2 v2) / (m1 + m2), and for v2'
    np.testing.assert_allclose(out, [((m1 - m2) * v1 + 2 * m2 * v2) / (m1 + m2),
                                     ((m2 - m1) * v2 + 2 * m1 * v1) / (m1 + m2)], rtol=1e-3)
    np.testing.assert_allclose(m1 * out[0] + m2 * out[1], 0.0, atol=1e-12)


def test_unlike_pair_damped_restitution_matches_the_ode():
    v0 = 1.0
    r = _unlike_pair(v0, "dashpot", 200)
    ref = an.restitution_hertz_dashpot(v0, r["m_eff"], r["K"], r["gamma_n"], clamp=True)
    out = np.asarray(r["st"].vel)[:, 0]
    e = (out[1] - out[0]) / v0
    # first-order onset error of the dashpot (2-4e-3 at 200 steps per contact)
    assert e == pytest.approx(float(ref.e), abs=5e-3)
    assert 0.3 < float(ref.e) < 0.95  # the damping acts


def test_mixed_gas_with_friction_conserves_momentum():
    """Grains of two species (unlike radius, density, stiffness and friction) thrown
    at each other with spin: total momentum stays at its start value to round-off."""
    spec = jd.SceneSpec(n=12, normal="hertz", damping="dashpot", tangential="history", neighbor="all_pairs",
                        n_materials=2, n_species=2)
    rng = np.random.default_rng(3)
    mat = np.arange(12) % 2
    R = np.where(mat, 0.75, 0.5)
    pos = np.stack(np.meshgrid(*(np.arange(3) * 1.6,) * 2, np.arange(2) * 1.6, indexing="ij"), -1).reshape(-1, 3)[:12]
    p = jd.make_params(spec, dt=2e-4, gravity=(0.0, 0.0, 0.0), hertz_k=[1e5, 3e5], gamma_n=15.0,
                       mu=[[0.5, 0.4], [0.4, 0.3]], k_t=2e4, gamma_t=7.5)
    vel = -2.0 * (pos - pos.mean(axis=0)) + rng.normal(0, 1.0, (12, 3))  # inward: they collide
    st = jd.make_state(spec, pos=pos, vel=vel, omega=rng.normal(0, 3.0, (12, 3)),
                       radius=R, mass=np.where(mat, 0.3375, 1.0), material=mat)
    P0 = np.sum(np.asarray(st.mass)[:, None] * np.asarray(st.vel), axis=0)
    KE0 = float(jnp.sum(st.mass[:, None] * st.vel**2))
    st, rec = rn.simulate(spec, p, st, 6000, record_every=500, observables=("momentum",))
    assert np.max(np.abs(rec["momentum"] - P0)) < 1e-12 * 12
    # the grains did collide: the kinetic energy fell
    assert float(jnp.sum(st.mass[:, None] * st.vel**2)) < 0.8 * KE0


# -- channel runs ---------------------------------------------------------------------


def _rollout(cfg, n=1500, start=None):
    from jaxdem.scene.pour import pour

    r = resolve(cfg)
    spec, params, ch, N, _ = build(r)
    g = start if start is not None else pour(r, spec, params, ch, N, log=lambda *a: None)
    st = stp.prepare(spec, params, channel_state(r, spec, **g))
    st, rec = rn.simulate(spec, params, st, n, record_every=n // 3, observables=("pos", "vel", "flow"),
                          check_dt_first=False, prepared=True)
    return st, rec


def test_one_species_is_no_mixture():
    """One [[species]] counts no species apart: no per-species records, flows or R̂."""
    from jaxdem.studies.critical.sampling import WalkerScene

    r = resolve(_cfg(species=[{"name": "g", "fraction": 1.0, "diameter": 1.4}], N=20))
    spec, *_ = build(r)
    assert spec.n_species == 1 and spec.n_materials == 2 and spec.max_radius == 0.7
    sc = WalkerScene(r)
    assert sc.species == [] and "flow_species" not in sc.observables


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_two_identical_species_run_as_one():
    same = [{"name": "a", "fraction": 0.5}, {"name": "b"}]
    st1, r1 = _rollout(_cfg(species=None))
    st2, r2 = _rollout(_cfg(species=same))
    # the same to round-off: the unlike-pair prefactor (eq. 3.9) and the like-pair one
    # (eq. 3.7) differ in their last bits (measured 1.4e-13 after 500 steps)
    np.testing.assert_allclose(r2["pos"], r1["pos"], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(r1["flow"], r2["flow"])


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_density_scales_out_with_the_stiffness():
    """Density 4 with the force constants 4x (the Hertz prefactors of grains and walls,
    and the friction's gamma_t, a force per speed; the dashpot's gamma_n m_eff scales by
    itself): every force per mass is unchanged, so from one start the positions agree to
    round-off (bit for bit: 4 is a power of 2).  With gamma_t left at 7.5 the virtual-grain
    walls' viscous friction breaks it by 8e-3 within 1 500 steps.  (Not from their own
    pours: the pour stops on the kinetic energy per grain, which scales with the mass.)"""
    from jaxdem.scene.pour import pour

    heavy = [{"name": "h", "fraction": 1.0, "density": 4.0, "hertz_k": 4e5}]
    c = _cfg(species=heavy)
    c["contact"] = {"hertz_k": 4e5, "gamma_t": 4 * 7.5}
    unit = _cfg(species=[{"name": "u", "fraction": 1.0}])
    r = resolve(unit)
    spec, params, ch, N, _ = build(r)
    start = pour(r, spec, params, ch, N, log=lambda *a: None)
    st1, r1 = _rollout(unit, start=start)
    st2, r2 = _rollout(c, start=start)
    np.testing.assert_allclose(r2["pos"], r1["pos"], atol=1e-9)
    assert not np.allclose(r1["pos"][0], r1["pos"][-1], atol=1e-3)  # the grains moved


def test_mixture_run_writes_per_species_flows(tmp_path):
    from jaxdem.studies.sorter import run_sorter

    c = _cfg(N=40)
    c["species"][1].pop("hertz_k")  # (3e5 at this mass would need a smaller dt)
    c["scene"]["duration"] = 8.0
    s = run_sorter(c, tmp_path, log=lambda *a: None)
    sp = s["species"]
    assert set(sp) == {"wheat", "chaff"}
    for k in ("up", "down", "inserted"):
        assert sum(d["counts"][k] for d in sp.values()) == s["counts"][k]
    assert all("R_net" in d["flow"] and d["flow"]["R_net_err"] >= 0 for d in sp.values())
    assert sum(d["N"] for d in sp.values()) == 40
    lines = (tmp_path / "flow.csv").read_text().splitlines()
    head = lines[0].split(",")
    assert "up_chaff" in head and "mean_vx_wheat" in head
    for ln in lines[1:]:  # per-species counts sum to the totals at every record
        row = dict(zip(head, ln.split(",")))
        for k in ("up", "down", "inserted", "n_active"):
            assert int(row[f"{k}_wheat"]) + int(row[f"{k}_chaff"]) == int(row[k])
    assert json.loads((tmp_path / "summary.json").read_text())["species"]["chaff"]["diameter"] == 1.5


# -- neighbours at a size ratio of 2 ------------------------------------------------------


def test_cell_list_equals_all_pairs_at_size_ratio_two():
    rng = np.random.default_rng(0)
    n = 300
    mat = (rng.random(n) < 0.5).astype(np.int32)
    R = np.where(mat, 1.0, 0.5)
    # a dense random packing with overlaps: grains on a jittered lattice of spacing 1.7
    g = np.stack(np.meshgrid(*(np.arange(7) * 1.7,) * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    pos = g + rng.uniform(-0.2, 0.2, g.shape)
    vel = rng.normal(0, 0.1, pos.shape)
    kw = dict(n=n, normal="hertz", damping="dashpot", tangential="viscous", n_materials=2, n_species=2, max_radius=1.0)
    forces = {}
    for mode in ("cell", "all_pairs"):
        spec = jd.SceneSpec(neighbor=mode, domain_lo=(-2.0,) * 3, domain_hi=(14.0,) * 3, **kw)
        p = jd.make_params(spec, dt=1e-4, gravity=(0.0, 0.0, 0.0), gamma_n=15.0, mu=0.5, gamma_t=7.5)
        st = jd.make_state(spec, pos=pos, vel=vel, radius=R,
                           mass=np.where(mat, 8.0, 1.0), material=mat)
        st = stp.prepare(spec, p, st)
        forces[mode] = np.asarray(st.force)
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    touching = (d < R[:, None] + R[None]) & ~np.eye(n, dtype=bool)
    assert touching[np.ix_(mat == 1, mat == 1)].sum() > 20  # big-big contacts, the ones a small cell would miss
    np.testing.assert_array_equal(forces["cell"], forces["all_pairs"])
    assert np.abs(forces["cell"]).max() > 1.0


@pytest.mark.slow  # compile-bound; float32 end to end is also tested on one species (test_implementation)
def test_float32_mixture_smoke():
    c = _cfg()
    c["scene"]["dtype"] = "float32"
    st, rec = _rollout(c, n=300)
    assert np.isfinite(rec["pos"]).all() and rec["pos"].dtype == np.float32
    assert jax.numpy.asarray(st.flow.species).shape == (2, 3)


# -- the full channel through the schema ---------------------------------------------


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_zigzag_channel_from_the_schema_feeds_at_its_rate():
    """kind = "zigzag": k chambers, the feed at the centre at channel.feed_rate (grains
    per time unit) into an empty channel: floor(feed_rate t) grains inserted by time t."""
    c = _cfg(N=60, kind="zigzag", k=2, feed_rate=20.0, start="empty")
    c["species"][1].pop("hertz_k")
    r = resolve(c)
    spec, params, ch, N, _ = build(r)
    assert ch.k == 2 and ch.H == pytest.approx(2 * ch.chamber_H) and spec.exits.hi == pytest.approx(ch.H)
    assert len(spec.walls) == 1 + 2 * 2 + 2 * 1 + 1 and spec.exits.feed_rate == 20.0
    # eta counts the k chambers' base
    one = resolve(_cfg(N=60))
    assert r["channel"]["eta_resolved"] == pytest.approx(one["channel"]["eta_resolved"] / 2)
    from jaxdem.scene.pour import start

    g = start(r, spec, params, ch, N)
    assert not g["active"].any()
    st = stp.prepare(spec, params, channel_state(r, spec, **g))
    st, rec = rn.simulate(spec, params, st, 1000, record_every=100, observables=("t", "flow", "flow_species", "pos", "active"),
                          check_dt_first=False, prepared=True)
    t, f = rec["t"], rec["flow"]
    # never ahead of the feed; behind it only while a new grain finds no free spot in the
    # block (grains fed earlier still falling through it: measured at most 1 behind)
    lag = np.minimum(np.floor(20.0 * t + 1e-9), 60).astype(int) - f[:, 2]
    assert lag.min() >= 0 and lag.max() <= 2, lag
    np.testing.assert_array_equal(rec["flow_species"][:, :, 2].sum(axis=1), f[:, 2])
    x = rec["pos"][-1][rec["active"][-1], 0]  # fed at the centre x = k H / 2
    assert np.all(np.abs(x - ch.H / 2) < 6.0)


@pytest.mark.parametrize("kw, msg", [
    ({"k": 3}, "channel.k is for channel.kind = 'zigzag'"),
    ({"kind": "zigzag", "phi_deg": 0.0, "H": 19.0}, "no teeth"),
    ({"kind": "zigzag", "variant": "zig"}, "channel.variant = 'zig'"),
    ({"feed_rate": -1.0}, "channel.feed_rate"),
    ({"start": "full"}, "channel.start"),
])
def test_bad_zigzag_keys_name_the_field(kw, msg):
    with pytest.raises(ConfigError) as e:
        resolve(_cfg(**kw))
    assert msg in str(e.value)


def test_search_targets_the_named_species(tmp_path):
    """critical.species: the search fits that species' R̂ (FakeWalkers: wheat's root at
    7 Hz with slope b, chaff's at 9 Hz with slope 2 b, the total's between), and the paired
    contrast gives nu_c(target) - nu_c(other) with the other species' own slope."""
    from test_critical import FakeWalkers

    from jaxdem.studies.critical import find

    class Two(FakeWalkers):
        def run(self, points, warm, window):
            out = super().run(points, warm, window)
            for s in out:
                nu = s["frequency_hz"]
                noise = s["rhat"] - (self.b * (nu - self.nu_c) + self.c * (nu - self.nu_c) ** 2)
                s["species"] = {n: {"rhat": k * self.b * (nu - r) + noise, "up": 0, "down": 0,
                                    "R_net": k * self.b * (nu - r) + noise} for n, r, k in (("wheat", 7.0, 1), ("chaff", 9.0, 2))}
            return out

    for name, root in (("wheat", 7.0), ("chaff", 9.0)):
        c = _cfg()
        c.setdefault("scene", {})["dt"] = 2.5e-4  # resolves the contacts up to the bracket's 12 Hz (the search checks)
        c["critical"] = {"bracket_hz": [4.0, 12.0], "tol_hz": 0.2, "max_time": 1e6, "species": name}
        res = find(c, tmp_path / name, progress=False, walkers_class=Two, log=lambda *a: None)
        lo, hi = res["interval_hz"]
        assert lo <= root <= hi and hi - lo < 0.6, (name, res["nu_c_hz"], res["interval_hz"])
        # the paired contrast: the shared noise cancels in D = R_other - R_target, which at the target's root is
        # R_other = b_other (nu_t - nu_o); divided by the other's slope (not the target's: they differ by 2 here)
        other = "chaff" if name == "wheat" else "wheat"
        ct = res["species_contrast"][other]
        dn = root - (9.0 if name == "wheat" else 7.0)
        k = {"wheat": (1, 7.0), "chaff": (2, 9.0)}
        nu = res["root_estimate_hz"]  # D is read at the fitted root, where the true lines give exactly:
        D = k[other][0] * Two.b * (nu - k[other][1]) - k[name][0] * Two.b * (nu - k[name][1])
        assert ct["D"] == pytest.approx(D, rel=1e-9) and ct["D_se"] < 1e-12
        # / the other's fitted slope; the fitted root's error enters times (1 - b_target / b_other)
        assert abs(ct["delta_nu_hz"] - dn) < 3 * ct["delta_nu_se_hz"] and ct["delta_nu_se_hz"] < 0.25 * abs(dn)


def test_sweep_rows_carry_each_species_and_a_seed_only_sweep_plots(tmp_path):
    """point_result adds R_*_NAME per species (per grain of that species); a sweep over
    seeds alone writes its figures (its rows against the seed)."""
    from jaxdem.studies.sweep.outputs import point_result, rows_of, write_outputs

    r = resolve(_cfg(N=40))
    spec, *_ = build(r)
    t = np.arange(0.0, 40.0, 0.5)
    up = np.floor(0.4 * t).astype(int)
    down = np.floor(0.2 * t).astype(int)
    fs = np.zeros((len(t), 2, 3), int)
    fs[:, 0, 0], fs[:, 1, 0] = up, 0  # wheat takes every exit up, chaff none
    fs[:, 0, 1], fs[:, 1, 1] = 0, down
    flow = np.stack([up, down, up + down], axis=1)
    ru = {"warmup": 5.0, "n_blocks": None}
    res = point_result(spec, t, flow, ru, nu=0.5, flow_species=fs, species=r["species"], counts=r["channel"]["N_species"])
    assert res["R_up_wheat"] == pytest.approx(2 * res["R_up"], rel=1e-9)  # 20 of the 40 grains
    assert res["R_up_chaff"] == 0 and res["R_down_chaff"] == pytest.approx(2 * res["R_down"], rel=1e-9)
    rows = rows_of([{"seed": 0}, {"seed": 1}], [res, res])
    assert "R_net_err_chaff" in rows[0]
    write_outputs(tmp_path, rows, {"seed": [0, 1]}, {}, [], 1.0)
    assert (tmp_path / "R_net_species.png").exists() and (tmp_path / "R_net.png").exists()

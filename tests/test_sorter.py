"""The micro-sorter: geometry tables, exits and masked re-insertion, frames, flow physics."""

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import run
from jaxdem.engine import step as stp
from jaxdem.engine import walls as wl
from jaxdem.observe import flows as observe
from jaxdem.scene import geometry as geo
from jaxdem.scene.build import build
from jaxdem.scene.channel import resolve
from jaxdem.scene.pour import pour, pour_key
from jaxdem.scene.reader import ConfigError
from jaxdem.studies.sorter import run_sorter


def test_area_fraction_table_5_1():
    phi = math.radians(30)
    for N, eta in [(150, 0.325), (200, 0.434), (250, 0.542)]:
        assert geo.area_fraction(N, 30, 8, phi) == pytest.approx(eta, abs=5e-4)
        assert geo.n_for_area_fraction(eta, 30, 8, phi) == pytest.approx(N, abs=1)


def test_taper_table_5_2_keeps_H_and_eta():
    H = geo.sorter_length(30, 8, math.radians(30))
    assert H == pytest.approx(19.05, abs=0.01)  # "H ~ 19 d for U = 30, L = 8, phi = 30"
    eta = geo.area_fraction(250, 30, 8, math.radians(30))
    for N, phi_deg, U in [(105, 0.0, 8), (168, 15.0, 18), (250, 30.0, 30), (360, 45.0, 46), (540, 60.0, 74)]:
        phi = math.radians(phi_deg)
        ch = geo.micro_sorter(L=8, phi_deg=phi_deg, H=H)
        assert ch.H == pytest.approx(H)
        assert ch.U == pytest.approx(U, abs=0.5)  # the table rounds U to whole diameters
        # the table's N follow from eq. 5.4 at its (rounded) U, at the baseline eta; to
        # +-1 grain except the 45 deg row, whose N = 360 is 1.6 % above eq. 5.4's 354
        assert geo.n_for_area_fraction(eta, U, 8, phi, H=H) == pytest.approx(N, rel=0.017, abs=1)


def test_side_walls_follow_the_taper():
    ch = geo.micro_sorter()
    side = [w for w in ch.walls if w[0].name == "side+"][0]
    v = np.asarray(side[1].vertices)
    for x in (2.0, 9.0, 17.0):  # interior points: the foot of the perpendicular is on the wall
        y = geo.half_width(x, 8.0, math.radians(30))
        # the grain at (x, y - 0.5, 1) touches the wall: distance 0.5
        foot, n, d = wl.foot_point(side[0], jd.make_params(jd.SceneSpec(n=1, walls=(side[0],)), walls=(side[1],)).walls[0],
                                   jnp.asarray([[x, y - 0.5 / math.cos(math.radians(30)), 1.0]]),
                                   jnp.zeros(3))
        assert float(d[0]) == pytest.approx(0.5, abs=1e-9)
    assert v[:, 0].min() == 0.0 and v[:, 0].max() == pytest.approx(ch.H)


def _sorter_scene(N=120, hz=8.0, theta_deg=1.0, frame="drive", duration=None, seed=0, A=2.0):
    cfg = resolve({"channel": {"N": N, "frequency_hz": hz, "theta_deg": theta_deg, "A": A},
                          "scene": {"frame": frame, "seed": seed}})
    spec, params, ch, N, nu = build(cfg)
    pos = geo.pour_lattice(ch, N, z0=0.6, seed=seed)
    st = jd.make_state(spec, pos=pos, seed=seed)
    return cfg, spec, params, ch, st


def test_exits_conserve_grains_and_insertions_never_overlap():
    """N_active + N_waiting = N at every step, counts are exact, no inserted grain overlaps
    another grain or a wall."""
    cfg, spec, params, ch, st = _sorter_scene(N=150, hz=10.0)
    # send the grains nearest each end out through it, so exits happen at once
    x = np.asarray(st.pos[:, 0])
    vx = np.where(x < 2.5, -3.0, np.where(x > ch.H - 2.5, 3.0, 0.0))
    st = dataclasses.replace(st, vel=st.vel.at[:, 0].set(jnp.asarray(vx)))
    st = stp.prepare(spec, params, st)
    step = __import__("jax").jit(stp.step, static_argnums=0)
    prev_active, prev_pos = np.asarray(st.active), np.asarray(st.pos)
    n_checked_inserts = 0
    walls = list(zip(spec.walls, params.walls))
    for _k in range(1500):
        st = step(spec, params, st)
        act = np.asarray(st.active)
        pos = np.asarray(st.pos)
        f = st.flow
        waiting = int((~act).sum())
        assert act.sum() + waiting == spec.n
        assert int(f.up) + int(f.down) == int(f.inserted) + waiting
        new = act & (~prev_active | (np.linalg.norm(pos - prev_pos, axis=1) > 0.5))
        R = np.asarray(st.radius)
        for i in np.where(new)[0]:
            n_checked_inserts += 1
            others = act & (np.arange(spec.n) != i)
            d = np.linalg.norm(pos[others] - pos[i], axis=1)
            assert (d >= (R[i] + R[others]) - 1e-12).all()
            for ws, wp in walls:
                _, _, dw = wl.foot_point(ws, wp, jnp.asarray(pos[i:i + 1]), jnp.zeros(3))
                assert float(dw[0]) >= R[i] - 1e-12
            # inserted inside the lab-frame block, shifted into the channel frame
            y_w = float(params.drive.displacement(st.t)[1])
            lo, hi = np.array(spec.exits.insert_lo), np.array(spec.exits.insert_hi)
            p_lab = pos[i] + np.array([0.0, y_w, 0.0])
            assert (p_lab >= lo - 1e-12).all() and (p_lab <= hi + 1e-12).all()
        prev_active, prev_pos = act, pos
    assert int(st.flow.up) + int(st.flow.down) > 0, "no grain exited: the test saw nothing"
    assert n_checked_inserts > 0


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_inserted_grains_are_at_rest_in_the_lab_frame():
    cfg, spec, params, ch, st = _sorter_scene(N=60, hz=10.0)
    st = stp.prepare(spec, params, st)
    # force one grain out of the bottom end
    st = dataclasses.replace(st, pos=st.pos.at[0, 0].set(-0.2))
    st2 = stp.step(spec, params, st)
    assert int(st2.flow.down) == 1 and int(st2.flow.inserted) == 1
    v_in = np.asarray(st2.vel[0])
    v_wall = np.asarray(params.drive.velocity(st2.t))
    np.testing.assert_allclose(v_in, -v_wall, atol=1e-12)  # lab-frame rest = -y_w'(t) here
    assert abs(v_wall[1]) > 0.5


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_lab_frame_and_channel_frame_agree():
    """Moving walls in the lab vs static walls plus the pseudo-force -m y_w'' (exact in
    the continuum): the two discretisations differ by O(dt^2) and converge together."""
    _, spec_c, p_c, ch, st_c = _sorter_scene(N=80, hz=8.0, frame="drive")
    _, spec_l, p_l, _, st_l = _sorter_scene(N=80, hz=8.0, frame="lab")
    assert all(w.moving for w in spec_l.walls) and not any(w.moving for w in spec_c.walls)
    spec_c = spec_c.replace(exits=None)
    spec_l = spec_l.replace(exits=None)
    # the same grains: lab velocity = channel velocity + wall velocity (zero displacement at t=0)
    v_w0 = np.asarray(p_c.drive.velocity(0.0))
    st_l = dataclasses.replace(st_l, vel=st_c.vel + v_w0)
    T = 0.5
    errs = []
    for dt in (5e-4, 2.5e-4):
        n = int(round(T / dt))
        pc = p_c.replace(dt=dt)
        pl = p_l.replace(dt=dt)
        sc, _ = run.simulate(spec_c, pc, st_c, n, chunk_steps=n, check_dt_first=False)
        sl, _ = run.simulate(spec_l, pl, st_l, n, chunk_steps=n, check_dt_first=False)
        y_w = np.asarray(p_c.drive.displacement(T))
        errs.append(np.max(np.abs(np.asarray(sl.pos) - (np.asarray(sc.pos) + y_w))))
    assert errs[0] < 1e-5, errs
    assert errs[1] < errs[0] / 2.5, errs  # second order: ~4x per halving


def test_flow_rates_block_errors():
    t = np.linspace(0, 200, 401)
    up = np.floor(0.5 * t)  # 0.5 exits per time unit
    down = np.floor(0.25 * t)
    r = observe.flow_rates(t, up, down, N=100, warmup=50)
    assert r["R_up"] == pytest.approx(0.005, rel=0.02)
    assert r["R_down"] == pytest.approx(0.0025, rel=0.02)
    assert r["R_net"] == pytest.approx(0.0025, rel=0.05)
    assert 0 <= r["R_up_err"] < 0.001
    with pytest.raises(ValueError, match="warm-up"):
        observe.flow_rates(t, up, down, N=100, warmup=500)


def test_bad_channel_config_names_the_field():
    with pytest.raises(ConfigError, match="channel.frequncy_hz.*frequency_hz"):
        resolve({"channel": {"frequncy_hz": 5, "N": 10}})
    with pytest.raises(ConfigError, match="channel.N"):
        resolve({"channel": {"frequency_hz": 5}})
    with pytest.raises(ConfigError, match="run.warmup"):
        resolve({"channel": {"frequency_hz": 5, "N": 10}, "scene": {"duration": 50}, "run": {"warmup": 100}})


def _flow(N, hz, theta_deg, duration, warmup, kind="micro_sorter", L=8.0, H=None, seed=0, A=2.0, tmp=None):
    cfg = {"channel": {"kind": kind, "N": N, "frequency_hz": hz, "theta_deg": theta_deg, "L": L, "A": A},
           "scene": {"duration": duration, "seed": seed},
           "run": {"warmup": warmup, "progress": False, "pour_max_time": 10.0, "n_blocks": 8}}
    if H is not None:
        cfg["channel"]["H"] = H
    s = run_sorter(cfg, out_dir=tmp, log=lambda *a: None)
    return s["flow"]


@pytest.mark.slow
def test_parallel_channel_at_zero_incline_has_zero_net_flow(tmp_path):
    """Sec. 4.3: with parallel walls and theta = 0 the two ends see the same flow."""
    f = _flow(105, 8.0, 0.0, 80.0, 20.0, kind="parallel", H=19.05, tmp=tmp_path)
    assert f["n_up"] + f["n_down"] > 40, f
    assert abs(f["R_net"]) <= 3 * f["R_net_err"] + 1e-4, f


@pytest.mark.slow
def test_inclined_parallel_channel_drains_downward(tmp_path):
    f = _flow(105, 8.0, 3.0, 80.0, 20.0, kind="parallel", H=19.05, tmp=tmp_path)
    assert f["R_down"] > f["R_up"] + 3 * f["R_net_err"], f


@pytest.mark.slow
def test_baseline_net_flow_changes_sign_between_2_and_10_hz(tmp_path):
    """The thesis baseline (N = 250, A = 2, theta = 1 deg, phi = 30 deg) has a critical
    frequency (Fig. 5.4): at 2 Hz the incline wins and the net flow is down (R_net < 0 by
    more than 3 sigma), at 10 Hz the taper's sorting wins and it is up (R_net > 0 by
    more than 3 sigma), with the upward flow grown several-fold.  The incline alone would
    give R_net < 0 at both; a drive, exit or counting error would break the sign change.
    The same poured state and compiled program serve both runs (only the frequency
    differs).  300-unit runs give -5.5e-3 and +8.4e-3 (docs/results/thesis.md)."""
    f2 = _flow(250, 2.0, 1.0, 60.0, 20.0, tmp=tmp_path / "2hz")
    f10 = _flow(250, 10.0, 1.0, 60.0, 20.0, tmp=tmp_path / "10hz")
    print("2 Hz:", f2, "\n10 Hz:", f10)
    assert f2["n_down"] > 20 and f10["n_up"] > 20, (f2, f10)
    assert f2["R_net"] + 3 * f2["R_net_err"] < 0, f2
    assert f10["R_net"] - 3 * f10["R_net_err"] > 0, f10
    assert f10["R_up"] > 5 * f2["R_up"] + 3 * f10["R_up_err"], (f2, f10)


def test_default_insertion_block_stays_inside_the_walls_at_every_phase():
    """Baseline: the lab-fixed block, shifted by -y_w(t) into the channel frame, keeps a
    grain radius clear of both side walls for every phase of A = 2 (and of A = 2.5)."""
    for A in (2.0, 2.5):
        ch = geo.micro_sorter()
        lo, hi = np.array(ch.exits.insert_lo), np.array(ch.exits.insert_hi)
        for y_w in np.linspace(-A, A, 41):
            for x in (lo[0], hi[0]):
                half = geo.half_width(x, ch.L, ch.phi)
                ymax = max(abs(lo[1] - y_w), abs(hi[1] - y_w))
                # perpendicular distance to the slanted wall exceeds R = 0.5
                assert (half - ymax) * math.cos(ch.phi) > 0.5
        assert lo[2] > 0.5 and hi[2] < ch.wall_height - 0.5


def test_pouring_is_cached_by_content(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXDEM_CACHE_DIR", str(tmp_path / "c"))
    cfg = resolve({"channel": {"N": 40, "frequency_hz": 5.0}, "run": {"pour_max_time": 6.0}})
    spec, params, ch, N, nu = build(cfg)
    logs = []
    p1 = pour(cfg, spec, params, ch, N, log=logs.append)
    p2 = pour(cfg, spec, params, ch, N, log=logs.append)
    assert "reusing" in logs[-1] and "reusing" not in logs[0]
    np.testing.assert_array_equal(p1["pos"], p2["pos"])
    assert len(list((tmp_path / "c").glob("pour_*.npz"))) == 1
    # a different scene content gets its own entry; the frequency does not matter
    cfg2 = resolve({"channel": {"N": 40, "frequency_hz": 9.0}, "run": {"pour_max_time": 6.0}})
    assert pour_key(cfg2, N) == pour_key(cfg, N)
    cfg3 = resolve({"channel": {"N": 40, "frequency_hz": 5.0, "theta_deg": 2.0}, "run": {"pour_max_time": 6.0}})
    assert pour_key(cfg3, N) != pour_key(cfg, N)
    # settled: grains rest on the base inside the chamber
    pos = p1["pos"]
    assert (pos[:, 2] < 1.6).all() and (pos[:, 0] > 0).all() and (pos[:, 0] < ch.H).all()


def test_ctrl_c_keeps_what_was_computed(tmp_path, monkeypatch):
    """An interrupt after the second chunk: flow.csv holds every record so far and
    summary.json says 'interrupted', with the counts and the time reached."""
    calls = {"n": 0}

    def boom(self, done, note=None):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt

    from jaxdem.output.progress import Progress

    monkeypatch.setattr(Progress, "update", boom)
    cfg = {"channel": {"N": 40, "frequency_hz": 8.0}, "scene": {"duration": 6.0},
           "run": {"warmup": 1.0, "chunk_time": 1.0, "record_interval": 0.5, "pour_max_time": 4.0}}
    with pytest.raises(KeyboardInterrupt):
        run_sorter(cfg, out_dir=tmp_path, log=lambda *a: None)
    import csv
    import json

    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "interrupted"
    assert s["simulated_time"] == pytest.approx(2.0)
    rows = list(csv.reader(open(tmp_path / "flow.csv")))
    assert len(rows) == 1 + 4  # header + 2 chunks of 2 records
    assert float(rows[-1][0]) == pytest.approx(2.0)
    assert (tmp_path / "flow.png").exists()

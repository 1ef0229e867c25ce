"""``channel.side_walls``: the chamber's slanted side walls end at its ends ("finite", the
thesis's trapezoid: rectangles from x = 0 to H) or go on past them ("planes", as a LAMMPS
deck's ``wall/gran/region plane``).

Known answers, for the right wall y = L/2 + x tan(phi) of the baseline chamber:

* a plane's distance is d = (L/2 + x tan(phi) - y) cos(phi), its normal (sin phi, -cos phi, 0);
* where that foot point lies on the rectangle, the finite wall gives the same d and normal;
* where it lies past the narrow end (x_foot = x - d sin(phi) < 0), the finite wall's
  closest point is on its edge x = 0, y = L/2: d = |(x, y - L/2)|.

The two differ only for grains within R sin(phi) of an end, which is where the exits are
counted: the reason the flows of the two geometries differ at high frequency
(experiments/wall_models.py --planes, the LAMMPS comparison on the validation page).
"""

import math

import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import walls as wl
from jaxdem.scene import ConfigError, resolve_channel
from jaxdem.scene.build import build
from jaxdem.scene.pour import pour_key
from jaxdem.studies.fingerprint import scene_fingerprint
from jaxdem.studies.sorter import modelling_choices


def _chamber(side_walls=None, **ch):
    jd.setup_jax()
    c = {"N": 250, "frequency_hz": 8.0, **ch}
    if side_walls is not None:
        c["side_walls"] = side_walls
    rcfg = resolve_channel({"channel": c})
    spec, params, channel, _, _ = build(rcfg)
    return rcfg, spec, params, channel


def _side(spec, params, name):
    k = [w.name for w in spec.walls].index(name)
    return spec.walls[k], params.walls[k]


def _foot(ws, wp, p):
    shift, _ = wl.offset(ws, wp, 0.0)
    foot, n, d = wl.foot_point(ws, wp, np.asarray(p, dtype=np.float64), shift)
    return np.asarray(foot), np.asarray(n), np.asarray(d)


def test_the_planes_are_the_rectangles_planes_inside_and_go_on_past_the_ends():
    _, sf, pf, ch = _chamber()
    _, sp, pp, _ = _chamber("planes")
    assert [w.kind for w in sf.walls] == ["plane", "polygon", "polygon", "plane"]
    assert [w.kind for w in sp.walls] == ["plane", "plane", "plane", "plane"]
    L, H, phi = ch.L, ch.H, ch.phi
    t, s, c = math.tan(phi), math.sin(phi), math.cos(phi)
    rng = np.random.default_rng(0)
    # grains inside the chamber whose foot points lie on the rectangles
    x = rng.uniform(1.0, H - 1.0, 64)
    z = rng.uniform(0.5, 5.5, 64)
    y = (L / 2 + x * t) - rng.uniform(0.3, 2.0, 64)
    p = np.stack([x, y, z], axis=1)
    d_closed = (L / 2 + x * t - y) * c
    for name, sign in (("side+", 1.0), ("side-", -1.0)):
        q = p * np.array([1.0, sign, 1.0])
        _, nf, df = _foot(*_side(sf, pf, name), q)
        _, npl, dpl = _foot(*_side(sp, pp, name), q)
        np.testing.assert_allclose(dpl, d_closed, rtol=1e-12)
        np.testing.assert_allclose(df, d_closed, rtol=1e-12)
        np.testing.assert_allclose(npl, np.broadcast_to([s, -sign * c, 0.0], npl.shape), atol=1e-12)
        np.testing.assert_allclose(nf, npl, atol=1e-12)
    # a grain at the narrow end whose plane foot point lies past it (x_foot < 0)
    q = np.array([[0.1, L / 2 - 0.35, 2.0], [-0.2, L / 2 - 0.2, 3.0]])
    _, nf, df = _foot(*_side(sf, pf, "side+"), q)
    _, npl, dpl = _foot(*_side(sp, pp, "side+"), q)
    d_plane = (L / 2 + q[:, 0] * t - q[:, 1]) * c
    assert np.all(q[:, 0] - d_plane * s < 0)
    np.testing.assert_allclose(dpl, d_plane, rtol=1e-12)
    edge = np.hypot(q[:, 0], q[:, 1] - L / 2)  # the rectangle's edge x = 0, y = L/2
    np.testing.assert_allclose(df, edge, rtol=1e-12)
    np.testing.assert_allclose(nf[:, :2], -np.stack([-q[:, 0], L / 2 - q[:, 1]], axis=1) / edge[:, None], atol=1e-12)
    assert np.all(np.abs(df - dpl) > 5e-3) and np.all(np.abs(nf[:, 0] - npl[:, 0]) > 0.2)  # they differ there


def test_the_key_is_recorded_and_checked():
    rf, _, _, chf = _chamber()
    rp, _, _, chp = _chamber("planes")
    assert rf["channel"]["side_walls"] == "finite"
    assert modelling_choices(rf, chf)["side_walls"] == "finite"
    assert modelling_choices(rp, chp)["side_walls"] == "planes"
    # the default adds nothing to the pour's cache key or the --from fingerprint, so the
    # pours and states of scenes that do not name it still match
    rf_old = {**rf, "channel": {k: v for k, v in rf["channel"].items() if k != "side_walls"}}
    assert pour_key(rf, 250) == pour_key(rf_old, 250) != pour_key(rp, 250)
    gf, gp = scene_fingerprint(rf, chf)["geometry"], scene_fingerprint(rp, chp)["geometry"]
    assert "channel.side_walls" not in gf and gp["channel.side_walls"] == "planes"
    assert gf["walls.side+"]["kind"] == "polygon" and gp["walls.side+"]["kind"] == "plane"
    # the parallel channel takes it too
    _, spar, _, _ = _chamber("planes", kind="parallel", N=105)
    assert [w.kind for w in spar.walls][1:3] == ["plane", "plane"]


@pytest.mark.parametrize("ch, words", [
    ({"side_walls": "plane"}, ["channel.side_walls", "did you mean 'planes'"]),
    ({"side_walls": True}, ["channel.side_walls", "'finite', 'planes'"]),
    ({"kind": "zigzag", "k": 2, "side_walls": "planes"}, ["channel.side_walls", "leave side_walls out"]),
])
def test_bad_side_walls_name_the_key(ch, words):
    with pytest.raises(ConfigError) as e:
        resolve_channel({"channel": {"N": 250, "frequency_hz": 8.0, **ch}})
    for w in words:
        assert w in str(e.value)


@pytest.mark.parametrize("lid", [True, False])
def test_without_a_lid_a_grain_thrown_above_the_walls_flies_and_falls_back(lid):
    """A grain launched straight up from z = 1 at v = sqrt(2 g (h + 2 - 1)), no drive: with
    a lid it bounces off it; without one the domain's top is a wall height above the walls
    (2 h + 1), so the grain rises to the ballistic apex h + 2 (to O(dt)), above the walls,
    and falls back with no guard stop."""
    from jaxdem.engine import run as rn
    from jaxdem.scene.build import channel_state

    rcfg, spec, params, ch = _chamber(N=1, A=0.0, frequency_hz=0.0, lid=lid, theta_deg=0.0)
    h = ch.wall_height
    assert spec.domain_hi[2] == pytest.approx((h if lid else 2 * h) + 1.0)
    g = float(np.linalg.norm(np.asarray(params.gravity)))
    v0 = math.sqrt(2 * g * (h + 2 - 1.0))
    st = channel_state(rcfg, spec, np.array([[ch.H / 2, 0.0, 1.0]]), vel=np.array([[0.0, 0.0, v0]]))
    n = int(round(2 * v0 / g / float(params.dt) / 100)) * 100
    st, rec = rn.simulate(spec, params, st, n, record_every=10, observables=("t", "pos"))
    z = np.asarray(rec["pos"])[:, 0, 2]
    if lid:
        assert z.max() < h - 0.5 + 0.05  # the lid (at h) turns the grain one radius below it, less the overlap
    else:
        assert z.max() == pytest.approx(h + 2, abs=v0 * 10 * float(params.dt))
        assert z[-1] < 1.5  # back down

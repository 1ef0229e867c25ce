"""``channel.shoulders``: the one chamber with the next chamber's shoulders across its wide
end, as it sits in a tree chain (jaxdem.scene.zigzag), so that a grain leaves upward only
through a neck of width L.

Known answers:

* the two walls are the planes x = H over L/2 <= |y| <= U/2, facing the chamber (normal
  -x): a grain in front of one at x = H - s sees d = s;
* they are the walls the k = 2 tree puts at the first shoulder, and a grain thrown at one
  follows the same path in both scenes (agreement between implementations);
* a grain thrown up the chamber outside the neck comes back, one inside it leaves (an exit
  "up"), and without shoulders both leave.
"""

import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import run as rn
from jaxdem.engine import walls as wl
from jaxdem.scene import ConfigError, resolve_channel
from jaxdem.scene.build import build, channel_state
from jaxdem.scene.pour import pour_key
from jaxdem.studies.fingerprint import scene_fingerprint
from jaxdem.studies.sorter import modelling_choices

RTOL = {"float64": 1e-10, "float32": 1e-4}


def _scene(dtype="float64", **ch):
    jd.setup_jax()
    c = {"N": 1, "frequency_hz": 0.0, "A": 0.0, "theta_deg": 0.0, **ch}
    rcfg = resolve_channel({"channel": c, "scene": {"dtype": dtype}})
    spec, params, channel, _, _ = build(rcfg)
    return rcfg, spec, params, channel


def _wall(spec, params, name):
    k = [w.name for w in spec.walls].index(name)
    return spec.walls[k], params.walls[k]


def _throw(rcfg, spec, params, y, z=5.0, v=1.0, back=2.0, time=2.5):
    """One grain from (H - back, y, z) at speed v along +x, no drive, no tilt: its x and
    v_x over ``time`` and the exits counted."""
    H = float(rcfg["channel"]["H_resolved"])
    st = channel_state(rcfg, spec, np.array([[H - back, y, z]]), vel=np.array([[v, 0.0, 0.0]]))
    n = int(round(time / float(params.dt) / 40)) * 40
    st, rec = rn.simulate(spec, params, st, n, record_every=40, observables=("t", "pos", "vel"))
    return np.asarray(rec["pos"])[:, 0], np.asarray(rec["vel"])[:, 0], int(st.flow.up), int(st.flow.down)


def test_the_shoulders_are_the_planes_x_H_over_the_wide_end_facing_the_chamber():
    rcfg, spec, params, ch = _scene(shoulders=True)
    _, s0, _, _ = _scene()
    assert [w.name for w in spec.walls] == [w.name for w in s0.walls[:3]] + ["shoulder+", "shoulder-"] + ["lid"]
    H, L, U = ch.H, ch.L, ch.U
    rng = np.random.default_rng(1)
    for name, sign in (("shoulder+", 1.0), ("shoulder-", -1.0)):
        ws, wp = _wall(spec, params, name)
        s = rng.uniform(0.05, 0.45, 32)
        p = np.stack([H - s, sign * rng.uniform(L / 2 + 0.6, U / 2 - 0.6, 32), rng.uniform(0.5, 5.5, 32)], axis=1)
        shift, _ = wl.offset(ws, wp, 0.0)
        _, n, d = wl.foot_point(ws, wp, p, shift)
        np.testing.assert_allclose(np.asarray(d), s, rtol=1e-12)
        np.testing.assert_allclose(np.asarray(n), np.broadcast_to([-1.0, 0.0, 0.0], (32, 3)), atol=1e-12)
    # the k = 2 tree's first shoulders are the same walls
    _, sz, pz, _ = _scene(kind="zigzag", k=2, start="poured")
    for name in ("shoulder+", "shoulder-"):
        np.testing.assert_allclose(_wall(spec, params, name)[1].vertices, _wall(sz, pz, name + ".1")[1].vertices,
                                   rtol=1e-14)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_a_grain_thrown_at_a_shoulder_comes_back_as_from_the_chain_s(dtype):
    """Thrown at the wide end outside the neck (y = (L + U) / 4), the grain bounces back
    off the shoulder, as the same grain in the first chamber of a k = 2 tree does."""
    rcfg, spec, params, ch = _scene(dtype, shoulders=True)
    y = (ch.L + ch.U) / 4
    x, vx, up, down = _throw(rcfg, spec, params, y)
    rz, sz, pz, _ = _scene(dtype, kind="zigzag", k=2, start="poured")
    rz["channel"]["H_resolved"] = ch.H  # the throw's start is measured from the first chamber's wide end
    xz, vxz, upz, _ = _throw(rz, sz, pz, y)
    assert (up, down, upz) == (0, 0, 0)
    assert x[:, 0].max() < ch.H and vx[-1, 0] < -0.3  # it came back, with a restitution well below 1
    assert -vx[-1, 0] < 1.0
    np.testing.assert_allclose(x, xz, rtol=RTOL[dtype], atol=RTOL[dtype])
    np.testing.assert_allclose(vx, vxz, rtol=RTOL[dtype], atol=RTOL[dtype])


def test_the_neck_lets_a_grain_out_and_without_shoulders_the_wide_end_does():
    rs, ss, ps, ch = _scene(shoulders=True)
    r0, s0, p0, _ = _scene()
    y_out = (ch.L + ch.U) / 4
    assert _throw(rs, ss, ps, 0.0)[2] == 1  # through the neck of width L
    assert _throw(r0, s0, p0, y_out)[2] == 1  # no shoulder: the whole wide end is open
    assert _throw(rs, ss, ps, y_out)[2] == 0


def test_the_key_is_recorded_and_checked():
    rs, _, _, chs = _scene(shoulders=True, N=250)
    r0, _, _, ch0 = _scene(N=250)
    assert modelling_choices(rs, chs)["shoulders"] is True and modelling_choices(r0, ch0)["shoulders"] is False
    # the default adds nothing to the pour's key or the --from fingerprint: older pours still match
    r_old = {**r0, "channel": {k: v for k, v in r0["channel"].items() if k != "shoulders"}}
    assert pour_key(r0, 250) == pour_key(r_old, 250) != pour_key(rs, 250)
    g0, gs = scene_fingerprint(r0, ch0)["geometry"], scene_fingerprint(rs, chs)["geometry"]
    assert "channel.shoulders" not in g0 and gs["channel.shoulders"] is True and "walls.shoulder+" in gs


@pytest.mark.parametrize("ch, words", [
    ({"kind": "zigzag", "k": 2, "shoulders": True}, ["channel.shoulders", "its own shoulders", "remove it"]),
    ({"kind": "parallel", "N": 100, "shoulders": True}, ["channel.shoulders", "no wide end"]),
    ({"shoulders": "yes"}, ["channel.shoulders"]),
])
def test_bad_shoulders_name_the_key(ch, words):
    with pytest.raises(ConfigError) as e:
        resolve_channel({"channel": {"N": 250, "frequency_hz": 8.0, **ch}})
    for w in words:
        assert w in str(e.value)

"""The zigzag (Christmas tree) channel of Fig. 1.1 (jaxdem.scene.zigzag) and the segregation
measures (jaxdem.observe.segregation): known answers for the geometry, the feed block, one
shoulder contact through the engine, and the measures on synthetic records."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import walls as wl
from jaxdem.engine.contact.geometry import hertz_prefactor
from jaxdem.observe import segregation as sg
from jaxdem.scene import geometry as geo
from jaxdem.scene import zigzag as zz

jax.config.update("jax_enable_x64", True)

T30 = math.tan(math.radians(30.0))


def _wall_distances(ch, pts):
    """(W, P) distances from the points (P, 3) to every wall of the channel."""
    x = jnp.asarray(pts, dtype=jnp.float64)
    return np.array([np.asarray(wl.foot_point(ws, wp, x, jnp.zeros(3))[2]) for ws, wp in ch.walls])


def _names(ch):
    return [ws.name for ws, _ in ch.walls]


# ---------------------------------------------------------------------------- geometry


@pytest.mark.parametrize("k", [1, 4])
def test_wall_count_and_names(k):
    tree = zz.zigzag_channel(k=k)
    names = _names(tree)
    assert len(names) == 1 + 2 * k + 2 * (k - 1) + 1
    assert names[0] == "base" and names[-1] == "lid"
    assert sum(n.startswith("side") for n in names) == 2 * k
    assert sum(n.startswith("shoulder") for n in names) == 2 * (k - 1)
    assert len(set(names)) == len(names)
    assert len(zz.zigzag_channel(k=k, lid=False).walls) == len(names) - 1
    sh = zz.zigzag_channel(k=k, variant="shifted")
    # right side: two partial teeth and k - 1 whole ones, k shoulders; left side as the tree
    assert sum(n.startswith("side+") for n in _names(sh)) == k + 1
    assert sum(n.startswith("shoulder+") for n in _names(sh)) == k
    assert sum(n.startswith("side-") for n in _names(sh)) == k
    assert tree.name == "zigzag_tree" and sh.name == "zigzag_shifted"
    Hc = (30.0 - 8.0) / (2 * T30)
    for ch in (tree, sh):
        assert ch.k == k and ch.chamber_H == pytest.approx(Hc) and ch.H == pytest.approx(k * Hc)
        assert ch.exits.lo == 0.0 and ch.exits.hi == pytest.approx(k * Hc)
        np.testing.assert_allclose(zz.chamber_edges(ch), np.arange(k + 1) * Hc)
        assert ch.area == pytest.approx(0.5 * (30.0 + 8.0) * k * Hc)


def test_given_chamber_length_sets_U():
    ch = zz.zigzag_channel(k=3, H=10.0, L=8.0, phi_deg=30.0)
    assert ch.chamber_H == 10.0 and ch.H == pytest.approx(30.0)
    assert ch.U == pytest.approx(8.0 + 2 * 10.0 * T30)


@pytest.mark.parametrize("variant", ["tree", "shifted"])
def test_half_width_formula_and_walls(variant):
    k, L, U = 3, 8.0, 30.0
    ch = zz.zigzag_channel(k=k, variant=variant)
    Hc = ch.chamber_H
    off = 0.5 * Hc if variant == "shifted" else 0.0
    x = np.concatenate([j * Hc + np.array([0.1, 0.37, 0.6, 0.9]) * Hc for j in range(k)])
    wm, wp = zz.half_widths(ch, x)
    np.testing.assert_allclose(wm, L / 2 + (x - np.floor(x / Hc) * Hc) * T30, rtol=1e-12)
    np.testing.assert_allclose(wp, L / 2 + np.mod(x - off, Hc) * T30, rtol=1e-12)
    assert np.all((wm >= L / 2) & (wm <= U / 2) & (wp >= L / 2) & (wp <= U / 2))
    # the walls themselves: (x, +-w, z) lies on a side wall, and a point 0.3 inside is
    # 0.3 cos(phi) from the nearest wall
    z = np.full_like(x, 3.0)
    for sgn, w in ((+1, wp), (-1, wm)):
        on = _wall_distances(ch, np.column_stack([x, sgn * w, z]))
        np.testing.assert_allclose(on.min(axis=0), 0.0, atol=1e-9)
        near = _wall_distances(ch, np.column_stack([x, sgn * (w - 0.3), z]))
        np.testing.assert_allclose(near.min(axis=0), 0.3 * math.cos(math.radians(30.0)), rtol=1e-9)


@pytest.mark.parametrize("variant", ["tree", "shifted"])
def test_footprint(variant):
    k = 3
    ch = zz.zigzag_channel(k=k, variant=variant)
    Hc = ch.chamber_H
    mid = (np.arange(k) + 0.5) * Hc
    wm, wp = zz.half_widths(ch, mid)
    assert np.all(ch.footprint(mid, 0 * mid, inset=0.6))
    assert np.all(ch.footprint(mid, 0.9 * wp) & ch.footprint(mid, -0.9 * wm))
    assert not np.any(ch.footprint(mid, wp + 0.05) | ch.footprint(mid, -wm - 0.05))
    # the shoulders: just before one a grain sits in the wide end, just past it outside
    xs = [(j + (0.5 if (variant == "shifted" and s > 0) else 0.0)) * Hc for s in (1, -1) for j in range(1, k)]
    for x0, s in zip(xs, [1] * (k - 1) + [-1] * (k - 1)):
        y = s * (ch.L / 2 + 1.0)
        assert ch.footprint(x0 - 0.05, y) and not ch.footprint(x0 + 0.05, y)
        # inset counts the distance to the shoulder: 0.3 before it
        assert ch.footprint(x0 - 0.3, y, inset=0.2) and not ch.footprint(x0 - 0.3, y, inset=0.4)
    # the open ends
    assert not ch.footprint(-0.01, 0.0) and not ch.footprint(ch.H + 0.01, 0.0)
    assert not ch.footprint(0.3, 0.0, inset=0.4)


def test_one_chamber_tree_is_the_micro_sorter():
    ms = geo.micro_sorter()
    zc = zz.zigzag_channel(k=1)
    assert len(ms.walls) == len(zc.walls)
    for (s1, p1), (s2, p2) in zip(ms.walls, zc.walls):
        assert s1.name == s2.name.split(".")[0]
        assert (s1.kind, s1.n_vertices, s1.rectangle, s1.moving) == (s2.kind, s2.n_vertices, s2.rectangle, s2.moving)
        for a in ("origin", "normal", "vertices"):
            np.testing.assert_allclose(getattr(p1, a), getattr(p2, a), atol=1e-12)
    assert zc.exits == ms.exits
    for a in ("H", "U", "L", "phi", "theta", "wall_height", "gravity", "vib_direction", "domain_lo", "domain_hi"):
        assert getattr(zc, a) == pytest.approx(getattr(ms, a)), a
    X, Y = np.meshgrid(np.linspace(-1, ms.H + 1, 101), np.linspace(-16, 16, 97), indexing="ij")
    np.testing.assert_array_equal(zc.footprint(X, Y), ms.footprint(X, Y))


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match="channel.k"):
        zz.zigzag_channel(k=0)
    with pytest.raises(ValueError, match="channel.variant"):
        zz.zigzag_channel(variant="star")
    with pytest.raises(ValueError, match="channel.phi_deg"):
        zz.zigzag_channel(phi_deg=0.0)


# ---------------------------------------------------------------------------- the feed


@pytest.mark.parametrize("variant", ["tree", "shifted"])
@pytest.mark.parametrize("k,R", [(10, 0.5), (10, 1.0), (3, 1.0)])
def test_feed_block_clears_every_wall_at_both_extreme_phases(variant, k, R):
    A = 2.0
    ch = zz.zigzag_channel(k=k, variant=variant, A=A, R=R)
    lo, hi = np.array(ch.exits.insert_lo), np.array(ch.exits.insert_hi)
    assert np.all(hi > lo)
    assert lo[0] <= ch.H / 2 <= hi[0]  # over the channel centre
    g = [np.linspace(a, b, 9) for a, b in zip(lo, hi)]
    pts = np.stack(np.meshgrid(*g, indexing="ij"), axis=-1).reshape(-1, 3)
    for phase in (+A, -A):  # the lab-fixed block seen from the channel, displaced by -+A
        d = _wall_distances(ch, pts + np.array([0.0, phase, 0.0]))
        assert d.min() >= R - 1e-9, (phase, _names(ch)[int(np.argmin(d.min(axis=1)))])


def test_given_feed_blocks_are_checked():
    ch = zz.zigzag_channel(k=2)  # the centre x = Hc is a shoulder
    Hc = ch.chamber_H
    with pytest.raises(ValueError, match=r"channel.insert_lo/insert_hi.*narrow the block"):
        zz.zigzag_channel(k=2, insert_lo=(Hc - 3, -3.0, 1.5), insert_hi=(Hc + 3, 3.0, 4.5))
    # a block ending 0.3 before the shoulder (R = 0.5) but reaching past y = L/2
    with pytest.raises(ValueError, match="channel.insert_lo/insert_hi"):
        zz.zigzag_channel(k=2, insert_lo=(Hc - 5, -1.0, 1.5), insert_hi=(Hc - 0.3, 5.0, 4.5))
    ok = zz.zigzag_channel(k=2, insert_lo=(Hc - 5, -1.0, 1.5), insert_hi=(Hc - 1.0, 5.0, 4.5))
    assert ok.exits.insert_hi == (Hc - 1.0, 5.0, 4.5)
    with pytest.raises(ValueError, match="channel.insert_lo/insert_hi.*z must"):
        zz.zigzag_channel(k=2, insert_lo=(Hc - 3, -1.0, 0.2), insert_hi=(Hc + 3, 1.0, 4.5))
    with pytest.raises(ValueError, match="channel.insert_lo/insert_hi.*leaves the channel"):
        zz.zigzag_channel(k=2, insert_lo=(-1.0, -1.0, 1.5), insert_hi=(3.0, 1.0, 4.5))
    with pytest.raises(ValueError, match="channel.insert_lo/insert_hi"):
        zz.zigzag_channel(k=2, L=3.0, A=2.0)  # no default block fits


# ---------------------------------------------------------------------------- the engine


@pytest.mark.parametrize("variant", ["tree", "shifted"])
def test_a_grain_pressed_on_a_shoulder(variant):
    ch = zz.zigzag_channel(k=2, variant=variant)
    names = _names(ch)
    kw = names.index("shoulder+.1")
    xs = float(ch.walls[kw][1].vertices[0, 0])
    R, xi = 0.5, 0.01
    pos = [[xs - (R - xi), 0.25 * (ch.L + ch.U), 3.0]]  # in the wide end before the shoulder
    spec = jd.SceneSpec(n=1, normal="hertz", damping="none", tangential="none",
                        walls=tuple(w[0] for w in ch.walls))
    p = jd.make_params(spec, dt=1e-4, gravity=(0.0, 0.0, 0.0), hertz_k=1e5, walls=tuple(w[1] for w in ch.walls))
    st = jd.step.init_forces(spec, p, jd.make_state(spec, pos=pos, radius=R))
    F = np.asarray(st.force[0])
    K = float(hertz_prefactor(p, 0, 0, R))
    np.testing.assert_allclose(F, [-K * xi**1.5, 0.0, 0.0], rtol=1e-9, atol=1e-12)
    Fw = np.asarray(st.wall_force)
    np.testing.assert_allclose(Fw[kw], -F, rtol=1e-9)
    assert np.all(np.delete(Fw, kw, axis=0) == 0.0)


# ---------------------------------------------------------------------------- the measures


def _flow(per_step, T=11):
    """Cumulative (T, S, 3) counts from per-step increments (S, 3)."""
    inc = np.asarray(per_step)[None].repeat(T, axis=0)
    inc[0] = 0
    return np.cumsum(inc, axis=0)


def test_perfect_separation_at_the_outlets():
    t = np.arange(11.0)
    f = _flow([[0, 1, 1], [2, 0, 2]])  # species 0 leaves down, species 1 up
    pur = sg.outlet_purity(t, f, window=2.0)
    np.testing.assert_allclose(pur["centres"], np.arange(1.0, 10.0))
    np.testing.assert_array_equal(pur["down"], [[1.0, 0.0]] * 9)
    np.testing.assert_array_equal(pur["up"], [[0.0, 1.0]] * 9)
    np.testing.assert_array_equal(pur["down_n"], 2)
    np.testing.assert_array_equal(pur["up_n"], 4)
    assert np.all(np.isnan(pur["down_cum"][0])) and np.all(np.isnan(pur["up_cum"][0]))
    np.testing.assert_array_equal(pur["down_cum"][1:], [[1.0, 0.0]] * 10)
    rec = sg.recovery(t, f)
    assert np.all(np.isnan(rec["down"][0]))
    np.testing.assert_array_equal(rec["down"][1:], [[1.0, 0.0]] * 10)
    np.testing.assert_array_equal(rec["up"][1:], [[0.0, 1.0]] * 10)


def test_mixed_outlets_and_nan_before_the_first_exit():
    t = np.arange(11.0)
    f = _flow([[1, 3, 0], [1, 1, 0]])
    f[:4] = 0  # nothing leaves before t = 4 (counts from t = 4 on keep the same rates)
    f[4:] -= f[4].copy()
    pur = sg.outlet_purity(t, f, window=3.0)
    # windows ending at t = 3, 4 hold no exit; from t = 7 on they hold 3 steps of flow
    assert np.all(np.isnan(pur["down"][:2])) and np.all(np.isnan(pur["up"][:2]))
    np.testing.assert_allclose(pur["down"][-1], [0.75, 0.25])
    np.testing.assert_allclose(pur["up"][-1], [0.5, 0.5])
    rec = sg.recovery(t, f)
    assert np.all(np.isnan(rec["down"][:5]))
    np.testing.assert_allclose(rec["down"][-1], [0.75, 0.5])
    np.testing.assert_allclose(rec["up"][-1] + rec["down"][-1], 1.0)
    # counts since t[0]: a record starting later ignores what left before
    rec_late = sg.recovery(t[6:], f[6:])
    np.testing.assert_allclose(rec_late["down"][-1], [0.75, 0.5])
    assert np.all(np.isnan(rec_late["down"][0]))


def test_segregation_profile_and_index():
    X = 40.0
    n = 20
    x0 = (np.arange(n) + 0.5) * (X / 2) / n  # species 0 fills the low half evenly
    x1 = X / 2 + x0  # species 1 the high half
    sites = (np.arange(2 * n) + 0.5) * X / (2 * n)  # evenly mixed: species 0 1 1 0 0 1 1 0 ...
    species = np.r_[np.zeros(n, int), np.ones(n, int)]
    sep = np.r_[x0, x1]
    mix = np.r_[sites[0::4], sites[3::4], sites[1::4], sites[2::4]]
    pos = np.zeros((2, 2 * n, 3))
    pos[0, :, 0], pos[1, :, 0] = sep, mix
    active = np.ones((2, 2 * n), bool)
    S = sg.segregation_index(pos, active, species, X)
    np.testing.assert_allclose(S, [1.0, 0.0], atol=1e-12)
    pos_swap = pos.copy()
    pos_swap[0, :, 0] = np.r_[x1, x0]
    assert sg.segregation_index(pos_swap[:1], active[:1], species, X)[0] == pytest.approx(-1.0)
    M = sg.segregation_matrix(pos, active, species, X)
    np.testing.assert_allclose(M[:, 0, 1], S)
    np.testing.assert_allclose(M[:, 1, 0], -S)
    # no active grain of species 1: NaN
    act = active.copy()
    act[1, n:] = False
    assert np.isnan(sg.segregation_index(pos, act, species, X)[1])
    # the profile over 4 chambers of 10
    prof = sg.segregation_profile(pos, active, species, np.linspace(0.0, X, 5))
    np.testing.assert_array_equal(prof["counts"][0], [[10, 0], [10, 0], [0, 10], [0, 10]])
    np.testing.assert_array_equal(prof["concentration"][0], [[1, 0], [1, 0], [0, 1], [0, 1]])
    np.testing.assert_array_equal(prof["counts"][1], [[5, 5]] * 4)
    np.testing.assert_allclose(prof["concentration"][1], 0.5)
    prof = sg.segregation_profile(pos, act, species, [0.0, 20.0, 40.0, 50.0], n_species=3)
    assert prof["counts"].shape == (2, 3, 3)
    assert np.all(np.isnan(prof["concentration"][:, 2]))  # an empty chamber
    # with the zigzag's chambers
    ch = zz.zigzag_channel(k=4)
    edges = zz.chamber_edges(ch)
    p = np.zeros((1, 4, 3))
    p[0, :, 0] = (np.arange(4) + 0.5) * ch.chamber_H
    prof = sg.segregation_profile(p, np.ones((1, 4), bool), np.array([0, 0, 1, 1]), edges)
    np.testing.assert_array_equal(prof["counts"][0], [[1, 0], [1, 0], [0, 1], [0, 1]])


def test_shape_mismatches_name_the_argument():
    t = np.arange(5.0)
    f = np.zeros((5, 2, 3), int)
    with pytest.raises(ValueError, match="flow_species"):
        sg.recovery(t, f[:4])
    with pytest.raises(ValueError, match="flow_species"):
        sg.outlet_purity(t, f[:, :, :2], 1.0)
    with pytest.raises(ValueError, match="window"):
        sg.outlet_purity(t, f, 0.0)
    with pytest.raises(ValueError, match="^t "):
        sg.recovery(t[:, None], f)
    pos, active, species = np.zeros((3, 4, 3)), np.ones((3, 4), bool), np.array([0, 1, 0, 1])
    with pytest.raises(ValueError, match="active"):
        sg.segregation_index(pos, active[:, :3], species, 10.0)
    with pytest.raises(ValueError, match="species"):
        sg.segregation_profile(pos, active, species[:3], [0.0, 5.0, 10.0])
    with pytest.raises(ValueError, match="pos"):
        sg.segregation_index(pos[:, :, :2], active, species, 10.0)
    with pytest.raises(ValueError, match="edges"):
        sg.segregation_profile(pos, active, species, [5.0, 0.0])

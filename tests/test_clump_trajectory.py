"""A clump scene's trajectory: the component spheres with their clump and its orientation
(OVITO's x, y, z, w), and one row per clump in bodies.xyz / bodies.pvd, read back with
the library that wrote them; the clumps rebuilt from the bodies rows and their templates
give back the sphere rows; `jaxdem animate` draws a clump run."""

import copy
import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import clump_step
from jaxdem.output import clump_frames as cf
from jaxdem.output import trajectory as tr
from jaxdem.scene.build import build
from jaxdem.scene.channel import resolve
from jaxdem.scene.clumps import Template, line_template

RHO = 6.0 / math.pi


def _random_quaternions(rng, B):
    q = rng.normal(size=(B, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _clumps(rng, B=6):
    """B clumps, rods and bent triples alternating, at random orientations and velocities."""
    bent = Template.from_spheres([[0.0, 0.0, 0.0], [0.7, 0.0, 0.0], [0.0, 0.6, 0.2]], [0.5, 0.4, 0.45])
    kind = [k % 2 for k in range(B)]
    spec = jd.SceneSpec(n=3 * B, n_bodies=B)  # 3 spheres in each template
    pos = rng.uniform(1.0, 6.0, (B, 3))
    q = _random_quaternions(rng, B)
    vel, om = rng.normal(size=(B, 3)), rng.normal(size=(B, 3))
    st = clump_step.make_clump_state(spec, [line_template(2.0), bent], kind, pos, q=q, vel=vel, omega=om, density=RHO)
    return st, pos, q, vel, om, [line_template(2.0), bent], kind


@pytest.mark.parametrize("fmt", ["xyz", "vtk"])
def test_the_clump_rows_round_trip_and_rebuild_the_sphere_rows(tmp_path, fmt):
    spec, params, channel, _, _ = build(resolve({"channel": {"N": 12, "frequency_hz": 8.0}}))
    rng = np.random.default_rng(3)
    st, pos, q, vel, om, tpls, kind = _clumps(rng)
    act_b = np.array([True, True, False, True, True, True])
    active = act_b[np.asarray(st.bodies.of)]
    static = {"radius": np.asarray(st.radius), "mass": np.asarray(st.mass), "material": np.asarray(st.material),
              "bodies": cf.body_static(st.bodies, st.radius, st.material)}
    w = tr.TrajectoryWriter(tmp_path, fmt, spec, params, static, channel.domain_lo, channel.domain_hi)
    t = 0.137
    w.write(t, st.pos, st.vel, st.omega, active, q=st.bodies.q)
    off, dv = tr.drive_shift(spec, params, t)
    assert np.linalg.norm(dv) > 0
    atol = 1e-7 if fmt == "xyz" else 1e-12  # ASE writes 8 decimals; VTK is binary float64
    (b,) = tr.read_frames(tmp_path, "bodies")
    (g,) = tr.read_frames(tmp_path)
    on = np.flatnonzero(act_b)
    np.testing.assert_array_equal(b["id"], on)
    qs = np.asarray(st.bodies.q)  # the state's q is the given one, in the principal frame
    np.testing.assert_allclose(b["pos"], np.asarray(st.bodies.pos)[on] + off, atol=atol, rtol=0)
    np.testing.assert_allclose(b["velo"], vel[on] + dv, atol=atol, rtol=0)
    np.testing.assert_allclose(b["omega"], om[on], atol=atol, rtol=0)
    np.testing.assert_allclose(b["orientation"], qs[on][:, [1, 2, 3, 0]], atol=atol, rtol=0)  # OVITO: x, y, z, w
    np.testing.assert_allclose(b["mass"], np.asarray(st.bodies.mass)[on], atol=atol, rtol=0)
    # the spheres rebuilt from each clump's row and its principal-frame offsets are the sphere rows
    of, offset = np.asarray(st.bodies.of), np.asarray(st.bodies.offset)
    sph = np.flatnonzero(active)
    row = np.searchsorted(b["id"], of[sph])
    qb = b["orientation"][row][:, [3, 0, 1, 2]]
    np.testing.assert_allclose(g["pos"], b["pos"][row] + cf.rotate(qb, offset[sph]), atol=5 * atol, rtol=0)
    np.testing.assert_array_equal(g["body"], of[sph])
    np.testing.assert_allclose(g["orientation"], b["orientation"][row], atol=atol, rtol=0)
    # the half-extents hold every sphere of the clump, and touch the outermost one
    half = b["aspherical_shape"]
    reach = np.abs(offset[sph]) + np.asarray(st.radius)[sph][:, None]
    assert np.all(reach <= half[row] + atol)
    for k, j in enumerate(on):
        np.testing.assert_allclose(half[k], reach[of[sph] == j].max(axis=0), atol=atol, rtol=0)
    # the rod's half-extent along its axis is its length / 2 = aspect * width / 2
    rod = [k for k, j in enumerate(on) if kind[j] == 0][0]
    width = 2 * float(np.max(np.asarray(st.radius)[of == on[rod]]))
    assert max(half[rod]) == pytest.approx(2.0 * width / 2, rel=0, abs=atol)


def test_a_clump_frame_without_orientations_is_refused(tmp_path):
    spec, params, channel, _, _ = build(resolve({"channel": {"N": 12, "frequency_hz": 8.0}}))
    st, *_ = _clumps(np.random.default_rng(0))
    static = {"radius": np.asarray(st.radius), "mass": np.asarray(st.mass), "material": np.asarray(st.material),
              "bodies": cf.body_static(st.bodies, st.radius, st.material)}
    w = tr.TrajectoryWriter(tmp_path, "xyz", spec, params, static, channel.domain_lo, channel.domain_hi)
    with pytest.raises(ValueError, match="orientations q"):
        w.write(0.0, st.pos, st.vel, st.omega, st.active)


def test_ovito_order_and_rotate_match_the_engine():
    rng = np.random.default_rng(1)
    q = _random_quaternions(rng, 5)
    v = rng.normal(size=(5, 3))
    from jaxdem.engine import rigid

    np.testing.assert_allclose(cf.rotate(q, v), np.asarray(rigid.rotate(jnp.asarray(q), jnp.asarray(v))), atol=1e-14)
    np.testing.assert_array_equal(cf.ovito_order(q)[:, 3], q[:, 0])


CLUMP_RUN = {"channel": {"N": 16, "frequency_hz": 6.0},
             "species": [{"name": "rod", "fraction": 0.5, "aspect": 2.0},
                         {"name": "disc", "fraction": 0.5, "diameter": 0.8, "density": 0.5, "flat": 2.0}],
             "scene": {"duration": 0.5, "dt": 5e-4},
             "run": {"warmup": 0.1, "chunk_time": 0.25, "record_interval": 0.125, "trajectory_interval": 0.25,
                     "pour_max_time": 2.0, "progress": False}}


@pytest.mark.slow  # compile-bound (a clump channel scene: about a minute)
@pytest.mark.parametrize("fmt", ["xyz", "vtk"])
def test_a_clump_run_writes_its_clumps_and_animate_draws_them(tmp_path, fmt):
    from jaxdem.output.animate import render_frames
    from jaxdem.studies.sorter import run_sorter

    c = copy.deepcopy(CLUMP_RUN)
    c["run"]["trajectory"] = fmt
    s = run_sorter(c, tmp_path, log=lambda *a: None)
    assert s["status"] == "completed"
    g, b = tr.read_frames(tmp_path), tr.read_frames(tmp_path, "bodies")
    assert len(g) == len(b) == 3  # the start and every 0.25 time units
    d = np.load(tmp_path / "state.npz")
    last = b[-1]
    assert last["t"] == pytest.approx(float(d["t"]))
    assert len(last["id"]) == int(d["active"].sum())
    off = np.asarray(tr.drive_shift(*build(resolve(c))[:2], float(d["t"]))[0])
    np.testing.assert_allclose(last["pos"], d["pos"][d["active"].astype(bool)] + off, atol=1e-7 if fmt == "xyz" else 1e-12)
    np.testing.assert_allclose(last["orientation"], d["q"][d["active"].astype(bool)][:, [1, 2, 3, 0]], atol=1e-7)
    n_spheres = {0: 3, 1: None}  # a rod: 3 spheres on a line (aspect's default n_spheres)
    for f, fb in zip(g, b):  # the frames hold whole clumps: the sphere rows' clumps are the clump rows
        assert f["t"] == pytest.approx(fb["t"])
        np.testing.assert_array_equal(np.unique(f["body"]), fb["id"])
        counts = np.bincount(f["body"])[fb["id"]]
        rods = fb["material"] == 0
        assert np.all(counts[rods] == n_spheres[0]) and np.all(counts[~rods] > 1)
    # the segregation profile counts clumps (16 of them, about 60 spheres), each at its centre of mass
    seg = json.loads((tmp_path / "segregation.json").read_text())
    inside = float(np.sum(seg["profile_counts_mean"]))
    assert 8 <= inside <= 16
    imgs = list(render_frames(tmp_path, pick=[-1]))
    assert imgs[0].ndim == 3 and imgs[0].std() > 0

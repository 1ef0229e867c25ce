"""Trajectory files for OVITO and ParaView (jaxdem.output.trajectory, `jaxdem run --trajectory`):
written as the run goes, read back with the library that wrote them (ASE for extended
XYZ, meshio for VTK), in the lab frame, waiting grains left out, walls at their phase."""

import json

import meshio
import numpy as np
import pytest
from ase import io as aseio

from jaxdem.cli import main
from jaxdem.output import trajectory as tr
from jaxdem.scene.build import build
from jaxdem.scene.channel import resolve
from jaxdem.studies.sorter import run_sorter

TINY = {"channel": {"N": 12, "frequency_hz": 8.0}, "scene": {"duration": 1.0, "dt": 5e-4},  # records: 250 steps
        "run": {"warmup": 0.25, "chunk_time": 0.5, "record_interval": 0.125, "trajectory_interval": 0.25,
                "pour_max_time": 1.0, "progress": False}}


def _quiet(*a):
    pass


def _scene():
    spec, params, channel, N, nu = build(resolve({**TINY, "run": {**TINY["run"], "trajectory": "xyz"}}))
    return spec, params, channel, N


def _synthetic(N, rng):
    pos = rng.uniform(0.5, 5.0, (N, 3))
    vel, om = rng.normal(size=(N, 3)), rng.normal(size=(N, 3))
    active = rng.uniform(size=N) > 0.3
    return pos, vel, om, active


@pytest.mark.parametrize("fmt", ["xyz", "vtk"])
def test_round_trip_with_the_writing_library(tmp_path, fmt):
    """Write frames of random grains; read them back with ase.io / meshio: lab-frame
    positions and velocities (channel + drive), the fields, only the active grains."""
    spec, params, channel, N = _scene()
    rng = np.random.default_rng(1)
    static = {"radius": rng.uniform(0.4, 0.6, N), "mass": rng.uniform(0.5, 2, N), "material": rng.integers(0, 3, N)}
    w = tr.TrajectoryWriter(tmp_path, fmt, spec, params, static, channel.domain_lo, channel.domain_hi)
    frames = [(0.1 * k + 0.03, *_synthetic(N, rng)) for k in range(3)]
    for f in frames:
        w.write(*f)
    if fmt == "xyz":
        got = aseio.read(tmp_path / "traj.xyz", index=":", format="extxyz")
        arrays = [dict(a.arrays, pos=a.positions) for a in got]
        atol = 1e-7  # ASE writes 8 decimals
    else:
        files = tr.read_pvd(tmp_path / "traj.pvd")
        meshes = [meshio.read(p) for _, p in files]
        arrays = [dict(m.point_data, pos=m.points) for m in meshes]
        assert [t for t, _ in files] == pytest.approx([f[0] for f in frames])
        atol = 0.0  # binary float64
    assert len(arrays) == len(frames)
    for (t, pos, vel, om, act), a in zip(frames, arrays):
        off, dv = tr.drive_shift(spec, params, t)
        assert np.linalg.norm(dv) > 0  # the drive moves: the shift is seen
        np.testing.assert_array_equal(a["id"], np.flatnonzero(act))
        np.testing.assert_allclose(a["pos"], pos[act] + off, atol=atol, rtol=0)
        np.testing.assert_allclose(a["velo"], vel[act] + dv, atol=atol, rtol=0)
        np.testing.assert_allclose(a["omega"], om[act], atol=atol, rtol=0)
        np.testing.assert_allclose(a["radius"], static["radius"][act], atol=atol, rtol=0)
        np.testing.assert_array_equal(a["material"], static["material"][act])
    # walls: one polygon per wall at its phase (the side walls shifted by the drive)
    walls = tr.read_walls(tmp_path)
    assert len(walls) == len(frames)
    t = frames[-1][0]
    off, _ = tr.drive_shift(spec, params, t)
    side = [k for k, s in enumerate(spec.walls) if s.name == "side+"][0]
    m = meshio.read(tr.read_pvd(tmp_path / "walls.pvd")[-1][1])
    ids = np.concatenate(m.cell_data["wall"])
    assert sorted(ids.tolist()) == list(range(len(spec.walls)))
    polys = walls[-1][1]
    np.testing.assert_allclose(polys[int(np.flatnonzero(ids == side)[0])],
                               np.asarray(params.walls[side].vertices) + off, atol=1e-12)
    meta = json.loads((tmp_path / "trajectory.json").read_text())
    assert meta["frame"] == "lab" and meta["drive_offset"][-1] == pytest.approx(off.tolist())


def test_plane_patch_is_the_cut_of_the_box():
    p = tr.plane_patch((0, 0, 1.0), (0, 0, 1.0), (-1, -2, 0), (3, 4, 5))
    assert p.shape == (4, 3) and np.allclose(p[:, 2], 1.0)
    assert sorted(map(tuple, np.round(p[:, :2], 9))) == [(-1, -2), (-1, 4), (3, -2), (3, 4)]
    hexagon = tr.plane_patch((0.5, 0.5, 0.5), (1, 1, 1), (0, 0, 0), (1, 1, 1))
    assert hexagon.shape == (6, 3) and np.allclose(hexagon.sum(axis=1), 1.5)
    assert tr.plane_patch((0, 0, 9), (0, 0, 1), (0, 0, 0), (1, 1, 1)).shape == (0, 3)


@pytest.mark.parametrize("fmt", ["xyz", "vtk"])
def test_resumed_writer_cuts_back_to_the_checkpoint(tmp_path, fmt):
    """Frames written after a checkpoint (lost on a kill) are dropped when the run resumes."""
    spec, params, channel, N = _scene()
    rng = np.random.default_rng(2)
    static = {"radius": np.full(N, 0.5), "mass": np.ones(N), "material": np.zeros(N, int)}
    w = tr.TrajectoryWriter(tmp_path, fmt, spec, params, static, channel.domain_lo, channel.domain_hi)
    w.write(0.0, *_synthetic(N, rng))
    w.write(0.5, *_synthetic(N, rng))
    saved = json.loads(json.dumps(w.state()))  # as the checkpoint keeps it
    w.write(1.0, *_synthetic(N, rng))  # after the checkpoint: lost
    w2 = tr.TrajectoryWriter(tmp_path, fmt, spec, params, static, channel.domain_lo, channel.domain_hi, resume=saved)
    w2.write(1.0, *_synthetic(N, rng))
    w2.write(1.5, *_synthetic(N, rng))
    assert [f["t"] for f in tr.read_frames(tmp_path)] == pytest.approx([0.0, 0.5, 1.0, 1.5])
    assert len(tr.read_walls(tmp_path)) == 4


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_run_writes_frames_as_it_goes_and_they_survive_a_ctrl_c(tmp_path, monkeypatch):
    """A channel run: the first frame at t = 0, one per trajectory_interval; the last
    equals the final state (lab frame); interrupted after one chunk, the frames so far
    read back whole."""
    out = tmp_path / "full"
    assert main(["run", *_toml(tmp_path), "--trajectory", "xyz", "--out", str(out), "--no-progress",
                 "--set", "run.warmup=0.3"]) == 0
    frames = tr.read_frames(out)
    assert [f["t"] for f in frames] == pytest.approx(np.arange(0, 1.0 + 1e-9, 0.25))
    st = np.load(out / "state.npz")
    spec, params, _, _ = _scene()
    off, dv = tr.drive_shift(spec, params, float(st["t"]))
    act = st["active"].astype(bool)
    np.testing.assert_allclose(frames[-1]["pos"], st["pos"][act] + off, atol=1e-7)
    np.testing.assert_allclose(frames[-1]["velo"], st["vel"][act] + dv, atol=1e-7)
    np.testing.assert_allclose(frames[-1]["omega"], st["omega"][act], atol=1e-7)
    s = json.loads((out / "summary.json").read_text())
    assert s["trajectory"]["frames"] == 5 and s["trajectory"]["frame"] == "lab"
    assert s["config"]["scene"]["name"] == "micro_sorter[warmup=0.3]"  # the name follows the overrides

    from jaxdem.output.progress import Progress

    def boom(self, done, note=None):
        raise KeyboardInterrupt

    real = Progress.update
    monkeypatch.setattr(Progress, "update", boom)
    part = tmp_path / "part"
    with pytest.raises(KeyboardInterrupt):
        run_sorter({**TINY, "run": {**TINY["run"], "trajectory": "vtk"}}, part, log=_quiet)
    got = tr.read_frames(part)  # one chunk (0.5): frames at 0, 0.25, 0.5
    assert [f["t"] for f in got] == pytest.approx([0.0, 0.25, 0.5])
    assert len(tr.read_walls(part)) == 3
    monkeypatch.setattr(Progress, "update", real)
    run_sorter({**TINY, "run": {**TINY["run"], "trajectory": "vtk"}}, part, log=_quiet, resume=True)
    got = tr.read_frames(part)  # carried on where the checkpoint was, as the full run
    assert [f["t"] for f in got] == pytest.approx([f["t"] for f in frames])
    np.testing.assert_allclose(got[-1]["pos"], frames[-1]["pos"], atol=1e-7)


def _toml(tmp_path):
    p = tmp_path / "tiny.toml"
    r = TINY["run"]
    p.write_text(f'[channel]\nN = {TINY["channel"]["N"]}\nfrequency_hz = 8.0\n[scene]\nduration = 1.0\ndt = 5e-4\n[run]\n'
                 + "".join(f"{k} = {str(v).lower()}\n" for k, v in r.items()))
    return [str(p)]


def test_trajectory_options_are_checked(tmp_path, capsys):
    with pytest.raises(Exception, match="run.trajectory = 'pdb'"):
        resolve({**TINY, "run": {**TINY["run"], "trajectory": "pdb"}})
    assert main(["run", "--trajectory", "xyz", "--out", str(tmp_path / "g")]) == 2
    assert "--trajectory is for channel scene files" in capsys.readouterr().err

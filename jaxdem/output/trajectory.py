"""Trajectory frames for OVITO and ParaView, written as a channel run goes.

``jaxdem run CONFIG --trajectory xyz|vtk`` (or ``run.trajectory``) writes a frame every
``run.trajectory_interval`` time units, after every chunk, so the files are readable
while the run goes and after a Ctrl-C:

* ``xyz``: ``traj.xyz``, extended XYZ, one frame appended at a time (a frame is one
  write).  Written by ASE (``ase.io``): ASE and libAtoms define extended XYZ, and OVITO
  and ASE read what it writes.  Per grain: ``pos``, ``radius``, ``velo`` (velocity:
  OVITO's Velocity), ``momenta`` and ``masses`` (ASE's names: ``ase.io.read(...)``
  then gives ``atoms.get_velocities()`` = momenta / masses, the same velocities),
  ``omega`` (angular velocity), ``material``, ``id`` (the grain's slot); per frame:
  ``time``, ``frame="lab"``, ``drive_offset`` and ``drive_velocity``.
* ``vtk``: ``frames/grains_NNNNNN.vtu`` (one vertex cell per grain, the same fields as
  point data, plus ``speed_channel``) and the series ``traj.pvd`` (ParaView), rewritten
  atomically after each frame.  Written by meshio: it is maintained, it reads back
  what it writes (the round-trip test), and it writes VTK's XML unstructured grid
  (``.vtu``), which ParaView reads as it does ``.vtp`` (meshio has no ``.vtp``
  writer; pyevtk has one but cannot read).
* ``trajectory.json``: the frame, the fields and, per frame, the time and the drive's
  offset and velocity (rewritten atomically with each frame).
* Clumps (a scene with rigid clumps): the rows above are the component spheres, each
  with its clump's index ``body`` and orientation ``orientation`` (x, y, z, w, as OVITO
  reads it), and one row per clump goes to ``bodies.xyz`` or ``frames/bodies_NNNNNN.vtu``
  (series ``bodies.pvd``): :mod:`jaxdem.output.clump_frames`.
* Walls, in both cases: ``frames/walls_NNNNNN.vtu`` (one VTK polygon per wall: a polygon
  wall as it is, a plane as the finite patch where it cuts the domain box) and the
  series ``walls.pvd``; cell data ``wall`` (the wall's index) and ``plane`` (1 for a
  plane's patch).

**Frame.** Everything is written in the *lab* frame.  A scene solved in the channel's
frame (``scene.frame = "drive"``) has its grains and walls shifted by the drive:
x_lab = x_channel + x_drive(t), v_lab = v_channel + v_drive(t); ``drive_offset`` and
``drive_velocity`` (per frame) undo it.  A waiting (inactive) grain is not written:
a frame holds the active grains only, ``id`` names their slots.

:func:`read_frames` and :func:`read_walls` read the files back (``jaxdem animate``).
"""

from __future__ import annotations

import io
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from jaxdem.output.clump_frames import BODY_FIELDS, body_rows

FORMATS = ("xyz", "vtk")
FIELDS = {"radius": "grain radius (d)", "velo": "velocity, lab frame (d / time unit)",
          "omega": "angular velocity (rad / time unit)", "mass": "VTK: mass (m)", "material": "material index",
          "id": "the grain's slot (waiting grains are left out)",
          "masses": "XYZ: mass (m), ASE's name", "momenta": "XYZ: mass times velocity, lab frame (ASE's name)",
          "speed_channel": "VTK only: |v - v_drive|, the speed relative to the channel"}
FRAME_NOTE = "jaxdem trajectory: positions and velocities in the lab frame (x_lab = x_channel + x_drive(t))"


def _motion(m, t):
    """(displacement, velocity) of a :class:`jaxdem.engine.spec.Motion` at t, as numpy."""
    A, nu, ph = float(m.A), float(m.nu), float(m.phase)
    d = np.asarray(m.direction, dtype=np.float64)
    w = 2.0 * np.pi * nu
    return A * np.sin(w * t + ph) * d, A * w * np.cos(w * t + ph) * d


def drive_shift(spec, params, t):
    """(offset, velocity) from the solver's frame to the lab at time t."""
    if spec.frame == "drive":
        return _motion(params.drive, t)
    return np.zeros(3), np.zeros(3)


def plane_patch(origin, normal, lo, hi):
    """The polygon where the plane through ``origin`` with ``normal`` cuts the box
    [lo, hi], its vertices in order ((k, 3), k = 3..6; (0, 3) if it misses the box)."""
    o, n = np.asarray(origin, float), np.asarray(normal, float)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[(lo, hi)[i >> a & 1][a] for a in range(3)] for i in range(8)])
    h = (corners - o) @ n
    pts = []
    for i in range(8):
        for a in range(3):
            j = i | (1 << a)
            if j == i:
                continue
            if h[i] == 0:
                pts.append(corners[i])
            elif h[i] * h[j] < 0:
                s = h[i] / (h[i] - h[j])
                pts.append(corners[i] + s * (corners[j] - corners[i]))
    if len(pts) < 3:
        return np.zeros((0, 3))
    p = np.unique(np.round(np.array(pts), 12), axis=0)
    c = p.mean(axis=0)
    u = p[0] - c if np.linalg.norm(p[0] - c) > 0 else np.cross(n, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    ang = np.arctan2((p - c) @ v, (p - c) @ u)
    return p[np.argsort(ang)]


def wall_polygons(spec, params, t, lo, hi):
    """[(index, is_plane, vertices (k, 3))] of every wall at time t, in the lab frame
    (planes cut to the box [lo, hi], given in the solver's frame)."""
    off, _ = drive_shift(spec, params, t)
    out = []
    for k, (ws, wp) in enumerate(zip(spec.walls, params.walls)):
        own = _motion(wp.motion, t)[0] if ws.moving else np.zeros(3)
        if ws.kind == "plane":
            v = plane_patch(np.asarray(wp.origin) + own, wp.normal, lo, hi)
        else:
            v = np.asarray(wp.vertices, dtype=np.float64) + own
        if len(v) >= 3:
            out.append((k, ws.kind == "plane", v + off))
    return out


def write_pvd(path, entries, note=FRAME_NOTE):
    """A ParaView series file: entries = [(time, relative file name)], written atomically."""
    rows = "".join(f'    <DataSet timestep="{t:.10g}" group="" part="0" file="{f}"/>\n' for t, f in entries)
    text = ('<?xml version="1.0"?>\n' f"<!-- {note} -->\n"
            '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n  <Collection>\n'
            f"{rows}  </Collection>\n</VTKFile>\n")
    tmp = Path(path).with_name(f".{Path(path).name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def read_pvd(path):
    """[(time, absolute path)] of a .pvd series."""
    path = Path(path)
    rows = re.findall(r'timestep="([^"]+)"[^>]*file="([^"]+)"', path.read_text())
    return [(float(t), path.parent / f) for t, f in rows]


def _write_vtu(path, points, cells, point_data=None, cell_data=None):
    import meshio

    mesh = meshio.Mesh(points, cells, point_data=point_data or {}, cell_data=cell_data or {})
    tmp = Path(path).with_name(f".{Path(path).name}.tmp")
    meshio.write(tmp, mesh, file_format="vtu")
    os.replace(tmp, path)


class TrajectoryWriter:
    """Writes the frames of one run (see the module docstring).

    ``static``: per-slot arrays radius, mass, material, and for a clump scene ``bodies``
    (:func:`jaxdem.output.clump_frames.body_static`).  ``lo, hi``: the domain box the
    planes are cut to.  ``resume``: the dict :meth:`state` returned at the checkpoint
    being resumed (the files are cut back to it), or None to start afresh."""

    def __init__(self, out_dir, fmt, spec, params, static, lo, hi, resume=None):
        if fmt not in FORMATS:
            raise ValueError(f"trajectory format {fmt!r}: choose one of {FORMATS}")
        self.out, self.fmt, self.spec, self.params = Path(out_dir), fmt, spec, params
        self.bodies = static.get("bodies")
        self.static = {k: np.asarray(v) for k, v in static.items() if k != "bodies"}
        self.lo, self.hi = lo, hi
        (self.out / "frames").mkdir(parents=True, exist_ok=True)
        self.times, self.drive, self.xyz_bytes, self.bodies_bytes = [], [], 0, 0
        self.xyz, self.bodies_xyz = self.out / "traj.xyz", self.out / "bodies.xyz"
        if resume and resume.get("format") == fmt:
            self.times = [float(t) for t in resume["times"]]
            self.drive = [list(d) for d in resume["drive"]]
            self.xyz_bytes = int(resume.get("xyz_bytes", 0))
            self.bodies_bytes = int(resume.get("bodies_bytes", 0))
            for path, n in ((self.xyz, self.xyz_bytes), (self.bodies_xyz, self.bodies_bytes)):
                if fmt == "xyz" and path.exists():
                    with open(path, "r+b") as fh:
                        fh.truncate(n)
        elif fmt == "xyz":
            self.xyz.write_text("")
            if self.bodies is not None:
                self.bodies_xyz.write_text("")
        n = len(self.times)
        for p in (self.out / "frames").glob("*_*.vtu"):  # frames past the checkpoint
            m = re.search(r"_(\d+)\.vtu$", p.name)
            if m and int(m.group(1)) >= n:
                p.unlink()

    def state(self) -> dict:
        """What a checkpoint keeps to resume the files."""
        return {"format": self.fmt, "times": list(self.times), "drive": list(self.drive), "xyz_bytes": self.xyz_bytes,
                "bodies_bytes": self.bodies_bytes}

    def _write_index(self):
        """trajectory.json: the format, the frame, the fields and, per frame, the time and
        the drive's offset and velocity (lab minus channel frame), rewritten atomically."""
        import json

        body = {"note": FRAME_NOTE, "frame": "lab", "format": self.fmt, "solver_frame": self.spec.frame,
                "grains": "traj.xyz" if self.fmt == "xyz" else "traj.pvd", "walls": "walls.pvd",
                "bodies": None if self.bodies is None else ("bodies.xyz" if self.fmt == "xyz" else "bodies.pvd"),
                "fields": FIELDS if self.bodies is None else {**FIELDS, **BODY_FIELDS}, "times": self.times,
                "drive_offset": [d[0] for d in self.drive],
                "drive_velocity": [d[1] for d in self.drive]}
        tmp = self.out / ".trajectory.json.tmp"
        tmp.write_text(json.dumps(body, indent=1))
        os.replace(tmp, self.out / "trajectory.json")

    def write(self, t, pos, vel, omega, active, q=None):
        """One frame: the grains (solver-frame arrays, (N, 3)) and the walls at time t;
        ``q``: the clumps' orientations (B, 4) in a clump scene."""
        t = float(t)
        off, dv = drive_shift(self.spec, self.params, t)
        a = np.asarray(active, dtype=bool)
        ids = np.flatnonzero(a)
        x = np.asarray(pos, dtype=np.float64)[a] + off
        v = np.asarray(vel, dtype=np.float64)[a] + dv
        w = np.asarray(omega, dtype=np.float64)[a]
        k = len(self.times)
        fields = {"radius": self.static["radius"][a].astype(np.float64), "velo": v, "omega": w,
                  "mass": self.static["mass"][a].astype(np.float64),
                  "material": self.static["material"][a].astype(np.int32), "id": ids.astype(np.int32)}
        if self.bodies is not None:
            if q is None:
                raise ValueError("a clump scene's frame needs the clumps' orientations q")
            xb, fb, per_sphere = body_rows(self.bodies, pos, vel, omega, active, q, off, dv)
            fields.update(per_sphere)
            self.bodies_bytes += self._grains(t, xb, fb, off, dv, "bodies", self.bodies_xyz, k)
        self.xyz_bytes += self._grains(t, x, fields, off, dv, "grains", self.xyz, k)
        self._walls_frame(t, k)
        self.times.append(t)
        self.drive.append([off.tolist(), dv.tolist()])
        self._write_index()
        if self.fmt == "vtk":
            for series, name in (("traj.pvd", "grains"), ("bodies.pvd", "bodies"))[:1 if self.bodies is None else 2]:
                write_pvd(self.out / series, [(s, f"frames/{name}_{i:06d}.vtu") for i, s in enumerate(self.times)])
        write_pvd(self.out / "walls.pvd", [(s, f"frames/walls_{i:06d}.vtu") for i, s in enumerate(self.times)])

    def _grains(self, t, x, fields, off, dv, name, xyz, k):
        """One frame of rows (grains or bodies) in the run's format; the bytes appended
        to ``xyz`` (0 for VTK)."""
        if self.fmt == "xyz":  # ASE's names for the masses, and the momenta it takes velocities from
            m = fields.pop("mass")
            return self._xyz_frame(t, x, dict(fields, masses=m, momenta=m[:, None] * fields["velo"]), off, dv, xyz)
        pd = dict(fields, speed_channel=np.linalg.norm(fields["velo"] - dv, axis=1))
        cells = [("vertex", np.arange(len(x))[:, None])] if len(x) else []
        _write_vtu(self.out / "frames" / f"{name}_{k:06d}.vtu", x.reshape(-1, 3), cells, point_data=pd)
        return 0

    def _xyz_frame(self, t, x, fields, off, dv, path):
        import ase
        import ase.io

        atoms = ase.Atoms(symbols=["X"] * len(x), positions=x, pbc=False)
        for name, arr in fields.items():
            atoms.new_array(name, arr)
        atoms.info.update(time=t, frame="lab", drive_offset=off, drive_velocity=dv)
        buf = io.StringIO()
        ase.io.write(buf, atoms, format="extxyz")
        data = buf.getvalue().encode()
        with open(path, "ab") as fh:  # one write: a frame is on disk whole or not at all
            fh.write(data)
            fh.flush()
        return len(data)

    def _walls_frame(self, t, k):
        polys = wall_polygons(self.spec, self.params, t, self.lo, self.hi)
        pts, blocks, wid, plane = [], {}, {}, {}
        n0 = 0
        for idx, is_plane, v in polys:
            pts.append(v)
            blocks.setdefault(len(v), []).append(np.arange(n0, n0 + len(v)))
            wid.setdefault(len(v), []).append(idx)
            plane.setdefault(len(v), []).append(int(is_plane))
            n0 += len(v)
        cells = [("polygon", np.array(b)) for b in blocks.values()]
        _write_vtu(self.out / "frames" / f"walls_{k:06d}.vtu", np.concatenate(pts) if pts else np.zeros((0, 3)), cells,
                   cell_data={"wall": [np.array(wid[n], dtype=np.int32) for n in blocks],
                              "plane": [np.array(plane[n], dtype=np.int32) for n in blocks]})


_OPTIONAL = ("body", "orientation", "aspherical_shape")  # clump scenes' fields


def read_frames(out_dir, rows="grains"):
    """The frames a run wrote in ``out_dir``: a list of dicts t, pos, velo, omega, radius,
    mass, material, id, drive_velocity (lab frame), and in a clump scene body and
    orientation.  ``rows``: "grains" (traj.xyz or traj.pvd: the spheres) or "bodies"
    (bodies.xyz or bodies.pvd, a clump scene's clumps, with aspherical_shape)."""
    d = Path(out_dir)
    xyz, pvd = {"grains": ("traj.xyz", "traj.pvd"), "bodies": ("bodies.xyz", "bodies.pvd")}[rows]
    frames = []
    if (d / xyz).exists():
        import ase.io

        for a in ase.io.iread(d / xyz, index=":", format="extxyz"):
            f: dict[str, Any] = {k: np.asarray(a.arrays[k]) for k in ("radius", "velo", "omega", "material", "id")}
            f.update({k: np.asarray(a.arrays[k]) for k in _OPTIONAL if k in a.arrays})
            f["mass"] = np.asarray(a.arrays["masses"] if "masses" in a.arrays else a.arrays["mass"])
            f.update(t=float(a.info["time"]), pos=np.asarray(a.positions),
                     drive_velocity=np.asarray(a.info.get("drive_velocity", np.zeros(3)), dtype=float))
            frames.append(f)
        return frames
    if (d / pvd).exists():
        import json

        import meshio

        dv = json.loads((d / "trajectory.json").read_text())["drive_velocity"]
        for k, (t, p) in enumerate(read_pvd(d / pvd)):
            m = meshio.read(p)
            f: dict[str, Any] = {k: np.asarray(m.point_data[k]) for k in ("radius", "velo", "omega", "mass", "material", "id")}
            f.update({k: np.asarray(m.point_data[k]) for k in _OPTIONAL if k in m.point_data})
            f.update(t=t, pos=np.asarray(m.points), drive_velocity=np.asarray(dv[k], float))
            frames.append(f)
        return frames
    if rows == "bodies":
        raise FileNotFoundError(f"{d}: no bodies.xyz or bodies.pvd (only a clump scene's trajectory has them)")
    raise FileNotFoundError(f"{d}: no traj.xyz or traj.pvd (run with `jaxdem run CONFIG --trajectory xyz|vtk --out {d}`)")


def read_walls(out_dir):
    """[(t, [vertices (k, 3) of each wall], [whether it is a plane's patch])] from
    ``out_dir/walls.pvd``."""
    import meshio

    out = []
    for t, p in read_pvd(Path(out_dir) / "walls.pvd"):
        m = meshio.read(p)
        polys = [m.points[c] for blk in m.cells for c in blk.data]
        planes = [bool(x) for blk in m.cell_data.get("plane", []) for x in blk]
        out.append((t, polys, planes or [False] * len(polys)))
    return out

"""What a channel run shows and keeps, as a LAMMPS user expects it: log.txt with every
message, a thermo line per chunk (also in flow.csv), the stepping rate apart from the
wall time, the flow rates on the last line, and .xyz velocities that ASE reads as
velocities."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from ase import io as aseio

from jaxdem.cli import main
from jaxdem.output import trajectory as tr
from jaxdem.scene.build import build
from jaxdem.scene.channel import resolve
from jaxdem.studies.sorter_outputs import FLOW_COLUMNS, THERMO_COLUMNS

N = 12
TINY = {"channel": {"N": N, "frequency_hz": 8.0}, "scene": {"duration": 1.0, "dt": 5e-4},
        "run": {"warmup": 0.25, "chunk_time": 0.5, "record_interval": 0.125, "trajectory_interval": 0.5,
                "pour_max_time": 1.0, "progress": False}}
REPO = Path(__file__).resolve().parents[1]


def _toml(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(f"[channel]\nN = {N}\nfrequency_hz = 8.0\nkind = 'micro_sorter'\n[contact]\nk_n = 3.0\n"
                 f"[scene]\nduration = 1.0\ndt = 5e-4\n[run]\n"
                 + "".join(f"{k} = {str(v).lower()}\n" for k, v in TINY["run"].items()))
    return str(p)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One tiny channel run through the command line, with an .xyz trajectory."""
    tmp = tmp_path_factory.mktemp("outputs")
    out = tmp / "out"
    cap = pytest.MonkeyPatch()
    import io
    import sys

    err, std = io.StringIO(), io.StringIO()
    cap.setattr(sys, "stderr", err)
    cap.setattr(sys, "stdout", std)
    try:
        code = main(["run", _toml(tmp), "--trajectory", "xyz", "--out", str(out), "--no-progress"])
    finally:
        cap.undo()
    return {"code": code, "out": out, "stdout": std.getvalue(), "stderr": err.getvalue()}


def test_log_holds_what_stderr_showed_and_a_thermo_line_per_chunk(run):
    assert run["code"] == 0
    log = (run["out"] / "log.txt").read_text().splitlines()
    assert log[0].startswith("# jaxdem ")
    shown = [ln for ln in run["stderr"].splitlines() if ln.startswith("jaxdem: ")]
    assert shown == log[1:-1]  # every message, in order
    assert any(ln.startswith("jaxdem: warning: ") for ln in log)  # the short window is warned about, in the log
    # a key with no effect is checked by the command, the run and the pour: shown and kept once
    said = [ln for ln in run["stderr"].splitlines() if "contact.k_n has no effect" in ln]
    assert len(said) == 1 and sum("contact.k_n has no effect" in ln for ln in log) == 1
    thermo = [ln for ln in log if ln.startswith("jaxdem: t ")]
    assert len(thermo) == 1 + 2  # the start, then 2 chunks of 0.5
    for ln in thermo:
        for word in ("active", "ke", "contacts", "wall_contacts", "max_overlap"):
            assert f"  {word} " in ln
    assert thermo[0].startswith("jaxdem: t 0  active 12  ")
    assert log[-1] == run["stdout"].strip().splitlines()[-1]  # the closing line is kept too


def test_flow_csv_has_the_thermo_columns_at_each_chunk_end(run):
    rows = list(csv.reader(open(run["out"] / "flow.csv")))
    head, body = rows[0], rows[1:]
    assert head == FLOW_COLUMNS + THERMO_COLUMNS  # the old columns first, as they were
    assert len(body) == 8  # 1.0 / 0.125
    ends = [r for r in body if r[-1] != ""]
    assert [float(r[0]) for r in ends] == pytest.approx([0.5, 1.0])  # the last record of each chunk
    for r in ends:
        d = dict(zip(head, r))
        assert int(d["n_active"]) == N
        assert float(d["ke"]) > 0 and int(d["contacts"]) >= 0 and int(d["wall_contacts"]) >= 0
        assert 0 <= float(d["max_overlap"]) < 0.05
    assert all(r[len(FLOW_COLUMNS):] == [""] * len(THERMO_COLUMNS) for r in body if r not in ends)


def test_summary_gives_the_stepping_rate_apart_from_the_wall_time(run):
    s = json.loads((run["out"] / "summary.json").read_text())
    for k in ("wall_time_s", "pour_time_s", "compile_time_s", "stepping_time_s"):
        assert s[k] >= 0, k
    assert s["stepping_time_s"] + s["compile_time_s"] <= s["wall_time_s"] * 1.05
    assert s["stepping_particle_steps_per_s"] > s["wall_particle_steps_per_s"] > 0
    assert s["wall_particle_steps_per_s"] == pytest.approx(N * s["steps"] / s["wall_time_s"])
    assert "particle_steps_per_s" not in s  # renamed: it mixed compile into the rate
    assert s["thermo"]["active"] == N and s["thermo"]["t"] == pytest.approx(1.0)


def test_last_line_gives_the_flow_rates_with_errors(run):
    last = run["stdout"].strip().splitlines()[-1]
    assert last.startswith("jaxdem: completed: ") and str(run["out"]) in last
    fl = json.loads((run["out"] / "summary.json").read_text())["flow"]
    for k in ("R_up", "R_down", "R_net"):
        assert f"{k} {fl[k]:.4g} ± {fl[k + '_err']:.2g}" in last


def test_ase_reads_the_xyz_velocities(run):
    """atoms.get_velocities() of each frame is the grains' velocity in the lab frame; the
    last frame is the final state."""
    frames = aseio.read(run["out"] / "traj.xyz", index=":")
    assert len(frames) == 3  # t = 0, 0.5, 1
    st = np.load(run["out"] / "state.npz")
    spec, params, *_ = build(resolve({**TINY, "run": {**TINY["run"], "trajectory": "xyz"}}))
    _, dv = tr.drive_shift(spec, params, float(st["t"]))
    act = st["active"].astype(bool)
    a = frames[-1]
    v = a.get_velocities()
    assert v is not None and math.isclose(a.info["time"], float(st["t"]), abs_tol=1e-9)
    np.testing.assert_allclose(v, st["vel"][act] + dv, atol=1e-6, rtol=0)
    np.testing.assert_allclose(a.arrays["velo"], v, atol=1e-6, rtol=0)  # OVITO's column: the same velocities
    assert (a.get_masses() > 0).all()
    got = tr.read_frames(run["out"])  # jaxdem reads its own files back (masses under their ASE name)
    np.testing.assert_allclose(got[-1]["mass"], a.get_masses())


def test_general_run_writes_a_log(tmp_path, capsys):
    out = tmp_path / "drop"
    assert main(["run", str(REPO / "configs" / "validation" / "drop_elastic.toml"), "--out", str(out),
                 "--set", "scene.duration=0.2", "--no-progress"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    log = (out / "log.txt").read_text().splitlines()
    assert log[0].startswith("# jaxdem ") and log[-1] == last


def test_resume_appends_to_the_log_and_gives_the_same_flow_csv(run, tmp_path, monkeypatch):
    """Stopped after the first chunk and resumed: log.txt holds both parts (two headers),
    flow.csv, thermo columns included, is the uninterrupted run's byte for byte."""
    from jaxdem.output.progress import Progress
    from jaxdem.studies.sorter import run_sorter

    def boom(self, done, note=None):
        raise KeyboardInterrupt

    cfg = {**TINY, "run": {**TINY["run"], "trajectory": "xyz"}}
    part = tmp_path / "part"
    shown = []
    monkeypatch.setattr(Progress, "update", boom)
    with pytest.raises(KeyboardInterrupt):
        run_sorter(cfg, part, log=shown.append)
    monkeypatch.undo()
    first = (part / "log.txt").read_text()
    assert "jaxdem: error: interrupted by the user (Ctrl-C)" in first.splitlines()
    run_sorter(cfg, part, log=shown.append, resume=True)
    log = (part / "log.txt").read_text()
    assert log.startswith(first) and log.count("# jaxdem ") == 2 and "resume of channel run" in log
    assert [ln for ln in log.splitlines() if ln.startswith("jaxdem: t ")][-1].startswith("jaxdem: t 1  ")
    assert all(f"jaxdem: {m}" in log for m in shown)
    assert (part / "flow.csv").read_text() == (run["out"] / "flow.csv").read_text()
    from jaxdem.scene import ConfigError

    with pytest.raises(ConfigError, match="no checkpoint"):  # finished: nothing to resume, and the log says so
        run_sorter(cfg, part, log=shown.append, resume=True)
    assert (part / "log.txt").read_text().splitlines()[-1].startswith("jaxdem: error: --resume: no checkpoint")

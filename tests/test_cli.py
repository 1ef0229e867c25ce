"""The command line (jaxdem.cli): run / validate / keys, summary.json, trajectories,
partial output on a guard stop or Ctrl-C, and a --help that does not import jax-md."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxdem import cli
from jaxdem.output.io import load_trajectory, save_trajectory

REPO = Path(__file__).resolve().parents[1]
VALIDATION = REPO / "configs" / "validation"
DROP = str(VALIDATION / "drop_elastic.toml")
SUMMARY_FIELDS = {
    "status", "config", "n_steps", "steps_done", "simulated_time", "wall_time_s", "particle_steps_per_s",
    "versions", "final_energy", "n_particles", "outputs", "dt",
}


def _run(cmd, timeout=60):
    return subprocess.run([sys.executable, *cmd], capture_output=True, text=True, timeout=timeout)


def test_import_cli_does_not_import_jax_md():
    r = _run(["-c", "import sys, jaxdem.cli; assert 'jax_md' not in sys.modules, 'jax_md imported'; print('ok')"])
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr


def test_help_subprocess():
    r = _run(["-m", "jaxdem", "--help"])
    assert r.returncode == 0, r.stderr
    assert "run" in r.stdout and "validate" in r.stdout


def test_run_drop_elastic(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["run", DROP, "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "%|" not in cap.err  # stderr is not a terminal here: no progress bar (tests/test_progress.py)
    assert str(out) in cap.out  # where the outputs went
    s = json.loads((out / "summary.json").read_text())
    assert SUMMARY_FIELDS <= set(s)
    assert s["status"] == "completed" and s["error"] is None
    assert s["n_steps"] == s["steps_done"] == 30000
    assert s["simulated_time"] == pytest.approx(6.0)
    assert s["wall_time_s"] > 0 and s["particle_steps_per_s"] > 0
    assert set(s["versions"]) >= {"jaxdem", "jax", "jax-md", "numpy"} and s["versions"]["jax-md"]
    from jaxdem.engine.kernels import build as kb  # which path ran, part by part (all of them fused on the CPU)

    assert s["kernel_parts"] == (list(kb.PARTS) if s["kernel"] == "fused" else [])
    assert s["config"]["scene"]["name"] == "drop_elastic" and s["config"]["output"]["every"] == 50
    E = s["final_energy"]
    assert E["total"] == pytest.approx(3.0 - 0.0, rel=1e-3)  # m g z at release, z = 3
    tr = load_trajectory(out / "traj.npz")
    assert tr["t"].shape == (600,) and tr["x"].shape == (600, 1, 3) and tr["v"].shape == (600, 1, 3)
    assert tr["metadata"]["scene"] == "drop_elastic" and tr["metadata"]["status"] == "completed"
    assert tr["static"]["radius"].tolist() == [0.5]
    # elastic: energy conserved and the grain comes back up to its release height
    assert np.ptp(tr["energy"]) < 1e-3
    assert tr["x"][300:, 0, 2].max() == pytest.approx(3.0, abs=1e-3)


def test_run_default_scene(tmp_path, capsys):
    code = cli.main(["run", "--out", str(tmp_path / "d"), "--no-progress", "--set", "scene.duration=0.5"])
    assert code == 0
    cap = capsys.readouterr()
    assert "drop_elastic" in cap.err and str(tmp_path / "d") in cap.out
    # the name follows the overrides
    assert json.loads((tmp_path / "d" / "summary.json").read_text())["scene"] == "drop_elastic[duration=0.5]"


def test_default_scene_is_one_file_shipped_with_the_package():
    # configs/validation/drop_elastic.toml is a link to the package's copy: one file, no duplicate
    assert (VALIDATION / cli.DEFAULT_CONFIG_NAME).resolve() == cli.default_config().resolve()
    assert cli.default_config().is_file()


def test_validate(capsys):
    assert cli.main(["validate", DROP]) == 0
    out = capsys.readouterr().out
    assert "OK" in out and "t_c" in out and "steps per contact" in out


def test_invalid_config_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text((VALIDATION / "drop_elastic.toml").read_text().replace("damping =", "dampng ="))
    assert cli.main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "contact.dampng" in err and "contact.damping" in err
    assert cli.main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert cli.main(["run", DROP, "--out", str(tmp_path / "o"), "--set", "scene.dt=0.01"]) == 2
    err = capsys.readouterr().err
    assert "t_c" in err and "guard.check_dt" in err
    assert not (tmp_path / "o" / "summary.json").exists()


def test_guard_stop_writes_partial_output(tmp_path, capsys):
    out = tmp_path / "fail"
    code = cli.main([
        "run", str(VALIDATION / "hertz_impact_wall.toml"), "--out", str(out), "--no-progress",
        "--set", "guard.max_overlap=0.005", "--set", "scene.chunk_steps=100",
    ])
    assert code == 1
    assert "overlap" in capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "failed" and "overlap" in s["error"]
    assert 0 < s["steps_done"] < s["n_steps"]
    tr = load_trajectory(out / "traj.npz")
    assert len(tr["t"]) == s["steps_done"] and tr["metadata"]["status"] == "failed"


def test_ctrl_c_writes_partial_output(tmp_path, monkeypatch, capsys):
    calls = []

    def interrupt(self, done, note=None):
        calls.append(done)
        if len(calls) == 2:
            raise KeyboardInterrupt

    from jaxdem.output.progress import Progress

    monkeypatch.setattr(Progress, "update", interrupt)
    out = tmp_path / "int"
    code = cli.main(["run", str(VALIDATION / "hertz_impact_pair.toml"), "--out", str(out), "--set", "scene.chunk_steps=500"])
    assert code == 130
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["steps_done"] == 1000
    assert len(load_trajectory(out / "traj.npz")["t"]) == 1000


def test_keys_command(capsys):
    assert cli.main(["keys"]) == 0
    assert "`contact.gamma_n`" in capsys.readouterr().out


def test_trajectory_roundtrip(tmp_path):
    rec = {"t": np.arange(3.0), "pos": np.zeros((3, 2, 3)), "vel": np.ones((3, 2, 3)),
           "energies": {"kinetic": np.ones(3), "total": np.ones(3)}}
    p = save_trajectory(tmp_path / "a", rec, metadata={"dt": 0.1, "arr": np.arange(2)}, static={"radius": [0.5, 0.5]})
    assert p.name == "a.npz"
    tr = load_trajectory(p)
    assert set(tr) >= {"t", "x", "v", "energies.kinetic", "metadata", "static"}
    assert tr["metadata"]["dt"] == 0.1 and tr["metadata"]["arr"] == [0, 1] and tr["metadata"]["n_records"] == 3
    tr = load_trajectory(p, observable_names=True)
    assert tr["pos"].shape == (3, 2, 3) and tr["energies"]["kinetic"].shape == (3,)
    with np.load(p) as z:  # plain numpy reads it, no pickle
        assert "x" in z.files


def test_channel_file_goes_to_the_sorter(tmp_path, capsys):
    pytest.importorskip("jaxdem.studies.sorter")
    p = tmp_path / "channel.toml"
    p.write_text('[channel]\nkind = "micro_sorter"\nN = 40\nfrequency_hz = 10\n[scene]\nduration = 120.0\n[run]\nwarmup = 10.0\n')
    assert cli.main(["validate", str(p)]) == 0
    assert "channel scene file" in capsys.readouterr().out
    assert cli.main(["validate", str(p), "--set", "channel.Nn=3"]) == 2
    assert "channel.Nn" in capsys.readouterr().err


@pytest.mark.skipif(not hasattr(__import__("os"), "sched_setaffinity"), reason="no CPU affinity on this OS")
def test_use_cores_pins_before_the_backend_and_refuses_after():
    import os

    import jax.numpy as jnp

    import jaxdem

    jnp.zeros(1).block_until_ready()  # this process's backend is up (never pin the test session)
    with pytest.raises(ValueError, match="whole number >= 1"):
        jaxdem.use_cores(0)
    if len(os.sched_getaffinity(0)) > 1:  # a clear refusal
        with pytest.raises(RuntimeError, match="before the first jax computation"):
            jaxdem.use_cores(1)
    code = ("import os, jaxdem; n0 = len(os.sched_getaffinity(0)); pinned = jaxdem.use_cores(1); "
            "import jax.numpy as jnp; jnp.zeros(3).block_until_ready(); "
            "print(n0, pinned, len(os.sched_getaffinity(0)))")
    r = _run(["-c", code])
    assert r.returncode == 0, r.stderr
    n0, pinned, n1 = r.stdout.split()
    assert n1 == "1" and pinned == ("True" if int(n0) > 1 else "False")


def test_bad_cores_argument_names_the_option():
    r = _run(["-m", "jaxdem", "run", DROP, "--cores", "0"])
    assert r.returncode == 2 and "--cores must be auto, all or a whole number" in r.stderr


def test_backend_check_survives_a_jax_without_the_private_api(monkeypatch):
    """``jax._src.xla_bridge`` is private: where it is gone (a later jax), the check says
    "unknown" and neither the XLA flag nor use_cores fails on it."""
    from jax._src import xla_bridge

    from jaxdem.engine import backend

    assert backend.backend_started() in (True, False)  # this jax has it
    monkeypatch.delattr(xla_bridge, "backends_are_initialized")  # as if it moved
    assert backend.backend_started() is None
    monkeypatch.delenv("JAXDEM_NO_XLA_FLAGS", raising=False)
    monkeypatch.setenv("XLA_FLAGS", "")
    assert backend._cpu_xla_flags() is False

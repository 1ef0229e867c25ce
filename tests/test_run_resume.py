"""Nothing lost on a kill: `jaxdem run --resume` continues a channel run bit for bit;
`--from` starts a new run from a finished run's state."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jaxdem.scene import ConfigError
from jaxdem.scene.build import build
from jaxdem.scene.channel import resolve
from jaxdem.studies.sorter import run_sorter

SMALL = {"channel": {"N": 40, "frequency_hz": 8.0}, "scene": {"duration": 6.0},
         "run": {"warmup": 1.0, "chunk_time": 1.0, "record_interval": 0.5, "pour_max_time": 4.0, "progress": False}}


def _quiet(*a):
    pass


def _same_outputs(a, b):
    assert (a / "flow.csv").read_text() == (b / "flow.csv").read_text()
    sa, sb = np.load(a / "state.npz"), np.load(b / "state.npz")
    for k in ("pos", "vel", "omega", "active", "t"):
        assert np.array_equal(sa[k], sb[k]), k


def test_interrupted_run_resumes_bit_for_bit(tmp_path, monkeypatch):
    full = tmp_path / "full"
    s_full = run_sorter(SMALL, full, log=_quiet)
    assert not (full / "checkpoint.npz").exists()  # removed on completion

    from jaxdem.output.progress import Progress

    calls = {"n": 0}
    real_update = Progress.update

    def boom(self, done, note=None):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        real_update(self, done, note)

    part = tmp_path / "part"
    monkeypatch.setattr(Progress, "update", boom)
    with pytest.raises(KeyboardInterrupt):
        run_sorter(SMALL, part, log=_quiet)
    monkeypatch.setattr(Progress, "update", real_update)
    assert (part / "checkpoint.npz").exists() and not (part / "state.npz").exists()
    # the checkpoint holds 3 chunks; flow.csv may hold more rows than it (a kill between
    # the flush and the checkpoint): the resumed run rewrites them
    with open(part / "flow.csv", "a") as fh:
        fh.write("9.5,99,99,99,40,0\n")
    s_res = run_sorter(SMALL, part, log=_quiet, resume=True)
    _same_outputs(full, part)
    chunk = round(SMALL["run"]["chunk_time"] / resolve(SMALL)["scene"]["dt"])  # steps per chunk
    assert s_res["counts"] == s_full["counts"] and s_res["resumed_at_step"] == 3 * chunk
    # a finished run has no checkpoint left; another scene's checkpoint is refused
    with pytest.raises(ConfigError, match="no checkpoint"):
        run_sorter(SMALL, part, log=_quiet, resume=True)
    with pytest.raises(KeyboardInterrupt):
        monkeypatch.setattr(Progress, "update", boom)
        calls["n"] = 0
        run_sorter(SMALL, tmp_path / "other", log=_quiet)
    monkeypatch.setattr(Progress, "update", real_update)
    other = {**SMALL, "channel": {**SMALL["channel"], "frequency_hz": 9.0}}
    with pytest.raises(ConfigError, match="different run"):
        run_sorter(other, tmp_path / "other", log=_quiet, resume=True)


def test_from_starts_at_another_runs_final_state(tmp_path):
    a = tmp_path / "a"
    run_sorter(SMALL, a, log=_quiet)
    logs = []
    cfg = {**SMALL, "channel": {**SMALL["channel"], "frequency_hz": 4.0}, "scene": {"duration": 2.0}}
    rc = resolve(cfg)
    spec, params, ch, N, nu = build(rc)
    from jaxdem.studies.sorter import _start_state

    st, src = _start_state(spec, params, ch, N, rc, a, logs.append)
    saved = np.load(a / "state.npz")
    assert np.array_equal(np.asarray(st.pos), saved["pos"]) and np.array_equal(np.asarray(st.vel), saved["vel"])
    assert float(st.t) == 0.0 and int(st.flow.up) + int(st.flow.down) == 0  # a new run: its own clock and counts
    assert src.endswith("state.npz") and any("from:" in m for m in logs)
    s = run_sorter(cfg, tmp_path / "b", log=logs.append, from_dir=a)
    assert s["from"] == src and s["status"] == "completed"
    assert not any("pour:" in m for m in logs)  # no pour
    with pytest.raises(ConfigError, match="channel.N = 41"):
        run_sorter({**cfg, "channel": {**cfg["channel"], "N": 41}}, tmp_path / "c", log=_quiet, from_dir=a)
    with pytest.raises(ConfigError, match="no state.npz"):
        run_sorter(cfg, tmp_path / "c", log=_quiet, from_dir=tmp_path / "nowhere")


TOML = """[channel]
N = 60
frequency_hz = 8.0
[scene]
duration = 40.0
[run]
warmup = 2.0
chunk_time = 1.0
pour_max_time = 4.0
"""


def _jaxdem(*args, cwd):
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    return subprocess.Popen([sys.executable, "-m", "jaxdem", "run", *args, "--no-progress"], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.mark.slow
def test_kill_9_then_resume_gives_the_uninterrupted_numbers(tmp_path):
    f = tmp_path / "scene.toml"
    f.write_text(TOML)
    full = _jaxdem(str(f), "--out", str(tmp_path / "full"), cwd=tmp_path)
    killed = _jaxdem(str(f), "--out", str(tmp_path / "killed"), cwd=tmp_path)
    ck = tmp_path / "killed" / "checkpoint.npz"
    t0 = time.time()
    while not ck.exists() and killed.poll() is None and time.time() - t0 < 300:
        time.sleep(0.02)
    time.sleep(0.3)  # a few chunks in
    killed.send_signal(signal.SIGKILL)
    killed.wait()
    assert killed.returncode == -signal.SIGKILL and ck.exists() and not (tmp_path / "killed" / "state.npz").exists()
    assert full.wait() == 0, full.stdout.read()
    res = _jaxdem(str(f), "--out", str(tmp_path / "killed"), "--resume", cwd=tmp_path)
    out = res.stdout.read()
    assert res.wait() == 0, out
    assert "resume: carrying on at step" in out
    _same_outputs(tmp_path / "full", tmp_path / "killed")

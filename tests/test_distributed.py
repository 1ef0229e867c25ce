"""A sweep over two processes (``jax.distributed``, CPU collectives by gloo) equals one process."""

import os
import socket
import subprocess
import sys

import numpy as np
import pytest

from jaxdem.studies import sweep
from jaxdem.studies.sweep import distributed

# SMALL of test_sweep.py, shorter: 2 frequencies x 2 seeds = 4 points, 2 chunks
CFG = """
[channel]
N = 40
A = 2.0
frequency_hz = 5.0
[scene]
duration = 2.0
[run]
warmup = 0.5
record_interval = 0.5
chunk_time = 1.0
pour_max_time = 4.0
n_blocks = 2
[sweep]
frequency_hz = [4.0, 9.0]
seed = [0, 1]
"""

# `jaxdem sweep FILE --out DIR --batch --no-progress`, keeping the last checkpoint (the
# final state of the batch and all its records) to compare beyond the rates in sweep.csv
_CMD = ("import sys; from jaxdem.output import checkpoint; checkpoint.remove = lambda path: None; "
        "from jaxdem.cli import main; sys.exit(main(['sweep', *sys.argv[1:], '--batch', '--no-progress']))")


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAXDEM_DISTRIBUTED") and k != "XLA_FLAGS"}
    import jax

    if jax.config.jax_compilation_cache_dir:  # the pours' programs, compiled once
        env["JAX_COMPILATION_CACHE_DIR"] = jax.config.jax_compilation_cache_dir
    env.update(extra)
    return env


def _start(cfg, out, env):
    return subprocess.Popen([sys.executable, "-c", _CMD, str(cfg), "--out", str(out)], cwd=str(cfg.parent), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _finish(procs, timeout=240):
    """Wait for all; a hang (a process waiting for a peer that died) fails, killing all."""
    outs = []
    try:
        for p in procs:
            outs.append(p.communicate(timeout=timeout)[0])
    except subprocess.TimeoutExpired:
        for p in procs:
            p.kill()
        pytest.fail("a sweep process hung:\n" + "\n".join(p.communicate()[0] for p in procs))
    for p, out in zip(procs, outs):
        assert p.returncode == 0, out
    return outs


def _free_port():
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_give_the_numbers_of_one_process_with_two_devices(tmp_path):
    """Two processes of one CPU device each, the batch of 4 sharded 2 + 2 across them
    (gloo collectives), against one process with two host devices: the same sharded
    computation, so the rows of sweep.csv and the final checkpoint (every state array
    and record, float64) are equal bit for bit.  Only process 0 writes.

    One process with ONE device (the batch of 4 on one device) gives the same sweep.csv
    but not the same bits: the final positions differ by 2e-15, the velocities by 2e-13,
    the forces by 1e-11 (round-off of another vectorisation; measured on this config;
    over 3 time units 4e-12 and 7e-11, the same counts and rates), as test_sweep's
    device-count test allows.  (So short a run counts no exits: sweep.csv is all zero
    rates here; the checkpoint carries the comparison.)  ~60 s on 2 shared cores: the
    cross-process sync of every step (the batch's one rebuild decision) makes the
    two-process run ~2.5x slower than one process here."""
    cfg = tmp_path / "small.toml"
    cfg.write_text(CFG)
    _finish([_start(cfg, tmp_path / "one", _env(XLA_FLAGS="--xla_force_host_platform_device_count=2"))])
    dist = dict(JAXDEM_DISTRIBUTED="1", JAXDEM_COORDINATOR=f"localhost:{_free_port()}", JAXDEM_NUM_PROCESSES="2")
    # process 1 gets an --out of its own, to show that it writes nothing
    outs = _finish([_start(cfg, tmp_path / f"p{k}", _env(**dist, JAXDEM_PROCESS_ID=str(k))) for k in range(2)])
    assert all("4 points" in o for o in outs)
    assert sorted(p.name for p in (tmp_path / "p1").iterdir()) == []
    one, two = tmp_path / "one", tmp_path / "p0"
    assert (two / "sweep.csv").read_text() == (one / "sweep.csv").read_text()
    assert len((two / "sweep.csv").read_text().splitlines()) == 5
    import json

    meta = json.loads((two / "sweep.json").read_text())
    assert len(meta["devices"]) == 2 and meta["groups"][0]["batch"] == 4
    a, b = np.load(one / "checkpoint.npz"), np.load(two / "checkpoint.npz")
    assert sorted(a.files) == sorted(b.files) and "state.pos" in a.files
    pos = a["state.pos"]  # the 4 points ran apart (frequency, seed): each copy is compared
    assert pos.shape[0] == 4 and min(np.max(np.abs(pos[0] - pos[k])) for k in (1, 2, 3)) > 1e-3
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_distributed_settings_from_the_environment_name_the_variable():
    assert not distributed.requested({}) and not distributed.requested({"JAXDEM_DISTRIBUTED": "0"})
    assert distributed.requested({"JAXDEM_DISTRIBUTED": "1"})
    with pytest.raises(sweep.SweepError, match="JAXDEM_DISTRIBUTED='yes'.*set it to 1"):
        distributed.requested({"JAXDEM_DISTRIBUTED": "yes"})
    assert distributed.arguments({}) == {}  # left to jax's cluster detection (SLURM, Open MPI)
    env = {"JAXDEM_COORDINATOR": "node0:1234", "JAXDEM_NUM_PROCESSES": "2", "JAXDEM_PROCESS_ID": "1"}
    assert distributed.arguments(env) == {"coordinator_address": "node0:1234", "num_processes": 2, "process_id": 1}
    for bad, match in [({"JAXDEM_COORDINATOR": "node0"}, "JAXDEM_COORDINATOR='node0': must be host:port"),
                       ({"JAXDEM_NUM_PROCESSES": "two"}, "JAXDEM_NUM_PROCESSES='two': must be a whole number >= 1"),
                       ({"JAXDEM_PROCESS_ID": "-1"}, "JAXDEM_PROCESS_ID='-1': must be a whole number >= 0"),
                       (dict(env, JAXDEM_PROCESS_ID="2"), "JAXDEM_PROCESS_ID=2: must be below JAXDEM_NUM_PROCESSES=2")]:
        with pytest.raises(sweep.SweepError, match=match):
            distributed.arguments(bad)


def test_the_cli_refuses_workers_in_a_distributed_run(tmp_path, capsys, monkeypatch):
    from jaxdem import cli

    cfg = tmp_path / "small.toml"
    cfg.write_text(CFG)
    monkeypatch.setenv("JAXDEM_DISTRIBUTED", "1")
    assert cli.main(["sweep", str(cfg), "--workers", "2"]) == 2
    assert "--workers and JAXDEM_DISTRIBUTED=1 do not combine" in capsys.readouterr().err
    monkeypatch.setenv("JAXDEM_DISTRIBUTED", "on")
    assert cli.main(["sweep", str(cfg), "--batch"]) == 2
    assert "JAXDEM_DISTRIBUTED='on'" in capsys.readouterr().err


def test_a_distributed_start_after_jax_has_run_names_the_fix():
    import jax

    jax.devices()  # the backend is up, as in a notebook that ran a scene before
    env = {"JAXDEM_DISTRIBUTED": "1", "JAXDEM_COORDINATOR": "localhost:1", "JAXDEM_NUM_PROCESSES": "2",
           "JAXDEM_PROCESS_ID": "0"}
    with pytest.raises(sweep.SweepError, match="fresh process"):
        distributed.initialize(env)

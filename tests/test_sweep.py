"""jaxdem sweep: the grid, batched runs, device-count independence, kill and resume."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import run
from jaxdem.scene import geometry as geo
from jaxdem.scene.build import build
from jaxdem.scene.channel import resolve
from jaxdem.studies import sweep
from jaxdem.studies.sweep.batch import stack_trees

ROOT = Path(__file__).resolve().parents[1]

SMALL = """
[channel]
N = 40
A = 2.0
frequency_hz = 5.0
[scene]
duration = 6.0
[run]
warmup = 1.0
record_interval = 0.5
chunk_time = 1.0
pour_max_time = 4.0
n_blocks = 4
[sweep]
frequency_hz = [4.0, 9.0]
seed = [0, 1, 2]
"""


def test_grid_and_point_configs():
    base, axes = sweep.split_config({"channel": {"N": 10}, "sweep": {"frequency_hz": [1, 2], "A": [1.0, 2.0, 3.0]}})
    pts = sweep.grid(axes)
    assert len(pts) == 6 and pts[0] == {"frequency_hz": 1, "A": 1.0} and pts[-1] == {"frequency_hz": 2, "A": 3.0}
    c = sweep.point_config({"channel": {"nu": 0.1, "N": 10}}, {"frequency_hz": 7.0, "eta": 0.4, "mu": 0.3})
    assert c["channel"]["frequency_hz"] == 7.0 and "nu" not in c["channel"] and "N" not in c["channel"]
    assert c["contact"]["mu"] == 0.3


@pytest.mark.parametrize("bad,match", [
    ({"channel": {"N": 10}}, "needs a \\[sweep\\]"),
    ({"channel": {"N": 10}, "sweep": {"frequncy_hz": [1]}}, "sweep.frequncy_hz.*frequency_hz"),
    ({"channel": {"N": 10}, "sweep": {"A": 2.0}}, "non-empty list"),
    ({"channel": {"N": 10}, "sweep": {"N": [10], "eta": [0.3]}}, "alternatives"),
])
def test_bad_sweep_files_name_the_field(bad, match):
    with pytest.raises(sweep.SweepError, match=match):
        sweep.split_config(bad)


def test_a_sweep_says_that_it_writes_no_frames():
    """run.trajectory is valid in a sweep file but a sweep writes no frames: a
    ConfigWarning names the key and the command that writes them (not silence)."""
    from jaxdem.scene import ConfigWarning
    from jaxdem.studies.sweep.points import checked_points

    cfg = {"channel": {"N": 10}, "run": {"trajectory": "xyz"}, "sweep": {"frequency_hz": [1.0, 2.0]}}
    with pytest.warns(ConfigWarning, match=r"run.trajectory = 'xyz' has no effect in a sweep.*jaxdem run") as rec:
        checked_points(cfg)
    assert sum("run.trajectory" in str(w.message) for w in rec) == 1  # once, not once per point
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", ConfigWarning)
        checked_points({"channel": {"N": 10}, "sweep": {"frequency_hz": [1.0, 2.0]}})


def test_seeds_combined_keep_each_species_rates():
    """sweep_seeds_combined.csv's rows: a mixture's per-species rates are averaged over
    the seeds with their error across seeds, like the totals."""
    from jaxdem.observe.flows import t_factor
    from jaxdem.studies.sweep.outputs import ROW_KEYS, combined_over_seeds

    def row(seed, up, up_w):
        r = {"frequency_hz": 5.0, "seed": seed, **{k: 0.0 for k in ROW_KEYS}}
        r.update(R_up=up, n_up=10, n_down=5, simulated_time=100.0, method="blocks", warning="")
        for nm, v in (("wheat", up_w), ("chaff", 2 * up_w)):
            for q in ("R_up", "R_down", "R_net"):
                r[f"{q}_{nm}"] = v if q == "R_up" else -v
                r[f"{q}_err_{nm}"] = 0.1 * v
        return r

    rows = [row(0, 1.0, 3.0), row(1, 2.0, 5.0)]
    c = combined_over_seeds(rows, {"frequency_hz": [5.0], "seed": [0, 1]})
    assert len(c) == 1 and c[0]["n_seeds"] == 2
    se = t_factor(1) * np.std([3.0, 5.0], ddof=1) / np.sqrt(2)
    assert c[0]["R_up_wheat"] == pytest.approx(4.0) and c[0]["R_up_err_wheat"] == pytest.approx(se)
    assert c[0]["R_down_chaff"] == pytest.approx(-8.0) and c[0]["R_up_err_chaff"] == pytest.approx(2 * se)
    assert c[0]["R_up"] == pytest.approx(1.5)


def _batch(hz_list, N=60, seed=0):
    cfgs = [resolve({"channel": {"N": N, "frequency_hz": hz}, "scene": {"seed": seed}}) for hz in hz_list]
    built = [build(c) for c in cfgs]
    spec = built[0][0]
    assert all(b[0] == spec for b in built)
    ch = built[0][2]
    pos = geo.pour_lattice(ch, N, z0=0.6, seed=seed)
    states = [jd.make_state(spec, pos=pos, seed=seed) for _ in hz_list]
    return spec, [b[1] for b in built], states


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_batch_of_one_equals_the_single_run():
    spec, plist, states = _batch([8.0])
    # extra_capacity=8 as in the next test, so the compiled batch-of-one chunk is shared
    st_b, recs, _ = sweep.run_batch(spec, stack_trees(plist), stack_trees(states), 2000, 500, 1000, extra_capacity=8)
    s1, r1 = run.simulate(spec, plist[0], states[0], 2000, record_every=500, chunk_steps=1000,
                          observables=("t", "flow"), check_dt_first=False, extra_capacity=8)
    np.testing.assert_allclose(np.asarray(st_b.pos[0]), np.asarray(s1.pos), atol=1e-10)
    np.testing.assert_array_equal(np.concatenate([r["flow"] for r in recs])[:, 0], r1["flow"])


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_a_batch_of_one_runs_with_the_unbatched_step_and_the_vmapped_steps_numbers():
    """run_batch runs a batch of one copy with the unbatched step (_single_chunk_fn); the
    step vmapped over the same copy (_batch_chunk_fn) gives the same records, the same
    state layout and the same positions to round-off over 1000 steps."""
    from jaxdem.studies.sweep.batch import _batch_chunk_fn, _single_chunk_fn

    spec, plist, states = _batch([8.0])
    pb = stack_trees(plist)
    sb = sweep.prepare_batch(spec, pb, stack_trees(states), 8)
    (a, ra), (b, rb) = (f()(spec, pb, sb, 2, 500) for f in (_single_chunk_fn, _batch_chunk_fn))
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    assert all(x.shape == y.shape for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))
    scale = float(np.max(np.abs(np.asarray(b.pos))))
    np.testing.assert_allclose(np.asarray(a.pos), np.asarray(b.pos), rtol=0, atol=1e3 * np.finfo(np.float64).eps * scale)
    assert set(ra) == set(rb)
    for k in ra:
        np.testing.assert_allclose(np.asarray(ra[k]), np.asarray(rb[k]), rtol=1e-12, atol=0)
    np.testing.assert_array_equal(np.asarray(ra["flow"]), np.asarray(rb["flow"]))


@pytest.mark.slow  # compile-bound (both variants); CI runs them with the slow tests
@pytest.mark.parametrize("each", [True, False])
def test_a_batch_rebuilds_only_the_copies_that_need_it(each):
    """jaxdem.engine.step.maybe_rebuild on a batch with one need per copy: with ``each`` (a
    CPU's default) only copy 0, whose grain moved past skin/2, gets new lists; without
    it every copy is rebuilt when one needs it (the vectorised rebuild)."""
    from jaxdem.engine import step as stp
    from jaxdem.engine.state import replace

    spec, plist, states = _batch([4.0, 8.0], N=250)
    assert spec.resolved_neighbor == "cell"
    pb = stack_trees(plist)
    st_b = sweep.prepare_batch(spec, pb, stack_trees(states), 0)
    # every grain of both copies moves by 0.1 skin, and one of copy 0 by 0.6 skin: only
    # copy 0 needs new lists, but a rebuild of copy 1 would show (new reference positions)
    pos = (st_b.pos + 0.1 * spec.skin * st_b.active[..., None]).at[0, 3, 0].add(0.5 * spec.skin)
    moved = replace(st_b, pos=pos)
    need = jax.vmap(stp.needs_rebuild, in_axes=(None, 0))(spec, moved)
    assert need.tolist() == [True, False]
    out = jax.jit(stp.maybe_rebuild, static_argnums=(0, 3, 5))(spec, moved, need, True, pb, each)
    ref0, ref1 = (np.asarray(out.nbrs.reference_position[b]) for b in (0, 1))
    old1 = np.asarray(st_b.nbrs.reference_position[1])
    assert not np.array_equal(ref0, np.asarray(st_b.nbrs.reference_position[0]))  # copy 0 rebuilt
    assert np.array_equal(ref1, old1) == each  # copy 1 untouched only with `each`
    # a copy rebuilt alone has the lists a rebuild of that scene alone gives
    one = stp.rebuild(spec, jax.tree.map(lambda a: a[0], moved), params=plist[0])
    np.testing.assert_array_equal(np.asarray(out.pairs.i[0]), np.asarray(one.pairs.i))
    np.testing.assert_array_equal(np.asarray(out.pairs.j[0]), np.asarray(one.pairs.j))


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_each_copy_of_a_batch_runs_as_its_scene_alone():
    """Three frequencies as one batch against three single runs: the same exits, and
    the positions to round-off (the batch's arithmetic is vectorised differently)."""
    spec, plist, states = _batch([4.0, 8.0, 12.0])
    st_b, recs, _ = sweep.run_batch(spec, stack_trees(plist), stack_trees(states), 2000, 500, 1000, extra_capacity=8)
    for b in range(3):
        s1, r1 = run.simulate(spec, plist[b], states[b], 2000, record_every=500, chunk_steps=1000,
                              observables=("t", "flow"), check_dt_first=False, extra_capacity=8)
        np.testing.assert_allclose(np.asarray(st_b.pos[b]), np.asarray(s1.pos), atol=1e-9)
        np.testing.assert_array_equal(np.concatenate([r["flow"] for r in recs])[:, b], r1["flow"])


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_list_slack_changes_shapes_not_numbers():
    """Extra list capacity adds padding slots only: the same run, bit for bit (what lets
    --workers start a point with the slack an earlier point grew to)."""
    spec, plist, states = _batch([8.0])
    pb, sb = stack_trees(plist), stack_trees(states)
    a, ra, _ = sweep.run_batch(spec, pb, sb, 1000, 500, 1000, extra_capacity=8)
    b, rb, ib = sweep.run_batch(spec, pb, sb, 1000, 500, 1000, extra_capacity=1)
    assert a.pairs.i.shape[-1] > b.pairs.i.shape[-1] and a.nbrs.idx.shape[-1] > b.nbrs.idx.shape[-1]
    np.testing.assert_array_equal(np.asarray(a.pos), np.asarray(b.pos))
    np.testing.assert_array_equal(np.asarray(a.omega), np.asarray(b.omega))
    np.testing.assert_array_equal(ra[-1]["flow"], rb[-1]["flow"])


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_batched_copies_follow_their_own_parameters_without_retracing():
    """A batch over frequencies: copy k matches a batch-of-one run of point k over a short
    horizon (one shared rebuild decision changes only round-off), and new parameter
    values reuse the compiled chunk."""
    spec, plist, states = _batch([3.0, 9.0])
    pb, sb = stack_trees(plist), stack_trees(states)

    def check_copies(pb):
        st_b, _, _ = sweep.run_batch(spec, pb, sb, 1000, 500, 1000, extra_capacity=8)
        ones = [sweep.run_batch(spec, jax.tree_util.tree_map(lambda x: x[k:k + 1], pb), stack_trees([states[k]]),
                                1000, 500, 1000, extra_capacity=8)[0].pos[0] for k in range(2)]
        for k in range(2):
            np.testing.assert_allclose(np.asarray(st_b.pos[k]), np.asarray(ones[k]), atol=1e-8, rtol=0)
        # the two points' runs differ by far more than that tolerance (0.04 here), so a copy
        # run with the other copy's parameters would fail the comparison above
        assert np.max(np.abs(np.asarray(ones[0]) - np.asarray(ones[1]))) > 1e-4
        return st_b

    check_copies(pb)
    n1 = sweep.TRACE_COUNT["batch_chunk"]
    pb2 = pb.replace(drive=pb.drive.replace(nu=jnp.asarray([0.05, 0.15]), A=jnp.asarray([1.0, 2.5])))
    check_copies(pb2)  # new values: the copies follow them, with the compiled chunk
    assert sweep.TRACE_COUNT["batch_chunk"] == n1  # same shapes, new values: no retrace


def _sweep_cmd(cfg_path, out, *extra, env_extra=None):
    env = dict(os.environ)
    env.update(env_extra or {})
    return subprocess.Popen([sys.executable, "-m", "jaxdem", "sweep", str(cfg_path), "--out", str(out), "--no-progress", *extra],
                            cwd=str(cfg_path.parent), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow
def test_sweep_results_do_not_depend_on_the_device_count_and_resume_after_a_kill(tmp_path):
    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL)
    import json

    # 2 host devices, uninterrupted: the batch of 6 is sharded 3 + 3
    p = _sweep_cmd(cfg, tmp_path / "two", "--batch", env_extra={"XLA_FLAGS": "--xla_force_host_platform_device_count=2"})
    out, _ = p.communicate(timeout=900)
    assert p.returncode == 0, out
    ref = _rows(tmp_path / "two" / "sweep.csv")
    assert len(ref) == 6 and (tmp_path / "two" / "R_net.png").exists()
    assert (tmp_path / "two" / "sweep_seeds_combined.csv").exists()
    meta = json.loads((tmp_path / "two" / "sweep.json").read_text())
    assert len(meta["devices"]) == 2
    # 1 device, with a real kill (SIGKILL) after the first checkpoints, then --resume:
    # the same numbers as the uninterrupted 2-device run
    p = _sweep_cmd(cfg, tmp_path / "killed", "--batch")
    meta_path = tmp_path / "killed" / "checkpoint.json"
    t0 = time.time()
    while time.time() - t0 < 600:
        if meta_path.exists() and json.loads(meta_path.read_text())["chunk"] >= 2:
            break
        if p.poll() is not None:
            pytest.fail("the sweep finished before it could be killed:\n" + p.stdout.read())
        time.sleep(0.2)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert not (tmp_path / "killed" / "sweep.csv").exists()
    p = _sweep_cmd(cfg, tmp_path / "killed", "--batch", "--resume")
    out, _ = p.communicate(timeout=900)
    assert p.returncode == 0, out
    assert "resume:" in out
    meta = json.loads((tmp_path / "killed" / "sweep.json").read_text())
    assert len(meta["devices"]) == 1
    assert _rows(tmp_path / "killed" / "sweep.csv") == ref
    # the group cut by the kill reports its rate over the steps this process ran, not all of them
    cut = [g for g in meta["groups"] if g.get("resumed_at_step")]
    assert len(cut) == 1
    for g in meta["groups"]:
        ran = g["steps"] - g.get("resumed_at_step", 0)
        rate = g["n"] * g["points"] * ran / g["wall_time_s"] if ran else None
        assert g["particle_steps_per_s"] == pytest.approx(rate)


def _small_cfg():
    import tomllib

    return tomllib.loads(SMALL)


def test_a_sweep_run_one_by_one_starts_with_its_remembered_slack_and_keeps_its_numbers(tmp_path):
    """The slack the last run of a sweep ended with (JAXDEM_CACHE_DIR) sizes every point's
    lists from the start; it changes shapes, not numbers."""
    from jaxdem.studies.sorter import known_slack, remember_slack

    cfg = _small_cfg()
    cfg["sweep"] = {"frequency_hz": [4.0, 9.0]}
    cfg["scene"]["duration"] = 3.0
    ref = sweep.run_sweep(cfg, tmp_path / "a", progress=False, one_by_one=True)
    grown = known_slack(cfg)
    remember_slack(cfg, grown + 6)
    rows = sweep.run_sweep(cfg, tmp_path / "b", progress=False, one_by_one=True)
    assert rows == ref
    import json

    groups = json.loads((tmp_path / "b" / "sweep.json").read_text())["groups"]
    assert [g["extra_capacity"] for g in groups] == [grown + 6] * 2 and all(g["reallocations"] == 0 for g in groups)
    assert known_slack(cfg) == grown + 6  # never lowered


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_workers_split_the_grid_and_give_the_numbers_of_one_worker(tmp_path, monkeypatch):
    """--workers 2: two processes, one core each, every point alone; the rows are bit for
    bit those of every point run alone in one process (what --workers 1 computes)."""
    import json

    cfg = _small_cfg()
    ref = sweep.run_sweep(cfg, tmp_path / "one", progress=False, one_by_one=True)
    # the workers load what this process compiled
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", jax.config.jax_compilation_cache_dir)
    rows = sweep.run_workers(cfg, tmp_path / "two", 2, progress=False)
    assert rows == ref and len(rows) == 6
    # workers started before their jobs were known (the command's pool) compute the same rows
    from jaxdem.cli.sweep import start_pool

    pool = start_pool(cfg, 2, "all", False)
    assert len(pool) == 2
    assert sweep.run_workers(cfg, tmp_path / "pool", 2, progress=False, pool=pool) == ref
    assert all(p.returncode == 0 for p in pool)
    assert (tmp_path / "two" / "sweep.csv").read_text() == (tmp_path / "one" / "sweep.csv").read_text()
    assert (tmp_path / "two" / "R_net.png").exists()
    meta = json.loads((tmp_path / "two" / "sweep.json").read_text())
    assert meta["workers"] == 2 and meta["one_by_one"] and meta["particle_steps_per_s"] > 0
    assert sorted({g["worker"] for g in meta["groups"]}) == [0, 1] and len(meta["groups"]) == 6
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) >= 2:
        assert meta["worker_cores"] == cores[:2]
    for k in range(2):  # point k goes to worker k mod 2, and no checkpoint is left behind
        job = json.loads((tmp_path / "two" / "workers" / f"w{k}" / "job.json").read_text())
        assert job["points"] == [k, k + 2, k + 4]
        assert not (tmp_path / "two" / "workers" / f"w{k}" / "checkpoint.npz").exists()
    # a resume with another worker count is refused, naming the one to use
    with pytest.raises(sweep.SweepError, match="--workers 2"):
        sweep.run_workers(cfg, tmp_path / "two", 3, resume=True, progress=False)
    # a finished sweep resumed: nothing is rerun, the outputs come back the same
    assert sweep.run_workers(cfg, tmp_path / "two", 2, resume=True, progress=False, log=lambda *a: None) == ref


def _fake_workers(tmp_path, monkeypatch):
    """Workers that finish at once, with no rows, except the one given point 1, which fails."""
    fake = tmp_path / "fake_worker.py"
    fake.write_text(
        "import json, sys\n"
        "job = json.load(open(sys.argv[1]))\n"
        "if 1 in job['points']:\n"
        "    print('jaxdem: error: batch copy 0: the largest overlap is 30% of a diameter', file=sys.stderr)\n"
        "    sys.exit(1)\n"
        "open(job['out'] + '/rows.json', 'w').write(json.dumps({'indices': job['points'], 'rows': [], 'groups': []}))\n")
    monkeypatch.setattr(sweep.workers, "WORKER_CMD", (sys.executable, str(fake)))


def test_the_pool_of_workers_starts_only_where_the_file_says_workers(monkeypatch):
    """jaxdem sweep starts its workers before it checks the sweep where the file alone
    says --workers K: K = min(--workers, points); without --workers, one a core on a
    CPU-only host for N < SMALL_SCENE given in [channel]; none for --batch, an N or eta
    axis, a single point or a malformed axis."""
    import subprocess as sp

    from jaxdem.cli.sweep import start_pool
    from jaxdem.engine import backend

    started = []
    monkeypatch.setattr(sp, "Popen", lambda *a, **k: started.append(a) or object())
    monkeypatch.setattr(backend, "has_accelerator_plugin", lambda: False)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2}, raising=False)
    cfg = {"channel": {"N": 250}, "sweep": {"frequency_hz": [4.0, 6.0, 8.0, 10.0]}}
    assert len(start_pool(cfg, 2, "all", False)) == 2
    assert len(start_pool(cfg, 8, "all", False)) == 4  # no more workers than points
    assert len(start_pool(cfg, None, "all", False)) == 3  # one a core
    assert start_pool(cfg, None, "all", True) == [] and start_pool(cfg, None, "2", False) == []
    assert start_pool({**cfg, "channel": {"N": backend.SMALL_SCENE}}, None, "all", False) == []
    assert start_pool({**cfg, "sweep": {"N": [100, 200]}}, None, "all", False) == []
    assert start_pool({**cfg, "sweep": {"frequency_hz": [4.0]}}, None, "all", False) == []
    assert start_pool({**cfg, "sweep": {"frequency_hz": 4.0}}, 2, "all", False) == []
    monkeypatch.setattr(backend, "has_accelerator_plugin", lambda: True)
    assert start_pool(cfg, None, "all", False) == [] and len(start_pool(cfg, 2, "all", False)) == 2
    assert all(a[0][-1] == "--wait" for a in started)


def test_a_waiting_worker_given_no_job_ends_quietly():
    """A worker of the pool whose stdin closes before a job arrives exits 0."""
    from jaxdem.cli.sweep import POOL_CMD

    p = subprocess.run(POOL_CMD, input="", capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and p.stdout == "", p.stderr


def test_the_wait_for_the_workers_returns_when_the_last_one_ends(tmp_path):
    """_wait returns once the last worker has ended, not at its next poll (an hour here)."""
    import threading

    procs = [subprocess.Popen([sys.executable, "-c", f"import time; time.sleep({s})"]) for s in (0.2, 0.6)]
    bar = type("Bar", (), {"active": False})()
    waiter = threading.Thread(target=sweep.workers._wait, args=(procs, bar, tmp_path, [[0], [1]]), kwargs={"poll": 3600})
    waiter.start()
    waiter.join(timeout=120)
    assert not waiter.is_alive() and all(p.returncode == 0 for p in procs)


def test_a_failed_worker_is_reported_and_the_others_results_are_kept(tmp_path, monkeypatch):
    import json

    _fake_workers(tmp_path, monkeypatch)
    with pytest.raises(sweep.WorkerError, match=r"(?s)worker 1 \(points \[1, 3, 5\]\) exited with code 1.*overlap"
                                                r".*1 of 2 workers finished.*--resume") as e:
        sweep.run_workers(_small_cfg(), tmp_path / "out", 2, progress=False)
    assert e.value.returncode == 1
    assert (tmp_path / "out" / "workers" / "w0" / "rows.json").exists()
    assert json.loads((tmp_path / "out" / "workers" / "plan.json").read_text())["workers"] == 2


def test_the_workers_bar_counts_points_and_only_on_a_terminal(tmp_path, monkeypatch):
    import io

    _fake_workers(tmp_path, monkeypatch)

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    for stream, out in ((Terminal(), "tty"), (io.StringIO(), "pipe")):
        with monkeypatch.context() as m:
            m.setattr(sys, "stderr", stream)
            with pytest.raises(sweep.WorkerError):
                sweep.run_workers(_small_cfg(), tmp_path / out, 2, progress=True)
            with pytest.raises(sweep.WorkerError):
                sweep.run_workers(_small_cfg(), tmp_path / out, 2, progress=False)
        if out == "tty":  # worker 0 finished its 3 points, worker 1 none; one bar (start, 3 points, close)
            assert "sweep, 2 workers" in stream.getvalue() and "3/6 points" in stream.getvalue()
            assert stream.getvalue().count("sweep, 2 workers") == stream.getvalue().count("\r") <= 3
        else:
            assert stream.getvalue() == ""


def test_workers_option_errors_name_the_option(tmp_path, capsys):
    from jaxdem import cli

    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL)
    with pytest.raises(SystemExit):
        cli.main(["sweep", str(cfg), "--workers", "0"])
    assert "--workers must be a whole number >= 1" in capsys.readouterr().err
    assert cli.main(["sweep", str(cfg), "--workers", "2", "--cores", "1"]) == 2
    assert "--cores and --workers do not combine" in capsys.readouterr().err
    with pytest.raises(sweep.SweepError, match="--workers must be"):
        sweep.run_workers(_small_cfg(), tmp_path / "x", 0)
    assert cli.main(["sweep", str(cfg), "--workers", "2", "--batch"]) == 2
    assert "--batch and --workers do not combine" in capsys.readouterr().err
    # with neither, a CPU with several cores runs small scenes one process per core, and says so
    from jaxdem.engine.backend import has_accelerator_plugin

    if len(os.sched_getaffinity(0)) >= 2 and not has_accelerator_plugin():
        assert cli.auto_workers(_small_cfg()) == 2
        assert "mode: 2 worker processes" in capsys.readouterr().err
        big = _small_cfg()  # (6000 grains fit in a zigzag of 30 chambers)
        big["channel"].update(N=6000, kind="zigzag", k=30)
        assert cli.auto_workers(big) is None
        assert "mode: one vmapped batch in this process (scenes of up to 6000 grains)" in capsys.readouterr().err

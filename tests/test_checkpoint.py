"""jaxdem.output.checkpoint: a State saved mid-run and restored continues bit for bit."""

import json

import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import run
from jaxdem.engine import step as stp
from jaxdem.output import checkpoint
from jaxdem.scene import geometry as geo
from jaxdem.scene.build import build
from jaxdem.scene.channel import resolve
from jaxdem.studies import sweep
from jaxdem.studies.sweep.batch import stack_trees


def _scene(seed=0):
    """A 60-grain micro-sorter with Cundall-Strack springs; the grains near the bottom end
    are sent out through it, so grains exit and are re-inserted (drawing on the state's
    PRNG key) in both halves of the run."""
    cfg = resolve({"channel": {"N": 60, "frequency_hz": 10.0}, "contact": {"tangential": "history"},
                          "scene": {"seed": seed}})
    spec, params, ch, N, _ = build(cfg)
    pos = geo.pour_lattice(ch, N, z0=0.6, seed=seed)
    vel = np.zeros_like(pos)
    vel[pos[:, 0] < 4.0, 0] = -4.0
    return spec, params, jd.make_state(spec, pos=pos, vel=vel, seed=seed)


KW = dict(record_every=250, chunk_steps=500, observables=("t", "flow", "pos"), check_dt_first=False)


def _arrays(st):
    return checkpoint._state_arrays(st)


@pytest.mark.slow  # compile-bound; tests/test_run_resume.py resumes a channel run bit for bit in the default run
def test_a_run_saved_and_restored_mid_way_continues_bit_for_bit(tmp_path):
    spec, params, st0 = _scene()
    assert spec.history and stp.uses_cell_list(spec) and spec.exits is not None
    ref, ref_recs = run.simulate(spec, params, st0, 2000, **KW)

    info = {}
    half, recs1 = run.simulate(spec, params, st0, 1000, info=info, **KW)
    path = checkpoint.save(tmp_path / "run" / "checkpoint.npz", half, recs1,
                           {"fingerprint": "scene A", "extra_capacity": info["extra_capacity"]})
    assert sorted(p.name for p in path.parent.iterdir()) == ["checkpoint.json", "checkpoint.npz"]  # no temporary left
    assert json.loads((path.parent / "checkpoint.json").read_text())["extra_capacity"] == info["extra_capacity"]
    # a fresh process would rebuild the scene and prepare it: lists sized at the start positions
    meta = checkpoint.read_meta(path, fingerprint="scene A")
    template = stp.prepare(spec, params, st0, meta["extra_capacity"])
    st, recs, meta = checkpoint.load(path, template, fingerprint="scene A")
    saved, back = _arrays(half), _arrays(st)  # every array back as saved, the neighbour list's included
    assert saved.keys() == back.keys()
    for k in saved:
        np.testing.assert_array_equal(saved[k], back[k], err_msg=k)
    out, recs2 = run.simulate(spec, params, st, 1000, prepared=True, extra_capacity=meta["extra_capacity"], **KW)

    # the restart mattered: the lists were rebuilt and grains re-inserted after the save.
    # (Continuing with the template's lists instead of the saved ones came out the same
    # here, so the round trip above is what checks that the lists are restored.)
    assert not np.array_equal(np.asarray(template.nbrs.reference_position), np.asarray(st.nbrs.reference_position))
    assert recs2["flow"][-1, 2] > recs1["flow"][-1, 2] > 0
    a, b = _arrays(ref), _arrays(out)
    assert a.keys() == b.keys() and "state.history" in a and "state.key" in a and "nbrs.idx" in a
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for k in ref_recs:
        np.testing.assert_array_equal(ref_recs[k], np.concatenate([recs[k], recs2[k]]), err_msg=k)
    assert (out.nbrs.max_occupancy, out.nbrs.cell_list_capacity) == (ref.nbrs.max_occupancy, ref.nbrs.cell_list_capacity)


@pytest.mark.slow  # compile-bound; the slow run takes it
def test_a_batched_state_and_ragged_records_round_trip_and_mismatches_are_refused(tmp_path):
    spec, params, st0 = _scene()
    _, _, st1 = _scene(seed=1)
    pb = stack_trees([params, params])
    st_b = sweep.prepare_batch(spec, pb, stack_trees([st0, st1]))
    recs = [{"t": np.arange(4.0), "flow": {"up": np.ones((4, 2), np.int32)}}, {"t": np.arange(1.0), "flow": None}]
    path = checkpoint.save(tmp_path / "c.npz", st_b, recs, {"fingerprint": [1, "x"], "chunk": 3})
    back, recs_back, meta = checkpoint.load(path, sweep.prepare_batch(spec, pb, stack_trees([st0, st0])))
    assert meta == {"fingerprint": [1, "x"], "chunk": 3}
    a, b = _arrays(st_b), _arrays(back)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        assert a[k].dtype == b[k].dtype
    assert not np.array_equal(a["state.pos"][0], a["state.pos"][1])  # the copies differ: a real batch
    assert recs_back[1]["flow"] is None and recs_back[1]["t"].tolist() == [0.0]
    np.testing.assert_array_equal(recs_back[0]["flow"]["up"], recs[0]["flow"]["up"])

    with pytest.raises(checkpoint.CheckpointError, match="different run"):
        checkpoint.read_meta(path, fingerprint=[2, "x"])
    with pytest.raises(checkpoint.CheckpointError, match="state.pos.*batched template"):
        checkpoint.load(path, stp.prepare(spec, params, st0))
    with pytest.raises(checkpoint.CheckpointError, match="in the checkpoint only: .*nbrs.idx"):
        checkpoint.load(path, stack_trees([st0, st0]))  # not prepared: no lists
    checkpoint.remove(path)
    assert list(tmp_path.iterdir()) == []


def test_a_growing_record_list_writes_each_item_once(tmp_path):
    """Each checkpoint of a run writes only the chunks recorded since the last one (a
    run's checkpoints cost O(chunks), not O(chunks^2)); another list starts afresh and
    the files of the old one go; what loads is always the list saved last."""
    spec, params, st = _scene()
    st = stp.prepare(spec, params, st)
    path = tmp_path / "checkpoint.npz"
    items = tmp_path / "checkpoint.records"
    rows = [{"t": np.arange(3.0), "flow": np.ones((3, 3), np.int32)}]
    checkpoint.save(path, st, rows, {"chunk": 1})
    first = {f.name: f.stat().st_mtime_ns for f in items.iterdir()}
    rows.append({"t": np.arange(3.0, 6.0), "flow": 2 * np.ones((3, 3), np.int32)})
    checkpoint.save(path, st, rows, {"chunk": 2})
    now = {f.name: f.stat().st_mtime_ns for f in items.iterdir()}
    assert len(now) == 2 and all(now[k] == v for k, v in first.items())  # item 0 was not written again
    _, got, meta = checkpoint.load(path, st)
    assert meta["chunk"] == 2 and len(got) == 2
    for a, b in zip(got, rows):
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) and a[k].dtype == b[k].dtype for k in a)
    other = [{"t": np.zeros(2)}]  # a new list (a new sweep group): a new generation of files
    checkpoint.save(path, st, other, {"chunk": 1})
    assert len(list(items.iterdir())) == 1
    _, got, _ = checkpoint.load(path, st)
    assert len(got) == 1 and np.array_equal(got[0]["t"], np.zeros(2))
    checkpoint._WRITTEN.clear()  # a resumed run in a new process writes a new generation, over none of the old
    before = {f.name for f in items.iterdir()}
    checkpoint.save(path, st, other, {"chunk": 1})
    after = {f.name for f in items.iterdir()}
    assert len(after) == 1 and not (after & before)
    _, got, _ = checkpoint.load(path, st)
    assert len(got) == 1 and np.array_equal(got[0]["t"], np.zeros(2))
    next(items.iterdir()).unlink()  # a damaged checkpoint is refused with the fix
    with pytest.raises(checkpoint.CheckpointError, match="without resuming"):
        checkpoint.load(path, st)
    checkpoint.remove(path)
    assert not path.exists() and not items.exists()

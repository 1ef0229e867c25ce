"""Checkpoints: an engine State with its records and metadata, in one file, atomically.

``save(path, state, records, meta)`` writes one ``.npz``: every array of the State
(batched or not; the jax-md neighbour list's index, reference positions, error code and
cell capacity included, so a restored run continues bit for bit), the records (any
nesting of dicts and lists of arrays, such as a list of per-chunk record dicts or
:func:`jaxdem.engine.run.simulate`'s dict of stacked arrays) and a JSON metadata dict.  It
writes a temporary file and renames it into place (``os.replace``), so a kill never
leaves a half-written checkpoint: the file holds the old checkpoint or the new one.  A
copy of the metadata goes to ``<path>.json`` beside it, for people and progress bars
to read (the ``.npz`` is the authority).

``load(path, template, fingerprint=...)`` puts the arrays back into a State built the
way the saved one was (the same scene spec, prepared: :func:`jaxdem.engine.step.prepare` or
:func:`jaxdem.studies.sweep.prepare_batch`, with the saved list slack).  The template gives the
structure and the static fields; the arrays (whose list capacities may have grown since
the template's allocation) come from the file.  ``fingerprint`` (any JSON value naming
what was run) must equal the saved one, so a checkpoint of another run is refused.

To continue a run::

    st, recs = simulate(spec, params, st0, n1, ..., info=info)
    checkpoint.save(d / "checkpoint.npz", st, recs, {"fingerprint": fp, "extra_capacity": info["extra_capacity"]})
    ...
    meta = checkpoint.read_meta(d / "checkpoint.npz", fingerprint=fp)
    template = step.prepare(spec, params, st0, meta["extra_capacity"])
    st, recs, meta = checkpoint.load(d / "checkpoint.npz", template, fingerprint=fp)
    st, more = simulate(spec, params, st, n2, ..., prepared=True, extra_capacity=meta["extra_capacity"])

With chunk boundaries at the same steps (``n1`` a multiple of ``chunk_steps``) this gives
the numbers of one uninterrupted run (tests/test_checkpoint.py).  To start a new run
from a saved state with other parameters, load it the same way and pass new Params.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path
from typing import Any, cast

import numpy as np

#: the layout version written to every checkpoint
FORMAT = 1
_NBRS = ("nbrs.idx", "nbrs.reference_position", "nbrs.error", "nbrs.cell_list_capacity")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used here (another run, another layout, a template
    built otherwise); the message names the field and the fix."""


def save(path, state, records=None, meta=None) -> Path:
    """Write ``state``, ``records`` and ``meta`` (a JSON-serialisable dict) to ``path``
    (``.npz``) atomically, and a copy of ``meta`` to ``path`` with suffix ``.json``.
    Returns the path."""
    from jaxdem.output.io import jsonable

    path = Path(path)
    arrays: dict[str, Any] = _state_arrays(state)
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(records, list):  # one file per item, each written once (see _save_items)
        gen, stale = _save_items(path, records)
        arrays["records_items"] = np.asarray([gen, len(records)])
        tree = None
    else:
        stale, tree = [], _encode(records, arrays)
    text = json.dumps(dict(meta or {}), default=jsonable)
    arrays["meta"] = np.asarray(text)
    arrays["records_tree"] = np.asarray(json.dumps(tree))
    arrays["format"] = np.asarray(FORMAT)
    _replace_atomically(path, lambda fh: np.savez(fh, **arrays), "wb")
    _replace_atomically(path.with_suffix(".json"), lambda fh: fh.write(text), "w")
    for f in stale:  # an earlier list's items, no longer named by the checkpoint
        f.unlink(missing_ok=True)
    return path


#: per checkpoint path: (generation, ids of the list items already in their files)
_WRITTEN: dict[str, tuple[int, list[int]]] = {}


def _items_dir(path: Path) -> Path:
    return path.with_name(path.stem + ".records")


def _save_items(path: Path, records: list):
    """Write the items of ``records`` that no earlier save of this list wrote, one file
    each (``<checkpoint>.records/<generation>_<k>.npz``): a run's records grow by a chunk
    at a time, so each chunk's records are written once, not again at every later
    checkpoint (which made a long run's checkpoints cost O(chunks^2)).  Another list (a
    new run, a new sweep group) starts a new generation, so a checkpoint never names a
    file of another list; returns (generation, the files of earlier generations)."""
    d = _items_dir(path)
    d.mkdir(exist_ok=True)
    if str(path) in _WRITTEN:
        gen, ids = _WRITTEN[str(path)]
    else:  # (a resumed run: past the generations an earlier process left, never over them)
        gen = max([0] + [int(f.name.split("_")[0]) for f in d.glob("*_*.npz") if f.name.split("_")[0].isdigit()]) + 1
        ids = []
    same = len(ids) <= len(records) and all(id(r) == i for r, i in zip(records, ids))
    if not same or not all((d / f"{gen}_{k}.npz").exists() for k in range(len(ids))):
        gen, ids = gen + 1, []
    for k in range(len(ids), len(records)):
        arrays: dict[str, Any] = {}
        arrays["tree"] = np.asarray(json.dumps(_encode(records[k], arrays)))
        _replace_atomically(d / f"{gen}_{k}.npz", lambda fh, a=arrays: np.savez(fh, **a), "wb")
        ids.append(id(records[k]))
    _WRITTEN[str(path)] = (gen, ids)
    return gen, [f for f in d.glob("*.npz") if not f.name.startswith(f"{gen}_")]


def _load_items(path: Path, gen: int, n: int) -> list:
    items = []
    for k in range(n):
        f = _items_dir(path) / f"{gen}_{k}.npz"
        try:
            with np.load(f, allow_pickle=False) as z:
                arrays = {key: z[key] for key in z.files}
        except OSError:
            raise CheckpointError(f"{path}: its records file {f} is missing or unreadable; start the run again "
                                  "without resuming") from None
        items.append(_decode(json.loads(str(arrays["tree"])), arrays))
    return items


def read_meta(path, fingerprint=None) -> dict:
    """The metadata dict of the checkpoint at ``path`` (checked against ``fingerprint``
    when one is given)."""
    with np.load(path, allow_pickle=False) as z:
        return _checked_meta(path, z, fingerprint)


def load(path, template, fingerprint=None) -> tuple[Any, Any, dict]:
    """(state, records, meta) from the checkpoint at ``path``; ``template`` is a State
    prepared as the saved one was (see the module docstring)."""
    with np.load(path, allow_pickle=False) as z:
        meta = _checked_meta(path, z, fingerprint)
        arrays = {k: z[k] for k in z.files}
    state = _restore_state(path, template, arrays)
    if "records_items" in arrays:
        gen, n = (int(v) for v in arrays["records_items"])
        records = _load_items(Path(path), gen, n)
    else:
        records = _decode(json.loads(str(arrays["records_tree"])), arrays)
    return state, records, meta


def remove(path):
    """Delete the checkpoint at ``path`` and its ``.json`` copy (those that exist)."""
    path = Path(path)
    for p in (path, path.with_suffix(".json")):
        if p.exists():
            p.unlink()
    shutil.rmtree(_items_dir(path), ignore_errors=True)
    _WRITTEN.pop(str(path), None)


# ----------------------------------------------------------------------------------
# layout
# ----------------------------------------------------------------------------------


def _replace_atomically(path, write, mode):
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, mode) as fh:
            write(fh)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _checked_meta(path, z, fingerprint):
    fmt = int(z["format"]) if "format" in z.files else None
    if fmt != FORMAT:
        raise CheckpointError(f"{path} is not a jaxdem checkpoint of format {FORMAT} (format: {fmt}); "
                              "start the run again without resuming from it")
    meta = json.loads(str(z["meta"]))
    if fingerprint is not None and meta.get("fingerprint") != fingerprint:
        raise CheckpointError(f"{path} holds a checkpoint of a different run (its fingerprint differs); "
                              "resume with the configuration it was written for, or start again")
    return meta


def _state_arrays(state):
    """Every array of a State (batched or not), the neighbour list's included, by name
    (``state.pos``, ``state.guard.code``, ``state.pairs.static.R_eff``, ``nbrs.idx``)."""
    out = dict(_named_leaves(dataclasses.replace(state, nbrs=None), "state"))
    nbrs = state.nbrs
    if nbrs is not None:
        cap = nbrs.cell_list_capacity
        out.update(zip(_NBRS, (np.asarray(nbrs.idx), np.asarray(nbrs.reference_position),
                               np.asarray(nbrs.error.code), np.asarray(-1 if cap is None else cap))))
    return out


def _children(obj, name):
    """(name, child) of a State node: dataclass fields, NamedTuple fields, tuple items."""
    if dataclasses.is_dataclass(obj):
        return [(f"{name}.{f.name}", getattr(obj, f.name)) for f in dataclasses.fields(obj)]
    if isinstance(obj, tuple) and hasattr(obj, "_fields"):
        return [(f"{name}.{f}", getattr(obj, f)) for f in cast(Any, obj)._fields]  # a NamedTuple
    if isinstance(obj, (tuple, list)):
        return [(f"{name}.{k}", v) for k, v in enumerate(obj)]
    return None


def _named_leaves(obj, name):
    if obj is None:
        return []
    kids = _children(obj, name)
    if kids is None:
        return [(name, np.asarray(obj))]
    return [leaf for n, v in kids for leaf in _named_leaves(v, n)]


def _rebuilt(obj, name, arrays) -> Any:
    """``obj`` (a template node) with every array replaced by ``arrays[name]``."""
    import jax.numpy as jnp

    if obj is None:
        return None
    kids = _children(obj, name)
    if kids is None:
        return jnp.asarray(arrays[name])
    new = [_rebuilt(v, n, arrays) for n, v in kids]
    if dataclasses.is_dataclass(obj):
        return dataclasses.replace(cast(Any, obj), **{f.name: v for f, v in zip(dataclasses.fields(obj), new)})
    if hasattr(obj, "_fields"):
        return obj._replace(**dict(zip(obj._fields, new)))
    return type(obj)(new)


def _restore_state(path, template, arrays):
    """Put checkpointed arrays back into a State built like the saved one."""
    import jax.numpy as jnp

    nbrs = template.nbrs
    base = dataclasses.replace(template, nbrs=None)
    leaves = _named_leaves(base, "state") + ([(k, None) for k in _NBRS] if nbrs is not None else [])
    saved = [k for k in arrays if k.startswith(("state.", "nbrs."))]
    names = [n for n, _ in leaves]
    missing, extra = sorted(set(names) - set(saved)), sorted(set(saved) - set(names))
    if missing or extra:
        raise CheckpointError(
            f"{path}: the template State does not match the saved one (in the template only: {missing}; "
            f"in the checkpoint only: {extra}); build the template with the saved run's scene spec and prepare "
            "it (step.prepare / sweep.prepare_batch) as that run was")
    for name, leaf in leaves:
        a = arrays[name]
        if leaf is not None and (a.ndim != leaf.ndim or a.dtype != leaf.dtype):
            raise CheckpointError(
                f"{path}: {name} is {a.dtype}{list(a.shape)} in the checkpoint but {leaf.dtype}{list(leaf.shape)} "
                "in the template; a batched checkpoint needs a batched template, and the scene's dtype must match "
                "(SceneSpec.dtype)")
    st = _rebuilt(base, "state", arrays)
    if nbrs is not None:
        idx = jnp.asarray(arrays["nbrs.idx"])
        cap = int(arrays["nbrs.cell_list_capacity"])
        nbrs = dataclasses.replace(
            nbrs, idx=idx, reference_position=jnp.asarray(arrays["nbrs.reference_position"]),
            error=dataclasses.replace(nbrs.error, code=jnp.asarray(arrays["nbrs.error"])),
            max_occupancy=int(idx.shape[-1]), cell_list_capacity=None if cap < 0 else cap,
        )
    return dataclasses.replace(st, nbrs=nbrs)


def _encode(tree, arrays):
    """The records' nesting as JSON (dicts, lists, None), each array replaced by its
    number; the arrays go to ``arrays["records.<number>"]``."""
    out = []

    def enc(t):
        if t is None:
            return None
        if isinstance(t, dict):
            return {"dict": {str(k): enc(v) for k, v in t.items()}}
        if isinstance(t, (list, tuple)):
            return {"list": [enc(v) for v in t]}
        out.append(np.asarray(t))
        return len(out) - 1

    tree = enc(tree)
    arrays.update((f"records.{n}", a) for n, a in enumerate(out))
    return tree


def _decode(tree, arrays):
    if tree is None:
        return None
    if isinstance(tree, int):
        return arrays[f"records.{tree}"]
    if "dict" in tree:
        return {k: _decode(v, arrays) for k, v in tree["dict"].items()}
    return [_decode(v, arrays) for v in tree["list"]]


__all__ = ["save", "load", "read_meta", "remove", "CheckpointError", "FORMAT"]

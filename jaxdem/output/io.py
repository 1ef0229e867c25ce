"""Trajectory files: ``.npz`` archives of the recorded observables plus metadata.

Layout of a trajectory written by :func:`save_trajectory`:

* ``t`` (R,): times of the records; ``x`` (R, N, 3): positions (observable ``pos``);
  ``v`` (R, N, 3): velocities (``vel``); ``omega`` (R, N, 3): angular velocities;
* every other recorded observable under its own name (``energy`` (R,), ``force``,
  ``torque``, ``active``, ``wall_force`` (R, W, 3), ``momentum`` (R, 3)); a dict
  observable such as ``energies`` is flattened to ``energies.kinetic``, ... ;
* optional static per-grain arrays (``radius``, ``mass``, ``material``) under
  ``static.<name>``;
* ``metadata``: a JSON string (any JSON-serialisable dict: scene name, dt, config, ...).

Only numpy is needed to read it back: ``np.load(path)`` works; :func:`load_trajectory`
also parses the metadata and restores the observable names.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

#: observable name -> name in the file
RENAME = {"pos": "x", "vel": "v"}
_BACK = {v: k for k, v in RENAME.items()}
FORMAT_VERSION = 1


def jsonable(o):
    """``json.dumps(..., default=jsonable)``: numpy (and jax) scalars become Python
    numbers, arrays become lists, anything else its ``str``."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray) or hasattr(o, "__array__"):
        return np.asarray(o).tolist()
    return str(o)


def _json_default(o):
    if isinstance(o, (np.generic, np.ndarray, Path)) or hasattr(o, "__array__"):
        return jsonable(o)
    return repr(o)


def to_json(obj, **kw) -> str:
    """json.dumps that accepts numpy / jax scalars and arrays."""
    return json.dumps(obj, default=_json_default, **kw)


def _flatten(records: dict[str, Any] | None, prefix: str = ""):
    out = {}
    for k, v in (records or {}).items():
        name = prefix + RENAME.get(k, k) if not prefix else prefix + k
        if isinstance(v, dict):
            out.update(_flatten(v, prefix=name + "."))
        else:
            out[name] = np.asarray(v)
    return out


def save_trajectory(path, records, metadata=None, static=None) -> Path:
    """Write the records of :func:`jaxdem.engine.run.simulate` to ``path`` (.npz).

    records: dict of stacked arrays (observable name -> array with a leading record
    axis; dict observables are flattened).  ``pos``/``vel`` are stored as ``x``/``v``.
    metadata: JSON-serialisable dict.  static: dict of per-grain arrays (radius, mass,
    ...) stored as ``static.<name>``.  The file is written atomically (a temporary
    file renamed into place), so an interrupted write never leaves a truncated file.
    Returns the path.
    """
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    arrays = _flatten(records)
    for k, v in (static or {}).items():
        arrays[f"static.{k}"] = np.asarray(v)
    meta = dict(metadata or {})
    meta.setdefault("format_version", FORMAT_VERSION)
    meta["n_records"] = int(len(arrays["t"])) if "t" in arrays else 0
    arrays["metadata"] = np.asarray(to_json(meta))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def load_trajectory(path, observable_names: bool = False) -> dict:
    """Read a trajectory written by :func:`save_trajectory`.

    Returns a dict of numpy arrays (``t``, ``x``, ``v``, ``omega``, ...) plus
    ``metadata`` (the parsed dict) and ``static`` (dict of per-grain arrays).  With
    ``observable_names=True`` the keys are the observables' (``pos``, ``vel``) and
    flattened dict observables are nested again (``energies`` -> dict).
    """
    out: dict = {}
    static: dict = {}
    with np.load(path, allow_pickle=False) as z:
        for k in z.files:
            if k == "metadata":
                continue
            if k.startswith("static."):
                static[k[len("static."):]] = z[k]
            else:
                out[k] = z[k]
        meta = json.loads(str(z["metadata"])) if "metadata" in z.files else {}
    if observable_names:
        nested: dict = {}
        for k, v in out.items():
            if "." in k:
                a, b = k.split(".", 1)
                nested.setdefault(a, {})[b] = v
            else:
                nested[_BACK.get(k, k)] = v
        out = nested
    out["metadata"] = meta
    out["static"] = static
    return out


__all__ = ["save_trajectory", "load_trajectory", "to_json", "jsonable", "RENAME"]


def versions() -> dict:
    """The versions a result was produced with (every summary records them), and the
    device it ran on."""
    import platform
    from importlib import metadata

    out = {}
    for name in ("jaxdem", "jax", "jaxlib", "jax-md", "numpy"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    out["python"] = platform.python_version()
    try:
        import jax

        out["device"] = str(jax.devices()[0])
    except Exception as err:  # pragma: no cover - never lose a summary over this
        out["device"] = f"unknown ({err})"
    return out


def agg_unless_notebook():
    """Draw off-screen (matplotlib's Agg backend), as on a headless machine, unless this
    runs inside a Jupyter kernel: there the inline backend shows the figures, and a
    switch to Agg would stop every later figure of the notebook from showing."""
    import sys

    if "ipykernel" in sys.modules:
        return
    import matplotlib

    matplotlib.use("Agg")

"""jax-md's cell lists without the rest of jax-md.

jaxdem uses two modules of jax-md: ``partition`` (cell and neighbour lists) and
``space``.  ``import jax_md`` runs ``jax_md/__init__.py``, which imports every module
(energy, nn with flax and e3nn-jax, rigid_body, simulate, ...): 6 s of a 17.5 s warm
start of a 1 time-unit ``jaxdem run`` (rigid_body alone traces and compiles ~100 small
eager ops at import).  ``partition`` itself needs only ``space``, ``dataclasses``,
``util`` and ``jraph``: 0.1 s.

The light path makes the ``jax_md`` package object from its import spec *without*
running its ``__init__``, then imports the two submodules into it.  The package keeps a
module ``__getattr__`` (PEP 562), so code that imports jax-md later in the same process
still finds all of it: ``jax_md.energy`` (or ``from jax_md import simulate``) imports
that submodule on first use, and any other name runs the real ``__init__`` in that same
module and is answered from it.

It depends on jax-md's package layout (what ``partition`` imports), so it is taken only
for the jax-md versions it was tested on (:data:`TESTED`), and it falls back to the
full ``import jax_md`` if it fails for any reason, or if ``JAXDEM_FULL_JAX_MD=1`` is set
(tests/test_jaxmd_import.py runs both paths in fresh processes).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys

TESTED = ((0, 2),)
"""jax-md (major, minor) versions whose ``partition`` imports only space, dataclasses,
util (and jraph) of jax-md; the light path was tested on 0.2.29."""

PATH: dict[str, str | None] = {"used": None}
"""Which path loaded jax-md in this process: "light", "full" or "already" (jax_md was
imported before jaxdem asked for it); None before the first call."""


def _version():
    try:
        from importlib.metadata import version

        parts = version("jax-md").split(".")
        return int(parts[0]), int(parts[1])
    except Exception:
        return None


def _light():
    """Import jax_md.partition and jax_md.space without running jax_md/__init__.py."""
    spec = importlib.util.find_spec("jax_md")
    if spec is None or spec.submodule_search_locations is None or spec.loader is None:
        raise ImportError("jax_md is not an importable package")
    pkg = importlib.util.module_from_spec(spec)

    def _rest_of_jax_md(name):
        # a name the light path did not import: a submodule is imported on its own (as
        # ``from jax_md import energy`` would); anything else runs the real __init__ in
        # this module object and is answered from it
        if name.startswith("__"):
            raise AttributeError(f"module 'jax_md' has no attribute {name!r}")
        full = f"jax_md.{name}"
        if full in sys.modules or importlib.util.find_spec(full) is not None:
            return importlib.import_module(full)
        pkg.__dict__.pop("__getattr__", None)
        spec.loader.exec_module(pkg)
        try:
            return pkg.__dict__[name]
        except KeyError:
            raise AttributeError(f"module 'jax_md' has no attribute {name!r}") from None

    pkg.__getattr__ = _rest_of_jax_md
    before = set(sys.modules)
    sys.modules["jax_md"] = pkg
    try:
        partition = importlib.import_module("jax_md.partition")
        space = importlib.import_module("jax_md.space")
    except BaseException:
        for m in set(sys.modules) - before:  # leave no half-made jax_md behind
            if m == "jax_md" or m.startswith("jax_md."):
                del sys.modules[m]
        raise
    return partition, space


def _full():
    from jax_md import partition, space

    return partition, space


def modules():
    """(jax_md.partition, jax_md.space), by the light path where it is safe."""
    if "jax_md" in sys.modules:
        if PATH["used"] is None:
            PATH["used"] = "already"
        return _full()
    if not os.environ.get("JAXDEM_FULL_JAX_MD") and _version() in TESTED:
        try:
            out = _light()
            PATH["used"] = "light"
            return out
        except Exception:  # pragma: no cover - a jax-md layout we have not seen
            pass
    out = _full()
    PATH["used"] = "full"
    return out


"""jaxdem: a JAX-native, differentiable DEM simulator for granular matter.

Functional design: a static, hashable :class:`SceneSpec`; a :class:`Params` pytree of
everything a sweep may vary or differentiate; a :class:`State` pytree of fixed-capacity
arrays with an ``active`` mask; pure steps run by ``lax.scan`` in jitted chunks.

Importing jaxdem changes no global state.  Call :func:`setup_jax` once, before building
a scene: it turns on ``jax_enable_x64`` (physics runs in float64 unless a scene asks for
float32) and sets jaxdem's XLA:CPU flag (:mod:`jaxdem.engine.backend`).  The command
line does this itself.

The layers, from the bottom up: :mod:`jaxdem.engine`, :mod:`jaxdem.scene`,
:mod:`jaxdem.observe`, :mod:`jaxdem.output`, :mod:`jaxdem.studies`,
:mod:`jaxdem.verify` and :mod:`jaxdem.cli`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from jaxdem.version import __version__

# The names below load on first use (PEP 562), so that ``import jaxdem.cli`` and the
# processes it starts (a sweep's workers) import jax only when a command needs it.
_FROM = {
    "step": None, "X64Error": "jaxdem.engine.backend", "setup_jax": "jaxdem.engine.backend",
    "use_cores": "jaxdem.engine.backend", "SimulationError": "jaxdem.engine.run", "simulate": "jaxdem.engine.run",
    "Motion": "jaxdem.engine.spec", "Params": "jaxdem.engine.spec", "SceneSpec": "jaxdem.engine.spec",
    "WallParams": "jaxdem.engine.spec", "WallSpec": "jaxdem.engine.spec", "gravity_incline": "jaxdem.engine.spec",
    "make_params": "jaxdem.engine.spec", "State": "jaxdem.engine.state", "make_state": "jaxdem.engine.state",
    "TimeStepError": "jaxdem.engine.timestep", "check_dt": "jaxdem.engine.timestep",
}

if TYPE_CHECKING:
    from jaxdem.engine import step
    from jaxdem.engine.backend import X64Error, setup_jax, use_cores
    from jaxdem.engine.run import SimulationError, simulate
    from jaxdem.engine.spec import Motion, Params, SceneSpec, WallParams, WallSpec, gravity_incline, make_params
    from jaxdem.engine.state import State, make_state
    from jaxdem.engine.timestep import TimeStepError, check_dt


def __getattr__(name: str):
    if name in _FROM:
        where = _FROM[name]
        value = importlib.import_module("jaxdem.engine.step") if where is None else getattr(importlib.import_module(where), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'jaxdem' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_FROM))


__all__ = [
    "Motion", "Params", "SceneSpec", "WallParams", "WallSpec", "gravity_incline", "make_params",
    "State", "make_state", "step",
    "SimulationError", "TimeStepError", "X64Error", "check_dt", "simulate", "setup_jax", "use_cores",
    "__version__",
]

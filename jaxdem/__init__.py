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

from jaxdem.engine import step
from jaxdem.engine.backend import X64Error, setup_jax, use_cores
from jaxdem.engine.run import SimulationError, simulate
from jaxdem.engine.spec import Motion, Params, SceneSpec, WallParams, WallSpec, gravity_incline, make_params
from jaxdem.engine.state import State, make_state
from jaxdem.engine.timestep import TimeStepError, check_dt
from jaxdem.version import __version__

__all__ = [
    "Motion", "Params", "SceneSpec", "WallParams", "WallSpec", "gravity_incline", "make_params",
    "State", "make_state", "step",
    "SimulationError", "TimeStepError", "X64Error", "check_dt", "simulate", "setup_jax", "use_cores",
    "__version__",
]

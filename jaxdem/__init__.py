"""jaxdem: a JAX-native, differentiable DEM simulator for granular matter.

Functional design: a static, hashable :class:`SceneSpec`; a :class:`Params` pytree of
everything a sweep may vary or differentiate; a :class:`State` pytree of fixed-capacity
arrays with an ``active`` mask; pure steps run by ``lax.scan`` in jitted chunks.

On import (jax 0.10 only, before any jax computation) jaxdem also turns off XLA:CPU's
YNNPACK reduce fusion, which made the DEM step 1.3x slower (``jaxdem/_xla.py``; set
``JAXDEM_NO_XLA_FLAGS=1`` to keep the XLA defaults).

``jaxdem.use_cores(1)``, called before the first jax computation, runs a small scene
(N below a few thousand) on one CPU core, which is faster than two (``jaxdem/_xla.py``).

Float64 is enabled on import (physics runs in float64 by default; a scene may ask for
float32 through ``SceneSpec.dtype``).
"""

from ._xla import CPU_XLA_FLAGS_SET, use_cores  # noqa: F401  (must run before the jax backend starts)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from .spec import Motion, Params, SceneSpec, WallParams, WallSpec, gravity_incline, make_params  # noqa: E402
from .state import State, make_state  # noqa: E402
from . import step  # noqa: E402  (module: step.step, step.batched_step, step.energy)
from .run import SimulationError, TimeStepError, check_dt, simulate  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Motion", "Params", "SceneSpec", "WallParams", "WallSpec", "gravity_incline", "make_params",
    "State", "make_state", "step",
    "SimulationError", "TimeStepError", "check_dt", "simulate", "use_cores",
]

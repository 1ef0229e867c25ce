"""Scene files: one schema for every file, validated with clear errors.

* :func:`load_scene` reads a general scene file (TOML path or parsed dict) into a
  :class:`Scene`: the static :class:`~jaxdem.engine.spec.SceneSpec`, the
  :class:`~jaxdem.engine.spec.Params` pytree, the initial :class:`~jaxdem.engine.state.State`, the run
  settings and the fully resolved configuration.
* :func:`resolve_channel` reads a channel scene file (one with ``[channel]``: the
  vibrated micro-sorter and its channels); :mod:`jaxdem.studies.sorter` builds and runs it.
  Sweep files are channel scene files plus ``[sweep]`` (:mod:`jaxdem.studies.sweep`).

Every key of every section is listed in :data:`SCHEMA` (:mod:`.schema`) with its type,
range, default, units and meaning; ``configs/README.md``'s key reference is generated
from it (:func:`key_reference`, ``jaxdem keys``).  The rules, everywhere:

* an unknown key, at any level, is an error naming its full path (``contact.gama_n``)
  and the closest valid key;
* a wrong type, an out-of-range value or a missing required field is an error
  (:class:`ConfigError`, a ``ValueError``) naming the field and the fix;
* a key that is valid but has no effect with the chosen options (``contact.k_n`` with
  ``normal = "hertz"``) is a :class:`ConfigWarning` (an error with ``strict=True``).

The reader is table-driven rather than pydantic v2 or attrs/cattrs: the files are
TOML tables whose rules cross keys (alternatives such as nu / frequency_hz and N / eta,
keys that only some laws read, material matrices sized by another section), and the
errors must name the fix; with a model library those would all be custom validators,
and its messages would have to be rewritten anyway.

Units are the engine's: grain diameter d = 1, grain mass m = 1 (density 6/pi), g = 1,
so one time unit is sqrt(d/g); ``scene.time_unit_s`` (default 0.018 s, the thesis's
3.2 mm grains) converts frequencies given in Hz: nu = frequency_hz * time_unit_s.
"""

from jaxdem.scene.channel import resolve as resolve_channel
from jaxdem.scene.general import Scene, load_scene
from jaxdem.scene.reader import ConfigError, ConfigWarning, apply_overrides, hz_to_nu, nu_to_hz, read_toml
from jaxdem.scene.reference import key_reference
from jaxdem.scene.schema import CHANNEL_DEFAULTS, DEFAULT_TIME_UNIT_S, DEFAULTS, SCHEMA, SWEEP_AXES, Key

__all__ = [
    "CHANNEL_DEFAULTS", "DEFAULT_TIME_UNIT_S", "ConfigError", "ConfigWarning", "DEFAULTS", "Key", "SCHEMA", "SWEEP_AXES", "Scene",
    "apply_overrides", "hz_to_nu", "key_reference", "load_scene", "nu_to_hz", "read_toml", "resolve_channel",
]

"""Reading a parsed TOML file: typed getters with clear errors, overrides.

Every getter names the key's full path (``contact.gamma_n``, ``walls[2].normal``) and
the fix; an unknown key gets the closest valid one (difflib) and, when the key belongs to
another section, that section's name.  Used for every section of every file.
"""

from __future__ import annotations

import builtins
import copy
import difflib
import math
import re
import tomllib
import warnings
from pathlib import Path
from typing import Any, overload

import numpy as np

from jaxdem.scene.schema import DEFAULT_TIME_UNIT_S, SCHEMA


class ConfigError(ValueError):
    """The scene file is invalid; the message names the key path and the fix."""


class ConfigWarning(UserWarning):
    """A valid key that has no effect with the chosen options."""


def warner(strict, stacklevel=4):
    """(warn, messages): ``warn(msg)`` issues a :class:`ConfigWarning` and keeps the
    message, or raises a :class:`ConfigError` in strict mode."""
    msgs: list[str] = []

    def warn(msg):
        if strict:
            raise ConfigError(msg + " (strict mode)")
        msgs.append(msg)
        warnings.warn(msg, ConfigWarning, stacklevel=stacklevel)

    return warn, msgs


def hz_to_nu(frequency_hz, time_unit_s=DEFAULT_TIME_UNIT_S):
    """Frequency in Hz -> cycles per time unit: nu = frequency_hz * time_unit_s."""
    return frequency_hz * time_unit_s


def nu_to_hz(nu, time_unit_s=DEFAULT_TIME_UNIT_S):
    """Cycles per time unit -> Hz: frequency_hz = nu / time_unit_s."""
    return nu / time_unit_s


_REQ = object()


def show_value(v):
    if isinstance(v, str):
        return f"the string {v!r}"
    if isinstance(v, bool):
        return f"the bool {str(v).lower()}"
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return f"a list of {len(v)}"
    return repr(v)


def _is_num(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _num(v, path, hint=""):
    if not _is_num(v):
        fix = ""
        if isinstance(v, str):
            try:
                float(v)
                fix = "; remove the quotes"
            except ValueError:
                pass
        raise ConfigError(f"{path} must be a number, got {show_value(v)}{fix}{hint}")
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(f"{path} must be finite, got {v}")
    return v


def _bounds(v, path, gt=None, ge=None, le=None, lt=None, what=""):
    bad = None
    if gt is not None and not v > gt:
        bad = f"> {gt:g}"
    elif ge is not None and not v >= ge:
        bad = f">= {ge:g}"
    elif le is not None and not v <= le:
        bad = f"<= {le:g}"
    elif lt is not None and not v < lt:
        bad = f"< {lt:g}"
    if bad:
        raise ConfigError(f"{path} must be {bad}, got {v:g}{what}")
    return v


def _vec3(v, path):
    if not isinstance(v, list) or len(v) != 3:
        raise ConfigError(f"{path} must be a 3-vector [x, y, z], got {show_value(v)}")
    return [_num(x, f"{path}[{i}]") for i, x in enumerate(v)]


def vec3_list(v, path, min_len=1):
    if not isinstance(v, list) or len(v) < min_len:
        raise ConfigError(f"{path} must be a list of (at least {min_len}) 3-vectors [[x, y, z], ...], got {show_value(v)}")
    return [_vec3(x, f"{path}[{i}]") for i, x in enumerate(v)]


class Table:
    """One table of the file: unknown-key check, typed getters, resolved output."""

    def __init__(self, d, path, schema, allowed=None, warn=None):
        if not isinstance(d, dict):
            raise ConfigError(f"{path or 'the scene'} must be a table, got {show_value(d)}")
        self.d, self.path, self.schema = d, path, schema
        self.keys = SCHEMA[schema]
        self.out: dict = {}
        valid = list(self.keys) if allowed is None else list(allowed)
        for k in d:
            if k not in valid:
                raise ConfigError(_unknown(path, k, valid, self.keys, schema))

    def p(self, k):
        return f"{self.path}.{k}" if self.path else k

    def has(self, k):
        return k in self.d

    def _hint(self, k):
        return f" ({self.keys[k].doc})" if k in self.keys else ""

    def raw(self, k: builtins.str, default: Any = _REQ, hint: builtins.str = "") -> Any:
        if k in self.d:
            return self.d[k]
        if default is _REQ:
            raise ConfigError(f"{self.p(k)} is required{hint or ': ' + self.keys[k].doc}")
        return default

    @overload
    def num(self, k: builtins.str, default: float = ..., hint: builtins.str = "", **b: float | None) -> float: ...
    @overload
    def num(self, k: builtins.str, default: None, hint: builtins.str = "", **b: float | None) -> float | None: ...
    def num(self, k, default=_REQ, hint="", **b):
        v = self.raw(k, default, hint)
        if v is None:
            self.out[k] = None
            return None
        v = _bounds(_num(v, self.p(k)), self.p(k), **b, what=self._hint(k))
        self.out[k] = v
        return v

    @overload
    def int(self, k: builtins.str, default: builtins.int = ..., ge: builtins.int | None = None, hint="") -> builtins.int: ...
    @overload
    def int(self, k: builtins.str, default: None, ge: builtins.int | None = None, hint="") -> builtins.int | None: ...
    def int(self, k, default=_REQ, ge=None, hint=""):
        v = self.raw(k, default, hint)
        if v is None:
            self.out[k] = None
            return None
        if isinstance(v, bool) or not isinstance(v, int):
            if _is_num(v) and float(v).is_integer():
                v = int(v)
            else:
                raise ConfigError(f"{self.p(k)} must be an integer, got {show_value(v)}")
        if ge is not None and v < ge:
            raise ConfigError(f"{self.p(k)} must be >= {ge}, got {v}{self._hint(k)}")
        self.out[k] = v
        return v

    def int_or_auto(self, k: builtins.str, default: Any = _REQ, ge: builtins.int | None = None):
        """An integer, or the string "auto"."""
        if self.raw(k, default) == "auto":
            self.out[k] = "auto"
            return "auto"
        try:
            return self.int(k, default, ge)
        except ConfigError as err:
            raise ConfigError(f"{err} or \"auto\"") from None

    def bool(self, k, default=_REQ):
        v = self.raw(k, default)
        if not isinstance(v, bool):
            raise ConfigError(f"{self.p(k)} must be true or false, got {show_value(v)}")
        self.out[k] = v
        return v

    @overload
    def str(self, k: builtins.str, default: builtins.str = ...) -> builtins.str: ...
    @overload
    def str(self, k: builtins.str, default: None) -> builtins.str | None: ...
    def str(self, k, default=_REQ):
        v = self.raw(k, default)
        if v is not None and not isinstance(v, str):
            raise ConfigError(f"{self.p(k)} must be a string, got {show_value(v)}")
        self.out[k] = v
        return v

    def choice(self, k, choices, default=_REQ):
        v = self.raw(k, default)
        if not isinstance(v, str) or v not in choices:
            close = difflib.get_close_matches(str(v), choices, n=1) if isinstance(v, str) else []
            sugg = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(f"{self.p(k)} = {v!r} is not one of {', '.join(map(repr, choices))}{sugg}")
        self.out[k] = v
        return v

    @overload
    def vec3(self, k: builtins.str, default: list[float] | tuple[float, ...] = ..., hint: builtins.str = "") -> list[float]: ...
    @overload
    def vec3(self, k: builtins.str, default: None, hint: builtins.str = "") -> list[float] | None: ...
    def vec3(self, k, default=_REQ, hint=""):
        v = self.raw(k, default, hint)
        if v is None:
            self.out[k] = None
            return None
        v = _vec3(v, self.p(k))
        self.out[k] = v
        return v

    @overload
    def table(self, k: builtins.str, schema: builtins.str, default: dict) -> Table: ...
    @overload
    def table(self, k: builtins.str, schema: builtins.str, default: None = None) -> Table | None: ...
    def table(self, k, schema, default=None):
        v = self.raw(k, default)
        if v is None:
            return None
        return Table(v, self.p(k), schema)


def _unknown(path, key, valid, keys, schema):
    where = f"{path}.{key}" if path else key
    close = difflib.get_close_matches(key, valid, n=1, cutoff=0.6)
    msg = f"unknown key '{where}'"
    if close:
        cp = f"{path}.{close[0]}" if path else close[0]
        msg += f"; did you mean '{cp}'?"
    studies = ("", "channel file", "sweep", "critical", "design", schema)
    elsewhere = [s for s, ks in SCHEMA.items() if s not in studies and key in ks]
    if elsewhere:
        msg += f" ('{key}' is a key of {', '.join(f'[{s}]' for s in elsewhere)})"
    if not close:
        msg += f"  Valid keys{' of ' + path if path else ' (sections)'}: {', '.join(valid)}"
    if schema == "walls" and key in SCHEMA["walls"]:
        msg = f"'{where}' is not a key of this kind of wall; its keys are {', '.join(valid)}"
    return msg


def pair_matrix(v, path, M, what="", **b):
    """A pair constant: a number, or a symmetric (M, M) matrix."""
    if _is_num(v):
        return _bounds(_num(v, path), path, **b, what=what)
    if isinstance(v, list) and all(isinstance(r, list) for r in v):
        if len(v) != M or any(len(r) != M for r in v):
            raise ConfigError(
                f"{path} must be a number or a {M}x{M} matrix (one row and column per material, "
                f"n_materials = {M} from [[materials]]), got a {len(v)}x{len(v[0]) if v else 0} matrix"
            )
        a = np.array([[_bounds(_num(x, f"{path}[{i}][{j}]"), f"{path}[{i}][{j}]", **b, what=what) for j, x in enumerate(r)]
                      for i, r in enumerate(v)])
        if not np.allclose(a, a.T):
            raise ConfigError(f"{path} must be a symmetric matrix ({path}[i][j] = {path}[j][i])")
        return a.tolist()
    raise ConfigError(f"{path} must be a number or a {M}x{M} matrix (list of lists), got {show_value(v)}")


def per_grain(v, path, N, positive=True):
    """A number (broadcast) or a list of N numbers."""
    key = path.split(".")[-1]
    what = f" ({SCHEMA['particles'][key].doc})" if key in SCHEMA["particles"] else ""
    if isinstance(v, list):
        if len(v) != N:
            raise ConfigError(f"{path} has {len(v)} entries but there are {N} grains; give one per grain or a single value")
        vals = [_num(x, f"{path}[{i}]") for i, x in enumerate(v)]
        if positive:
            for i, x in enumerate(vals):
                _bounds(x, f"{path}[{i}]", gt=0, what=what)
        return vals
    x = _num(v, path)
    if positive:
        _bounds(x, path, gt=0, what=what)
    return x


def vec3_per_grain(v, path, N):
    if isinstance(v, list) and v and all(isinstance(r, list) for r in v):
        if len(v) != N:
            raise ConfigError(f"{path} has {len(v)} rows but there are {N} grains; "
                              "give one 3-vector per grain or a single 3-vector")
        return vec3_list(v, path)
    return _vec3(v, path)


def read_toml(path) -> dict:
    """Parse a TOML file, with a ConfigError naming the file on failure."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"scene file not found: {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None


_ALTERNATIVES = {
    "duration": ("n_steps",), "n_steps": ("duration",),
    "every": ("interval",), "interval": ("every",),
    "nu": ("frequency_hz",), "frequency_hz": ("nu",),
    "Y": ("hertz_k",), "hertz_k": ("Y",),
    "density": ("mass",), "mass": ("density",),
    "g": ("theta_deg", "g0"), "theta_deg": ("g",),
    "N": ("eta",), "eta": ("N",),
}


def apply_overrides(cfg: dict, overrides) -> dict:
    """Apply ``key.path=value`` overrides (value parsed as TOML, else a string);
    ``walls.0.origin=[0,0,1]`` indexes arrays of tables.  Setting one of two
    alternatives (duration / n_steps, every / interval, nu / frequency_hz, Y / hertz_k,
    density / mass, g / theta_deg, N / eta) removes the file's other one.  Returns a new dict."""
    cfg = copy.deepcopy(cfg)
    set_keys: set = set()
    for ov in overrides or ():
        if "=" not in ov:
            raise ConfigError(f"override {ov!r} must look like section.key=value")
        key, val = ov.split("=", 1)
        key = key.strip()
        try:
            value = tomllib.loads(f"v = {val}")["v"]
        except tomllib.TOMLDecodeError:
            value = val.strip()
        parts = key.split(".")
        node = cfg
        for i, p in enumerate(parts[:-1]):
            if isinstance(node, list):
                if not p.isdigit() or int(p) >= len(node):
                    raise ConfigError(f"override {key!r}: {'.'.join(parts[:i])} has {len(node)} entries; "
                                      f"index with 0..{len(node) - 1}")
                node = node[int(p)]
            else:
                node = node.setdefault(p, {})
            if not isinstance(node, (dict, list)):
                raise ConfigError(f"override {key!r}: {'.'.join(parts[:i + 1])} is not a table")
        last = parts[-1]
        if isinstance(node, list):
            if not last.isdigit() or int(last) >= len(node):
                raise ConfigError(f"override {key!r}: bad index {last!r}")
            node[int(last)] = value
        else:
            node[last] = value
            # an override replaces the file's alternative to it (every <-> interval, ...)
            for other in _ALTERNATIVES.get(last, ()):
                if other in node and f"{'.'.join(parts[:-1])}.{other}" not in set_keys:
                    del node[other]
        set_keys.add(key)
    return cfg


def override_label(overrides) -> str:
    """The ``--set`` overrides as a run's name shows them: ``frequency_hz=10,mu=0.3``
    (the last part of each key, the value as given, spaces dropped); ``scene.name`` is
    left out (an explicit name is used as it is)."""
    out = []
    for ov in overrides or ():
        if "=" not in ov:
            continue
        key, val = ov.split("=", 1)
        key = key.strip()
        if key == "scene.name":
            continue
        out.append(f"{key.split('.')[-1]}={''.join(val.split())}")
    return ",".join(out)


def name_with_overrides(name, overrides) -> str:
    """A run's name after its overrides: ``baseline_5hz`` with ``--set
    channel.frequency_hz=10`` is ``baseline_5hz[frequency_hz=10]``; unchanged without
    overrides, or when ``scene.name`` is among them (that name is used as given)."""
    if any(ov.split("=", 1)[0].strip() == "scene.name" for ov in overrides or ()):
        return name
    label = override_label(overrides)
    return f"{name}[{label}]" if label else name


def dir_name(name) -> str:
    """A run's name as a directory name: ``baseline_5hz[frequency_hz=10]`` ->
    ``baseline_5hz_frequency_hz=10`` (characters a shell would expand become ``_``)."""
    return re.sub(r"[^A-Za-z0-9._,=+@-]+", "_", str(name)).strip("_") or "run"

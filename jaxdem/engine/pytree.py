"""Frozen dataclasses registered as pytrees, whose ``replace`` keeps each leaf's dtype
(the form of Params, State and their parts)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Self, TypeVar, cast, dataclass_transform

import jax
import jax.core
import jax.numpy as jnp
import numpy as np

_C = TypeVar("_C", bound=type)
_T = TypeVar("_T", bound="DataclassInstance")

if TYPE_CHECKING:
    from _typeshed import DataclassInstance


class PyTreeNode:
    """Base of the pytree dataclasses: it declares ``replace`` (:func:`replace_cast`) to a type checker."""

    def replace(self, **kw: Any) -> Self:
        return replace_cast(cast(Any, self), **kw)  # every subclass is made a dataclass by pytree_dataclass


@dataclass_transform(frozen_default=True)
def pytree_dataclass(cls: _C) -> _C:
    """Register a frozen dataclass whose fields are all pytree children."""
    cls = dataclass(frozen=True)(cls)
    names = [f.name for f in dataclasses.fields(cls)]

    def flatten(obj):
        return [getattr(obj, n) for n in names], None

    def unflatten(_, children):
        return cls(*children)

    jax.tree_util.register_pytree_node(cls, flatten, unflatten)
    cls.replace = replace_cast
    return cls


def replace_cast(self: _T, **kw: Any) -> _T:
    """dataclasses.replace that casts new array values to the old leaf's dtype.

    A Python float passed as ``jnp.asarray(0.3)`` is *weakly typed*; putting it in the
    pytree would change the jit signature and recompile (MuJoCo MJX, google-deepmind/mujoco#2306).  Casting
    to the existing leaf's dtype keeps the signature, so sweeps never retrace."""
    for name, new in kw.items():
        old = getattr(self, name)
        if isinstance(old, (jax.Array, np.ndarray)) and not isinstance(new, jax.core.Tracer):
            kw[name] = put(new, old.dtype)
        elif isinstance(old, (jax.Array, np.ndarray)) and isinstance(new, jax.core.Tracer):
            kw[name] = new.astype(old.dtype)
    return dataclasses.replace(self, **kw)


def put(x: Any, dtype: Any = None) -> jax.Array:
    """``jnp.asarray(x, dtype)`` without an XLA program for a host value.

    A Python number, list or numpy array is converted by numpy and transferred
    (``jax.device_put``); ``jnp.asarray`` would trace, lower and load a one-op program
    for it (~7 ms each on a CPU, warm compile cache or not: the 30 of a scene's set-up cost
    a rerun ~0.2 s).  A jax array or a tracer goes through ``jnp.asarray``, so this
    works under ``jit``, ``vmap`` and ``grad`` too."""
    if not on_host(x) or (dtype is None and not isinstance(x, np.ndarray)):
        return jnp.asarray(x, dtype)  # (a Python number without a dtype stays weakly typed, as jnp makes it)
    return jax.device_put(np.asarray(x, dtype))


def on_host(*xs: Any) -> bool:
    """True if no leaf of ``xs`` is a jax array or a tracer (host values, which numpy can
    compute with)."""
    return not any(isinstance(v, jax.Array) for v in jax.tree.leaves(xs))


def prng_key(seed: Any) -> jax.Array:
    """``jax.random.PRNGKey(seed)`` without an XLA program for a host seed in [0, 2**31):
    the default threefry key of such a seed is the pair (0, seed) of uint32 in both
    precisions (checked against jax in tests/test_startup.py).  Any other seed or
    key implementation goes through jax."""
    impl = str(getattr(jax.config, "jax_default_prng_impl", "threefry2x32"))
    if (on_host(seed) and isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)
            and 0 <= int(seed) < 2**31 and impl == "threefry2x32"):
        return jax.device_put(np.array([0, int(seed)], np.uint32))
    return jax.random.PRNGKey(seed)

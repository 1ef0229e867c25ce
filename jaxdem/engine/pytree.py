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
            kw[name] = jnp.asarray(new, dtype=old.dtype)
        elif isinstance(old, (jax.Array, np.ndarray)) and isinstance(new, jax.core.Tracer):
            kw[name] = new.astype(old.dtype)
    return dataclasses.replace(self, **kw)

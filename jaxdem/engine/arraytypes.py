"""Shorthands for the jaxtyping annotations of the public API (annotations only: nothing
is checked at run time).  Shapes: N grains, C half-list slots, W walls, M materials."""

from __future__ import annotations

from collections.abc import Sequence

import numpy.typing as npt
from jaxtyping import Array, Bool, Float, Int, UInt32

__all__ = ["Array", "Bool", "Float", "Int", "UInt32", "Sequence", "PairConstant", "PairIn", "Vec3In", "PerMaterialIn"]

# a pair constant of Params: a scalar, or a symmetric (M, M) matrix indexed by material
PairConstant = Float[Array, ""] | Float[Array, "M M"]
# what make_params takes: host values (numbers, lists, numpy or jax arrays)
PairIn = Float[npt.ArrayLike, ""] | Float[npt.ArrayLike, "M M"]
Vec3In = Float[npt.ArrayLike, "3"]
PerMaterialIn = Float[npt.ArrayLike, " M"] | Float[npt.ArrayLike, ""]

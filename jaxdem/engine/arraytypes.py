"""Shorthands for the jaxtyping annotations of the public API (annotations only: nothing
is checked at run time).  Shapes: N grains, C half-list slots, W walls, M materials."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from jaxtyping import Array, Bool, Float, Int, UInt32

__all__ = ["Array", "Bool", "Float", "Int", "UInt32", "Sequence", "HostArray", "PairConstant", "PairIn", "Vec3In",
           "PerMaterialIn"]

# a pair constant of Params: a scalar, or a symmetric (M, M) matrix indexed by material
PairConstant = Float[Array, ""] | Float[Array, "M M"]
# what make_params takes: host values (numbers, lists, numpy or jax arrays).  Spelled as
# plain classes, not numpy.typing.ArrayLike: from numpy 2.5 that alias holds subscripted
# generics, which jaxtyping refuses when this module is imported
HostArray = np.ndarray | Array | float | int | bool | list | tuple
PairIn = Float[HostArray, ""] | Float[HostArray, "M M"]
Vec3In = Float[HostArray, "3"]
PerMaterialIn = Float[HostArray, " M"] | Float[HostArray, ""]

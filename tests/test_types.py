"""The public types are real: State's and Params' fields carry jaxtyping annotations with
the documented shapes and dtypes, and make_state / make_params build arrays that match
them (float32 scene, jaxtyping's isinstance checks; nothing is checked at run time)."""

from __future__ import annotations

import dataclasses
import typing

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int, UInt32

from jaxdem.engine import walls as wl
from jaxdem.engine.spec import Params, SceneSpec, make_params
from jaxdem.engine.state import Guard, State, make_state


def _dims(tp):
    """(dtype kind, dim string) of a jaxtyping annotation, None for anything else."""
    if not hasattr(tp, "dim_str"):
        return None
    return tp.dtype.__name__, tp.dim_str


def test_state_fields_carry_documented_shapes():
    hints = typing.get_type_hints(State)
    assert set(hints) == {f.name for f in dataclasses.fields(State)}
    want = {
        "pos": ("Float", "N 3"), "vel": ("Float", "N 3"), "omega": ("Float", "N 3"),
        "force": ("Float", "N 3"), "torque": ("Float", "N 3"),
        "radius": ("Float", "N"), "mass": ("Float", "N"), "material": ("Int", "N"), "active": ("Bool", "N"),
        "t": ("Float", ""), "step": ("Int", ""), "key": ("UInt32", "2"),
    }
    for name, dims in want.items():
        assert _dims(hints[name]) == dims, (name, hints[name])
    # optional fields: the array type or None
    for name, dims in {"history": "C 3", "wall_history": "N W 3", "wall_force": "W 3"}.items():
        args = typing.get_args(hints[name])
        assert type(None) in args, name
        assert [_dims(a) for a in args if a is not type(None)] == [("Float", dims)], name
    assert hints["guard"] is Guard


def test_params_fields_carry_documented_shapes():
    hints = typing.get_type_hints(Params)
    assert _dims(hints["dt"]) == ("Float", "")
    assert _dims(hints["gravity"]) == ("Float", "3")
    assert _dims(hints["Y"]) == ("Float", "M")
    assert _dims(hints["seed"]) == ("UInt32", "")
    for name in ("k_n", "gamma_n", "e", "A_visc", "epsilon", "gamma_t", "mu", "k_t"):  # scalar or (M, M)
        assert sorted(_dims(a)[1] for a in typing.get_args(hints[name])) == ["", "M M"], name


def test_make_state_matches_its_annotations_float32():
    walls = wl.box_walls((0, 0, 0), (4, 4, 4))
    spec = SceneSpec(n=5, dtype="float32", tangential="history", walls=tuple(w[0] for w in walls),
                     neighbor="all_pairs", n_materials=2)
    pos = np.array([[0.5 + 0.8 * i, 2.0, 2.0] for i in range(5)])
    st = make_state(spec, pos, radius=0.3, material=[0, 1, 0, 1, 0])
    hints = typing.get_type_hints(State)
    for name in ("pos", "vel", "omega", "force", "torque", "radius", "mass", "material", "active", "t", "step", "key"):
        assert isinstance(getattr(st, name), hints[name]), name
    assert isinstance(st.pos, Float[Array, "N 3"]) and st.pos.dtype == jnp.float32
    assert isinstance(st.radius, Float[Array, " N"]) and isinstance(st.active, Bool[Array, " N"])
    assert isinstance(st.material, Int[Array, " N"]) and isinstance(st.key, UInt32[Array, "2"])
    assert isinstance(st.wall_history, Float[Array, "N W 3"]) and st.wall_history.shape == (5, 6, 3)
    assert isinstance(st.wall_force, Float[Array, "W 3"])
    # N is bound once: a (N, 3) array and a (N,) array of another N do not match one annotation
    assert not isinstance(st.pos[:4], Float[Array, "5 3"])
    assert not isinstance(st.material, Float[Array, " N"])  # int32 is not a float

    params = make_params(spec, walls=[w[1] for w in walls], k_n=np.full((2, 2), 1e4))
    ph = typing.get_type_hints(Params)
    for name in ("dt", "gravity", "Y", "poisson", "k_n", "mu", "seed"):
        assert isinstance(getattr(params, name), ph[name]), name
    assert params.k_n.dtype == jnp.float32 and params.k_n.shape == (2, 2)


def test_pytree_dataclass_still_a_pytree_with_replace():
    import jax

    spec = SceneSpec(n=2, dtype="float32")
    st = make_state(spec, [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    leaves, treedef = jax.tree_util.tree_flatten(st)
    again = jax.tree_util.tree_unflatten(treedef, leaves)
    assert isinstance(again, State) and bool(jnp.all(again.pos == st.pos))
    st2 = st.replace(t=0.5)  # replace casts to the leaf's dtype (no weak type, no retrace)
    assert st2.t.dtype == jnp.float32 and not st2.t.weak_type

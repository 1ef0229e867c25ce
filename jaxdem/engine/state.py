"""The State pytree: fixed-capacity arrays plus an ``active`` mask.

Inactive grains (exited, waiting for re-insertion) keep their slot; they are masked out
of every force and parked away from the others in the neighbour box.  Arrays are never
resized.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jaxtyping import Array, Bool, Float, Int, UInt32

from jaxdem.engine.backend import require_x64
from jaxdem.engine.neighbors import Pairs
from jaxdem.engine.pytree import PyTreeNode, prng_key, put, pytree_dataclass
from jaxdem.engine.spec import SceneSpec
from jaxdem.engine.wall_lists import WallLists

# error codes raised by the runtime guard (see run.SimulationError)
ERR_NONE = 0
ERR_NONFINITE = 1
ERR_OVERLAP = 2
ERR_DOMAIN = 3
ERR_NAMES = {ERR_NONE: "none", ERR_NONFINITE: "non-finite value", ERR_OVERLAP: "overlap too large",
             ERR_DOMAIN: "grain left the domain"}


@pytree_dataclass
class Guard(PyTreeNode):
    """First failure seen by the runtime guard (code 0: none)."""

    code: Int[Array, ""]  # int32
    step: Int[Array, ""]  # int32, global step index of the failure
    particle: Int[Array, ""]  # int32
    value: Float[Array, ""]  # float: the offending overlap / coordinate
    axis: Int[Array, ""] | None = None  # int32: the axis of an out-of-domain coordinate (-1 otherwise)


@pytree_dataclass
class Flow(PyTreeNode):
    """Cumulative exit counters: grains out of the top ("up"), the bottom ("down"), and
    grains re-inserted; ``species`` (S, 3) int32 the same per species [up, down,
    inserted] when ``spec.n_species > 1`` (else None)."""

    up: Int[Array, ""]
    down: Int[Array, ""]
    inserted: Int[Array, ""]
    species: Int[Array, "S 3"] | None = None


@pytree_dataclass
class Cadence(PyTreeNode):
    """The rebuild check at a cadence (``spec.check_every`` = k > 1, jaxdem.engine.step):

    base: (N,) each grain's displacement since the last build, measured at the block's
    check step (0 after a rebuild there);
    path: (N,) the path length each grain has run since that check step;
    broken: sticky bool: some grain's bound base + path passed skin/2 within a block (a
    contact may then have been missed: the host reruns the chunk checking every step)."""

    base: Float[Array, " N"]
    path: Float[Array, " N"]
    broken: Bool[Array, ""]


@pytree_dataclass
class Bodies(PyTreeNode):
    """Rigid clumps (``spec.n_bodies`` = B > 0): the State's N grains are their component
    spheres.  pos, vel: (B, 3) centre of mass; q: (B, 4) orientation (unit quaternion,
    body principal frame -> space); L: (B, 3) angular momentum in the body frame; force,
    torque: (B, 3) at the current time (space frame); mass: (B,); moments: (B, 3)
    principal moments of inertia; of: (N,) int32 each sphere's body; offset: (N, 3) each
    sphere's centre in its body's principal frame; members: (B, M) int32 each body's
    spheres, padded with N (M: the most spheres of one clump).  A body is active when its
    spheres are (``State.active``, the same for all of them).  :mod:`jaxdem.engine.clump_step`."""

    pos: Float[Array, "B 3"]
    vel: Float[Array, "B 3"]
    q: Float[Array, "B 4"]
    L: Float[Array, "B 3"]
    force: Float[Array, "B 3"]
    torque: Float[Array, "B 3"]
    mass: Float[Array, " B"]
    moments: Float[Array, "B 3"]
    of: Int[Array, " N"]
    offset: Float[Array, "N 3"]
    members: Int[Array, "B M"]


@pytree_dataclass
class State(PyTreeNode):
    """Dynamic state of one scene.

    pos, vel, omega, force, torque: (N, 3).  force/torque are the values at the current
    time, kept for the first half-kick of velocity Verlet.
    radius, mass: (N,).  material: (N,) int32.  active: (N,) bool.
    t: time; step: step counter (int32).
    history: Cundall-Strack spring per slot of the half pair list (C, 3), or None.
    wall_history: (N, W, 3) or None.
    wall_force: (W, 3) total force the grains exert on each wall (None without walls).
    nbrs: the jax-md NeighborList (None in all-pairs mode).
    pairs: the half list (:class:`jaxdem.engine.neighbors.Pairs`) compacted from ``nbrs`` (None
    in all-pairs mode, where it is static).  It carries its slots' radii and masses
    (``pairs.static``, :class:`jaxdem.engine.pairs.PairStatic`), refreshed at each rebuild: after
    changing ``radius`` or ``mass`` by hand, call :func:`jaxdem.engine.step.prepare` again.
    wall_lists: the grains near each static wall (:class:`jaxdem.engine.wall_lists.WallLists`), built
    with the neighbour list; None in all-pairs mode.
    key: PRNG key for stochastic steps (re-insertion).
    guard: :class:`Guard`.
    flow: :class:`Flow` exit and insertion counters (None without exits).
    cadence: :class:`Cadence` (only with ``spec.check_every`` > 1 and a cell list), or None.
    bodies: :class:`Bodies` (the rigid clumps the grains make up), or None (free spheres).
    """

    pos: Float[Array, "N 3"]
    vel: Float[Array, "N 3"]
    omega: Float[Array, "N 3"]
    force: Float[Array, "N 3"]
    torque: Float[Array, "N 3"]
    radius: Float[Array, " N"]
    mass: Float[Array, " N"]
    material: Int[Array, " N"]
    active: Bool[Array, " N"]
    t: Float[Array, ""]
    step: Int[Array, ""]
    history: Float[Array, "C 3"] | None
    wall_history: Float[Array, "N W 3"] | None
    wall_force: Float[Array, "W 3"] | None
    nbrs: Any  # jax_md.partition.NeighborList | None (jax-md is imported lazily: jaxdem.engine.jaxmd_light)
    key: UInt32[Array, " 2"]
    guard: Guard
    flow: Flow | None = None
    pairs: Pairs | None = None
    wall_lists: WallLists | None = None
    cadence: Cadence | None = None
    bodies: Bodies | None = None


def inertia(state: State) -> Float[Array, " N"]:
    """Moment of inertia of a solid sphere, I = 2/5 m R^2 (eq. 3.3)."""
    return 0.4 * state.mass * state.radius**2


def make_state(
    spec: SceneSpec,
    pos: Float[npt.ArrayLike, "N 3"],
    vel: Float[npt.ArrayLike, "N 3"] | Float[npt.ArrayLike, 3] | None = None,
    omega: Float[npt.ArrayLike, "N 3"] | Float[npt.ArrayLike, 3] | None = None,
    radius: Float[npt.ArrayLike, " N"] | Float[npt.ArrayLike, ""] = 0.5,
    density: Float[npt.ArrayLike, " N"] | Float[npt.ArrayLike, ""] | None = None,
    mass: Float[npt.ArrayLike, " N"] | Float[npt.ArrayLike, ""] | None = None,
    material: Int[npt.ArrayLike, " N"] | Int[npt.ArrayLike, ""] = 0,
    active: Bool[npt.ArrayLike, " N"] | Bool[npt.ArrayLike, ""] | None = None,
    t: float = 0.0,
    seed: int = 0,
) -> State:
    """Build a State with the spec's capacity and dtype.

    Either ``mass`` or ``density`` (default 6/pi, i.e. a unit-diameter grain has m = 1)
    sets the masses: m = density * (4/3) pi R^3.
    Forces start at zero; :func:`jaxdem.engine.step.init_forces` fills them (``step.prepare`` and run() do).
    """
    dtype = spec.float_dtype
    require_x64(dtype, "this scene (SceneSpec.dtype float64)")
    N = spec.n
    pos = np.asarray(pos, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"particles.pos must have shape (N, 3), got {pos.shape}")
    if pos.shape[0] != N:
        raise ValueError(f"particles.pos has {pos.shape[0]} rows but spec.n (capacity) is {N}")

    def vec3(v, name):
        if v is None:
            return np.zeros((N, 3))
        a = np.asarray(v, dtype=np.float64)
        try:
            return np.broadcast_to(a, (N, 3))
        except ValueError:
            raise ValueError(f"particles.{name} must broadcast to ({N}, 3), got shape {a.shape}") from None

    def per(v, name):
        a = np.asarray(v, dtype=np.float64)
        try:
            return np.broadcast_to(a, (N,)).copy()
        except ValueError:
            raise ValueError(f"particles.{name} must be a scalar or have {N} entries, got shape {a.shape}") from None

    radius = per(radius, "radius")
    if np.any(~np.isfinite(radius)) or np.any(radius <= 0):
        bad = int(np.argmax(~(radius > 0)))
        raise ValueError(f"particles.radius must be > 0; particle {bad} has radius {radius[bad]}")
    if mass is None:
        if density is None:
            density = 6.0 / np.pi
        density = per(density, "density")
        if np.any(density <= 0):
            raise ValueError("particles.density must be > 0")
        mass = density * (4.0 / 3.0) * np.pi * radius**3
    mass = per(mass, "mass")
    if np.any(mass <= 0):
        raise ValueError("particles.mass must be > 0")
    material = np.broadcast_to(np.asarray(material, dtype=np.int32), (N,)).copy()
    if np.any(material < 0) or np.any(material >= spec.n_materials):
        raise ValueError(f"particles.material indices must lie in [0, {spec.n_materials})")
    active = np.ones(N, bool) if active is None else np.broadcast_to(np.asarray(active, bool), (N,)).copy()

    W = len(spec.walls)
    f = lambda a: put(a, dtype)  # host values: transferred, no XLA program
    zeros3 = put(np.zeros((N, 3)), dtype)
    return State(
        pos=f(pos),
        vel=f(vec3(vel, "vel")),
        omega=f(vec3(omega, "omega")),
        force=zeros3,
        torque=zeros3,
        radius=f(radius),
        mass=f(mass),
        material=put(material),
        active=put(active),
        t=put(t, dtype),
        step=put(0, jnp.int32),
        history=None,
        wall_history=put(np.zeros((N, W, 3)), dtype) if (spec.history and W) else None,
        wall_force=put(np.zeros((W, 3)), dtype) if W else None,
        nbrs=None,
        key=prng_key(seed),
        guard=Guard(
            code=put(ERR_NONE, jnp.int32),
            step=put(-1, jnp.int32),
            particle=put(-1, jnp.int32),
            value=put(0.0, dtype),
            axis=put(-1, jnp.int32),
        ),
        flow=new_flow(spec) if spec.exits is not None else None,
    )


def new_flow(spec: SceneSpec, total: Int[npt.ArrayLike, 3] | tuple[int, int, int] = (0, 0, 0),
             species: Int[npt.ArrayLike, "S 3"] | None = None) -> Flow:
    """Exit counters: ``total`` [up, down, inserted] and, when ``spec.n_species > 1``,
    ``species`` (S, 3) the same per species (zeros when not given)."""
    S = spec.n_species
    i32 = lambda v: put(v, jnp.int32)  # noqa: E731
    t = np.asarray(total).reshape(-1)
    per = None
    if S > 1:
        per = i32(np.zeros((S, 3), np.int64) if species is None else np.asarray(species).reshape(S, 3))
    return Flow(up=i32(t[0]), down=i32(t[1]), inserted=i32(t[2]), species=per)


def replace(state: State, **kw: Any) -> State:
    return dataclasses.replace(state, **kw)


def book_insertions(st: State, key, placed) -> State:
    """st with its key and the insertions ``placed`` (per species, or one count) added to
    its flow counters (the sphere and the clump insertion share it)."""
    f = st.flow
    if f.species is not None:
        return replace(st, key=key, flow=Flow(up=f.up, down=f.down, inserted=f.inserted + jnp.sum(placed, dtype=jnp.int32),
                                              species=f.species.at[:, 2].add(placed)))
    return replace(st, key=key, flow=Flow(up=f.up, down=f.down, inserted=f.inserted + placed))

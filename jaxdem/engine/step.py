"""The integrator: velocity Verlet (thesis eqs. 3.27-3.28) as a pure, jittable step,
with the neighbour-list rebuild decision and the host-side set-up of a run.

One step, for translation and rotation alike:

1. half kick and drift:  v' = v + dt/2 F/m,  x(t+dt) = x + dt v'          (3.27)
2. neighbour list: rebuilt only if a grain moved more than skin/2 (checked every step,
   or once per block of ``spec.check_every`` steps with a bound: :mod:`jaxdem.engine.cadence`)
3. forces at t+dt.  Velocity-dependent forces (damping, friction) use the predicted
   velocity v* = v' + dt/2 F(t)/m = v(t+dt) + O(dt^2) (v' alone lags by dt/2).  For
   laws that vanish at first touch (Tsuji, Brilliantov) the restitution error is then
   second order.  A linear dashpot jumps from 0 to gamma m v0 at first touch, and the
   friction with it; applied over whole steps (``spec.onset = "step"``, LAMMPS's
   scheme) that impulse is misplaced by up to dt/2, a first-order restitution error
   (1.4e-3 at 100 steps per contact).  The default ``onset = "touch"`` weights the
   jumping part by the share of the step's window in contact
   (:func:`jaxdem.engine.contact.table.onset_weights`): second order (1.2e-4 at 100 steps,
   tests/test_onset.py).
4. second half kick: v(t+dt) = v' + dt/2 F(t+dt)/m                          (3.28)

Everything a scene does not need is dropped at trace time by Python ``if`` on the
static spec: a frictionless scene has no tangential force, no torque and no rotation;
a scene without walls has no wall pass; a one-grain scene has no pair pass; laws
without history carry none.

The contact passes are in :mod:`jaxdem.engine.pairs` and :mod:`jaxdem.engine.wall_pass`, the near-wall
lists in :mod:`jaxdem.engine.wall_lists`, the runtime guard in :mod:`jaxdem.engine.guard`, the
energy in :mod:`jaxdem.engine.energy`.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Bool, Float, Int

from jaxdem.engine import clump_step, guard
from jaxdem.engine import exits as ex
from jaxdem.engine import neighbors as nb
from jaxdem.engine.cadence import add_path, block_end, block_start, bound_need, with_cadence
from jaxdem.engine.frame import body_acceleration
from jaxdem.engine.guard import merge_worst
from jaxdem.engine.kernels import build as kernel_build
from jaxdem.engine.kernels import neighbor_kernel
from jaxdem.engine.neighbors import layout, uses_cell_list
from jaxdem.engine.pairs import batched_pair_pass, pair_list, pair_pass, with_static
from jaxdem.engine.spec import Params, SceneSpec
from jaxdem.engine.state import State, inertia, replace
from jaxdem.engine.wall_lists import allocate_wall_lists, build_wall_lists
from jaxdem.engine.wall_pass import wall_pass

# the pair pass's result (force, torque or None, history or None, worst overlap): pairs.pair_pass
PairOut = tuple[Any, Any, Any, Any]
# forces(): force (N, 3), torque (N, 3) or None, history, wall history, wall force, worst overlap (value, grain)
Forces = tuple[Float[Array, "N 3"], Float[Array, "N 3"] | None, Float[Array, "C 3"] | None,
               Float[Array, "N W 3"] | None, Float[Array, "W 3"] | None, tuple[Float[Array, ""], Int[Array, ""]]]


def forces(spec: SceneSpec, params: Params, st: State, pos: Float[Array, "N 3"], vel: Float[Array, "N 3"],
           omega: Float[Array, "N 3"], t: Float[Array, ""], pair_out: PairOut | None = None) -> Forces:
    """All forces and torques at (pos, vel, omega, t), each (N, 3).

    ``pair_out``: the pair pass's result (force (N,3), torque, history, overlap), when it
    was computed outside (for a whole batch at once, :func:`jaxdem.engine.pairs.batched_pair_pass`).
    Returns (force, torque, history, wall_history, wall_force, worst overlap); the worst
    overlap is (value, grain): the largest overlap relative to the smaller diameter."""
    F = st.mass[None, :] * body_acceleration(spec, params, t)[:, None]  # component-first
    T = jnp.zeros_like(F) if spec.friction else None
    hist, whist, wforce = st.history, st.wall_history, st.wall_force
    rel = (jnp.zeros((), pos.dtype), jnp.zeros((), jnp.int32))
    pos, vel, omega = pos.T, vel.T, omega.T
    if spec.has_pairs:
        if pair_out is None:
            with jax.named_scope("pairs"):
                fp, tp, hist, rp = pair_pass(spec, params, st, pos, vel, omega, pair_list(spec, st), hist)
        else:
            fp, tp, hist, rp = pair_out
            fp, tp = fp.T, (None if tp is None else tp.T)
        F = F + fp
        if spec.friction:
            T = T + tp  # pyright: ignore[reportOperatorIssue]  # T and the torques exist with spec.friction
        rel = merge_worst(rel, rp)
    if spec.walls:
        with jax.named_scope("walls"):
            fw, tw, whist, wforce, rw = wall_pass(spec, params, st, pos, vel, omega, t, whist)
        F = F + fw
        if spec.friction:
            T = T + tw  # pyright: ignore[reportOperatorIssue]  # T and the torques exist with spec.friction
        rel = merge_worst(rel, rw)
    act = st.active[:, None]
    F = jnp.where(act, F.T, 0.0)
    if spec.friction:
        T = jnp.where(act, T.T, 0.0)
    return F, T, hist, whist, wforce, rel


# ----------------------------------------------------------------------------------
# the step, in stages (so a batch can make one neighbour decision between them)
# ----------------------------------------------------------------------------------


def predict(spec: SceneSpec, params: Params, st: State) -> State:
    """Half kick and drift (3.27).  Leaves the half-step velocity in ``vel``."""
    if spec.n_bodies:
        return clump_step.predict(spec, params, st)
    with jax.named_scope("predict"):
        dt = params.dt
        act = st.active[:, None]
        v_half = st.vel + 0.5 * dt * st.force / st.mass[:, None]
        pos = jnp.where(act, st.pos + dt * v_half, st.pos)
        st = replace(st, pos=pos, vel=jnp.where(act, v_half, st.vel), t=st.t + dt)
        if spec.rotation:
            w_half = st.omega + 0.5 * dt * st.torque / inertia(st)[:, None]
            st = replace(st, omega=jnp.where(act, w_half, st.omega))
    return st


def needs_rebuild(spec: SceneSpec, st: State) -> Bool[Array, ""]:
    return nb.needs_rebuild(layout(spec), st.pos, st.active, st.nbrs)


def rebuild(spec: SceneSpec, st: State, params: Params | None = None) -> State:
    """Rebuild the neighbour list (and the wall lists: they need ``params``) and carry
    the contact history over to its slots."""
    _check_params_for_walls(st, params)
    out = rebuild_lists(spec, params, (st.pos, st.active, st.radius, st.mass, _body(st), st.nbrs, st.pairs,
                                        st.history, st.wall_lists))
    return replace(st, nbrs=out[0], pairs=out[1], history=out[2], wall_lists=out[3])


def _check_params_for_walls(st, params):
    if st.wall_lists is not None and params is None:
        raise ValueError("rebuilding the neighbour lists of a scene with wall lists needs the params (the walls' "
                         "geometry): pass params= to maybe_rebuild / rebuild")


def _body(st):
    """Each sphere's clump (N,), or None for a scene of spheres."""
    return None if st.bodies is None else st.bodies.of


def rebuild_lists(spec, params, ops):
    """(nbrs, pairs, history, wall_lists) rebuilt; ``ops`` = (pos, active, radius, mass,
    body, nbrs, pairs, history, wall_lists), ``body`` each sphere's clump or None."""
    pos, active, radius, mass, body, nbrs, old_pairs, hist, wlists = ops
    # the lists are discrete (which grains are near which): no derivative flows through
    # their construction (forward: the identity; reverse mode: a far smaller graph)
    pos = lax.stop_gradient(pos)
    with jax.named_scope("neighbors"):
        C = old_pairs.i.shape[0]
        if kernel_build.as_kernel(spec, "rebuild"):  # the same lists by one kernel (kernels/neighbors.cc)
            new, half = neighbor_kernel.rebuild(layout(spec), pos, active, nbrs, C, old_pairs.overflow, body)
        else:
            new = nb.rebuild(layout(spec), pos, active, nbrs)
            half = nb.pairs_from_dense(new.idx, C, old_pairs.overflow, body)
        pairs = with_static(half, radius, mass)
        if spec.history:
            hist = nb.remap_history(old_pairs, pairs, hist, spec.n)
        if wlists is not None:
            wlists = build_wall_lists(spec, params, pos, radius, active, wlists)
    return new, pairs, hist, wlists


def maybe_rebuild(spec: SceneSpec, st: State, need: Bool[Array, " *B"], batched: bool = False, params: Params | None = None,
                  each: bool | None = None) -> State:
    """Rebuild the lists if ``need``: one scalar; for a batch, one per copy (B,) or one
    scalar for all.

    The ``lax.cond`` carries only what a rebuild reads and writes: with the whole state as
    its operand XLA:CPU copied the state through the cond every step, which cost more
    than the rest of the step for a batch of 10 (1.77e6 against 2.32e6 p-steps/s).

    A batch (``batched``) with a per-copy ``need``: ``each`` (default: on a CPU backend
    with one device) rebuilds only the copies that need it, one after another in a loop
    of real conds, when any does; else every copy is rebuilt when any needs it (one
    vectorised rebuild: the choice on a GPU, and for a batch sharded over devices, where
    indexing one copy would move data between them).  On this 2-core CPU, 10 copies of
    the micro-sorter needed a rebuild on 559 of 8 000 steps together against 58 each, and
    a batch rebuild cost 12.6 ms (1.3 ms a copy, against 0.77 ms for one scene): per copy
    and step 91 us rebuilding per copy against 124 rebuilding all
    (docs/benchmarks.md).  Either way the forces are the same: a
    slot a rebuild adds holds no contact and adds an exact zero."""
    pairs = st.pairs
    if pairs.static is None:  # a list made by hand: the rebuild branch returns it with one
        pairs = (jax.vmap(with_static) if batched else with_static)(pairs, st.radius, st.mass)
    _check_params_for_walls(st, params)
    ops = (st.pos, st.active, st.radius, st.mass, _body(st), st.nbrs, pairs, st.history, st.wall_lists)
    if batched and jnp.ndim(need) == 1:
        if each is None:  # a batch sharded over devices keeps one vectorised rebuild
            each = jax.default_backend() == "cpu" and jax.device_count() == 1
        if each:
            fn = functools.partial(_rebuild_each_copy, spec, params, need)
        else:
            fn = lambda o: jax.vmap(functools.partial(rebuild_lists, spec))(params, o)  # noqa: E731
        need = jnp.any(need)
    elif batched:
        fn = lambda o: jax.vmap(functools.partial(rebuild_lists, spec))(params, o)  # noqa: E731
    else:
        fn = functools.partial(rebuild_lists, spec, params)
    nbrs, pairs, hist, wlists = lax.cond(need, fn, lambda o: o[5:], ops)
    return replace(st, nbrs=nbrs, pairs=pairs, history=hist, wall_lists=wlists)


def _rebuild_each_copy(spec, params, need, ops):
    """The lists of the copies b with need[b], rebuilt one copy at a time (a fori_loop
    over the copies, a real cond in each); the others' lists pass through unchanged."""
    B = need.shape[0]

    def body(b, lists):
        at = lambda tree: jax.tree.map(lambda a: a[b], tree)  # noqa: E731
        mine = at(lists)
        new = lax.cond(need[b], lambda o: rebuild_lists(spec, at(params), at(ops[:5]) + o), lambda o: o, mine)
        return jax.tree.map(lambda a, x: a.at[b].set(x), lists, new)

    return lax.fori_loop(0, B, body, ops[5:])


def predicted_velocities(spec: SceneSpec, params: Params, st: State) -> tuple[Float[Array, "N 3"], Float[Array, "N 3"]]:
    """v* = v' + dt/2 F(t)/m and the same for omega (see the module docstring)."""
    if spec.n_bodies:
        return clump_step.predicted_velocities(spec, params, st)
    dt = params.dt
    v_pred = st.vel + 0.5 * dt * st.force / st.mass[:, None]
    w_pred = st.omega
    if spec.rotation:
        w_pred = st.omega + 0.5 * dt * st.torque / inertia(st)[:, None]
    return v_pred, w_pred


def correct(spec: SceneSpec, params: Params, st: State, pair_out: PairOut | None = None) -> State:
    """Forces at t+dt and the second half kick (3.28), then the runtime guard.

    ``pair_out``: the pair forces, if computed for the whole batch (see batched_step)."""
    if spec.n_bodies:
        return clump_step.correct(spec, params, st, forces, pair_out)
    dt = params.dt
    inv_m = 1.0 / st.mass[:, None]
    v_pred, w_pred = predicted_velocities(spec, params, st)
    if spec.rotation:
        I = inertia(st)[:, None]
    with jax.named_scope("forces"):
        F, T, hist, whist, wforce, rel = forces(spec, params, st, st.pos, v_pred, w_pred, st.t, pair_out)
    with jax.named_scope("correct"):
        vel = st.vel + 0.5 * dt * F * inv_m
        st = replace(st, vel=vel, force=F, history=hist, wall_history=whist, wall_force=wforce, step=st.step + 1)
        if spec.rotation:
            st = replace(st, omega=st.omega + 0.5 * dt * T / I, torque=T)  # pyright: ignore[reportOperatorIssue]  # T exists with spec.rotation
    with jax.named_scope("guard"):
        st = replace(st, guard=guard.update(spec, st, rel))
    return st


def step(spec: SceneSpec, params: Params, st: State) -> State:
    """One velocity-Verlet step of a single scene (pure)."""
    return _step(spec, params, st, "every", True)


def batched_step(spec: SceneSpec, params: Params, st: State) -> State:
    """One step of a batch of scenes (leading axis), with ONE decision whether to rebuild.

    Under vmap a per-copy ``lax.cond`` turns into a select that rebuilds every copy
    every step; here the test is an ``any`` over the whole batch outside the vmap, and
    then (on a CPU) only the copies that need it rebuild (:func:`maybe_rebuild`)."""
    return _step(spec, params, st, "every", True, batched=True)


def _step(spec, params, st, check, insert, batched=False):
    """One step.  ``check``: "every" (rebuild if a grain moved skin/2), "bound" (the
    check step of a block: rebuild if one could before the block ends), or None (no
    rebuild decision: a path length accumulates instead); ``insert``: run the
    re-insertion (exits are counted either way)."""
    vm = (lambda f, *ax: jax.vmap(f, in_axes=ax)) if batched else (lambda f, *ax: f)  # noqa: E731
    st = vm(predict, None, 0, 0)(spec, params, st)
    cell = uses_cell_list(spec)
    if cell and check == "every":
        need = vm(needs_rebuild, None, 0)(spec, st)
        st = maybe_rebuild(spec, st, need, batched=batched, params=params)
    elif cell and check == "bound":
        need = vm(bound_need, None, 0, 0)(spec, params, st)
        st = maybe_rebuild(spec, st, need, batched=batched, params=params)
        st = vm(block_start, None, 0)(spec, st)
    elif cell:
        st = vm(add_path, None, 0, 0)(spec, params, st)
    pair_out = None
    if batched and spec.has_pairs:
        # the pair pass of all copies as one flattened half list (not vmapped)
        with jax.named_scope("pairs"):
            v_pred, w_pred = jax.vmap(predicted_velocities, in_axes=(None, 0, 0))(spec, params, st)
            pair_out = batched_pair_pass(spec, params, st, st.pos, v_pred, w_pred)
    if batched:
        st = jax.vmap(correct, in_axes=(None, 0, 0, 0))(spec, params, st, pair_out)
    else:
        st = correct(spec, params, st)
    if spec.exits is not None:
        with jax.named_scope("exits"):
            if batched:
                st = ex.batched_exits_stage(spec, params, st) if insert else jax.vmap(ex.count_exits, (None, 0))(spec, st)
            else:
                st = ex.exits_stage(spec, params, st) if insert else ex.count_exits(spec, st)
    return st


# ----------------------------------------------------------------------------------
# checks at a cadence (spec.check_every = k > 1): the bound in jaxdem.engine.cadence
# ----------------------------------------------------------------------------------


def cadence_rollout(spec: SceneSpec, params: Params, st: State, n: int, batched: bool = False) -> State:
    """``n`` steps as blocks of ``spec.check_every`` (:mod:`jaxdem.engine.cadence`), the
    remainder as ordinary steps; ``st.cadence`` must be set (:func:`prepare` does it)."""
    k = spec.check_every
    if k == "auto":
        raise ValueError('spec.check_every = "auto" is resolved by the host loop (run.simulate, sweep.run_batch); '
                         "for a chunk of your own, give k: spec.replace(check_every=step.auto_check_every(...))")
    blocks, rest = divmod(n, k)

    def block(s, _):
        s = _step(spec, params, s, "bound", False, batched)
        if k > 2:
            s = lax.scan(lambda q, _: (_step(spec, params, q, None, False, batched), None), s, None, length=k - 2)[0]
        s = _step(spec, params, s, None, True, batched)
        return (jax.vmap(block_end, in_axes=(None, 0)) if batched else block_end)(spec, s), None

    if blocks:
        st = lax.scan(block, st, None, length=blocks)[0]
    if rest:
        st = lax.scan(lambda q, _: (_step(spec, params, q, "every", True, batched), None), st, None, length=rest)[0]
    return st


# ----------------------------------------------------------------------------------
# initialisation and observables
# ----------------------------------------------------------------------------------


def prepare(spec: SceneSpec, params: Params, st: State, extra_capacity: int = 0) -> State:
    """Host-side: allocate the neighbour list and the history, and fill the forces at t.

    Not jittable (allocation sizes buffers from the data)."""
    if uses_cell_list(spec):
        r_act = np.where(np.asarray(st.active), np.asarray(st.radius), 0.0)  # (numpy: no XLA program on the host)
        r_max = float(r_act.max(initial=0.0))
        if r_max > spec.max_radius * (1 + 1e-12):
            i = int(np.argmax(r_act))
            raise ValueError(
                f"particle {i} has radius {r_max:.4g} > spec.max_radius = {spec.max_radius:.4g}, which sets "
                "the neighbour cutoff: contacts would be missed; raise spec.max_radius (scene.max_radius)"
            )
        st = allocate(spec, st, extra_capacity, params)  # a continued run keeps its springs
    st = with_cadence(spec, st)
    if spec.history and spec.has_pairs:
        C = pair_list(spec, st).i.shape[0]
        if st.history is None or st.history.shape != (C, 3):
            st = replace(st, history=jnp.zeros((C, 3), st.pos.dtype))
    return init_forces(spec, params, st)


def allocate(spec: SceneSpec, st: State, extra_capacity: int = 0, params: Params | None = None) -> State:
    """Host side: a new neighbour list, half list and (with ``params``) wall lists sized
    for st (the springs follow their pairs to the new slots)."""
    nbrs = nb.allocate(layout(spec), st.pos, st.active, extra_capacity=extra_capacity)
    pairs = with_static(nb.allocate_pairs(nbrs.idx, spec.capacity_multiplier, extra_capacity, _body(st)), st.radius,
                        st.mass)
    hist = st.history
    if spec.history and st.pairs is not None and hist is not None:
        hist = _remap(st.pairs, pairs, hist, spec.n)
    wlists = None if params is None else allocate_wall_lists(spec, params, st.pos, st.radius, st.active,
                                                             extra_capacity)
    return replace(st, nbrs=nbrs, pairs=pairs, history=hist, wall_lists=wlists)


_remap = jax.jit(nb.remap_history, static_argnums=3)


@functools.partial(jax.jit, static_argnums=0)
def init_forces(spec: SceneSpec, params: Params, st: State) -> State:
    """st with its forces, torques and wall forces at (pos, vel, omega, t)."""
    if spec.n_bodies:
        return clump_step.init_forces(spec, params, st, forces)
    F, T, hist, whist, wforce, _ = forces(spec, params, st, st.pos, st.vel, st.omega, st.t)
    st = replace(st, force=F, wall_force=wforce)
    if spec.rotation:
        st = replace(st, torque=T)
    return st

"""The chunked host loop: jitted ``lax.scan`` chunks, with checks between them.

Between chunks, and only there, the host

* checks the neighbour list's overflow bits; on overflow it reallocates with more room
  and reruns the chunk from its saved start state, so no step is lost and the result is
  the one a run with that capacity from the start gives;
* checks the runtime guard (NaN/Inf, overlap past ``spec.max_overlap``, a grain outside
  the domain) and stops with :class:`SimulationError`, which carries the last good
  state and every record made before the failing chunk;
* hands the chunk's records to a callback (I/O, progress, checkpoints).
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxdem.engine import clump_step
from jaxdem.engine import neighbors as nb
from jaxdem.engine import reorder as ro
from jaxdem.engine import step as stp
from jaxdem.engine.cadence import auto_check_every, uses_cadence, with_cadence
from jaxdem.engine.energy import energy
from jaxdem.engine.spec import Params, SceneSpec
from jaxdem.engine.state import ERR_NAMES, ERR_NONE, State
from jaxdem.engine.state import replace as _replace
from jaxdem.engine.timestep import check_dt, expected_impact_speed
from jaxdem.engine.wall_lists import allocate_wall_lists, overflowed_walls, wall_counts

TRACE_COUNT = {"chunk": 0}  # incremented at trace time; tests use it to detect retracing


class SimulationError(RuntimeError):
    """The runtime guard stopped the run.  ``.state`` is the last good state (start of
    the failing chunk); ``.records`` holds everything recorded before it."""

    def __init__(self, msg, state=None, records=None, code=None, step=None, particle=None, value=None):
        super().__init__(msg)
        self.state = state
        self.records = records
        self.code, self.step, self.particle, self.value = code, step, particle, value


# ----------------------------------------------------------------------------------
# observables recorded during a run
# ----------------------------------------------------------------------------------


def _observe(spec, params, st, names):
    """The observables ``names`` of ``st``.  The per-grain ones are the State's arrays (for
    clumps, the component spheres'); the counts and sums over grains (n_active, mean_vx,
    momentum, species_vx, n_active_species) and grain_pos, grain_active count each clump
    once, at its centre of mass."""
    out = {}
    grains = clump_step.grain_view(st)
    for n in names:
        if n == "t":
            out[n] = st.t
        elif n in ("pos", "vel", "omega", "force", "torque", "active"):
            out[n] = getattr(st, n)
        elif n == "wall_force":
            out[n] = st.wall_force
        elif n == "grain_pos":  # one row per grain: a clump's centre of mass
            out[n] = st.pos if st.bodies is None else st.bodies.pos
        elif n == "grain_active":
            out[n] = grains[1]
        elif n == "q":  # (B, 4) the clumps' orientations
            if st.bodies is None:
                raise ValueError("observable 'q' is for a scene with rigid clumps (spec.n_bodies > 0)")
            out[n] = st.bodies.q
        elif n == "energy":
            out[n] = energy(spec, params, st)["total"]
        elif n == "energies":
            out[n] = energy(spec, params, st)
        elif n == "flow":
            f = st.flow
            out[n] = jnp.stack([f.up, f.down, f.inserted])
        elif n == "flow_species":  # (S, 3) per species [up, down, inserted]
            out[n] = st.flow.species
        elif n == "species_vx":  # (S,) sum of v_x over each species' active grains
            vel, act, mat, _ = grains
            out[n] = jnp.zeros(spec.n_species, vel.dtype).at[mat].add(jnp.where(act, vel[:, 0], 0.0), mode="drop")
        elif n == "n_active_species":
            _, act, mat, _ = grains
            out[n] = jnp.zeros(spec.n_species, jnp.int32).at[mat].add(act.astype(jnp.int32), mode="drop")
        elif n == "n_active":
            out[n] = jnp.sum(grains[1], dtype=jnp.int32)
        elif n == "mean_vx":
            vel, act, _, _ = grains
            out[n] = jnp.sum(jnp.where(act, vel[:, 0], 0.0)) / jnp.maximum(jnp.sum(act), 1)
        elif n == "momentum":
            vel, act, _, mass = grains
            out[n] = jnp.sum(jnp.where(act[:, None], mass[:, None] * vel, 0.0), axis=0)
        else:
            raise ValueError(f"unknown observable {n!r}; choose from {OBSERVABLES}")
    return out


OBSERVABLES = ("t", "pos", "vel", "omega", "force", "torque", "active", "wall_force", "q", "grain_pos", "grain_active",
               "energy", "energies",
               "momentum", "flow", "n_active", "mean_vx", "flow_species", "species_vx", "n_active_species")


def rollout(spec: SceneSpec, params: Params, st: State, n: int, remat: bool = False, blocks: bool = False) -> State:
    """``n`` steps by ``lax.scan`` (traceable: jit it, or differentiate through it).

    ``remat=True`` wraps each step in ``jax.checkpoint``: reverse mode then stores only
    the state between steps and recomputes a step's intermediates on the way back, so a
    gradient's memory grows with the state, not with everything a step computes.  Ask
    for it where a gradient is taken through a long rollout.  A forward run gains nothing
    from it (undifferentiated, the step is inlined: the micro-sorter's numbers came out
    bit for bit the same with and without, experiments/bit_identity.py), so the forward
    paths here (:func:`run_chunk`, :func:`advance`) leave it off.

    ``blocks=True``: with ``spec.check_every`` > 1, the steps run as blocks that check
    at that cadence (:func:`jaxdem.engine.step.cadence_rollout`); only :func:`run_chunk` asks
    for it, since only :func:`simulate` reads the flag that says a bound broke."""
    if blocks and uses_cadence(spec):
        return stp.cadence_rollout(spec, params, st, n)
    body = lambda s, _: (stp.step(spec, params, s), None)  # noqa: E731
    if remat:
        body = jax.checkpoint(body)
    st, _ = lax.scan(body, st, None, length=n)
    return st


@functools.partial(jax.jit, static_argnums=(0, 3, 4, 5))
def run_chunk(spec: SceneSpec, params: Params, st: State, n_records: int, every: int, observables: tuple[str, ...]) -> tuple:
    """``n_records * every`` steps; records the observables every ``every`` steps."""
    TRACE_COUNT["chunk"] += 1

    def outer(s, _):
        s = rollout(spec, params, s, every, blocks=True)
        return s, _observe(spec, params, s, observables)

    return lax.scan(outer, st, None, length=n_records)


@functools.partial(jax.jit, static_argnums=(0, 3))
def advance(spec: SceneSpec, params: Params, st: State, n_steps: int) -> State:
    """``n_steps`` steps with no records (the neighbour list must not overflow: use
    :func:`simulate` for checked runs)."""
    return rollout(spec, params, st, n_steps)


# ----------------------------------------------------------------------------------
# the host loop
# ----------------------------------------------------------------------------------


def guard_error(spec: SceneSpec, st: State, dt: float) -> tuple[str, int, int, int, float]:
    g = st.guard
    code = int(g.code)
    step = int(g.step)
    p = int(g.particle)
    val = float(g.value)
    what = ERR_NAMES.get(code, str(code))
    if code == 2:
        detail = f"overlap {val:.4g} of the diameter exceeds spec.max_overlap = {spec.max_overlap}"
        hint = ("a soft contact at a hard impact overlaps this much: raise guard.max_overlap (scene file) if that "
                "is the physics you want, stiffen the contact, or reduce dt; or check the initial configuration")
    elif code == 3:
        ax = int(g.axis) if g.axis is not None else -1
        name = "xyz"[ax] if 0 <= ax < 3 else "?"
        lim = f"domain_lo[{ax}] = {spec.domain_lo[ax]}" if ax >= 0 and val < spec.domain_lo[ax] else (
            f"domain_hi[{ax}] = {spec.domain_hi[ax]}" if ax >= 0 else f"{spec.domain_lo}..{spec.domain_hi}")
        detail = f"pos[{name}] = {val:.4g} is outside the domain ({lim})"
        hint = "a grain tunnelled through a wall or escaped: reduce dt or close the domain"
    else:
        detail = "position or velocity became NaN/Inf"
        hint = "reduce dt (see check_dt) or check the contact constants"
    msg = f"simulation stopped at step {step} (t = {step * dt:.6g}): {what} for particle {p}: {detail}; {hint}"
    return msg, code, step, p, val


def simulate(
    spec: SceneSpec,
    params: Params,
    st: State,
    n_steps: int,
    *,
    record_every: int | None = None,
    observables: Sequence[str] = ("t",),
    chunk_steps: int = 2000,
    callback: Callable | None = None,
    check_dt_first: bool = True,
    v_impact: float | None = None,
    extra_capacity: int = 0,
    prepared: bool = False,
    info: dict | None = None,
) -> tuple[State, dict[str, np.ndarray]]:
    """Run ``n_steps`` steps in checked, jitted chunks.

    Records the observables every ``record_every`` steps (default: once per chunk).
    Returns (final state, records: dict of stacked numpy arrays).  ``callback(state,
    records_of_chunk, steps_done)`` runs after each chunk.
    """
    observables = tuple(observables)
    every = int(record_every or min(chunk_steps, n_steps))
    if every <= 0 or n_steps % every:
        raise ValueError(f"n_steps ({n_steps}) must be a multiple of record_every ({every})")
    per_chunk = max(1, chunk_steps // every)
    if spec.check_every == "auto":
        spec = spec.replace(check_every=resolve_check_every(spec, params, st, every, v_impact))
    k = spec.check_every
    if uses_cadence(spec) and k != "auto" and every % k:
        warnings.warn(f"spec.check_every = {spec.check_every} does not divide the record interval ({every} steps): "
                      f"the last {every % k} steps of each interval check every step; choose a "
                      "divisor of the interval", stacklevel=2)
    if check_dt_first:
        check_dt(spec, params, st, v_impact)
    if not prepared:
        st = stp.prepare(spec, params, st, extra_capacity=extra_capacity)
    elif st.cadence is None:  # prepared for a spec that checked every step
        st = with_cadence(spec, st)
    n_rec_total = n_steps // every
    n_realloc = n_wall_realloc = n_reruns = 0
    done = 0
    recs = []
    reorder = ro.uses_reorder(spec)
    while done < n_rec_total:
        n_rec = min(per_chunk, n_rec_total - done)
        start, perm = ro.to_cell_order(spec, params, st) if reorder else (st, None)
        walls_regrown = False
        chunk_spec = spec
        while True:
            new, out = run_chunk(chunk_spec, params, start, n_rec, every, observables)
            if chunk_spec is spec and cadence_broken(spec, new):
                # a grain could have passed skin/2 between two checks: this chunk again,
                # checking every step (no contact missed; one more compile, rarely)
                chunk_spec = spec.replace(check_every=1)
                n_reruns += 1
                continue
            if nb.uses_cell_list(spec) and (nb.overflowed(new.nbrs) or nb.overflowed_pairs(new.pairs)
                                            or overflowed_walls(new.wall_lists)):
                if not walls_regrown and not (nb.overflowed(new.nbrs) or nb.overflowed_pairs(new.pairs)):
                    # only a wall list: resize the wall lists from the grains near each wall at
                    # the end of the chunk (more than at its start), not every list's slack
                    start = regrow_wall_lists(spec, params, start, new, extra_capacity)
                    walls_regrown = True
                    n_wall_realloc += 1
                    continue
                extra_capacity = grow_extra(extra_capacity)
                start = reallocate(spec, params, start, extra_capacity)
                n_realloc += 1
                continue
            break
        if int(new.guard.code) != ERR_NONE:
            if reorder:  # name the grain as the caller knows it
                new = _replace(new, guard=ro.guard_back(new.guard, perm))
            records = _stack(recs)
            msg, code, step, p, val = guard_error(spec, new, float(params.dt))
            raise SimulationError(msg, state=st if reorder else start, records=records, code=code, step=step,
                                  particle=p, value=val)
        st = ro.back(spec, params, new, perm) if reorder else new
        out = jax.tree_util.tree_map(np.asarray, out)
        if reorder:
            out = ro.records_back(out, perm)
        recs.append(out)
        done += n_rec
        if callback is not None:
            callback(st, out, done * every)
    if info is not None:
        info.update(reallocations=n_realloc, wall_reallocations=n_wall_realloc, extra_capacity=extra_capacity,
                    cadence_reruns=n_reruns, check_every=spec.check_every)
        if st.pairs is not None and spec.resolved_neighbor == "cell":
            info.update(pair_capacity=int(st.pairs.i.shape[-1]), dense_width=int(st.nbrs.idx.shape[-1]),
                        cell_capacity=st.nbrs.cell_list_capacity)
    return st, _stack(recs)


def resolve_check_every(spec: SceneSpec, params: Params, st: State, every: int, v_impact: float | None = None) -> int:
    """k for ``check_every = "auto"``: :func:`jaxdem.engine.step.auto_check_every` at ``v_impact``
    or at the fastest speed the scene's drive, walls and fall can give
    (:func:`expected_impact_speed` with the grains at rest: the same k for every chunk
    of a run, whatever the grains do)."""
    if v_impact is None:
        v_impact = expected_impact_speed(spec, params, _replace(st, vel=jnp.zeros_like(st.vel)))
    return auto_check_every(spec, params.dt, v_impact, every)


def cadence_broken(spec: SceneSpec, st: State) -> bool:
    """Host side: did a chunk that checked at a cadence break its bound (any copy)?"""
    return uses_cadence(spec) and st.cadence is not None and bool(np.any(np.asarray(st.cadence.broken)))


def grow_extra(extra_capacity: int) -> int:
    """The list slack after an overflow: 4, 8, 16, ... units (a unit: one Dense column,
    one cell slot, N/8 half-list slots, 2 slots per wall list).  Growing from 1 instead
    was measured worse: a 150-grain cloud falling onto a base needed 4 reallocations
    (each a recompile) instead of 2 and still ended at 8 units."""
    return max(4, 2 * int(extra_capacity))


def regrow_wall_lists(spec: SceneSpec, params: Params, start: State, end: State, extra_capacity: int) -> State:
    """``start`` with wall lists sized for the larger of the per-wall counts at ``start``
    and at ``end`` (the state whose wall list overflowed), the other lists unchanged.

    A wall list overflows when grains gather at a wall (a pour settling, a pile against a
    shoulder); growing every list's slack for it (:func:`grow_extra`) would also widen the
    neighbour and half lists, whose cost every step pays.  The wall lists' capacities do not
    change the numbers (each grain's wall forces are summed wall by wall)."""
    c0 = wall_counts(spec, params, start.pos, start.radius, start.active)
    c1 = wall_counts(spec, params, end.pos, end.radius, end.active)
    counts = [None if a is None or b is None else max(a, b) for a, b in zip(c0, c1)]
    wlists = allocate_wall_lists(spec, params, start.pos, start.radius, start.active, extra_capacity, counts=counts)
    return _replace(start, wall_lists=wlists)


def reallocate(spec: SceneSpec, params: Params, st: State, extra_capacity: int) -> State:
    """A new, larger neighbour list at st's positions; the history follows its slots."""
    return stp.allocate(spec, st, extra_capacity, params)


def _stack(recs):
    if not recs:
        return {}
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs, axis=0), *recs)

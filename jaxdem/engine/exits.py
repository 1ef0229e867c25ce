"""Open ends: exit detection, counting, and masked re-insertion.

Capacity is fixed and arrays are never resized.  Each step:

1. grains past an end are counted (up / down) and masked out (``active = False``);
2. up to ``max_insert`` waiting grains (lowest index first) are re-inserted: each draws
   ``n_candidates`` points in the lab-frame insertion block and takes the first that
   overlaps no active grain and no wall; grains placed earlier in the same step count as
   obstacles, so two grains never take overlapping spots.  A grain with no free
   candidate waits, masked out, and tries again next step.
3. Re-inserted grains are at rest in the lab frame, as grains fed from a hopper are.  In
   the driven (channel) frame the block is shifted by -x_drive(t) and the grain arrives
   with velocity -x_drive'(t).  (A prototype that inserted at rest in the channel frame
   had R_up 2.3x too high at 10 Hz and the wrong sign of R_net at 8 Hz.)

Grains are conserved: N_active + N_waiting = N at every step, and
exits_up + exits_down = inserted + waiting (for a start with every grain active).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from jaxdem.engine import clump_exits
from jaxdem.engine import walls as wl
from jaxdem.engine.contact.table import NORMAL
from jaxdem.engine.frame import body_acceleration, lab_shift
from jaxdem.engine.pairs import pair_list
from jaxdem.engine.spec import Params, SceneSpec
from jaxdem.engine.state import Flow, State, book_insertions, replace


def count_exits(spec: SceneSpec, st: State) -> State:
    """Mask out and count the grains that crossed an end (whole clumps:
    :func:`jaxdem.engine.clump_exits.count_exits`)."""
    if spec.n_bodies:
        return clump_exits.count_exits(spec, st)
    ex = spec.exits
    x = st.pos[:, ex.axis]
    down = st.active & (x < ex.lo)
    up = st.active & (x > ex.hi)
    gone = up | down
    f = st.flow
    per = f.species
    if per is not None:  # per species: a grain's species is its material index
        S = spec.n_species
        add = lambda m: jnp.zeros(S, jnp.int32).at[st.material].add(m.astype(jnp.int32), mode="drop")  # noqa: E731
        per = per + jnp.stack([add(up), add(down), jnp.zeros(S, jnp.int32)], axis=1)
    flow = Flow(up=f.up + jnp.sum(up, dtype=jnp.int32), down=f.down + jnp.sum(down, dtype=jnp.int32), inserted=f.inserted,
                species=per)
    z = jnp.zeros_like(st.vel)
    st = replace(
        st,
        active=st.active & ~gone,
        vel=jnp.where(gone[:, None], z, st.vel),
        omega=jnp.where(gone[:, None], z, st.omega),
        force=jnp.where(gone[:, None], z, st.force),
        torque=jnp.where(gone[:, None], z, st.torque),
        flow=flow,
    )
    return st


def _free(spec, params, st, cand, R):
    """Which candidate points (K, 3) overlap no active grain and no wall."""
    rf = NORMAL[spec.normal].range_factor
    d2 = jnp.sum((cand[:, None, :] - st.pos[None, :, :]) ** 2, axis=-1)  # (K, N)
    reach = (R + st.radius)[None, :] * rf
    ok = jnp.all(~st.active[None, :] | (d2 >= reach * reach), axis=1)
    for ws, wp in zip(spec.walls, params.walls):
        shift, _ = wl.offset(ws, wp, st.t)
        _, _, d = wl.foot_point(ws, wp, cand, shift)
        ok = ok & (d >= R * rf)
    return ok


def insert(spec: SceneSpec, params: Params, st: State) -> State:
    """Re-insert up to ``max_insert`` waiting grains (see module docstring; whole clumps:
    :func:`jaxdem.engine.clump_exits.insert`)."""
    if spec.n_bodies:
        return clump_exits.insert(spec, params, st)
    ex = spec.exits
    N, K, S = spec.n, ex.n_candidates, ex.max_insert
    dtype = st.pos.dtype
    key, sub = jax.random.split(st.key)
    slots = jnp.nonzero(~st.active, size=S, fill_value=N)[0]
    if ex.feed_rate is not None:  # the feed: at most floor(feed_rate t) insertions by time t
        budget = jnp.floor(ex.feed_rate * st.t + 1e-9).astype(jnp.int32) - st.flow.inserted
        slots = jnp.where(jnp.arange(S) < budget, slots, N)
    lo = jnp.asarray(ex.insert_lo, dtype)
    hi = jnp.asarray(ex.insert_hi, dtype)
    u = jax.random.uniform(sub, (S, K, 3), dtype=dtype)
    shift, v_in = lab_shift(spec, params, st.t)
    cands = lo + u * (hi - lo) + shift
    a_body = body_acceleration(spec, params, st.t)
    zero3 = jnp.zeros(3, dtype)

    def place_one(s, carry):
        # one slot at a time (a loop, not unrolled: the body compiles once), so a grain
        # placed earlier in this step is an obstacle for the next
        st, placed = carry
        i = slots[s]
        valid = i < N
        ii = jnp.where(valid, i, 0)
        R = st.radius[ii]
        cand = cands[s]
        ok = _free(spec, params, st, cand, R)
        k = jnp.argmax(ok)
        place = valid & ok[k]
        upd = lambda a, v: a.at[ii].set(jnp.where(place, v, a[ii]))
        st = replace(
            st,
            pos=upd(st.pos, cand[k]),
            vel=upd(st.vel, v_in),
            omega=upd(st.omega, zero3),
            force=upd(st.force, st.mass[ii] * a_body),
            torque=upd(st.torque, zero3),
            active=st.active.at[ii].set(st.active[ii] | place),
        )
        if st.history is not None:
            # a grain can leave and come back within one step: clear its springs
            pl = pair_list(spec, st)
            mine = place & ((pl.i == ii) | (pl.j == ii))
            st = replace(st, history=jnp.where(mine[:, None], 0.0, st.history))
        if st.wall_history is not None:
            st = replace(st, wall_history=st.wall_history.at[ii].set(jnp.where(place, 0.0, st.wall_history[ii])))
        if spec.n_species > 1:
            placed = placed.at[st.material[ii]].add(place.astype(jnp.int32))
        else:
            placed = placed + place.astype(jnp.int32)
        return st, placed

    zero = jnp.zeros(spec.n_species, jnp.int32) if spec.n_species > 1 else jnp.asarray(0, jnp.int32)
    st, placed = lax.fori_loop(0, S, place_one, (st, zero))
    # a copy with nothing waiting keeps its key: in a batch, one copy's insertion must not
    # change another copy's random stream (a grid point then follows its own run)
    key = jnp.where(jnp.any(slots < N), key, st.key)
    return book_insertions(st, key, placed)


# what an insertion writes; the cond carries only these (see _maybe_insert)
_WRITES = ("pos", "vel", "omega", "force", "torque", "active", "key", "flow", "history", "wall_history", "bodies")


def _maybe_insert(spec, params, st, need, batched):
    """Insert if ``need``.  The ``lax.cond`` returns only the fields an insertion writes:
    a cond over the whole state made XLA:CPU copy it every step (as for the rebuild,
    step.maybe_rebuild)."""

    def do(w):
        s = replace(st, **w)
        s = jax.vmap(insert, in_axes=(None, 0, 0))(spec, params, s) if batched else insert(spec, params, s)
        return {k: getattr(s, k) for k in _WRITES}

    out = lax.cond(need, do, lambda w: w, {k: getattr(st, k) for k in _WRITES})
    return replace(st, **out)


def _waiting(spec, st):
    """Some grain waits (and, with a feed rate, the feed allows one now)."""
    w = jnp.any(~st.active, axis=-1)
    fr = spec.exits.feed_rate
    if fr is not None:
        w = w & (jnp.floor(fr * st.t + 1e-9).astype(jnp.int32) > st.flow.inserted)
    return jnp.any(w)


def exits_stage(spec: SceneSpec, params: Params, st: State) -> State:
    """Count exits, then (only if some grain waits) re-insert - one scene."""
    st = count_exits(spec, st)
    return _maybe_insert(spec, params, st, _waiting(spec, st), False)


def batched_exits_stage(spec: SceneSpec, params: Params, st: State) -> State:
    """The same for a batch, with one insertion decision for the whole batch."""
    st = jax.vmap(count_exits, in_axes=(None, 0))(spec, st)
    return _maybe_insert(spec, params, st, _waiting(spec, st), True)

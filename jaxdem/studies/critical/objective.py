"""The differentiable flow objective: the window average of R̂ = 2 <v_x> / H.

The counted flow rates (eqs. 5.1-5.3) are integers and have no derivative.  Their smooth
counterpart: every grain is re-inserted uniformly over a block centred at x = H/2 and
leaves at x = 0 or x = H, so each completed passage moves it by -H/2 or +H/2 and

    R_net = (exits up - exits down) / (N T)  ~  2 / (N H T) * int_0^T sum_active v_x dt,

the net flux of x-displacement in units of half a chamber.  :func:`rhat` is that
integrand, ``2 sum_active v_x / (N H)`` (v_x in the solver frame: the channel frame when
``scene.frame = "drive"``; the drive is along y, so v_x is the same in the lab), and
:func:`window_rhat` its average over a window of steps, with exits and re-insertion
masked inside the step as in every run.  Its expectation equals R_net's; its scatter over
a window is smaller, since it sees the drift of every grain, not only the few that leave
(experiments/critical_estimators.py measures both).

Everything here is pure and traceable: ``jax.jit``, ``jax.grad``, ``jax.jvp`` and
``jax.vmap`` apply.  Reverse mode over n steps stores ~2 sqrt(n) states, not n: the
window is a scan of ``jax.checkpoint``-ed segments of ``segment`` steps, each a scan of
checkpointed steps (the binomial two-level scheme, Griewank & Walther 2000).

Parameters a search varies (:data:`PARAMS`) enter through :func:`with_values`, which puts
them into the params pytree at the leaves the step reads:

* ``frequency_hz``: the drive frequency nu in Hz (``nu = frequency_hz * time_unit_s``
  cycles per time unit);
* ``A``: the drive amplitude (grain diameters);
* ``theta_deg``: the incline theta in degrees (gravity g (-sin theta, 0, -cos theta),
  |g| kept);
* ``mu``: the Coulomb coefficient of every pair, grain-grain and grain-wall.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import lax

from jaxdem.engine import step as stp
from jaxdem.engine.run import rollout

#: the parameters a search or a sensitivity may vary
PARAMS = ("frequency_hz", "A", "theta_deg", "mu")


def _drives(spec, params):
    """The Motions that carry the drive: the frame's, or the moving walls'."""
    if spec.frame == "drive":
        return [params.drive]
    return [wp.motion for ws, wp in zip(spec.walls, params.walls) if ws.moving]


def drive_of(spec, params):
    """The scene's drive (the first Motion that moves it)."""
    d = _drives(spec, params)
    if not d:
        raise ValueError("the scene has no drive: neither scene.frame = 'drive' nor a moving wall")
    return d[0]


def set_motion(spec, params, **kw):
    if spec.frame == "drive":
        return params.replace(drive=params.drive.replace(**kw))
    walls = tuple(wp.replace(motion=wp.motion.replace(**kw)) if ws.moving else wp
                  for ws, wp in zip(spec.walls, params.walls))
    return params.replace(walls=walls)


def with_values(spec, params, values: dict, time_unit_s: float, t=None):
    """params with ``values`` (keys from :data:`PARAMS`) put in (traceable).

    With ``t`` given and the frequency changed, the drive's phase is shifted so that the
    phase angle 2 pi nu t + phase, and hence the wall displacement, is continuous at t:
    a walker that carries on at another frequency gets no jump of the walls."""
    unknown = set(values) - set(PARAMS)
    if unknown:
        raise ValueError(f"unknown parameter(s) {sorted(unknown)}: choose from {PARAMS}")
    if "frequency_hz" in values:
        d = drive_of(spec, params)
        nu = jnp.asarray(values["frequency_hz"]) * time_unit_s
        kw = {"nu": nu}
        if t is not None:
            kw["phase"] = d.phase + 2.0 * jnp.pi * (d.nu - nu) * t
        params = set_motion(spec, params, **kw)
    if "A" in values:
        params = set_motion(spec, params, A=jnp.asarray(values["A"]))
    if "theta_deg" in values:
        g = jnp.linalg.norm(params.gravity)
        th = jnp.deg2rad(jnp.asarray(values["theta_deg"]))
        params = params.replace(gravity=g * jnp.stack([-jnp.sin(th), jnp.zeros_like(th), -jnp.cos(th)]))
    if "mu" in values:
        params = params.replace(mu=jnp.ones_like(params.mu) * values["mu"])
    return params


def values_of(spec, params, time_unit_s: float) -> dict:
    """The current values of :data:`PARAMS` in params (host floats)."""
    d = drive_of(spec, params)
    g = [float(x) for x in params.gravity]
    return {"frequency_hz": float(d.nu) / time_unit_s, "A": float(d.A),
            "theta_deg": math.degrees(math.atan2(-g[0], -g[2])), "mu": float(jnp.max(params.mu))}


def rhat(st, n, H):
    """The instantaneous flux 2 sum_active v_x / (N H) (module docstring); a clump counts
    once, with its centre-of-mass velocity."""
    from jaxdem.engine.clump_step import grain_view

    vel, act, _, _ = grain_view(st)
    return 2.0 * jnp.sum(jnp.where(act, vel[:, 0], 0.0)) / (n * H)


def default_segment(n_steps: int) -> int:
    """~sqrt(n): the segment length that minimises the states reverse mode stores."""
    return max(1, int(round(math.sqrt(max(n_steps, 1)))))


def _sum_rhat(spec, params, st, H, n, segment):
    """(state after n steps, sum of R̂ after each step), checkpointed in segments."""

    def one(s, _):
        s = stp.step(spec, params, s)
        return s, rhat(s, spec.n_bodies or spec.n, H)

    one = jax.checkpoint(one)
    if n == 0:
        return st, jnp.zeros((), st.pos.dtype)
    seg = min(int(segment or default_segment(n)), n)
    n_seg, rest = divmod(n, seg)

    @jax.checkpoint
    def block(s, _):
        s, r = lax.scan(one, s, None, length=seg)
        return s, jnp.sum(r)

    st, sums = lax.scan(block, st, None, length=n_seg)
    total = jnp.sum(sums)
    if rest:
        st, r = lax.scan(one, st, None, length=rest)
        total = total + jnp.sum(r)
    return st, total


def window_rhat(spec, params, st, H, n_warm: int, n_window: int, segment: int | None = None):
    """(mean of R̂ over the ``n_window`` steps after ``n_warm`` steps, final state).

    Pure and traceable in params and st; ``spec``, ``n_warm``, ``n_window`` and
    ``segment`` are static.  The start state must be prepared (:func:`jaxdem.engine.step.prepare`)
    with room enough: a neighbour list cannot grow inside a trace, so check
    :func:`overflowed` on the final state (:func:`objective` does, and says what to do).
    """
    st = rollout(spec, params, st, n_warm, remat=True) if n_warm else st
    st, total = _sum_rhat(spec, params, st, H, int(n_window), segment)
    return total / n_window, st


def overflowed(spec, st) -> bool:
    """Host side: did the neighbour, half or wall lists overflow during the window?"""
    from jaxdem.engine import neighbors as nb
    from jaxdem.engine.wall_lists import overflowed_walls

    if not nb.uses_cell_list(spec) or st.nbrs is None:
        return False
    return bool(nb.overflowed(st.nbrs) or nb.overflowed_pairs(st.pairs) or overflowed_walls(st.wall_lists))

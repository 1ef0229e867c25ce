"""Name -> law tables, and the normal force they make together.  Add a law by writing one
function and one entry here."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from jaxdem.engine.contact import damping, normal, tangential
from jaxdem.engine.contact.geometry import Constants, Contact

if TYPE_CHECKING:  # (engine.spec imports the laws' table through kernels.laws)
    from jaxdem.engine.spec import SceneSpec


class NormalLaw(NamedTuple):
    force: Callable
    energy: Callable
    range_factor: float  # contact when r < range_factor * sigma


class TangentialLaw(NamedTuple):
    force: Callable
    requires_history: bool


NORMAL = {
    "hertz": NormalLaw(normal.hertz, normal.hertz_energy, 1.0),
    "linear": NormalLaw(normal.linear, normal.linear_energy, 1.0),
    "wca": NormalLaw(normal.wca, normal.wca_energy, normal.WCA_CUT),
}

DAMPING = {
    "none": damping.none,
    "dashpot": damping.dashpot,
    "dashpot_e": damping.dashpot_e,
    "tsuji": damping.tsuji,
    "brilliantov": damping.brilliantov,
}

TANGENTIAL = {
    "none": TangentialLaw(tangential.none, False),
    "viscous": TangentialLaw(tangential.viscous, False),
    "history": TangentialLaw(tangential.history, True),
}


def normal_force(spec: SceneSpec, c: Contact, k: Constants) -> Float[Array, " *S"]:
    """The normal force along n of contacts c: the elastic law plus the dissipative one
    (Sec. 3.4.1), clamped at >= 0 if ``spec.clamp_normal`` (Sec. 3.4), zero off contact."""
    fn = NORMAL[spec.normal].force(c, k) + DAMPING[spec.damping](c, k)
    if spec.clamp_normal:
        fn = jnp.maximum(fn, 0.0)
    return jnp.where(c.mask, fn, 0.0)


def onset_weights(c: Contact, dt: Float[Array, " *S"] | Float[Array, ""], spring: bool = False) -> Onset:
    """The share of a step's impulse that falls inside the contact (``spec.onset =
    "touch"``), from the overlap xi and the normal speed at the step.

    Velocity Verlet applies the force at t as the impulse F(t) dt over the window
    [t - dt/2, t + dt/2].  A force that jumps when the contact closes or opens (the
    linear dashpot of eq. 3.11 jumps to -gamma_n m_eff v_n, the friction of eq. 3.17 to
    -gamma_t v_t) is then placed with an error of up to dt/2 per contact, and the
    restitution error is first order in dt.  With xi linear across the window
    (xi_dot = -v_n), the window spends the share

        w = clip(xi / (|v_n| dt) + 1/2, 0, 1)

    in contact: 1/2 at the touch, 0 half a step before it.  Weighting the jumping part of
    the force by w puts each contact's opening and closing impulse where it belongs to
    O(dt^2), whatever the touch phase; a window that only starts touching (xi < 0 at t,
    xi > 0 before t + dt/2) gets its share as well, so the windows tile the contact.

    The friction's dissipative part (gamma_t v_t of eqs. 3.17 and 3.18) is weighted by
    w too; its Coulomb cap reads the weighted normal force.  The spring of a history law
    (eq. 3.18) integrates v_t over the contact: in the step in which the contact closes
    it grows over the part of [t - dt, t] in contact, the share
    ``f_s = clip(xi / (-v_n dt), 0, 1)`` of an approach (1 while separating).  In the
    window in which the contact closes (``fresh``: approaching, w < 1) the spring's force
    is that at the middle of the window's part in contact, v_t w dt / 2, weighted by w:
    a stiff spring that reaches the Coulomb cap within a step then slides from the touch.

    Returns :class:`Onset` (w, f_s, fresh), each of the contacts' shape; f_s and fresh
    only with ``spring`` (a history law), else None."""
    a = jnp.abs(c.vn) * dt
    # xi / a + 1/2 with a = 0 sent to +-inf by the sign of xi (a contact at rest: w = 1)
    w = jnp.clip(c.xi / jnp.maximum(a, 1e-30) + 0.5, 0.0, 1.0)
    if not spring:
        return Onset(w, None, None)
    ap = jnp.maximum(-c.vn, 0.0) * dt
    f_s = jnp.where(ap > 0, jnp.clip(c.xi / jnp.where(ap > 0, ap, 1.0), 0.0, 1.0), 1.0)
    return Onset(w, f_s, (c.vn < 0) & (w < 1))


class Onset(NamedTuple):
    """The onset shares of a step's contacts (:func:`onset_weights`)."""

    w: Float[Array, " *S"]
    f_s: Float[Array, " *S"] | None
    fresh: Bool[Array, " *S"] | None


ONSET_SPEED = 20.0
"""Normal speed (d per time unit) up to which ``onset = "touch"`` finds every step window
that reaches a touch: the contacts of a step are those with xi > -ONSET_SPEED dt / 2.  A
window reaches a touch if xi > -|v_n| dt / 2; its share w of :func:`onset_weights` is 0
below that, so the larger set costs nothing but a few masked slots.  A test on position
alone keeps the mask out of the velocity gathers' dependency chain: testing
xi > -|v_n| dt / 2 made the micro-sorter's pair pass 1.3x slower (34.1 against 27.0
us, one core).  A faster impact misses the part of its first window before
xi = -ONSET_SPEED dt / 2 (first order in dt, as with "step", for that impact only)."""


def touch_mask(c: Contact, dt: Float[Array, " *S"] | Float[Array, ""]) -> Bool[Array, " *S"]:
    """The contacts of a step with ``onset = "touch"``: those within ONSET_SPEED dt / 2
    of touching (xi > -ONSET_SPEED dt / 2), where c.mask holds the pairs that count (both
    grains active, r > 0) and c.xi is valid for every slot c.mask holds."""
    return c.mask & (c.xi > (-0.5 * ONSET_SPEED) * dt)


def normal_forces(spec: SceneSpec, c: Contact, k: Constants, dt: Float[Array, " *S"] | Float[Array, ""]
                  ) -> tuple[Float[Array, " *S"], Onset | None]:
    """The normal force of a step, and the onset shares of :func:`onset_weights`.

    ``spec.onset = "step"``: :func:`normal_force`, and None.  ``"touch"``: the
    dissipative part is weighted by the share w (the elastic part vanishes at xi = 0 and
    needs none).  The friction then reads this force for its Coulomb cap (so in gross
    sliding the tangential impulse stays mu times the normal one, step by step) and
    weights its own dissipative part by w.  Returns (fn, onset): onset is the
    :class:`Onset` of the contacts, None for "step"."""
    if not spec.touch_onset:
        return normal_force(spec, c, k), None
    on = onset_weights(c, dt, spec.history)
    fn = NORMAL[spec.normal].force(c, k) + on.w * DAMPING[spec.damping](c, k)
    if spec.clamp_normal:
        fn = jnp.maximum(fn, 0.0)
    return jnp.where(c.mask, fn, 0.0), on

"""The solver's frame: the lab, or the frame that translates with ``Params.drive`` (the
vibrating channel's frame, ``spec.frame == "drive"``)."""

from __future__ import annotations

import jax.numpy as jnp


def body_acceleration(spec, params, t):
    """Uniform acceleration: gravity, plus -x_drive''(t) in the driven frame."""
    a = params.gravity
    if spec.frame == "drive":
        a = a - params.drive.acceleration(t)
    return a


def lab_shift(spec, params, t):
    """Lab -> solver frame: position shift and velocity of a grain at rest in the lab."""
    if spec.frame == "drive":
        return -params.drive.displacement(t), -params.drive.velocity(t)
    z = jnp.zeros(3, params.dt.dtype)
    return z, z

"""Which laws the fused pair kernel covers, the codes it reads them by, and the table of
pair constants it reads (``pairs.cc``: ``enum Col``)."""

from __future__ import annotations

import jax.numpy as jnp

from jaxdem.engine.contact.damping import linear_beta, tsuji_alpha

# law name -> the kernel's code for it (pairs.cc)
NORMAL = {"hertz": 0, "linear": 1}
DAMPING = {"none": 0, "dashpot": 1, "dashpot_e": 2, "tsuji": 3, "brilliantov": 4}
TANGENTIAL = {"none": 0, "viscous": 1, "history": 2}
TABLE_COLUMNS = ("K4_3", "k_n", "gamma_n", "gamma_t", "mu", "beta", "alpha", "A_visc", "k_t")


def unsupported(spec) -> str | None:
    """None if the pair kernel computes this spec's pair pass, else the first law it lacks
    (the XLA pass then runs)."""
    for field, table in (("normal", NORMAL), ("damping", DAMPING), ("tangential", TANGENTIAL)):
        law = getattr(spec, field)
        if law not in table:
            return (f"contact.{field} = {law!r} has no fused kernel (it has {', '.join(map(repr, table))}); "
                    "use kernel = \"xla\" or \"auto\"")
    return None


def codes(spec) -> dict[str, int]:
    """The kernel's attributes for this spec's laws."""
    return {"normal": NORMAL[spec.normal], "damping": DAMPING[spec.damping], "tangential": TANGENTIAL[spec.tangential],
            "touch": int(spec.touch_onset), "clamp": int(spec.clamp_normal)}


def _material(a, batched):
    """A per-material property, (M,) or (B, M), as (B, M)."""
    return a if batched else a[None]


def _pair(a, M, B, batched):
    """A pair constant, scalar or (M, M) (with a leading B when batched), as (B, M, M)."""
    if not batched:
        a = a[None]
    a = a.reshape(a.shape + (1, 1)) if a.ndim == 1 else a
    return jnp.broadcast_to(a, (B, M, M))


def table(spec, params, B: int, batched: bool):
    """The pair constants (B, M, M, len(TABLE_COLUMNS)) of B copies; columns a spec's laws
    do not read are zero.  ``K4_3`` is (4/3) over the bracket of eq. 3.9, (1 - nu_i^2)/Y_i +
    (1 - nu_j^2)/Y_j, so that K = K4_3 sqrt(R_eff)."""
    M = spec.n_materials
    dt_ = spec.float_dtype
    zero = jnp.zeros((B, M, M), dt_)
    need_K = spec.normal == "hertz" or spec.damping in ("tsuji", "brilliantov")
    if need_K:
        Y, nu = _material(params.Y, batched), _material(params.poisson, batched)
        a = (1.0 - nu**2) / Y
        k43 = (4.0 / 3.0) / (a[:, :, None] + a[:, None, :])
    else:
        k43 = zero
    pair = lambda name: _pair(getattr(params, name), M, B, batched)
    cols = {
        "K4_3": k43,
        "k_n": pair("k_n") if spec.normal == "linear" or spec.damping == "dashpot_e" else zero,
        "gamma_n": pair("gamma_n") if spec.damping == "dashpot" else zero,
        "gamma_t": pair("gamma_t") if spec.friction else zero,
        "mu": pair("mu") if spec.friction else zero,
        "beta": linear_beta(pair("e")) if spec.damping == "dashpot_e" else zero,
        "alpha": tsuji_alpha(pair("e")) if spec.damping == "tsuji" else zero,
        "A_visc": pair("A_visc") if spec.damping == "brilliantov" else zero,
        "k_t": pair("k_t") if spec.history else zero,
    }
    return jnp.stack([cols[c].astype(dt_) for c in TABLE_COLUMNS], axis=-1)

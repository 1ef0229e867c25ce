"""A resolved channel scene -> the engine's spec and params (and the chamber geometry)."""

from __future__ import annotations

import dataclasses

from ..config.channel import PARALLEL_H
from ..config.reader import ConfigError


def _chamber(geo, ch):
    kw = dict(wall_height=ch["wall_height"], lid=ch["lid"], insert_lo=ch["insert_lo"], insert_hi=ch["insert_hi"],
              n_candidates=ch["n_candidates"], max_insert=ch["max_insert"], A=ch["A"])
    if ch["kind"] == "micro_sorter":
        return geo.micro_sorter(U=ch["U"], L=ch["L"], phi_deg=ch["phi_deg"], theta_deg=ch["theta_deg"], H=ch["H"], **kw)
    if ch["kind"] == "parallel":
        return geo.parallel_channel(L=ch["L"], H=ch["H"] or PARALLEL_H, theta_deg=ch["theta_deg"], **kw)
    # vibrated along the incline: the block need not clear the side walls by A
    return geo.inclined_channel(L=ch["L"], H=ch["H"] or PARALLEL_H, theta_deg=ch["theta_deg"], **{**kw, "A": 0.0})


def build(cfg: dict):
    """(spec, params, channel, N, nu) from a resolved channel config
    (:func:`jaxdem.config.resolve_channel`)."""
    import jaxdem as jd
    from .. import geometry as geo
    from .. import walls as wl

    ch, sc, co, gd = cfg["channel"], cfg["scene"], cfg["contact"], cfg["guard"]
    try:
        channel = _chamber(geo, ch)
    except ValueError as err:
        raise ConfigError(f"channel: {err}") from None
    N = int(ch["N_resolved"])
    nu = ch["nu_resolved"]
    spec = jd.SceneSpec(
        n=N, normal=co["normal"], damping=co["damping"], tangential=co["tangential"], clamp_normal=co["clamp_normal"],
        walls=tuple(w[0] for w in channel.walls), frame=sc["frame"], neighbor=sc["neighbor"],
        domain_lo=channel.domain_lo, domain_hi=channel.domain_hi, skin=sc["skin"], dtype=sc["dtype"],
        capacity_multiplier=sc["capacity_multiplier"], exits=channel.exits, max_overlap=gd["max_overlap"],
        check_domain=gd["check_domain"],
    )
    drive = jd.Motion(A=ch["A"], nu=nu, phase=0.0, direction=channel.vib_direction)
    wparams = [w[1] for w in channel.walls]
    if sc["frame"] == "lab":  # the walls move instead of the frame
        spec = spec.replace(walls=tuple(dataclasses.replace(s, moving=True) for s in spec.walls))
        wparams = [p.replace(motion=wl.motion(ch["A"], nu, channel.vib_direction)) for p in wparams]
    params = jd.make_params(
        spec, dt=sc["dt"], gravity=channel.gravity, hertz_k=co["hertz_k"], poisson=co["poisson"], k_n=co["k_n"],
        gamma_n=co["gamma_n"], e=co["e"], A_visc=co["A_visc"], epsilon=co["epsilon"], gamma_t=co["gamma_t"],
        mu=co["mu"], k_t=co["k_t"], walls=tuple(wparams), drive=drive, seed=sc["seed"],
    )
    return spec, params, channel, N, nu


def area_fraction(channel, N):
    """eta of N grains on the chamber's base (eq. 5.4)."""
    from .. import geometry as geo

    return geo.area_fraction(N, channel.U, channel.L, channel.phi, H=channel.H)

"""Near-wall lists that overflow are regrown alone (jaxdem.engine.run.regrow_wall_lists).

A layer of grains 1.5 d apart falls onto a base plane: no pair ever forms, but the grains
near the base go from none to all.  The base's list (sized for 0 grains at the start)
overflows; the run must resize only the wall lists, keep the neighbour and half lists'
slack at 0, and miss no wall contact: every grain ends at rest on the base with the
static Hertz overlap (m g / K_wall)^(2/3)."""

import numpy as np

import jaxdem as jd
from jaxdem.engine import run
from jaxdem.engine import walls as wl
from jaxdem.engine.contact.geometry import hertz_prefactor

R = 0.5


def test_a_wall_list_overflow_regrows_only_the_wall_lists():
    side = 6
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side), indexing="ij"), -1).reshape(-1, 2) * 1.5 + 1.0
    N = len(g)
    pos = np.concatenate([g, np.full((N, 1), 2.5)], axis=1)
    base, bp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    lid, lp = wl.plane((0.0, 0.0, 6.0), (0.0, 0.0, -1.0))
    spec = jd.SceneSpec(n=N, normal="hertz", damping="dashpot", tangential="none", walls=(base, lid),
                        neighbor="cell", domain_lo=(0.0, 0.0, 0.0), domain_hi=(side * 1.5 + 1.0,) * 2 + (6.0,),
                        capacity_multiplier=1.5)
    p = jd.make_params(spec, dt=5e-4, gravity=(0.0, 0.0, -1.0), hertz_k=1e5, gamma_n=300.0, walls=(bp, lp))
    st = jd.make_state(spec, pos=pos)
    info = {}
    st, _ = run.simulate(spec, p, st, 16000, chunk_steps=2000, info=info)
    assert info["wall_reallocations"] >= 1, info
    assert info["reallocations"] == 0 and info["extra_capacity"] == 0, info
    K = float(hertz_prefactor(p, 0, 0, R))
    xi = (float(np.asarray(st.mass)[0]) * 1.0 / K) ** (2.0 / 3.0)
    z = np.asarray(st.pos)[:, 2]
    np.testing.assert_allclose(z, R - xi, rtol=0, atol=1e-3 * xi)
    assert np.max(np.abs(np.asarray(st.vel))) < 1e-3

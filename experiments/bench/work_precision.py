"""Work-precision: error against wall time for dt = t_c/10 .. t_c/200, float32/float64,
cell list against all pairs.

    python experiments/bench/work_precision.py            # default, minutes
    python experiments/bench/work_precision.py --full     # + t_c/200 on the channel, a 20-unit window,
                                                          #   all_pairs on the channel
    python experiments/bench/work_precision.py --only validation   (or: channel)
    python experiments/bench/work_precision.py --quick    # smoke: the validation at t_c/10, t_c/20

Quantities (error measure in brackets):

* ``e_hertz_dashpot``: the production law, Hertz (hertz_k = 1e5) + linear dashpot
  (gamma_n = 15), clamped, pairs, v0 = 1 [max |e_sim - e_RK4| over 5 touch phases against
  jaxdem.verify.analytic.restitution_hertz_dashpot].  Run with both contact onsets:
  ``"touch"`` (jaxdem's default, second order) and ``"step"`` (LAMMPS's scheme: the
  dashpot's jump applied over whole steps, first order).
* ``e_linear``: linear spring + dashpot_e (k_n = 1e5, e = 0.7), unclamped, head-on pairs
  of unit grains, v0 = 1 [max over 5 touch phases of |e_sim - e|; the exact e of the
  unclamped linear law is the target itself].  t_c = pi sqrt(m_eff / k_n).  Both onsets.
* ``e_tsuji``: Hertz (hertz_k = 1e5) + Tsuji damping, e = 0.7, unclamped, pairs, v0 = 1
  [max |e_sim - e_RK4| against jaxdem.verify.analytic.restitution_hertz_tsuji].
  t_c = jaxdem.verify.analytic.hertz_contact_duration.
* ``tc_hertz`` / ``ximax_hertz``: elastic Hertz pair, v0 = 1 [max relative error of the
  contact duration / peak overlap against hertz_contact_duration(exact=True) /
  hertz_peak_overlap; measured as in tests/test_validation_impact.py].
* ``a_incline``: a grain rolling on a 10 deg incline, Hertz 1e5 + viscous friction
  (gamma_t = 100, mu = 0.5) [relative error of the fitted acceleration against the
  lever-corrected 5/7 g sin(theta), tests/test_validation_incline.py].  t_c here is the
  half period pi sqrt(m / k_eff) of the resting contact, k_eff = 1.5 K xi_static^{1/2}.
  Three grains far apart (so the pair pass runs, with no contacts).
* ``R_net`` / ``ke_channel``: the micro-sorter (jaxdem.studies.sorter, N = 250, 5 Hz, A = 2),
  started from one common warm state (cached pour + one drive period at dt = 5e-4,
  float64), run for a short window; R_net = (up - down) / (N T) and the mean kinetic
  (+ rotational) energy per grain over the window, against a float64 run at
  dt = 5e-4 / 8.  The statistical noise is measured too: float64 replicas at dt = 5e-4
  whose warm positions are perturbed by 1e-6 d (about float32 round-off at x ~ 10; the dynamics is chaotic, so after a few
  time units they are independent samples of the same window).  t_c for the channel is
  the engine's contact time at the fastest expected impact (timestep.check_dt).  The channel
  variants run with onset "touch", and float64 / cell also with "step".

The validation scenes use pairs 3 d apart in one scene (several touch phases at once),
so the neighbour mode changes what runs; the channel uses the cell list (all pairs in
--full only: 250^2 pairs).  Wall time: steady state (compile excluded): the validation
runs are called twice and the second call is timed (block_until_ready); the channel
runs are timed from the end of the first chunk (compile + first chunk) to the end of
the last.  Writes out/work_precision.json and out/work_precision.png.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

import harness  # noqa: E402
import scenes  # noqa: E402

harness.setup()

import jax  # noqa: E402

import jaxdem as jd  # noqa: E402
from jaxdem.engine import run, timestep  # noqa: E402
from jaxdem.engine import step as stp  # noqa: E402
from jaxdem.engine import walls as wl  # noqa: E402
from jaxdem.engine.contact.geometry import hertz_prefactor  # noqa: E402
from jaxdem.verify import analytic as an  # noqa: E402

R = 0.5
PHASES = (0.1, 0.3, 0.5, 0.7, 0.9)
STEPS_PER_CONTACT = (10, 20, 50, 100, 200)
ONSETS = ("touch", "step")  # jaxdem's second-order contact onset; LAMMPS's scheme (first order)
DTYPES = ("float64", "float32")
NEIGHBORS = ("cell", "all_pairs")
THETA = np.deg2rad(10.0)


def _timed_simulate(spec, p, st, n, **kw):
    """(state, records, steady wall time): harness.time_call, one warm-up call (compile)
    and one timed call."""
    out = {}

    def call():
        s, rec = run.simulate(spec, p, st, n, check_dt_first=False, **kw)
        jax.block_until_ready(s.pos)
        out["r"] = (s, rec)

    t = harness.time_call(call, repeats=1)
    return (*out["r"], t["best_s"])


# ---------------------------------------------------------------------------------
# head-on pairs
# ---------------------------------------------------------------------------------


def _pairs(normal, damping, neighbor, dtype, dt, n, v0=1.0, record=False, onset="touch", clamp=False, **kw):
    """len(PHASES) head-on pairs of unit grains along x, 3 d apart in y; pair k first
    touches at PHASES[k] of the third step.  Returns (e per pair, t, xi (steps, pairs), wall)."""
    P = len(PHASES)
    n = n + 3
    lo, hi = (-3.0, -3.0, -3.0), (3.0, 3.0 * P, 3.0)
    spec = jd.SceneSpec(n=2 * P, normal=normal, damping=damping, tangential="none", clamp_normal=clamp,
                        neighbor=neighbor, dtype=dtype, domain_lo=lo, domain_hi=hi, onset=onset)
    p = jd.make_params(spec, dt=dt, gravity=(0.0, 0.0, 0.0), **kw)
    pos, vel = np.zeros((2 * P, 3)), np.zeros((2 * P, 3))
    for k, ph in enumerate(PHASES):
        # first touch PHASES[k] of a step into the third step: a contact that closes in the
        # first half step of a run is placed to first order (its first half kick uses the
        # force at t = 0; jaxdem.engine.contact.table.onset_weights)
        x = R + 0.5 * (2.0 + ph) * v0 * dt
        pos[2 * k], pos[2 * k + 1] = (-x, 3.0 * k, 0.0), (x, 3.0 * k, 0.0)
        vel[2 * k, 0], vel[2 * k + 1, 0] = 0.5 * v0, -0.5 * v0
    st = jd.make_state(spec, pos=pos, vel=vel)
    kw_sim = dict(record_every=1, observables=("pos",), chunk_steps=n) if record else dict(record_every=n)
    s, rec, wall = _timed_simulate(spec, p, st, n, **kw_sim)
    v = np.asarray(s.vel, np.float64)[:, 0]
    e = (v[1::2] - v[0::2]) / v0
    xi = None
    if record:
        ps = np.concatenate([pos[None], rec["pos"].astype(np.float64)])
        xi = 2 * R - np.linalg.norm(ps[:, 1::2] - ps[:, 0::2], axis=2)
    return e, xi, wall, spec, p


def _crossings(t, y):
    s = y > 0
    ks = np.flatnonzero(np.diff(s.astype(int)))
    return np.array([t[k] - y[k] * (t[k + 1] - t[k]) / (y[k + 1] - y[k]) for k in ks])


def _peak(y):
    k = int(np.argmax(y))
    y0, y1, y2 = y[k - 1], y[k], y[k + 1]
    d = y0 - 2 * y1 + y2
    return y1 - 0.125 * (y0 - y2) ** 2 / d if d < 0 else y1


def case_linear(neighbor, dtype, spc, k_n=1e5, e=0.7, onset="touch"):
    tc = np.pi * np.sqrt(0.5 / k_n)
    dt = tc / spc
    es, _, wall, _, _ = _pairs("linear", "dashpot_e", neighbor, dtype, dt, int(1.4 * spc) + 5, k_n=k_n, e=e,
                               onset=onset)
    return dict(error=float(np.max(np.abs(es - e))), values=es.tolist(), ref=e, dt=dt, t_c=tc, wall_s=wall)


def case_hertz_dashpot(neighbor, dtype, spc, hertz_k=1e5, gamma_n=15.0, v0=1.0, onset="touch"):
    """The production law: Hertz + linear dashpot (gamma_n 15), clamped, v0 = 1."""
    tc = float(an.hertz_contact_duration(0.5, hertz_k, v0))
    dt = tc / spc
    es, _, wall, spec, p = _pairs("hertz", "dashpot", neighbor, dtype, dt, int(1.6 * spc) + 5, hertz_k=hertz_k,
                                  gamma_n=gamma_n, onset=onset, clamp=True)
    K = float(hertz_prefactor(p, 0, 0, 0.25))
    ref = float(an.restitution_hertz_dashpot(v0, 0.5, K, gamma_n, True).e)
    return dict(error=float(np.max(np.abs(es - ref))), values=es.tolist(), ref=ref, dt=dt, t_c=tc, wall_s=wall)


def case_tsuji(neighbor, dtype, spc, hertz_k=1e5, e=0.7, v0=1.0):
    tc = float(an.hertz_contact_duration(0.5, hertz_k, v0))
    dt = tc / spc
    es, _, wall, spec, p = _pairs("hertz", "tsuji", neighbor, dtype, dt, int(1.6 * spc) + 5, hertz_k=hertz_k, e=e)
    K = float(hertz_prefactor(p, 0, 0, 0.25))
    ref = float(an.restitution_hertz_tsuji(v0, 0.5, K, e, clamp=False).e)
    return dict(error=float(np.max(np.abs(es - ref))), values=es.tolist(), ref=ref, dt=dt, t_c=tc, wall_s=wall)


def case_hertz(neighbor, dtype, spc, hertz_k=1e5, v0=1.0):
    tc = float(an.hertz_contact_duration(0.5, hertz_k, v0, exact=True))
    dt = tc / spc
    n = int(1.3 * spc) + 5
    _, xi, wall, spec, p = _pairs("hertz", "none", neighbor, dtype, dt, n, record=True, hertz_k=hertz_k)
    K = float(hertz_prefactor(p, 0, 0, 0.25))
    tc_ref = float(an.hertz_contact_duration(0.5, K, v0, exact=True))
    xm_ref = float(an.hertz_peak_overlap(0.5, K, v0))
    t = np.arange(n + 1) * dt
    etc, exm = [], []
    for k in range(xi.shape[1]):
        c = _crossings(t, xi[:, k])
        etc.append(((c[1] - c[0]) / tc_ref - 1.0) if len(c) == 2 else np.nan)
        exm.append(_peak(xi[:, k]) / xm_ref - 1.0)
    common = dict(dt=dt, t_c=tc_ref, wall_s=wall)
    return (dict(common, error=float(np.max(np.abs(etc))), values=etc),
            dict(common, error=float(np.max(np.abs(exm))), values=exm))


def case_incline(neighbor, dtype, spc, hertz_k=1e5, gamma_t=100.0, mu=0.5, slip0=0.3, T_end=2.0, T_fit=1.0):
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    spec = jd.SceneSpec(n=3, normal="hertz", damping="dashpot", tangential="viscous", walls=(ws,), neighbor=neighbor,
                        dtype=dtype, domain_lo=(-6.0, -6.0, -1.0), domain_hi=(3.0, 6.0, 4.0))
    p = jd.make_params(spec, dt=1.0, gravity=jd.gravity_incline(THETA), hertz_k=hertz_k, gamma_n=20.0, mu=mu,
                       gamma_t=gamma_t, walls=(wp,))
    K = float(hertz_prefactor(p, 0, 0, R))
    xi = (np.cos(THETA) / K) ** (2.0 / 3.0)
    tc = np.pi / np.sqrt(1.5 * K * np.sqrt(xi))
    n = int(np.ceil(T_end / (tc / spc)))
    dt = T_end / n
    p = p.replace(dt=dt)
    pos = np.array([[0.0, y, R - xi] for y in (-3.0, 0.0, 3.0)])
    vel = np.tile([-slip0, 0.0, 0.0], (3, 1))
    st = jd.make_state(spec, pos=pos, vel=vel)
    _, rec, wall = _timed_simulate(spec, p, st, n, record_every=1, observables=("t", "vel"), chunk_steps=n)
    t = np.arange(1, n + 1) * dt
    m = t >= T_fit - 1e-12
    a = np.array([-np.polyfit(t[m], rec["vel"][m, k, 0].astype(np.float64), 1)[0] for k in range(3)])
    ref = np.sin(THETA) / (1.0 + 0.4 * (R / (R - xi)) ** 2)
    err = a / ref - 1.0
    return dict(error=float(np.max(np.abs(err))), values=err.tolist(), ref=float(ref), dt=dt, t_c=float(tc),
                wall_s=wall, a_57=float(an.incline_acceleration(THETA, rolling=True)))


def validation(spcs, log):
    recs = []
    for dtype in DTYPES:
        for neighbor in NEIGHBORS:
            for spc in spcs:
                base = dict(dtype=dtype, neighbor=neighbor, steps_per_contact=spc, onset="touch")
                for onset in ONSETS:  # the laws whose force jumps at first touch: both schemes
                    r = case_linear(neighbor, dtype, spc, onset=onset)
                    recs.append(dict(base, quantity="e_linear", **dict(r, onset=onset)))
                    r = case_hertz_dashpot(neighbor, dtype, spc, onset=onset)
                    recs.append(dict(base, quantity="e_hertz_dashpot", **dict(r, onset=onset)))
                r = case_tsuji(neighbor, dtype, spc)
                recs.append(dict(base, quantity="e_tsuji", **r))
                rt, rx = case_hertz(neighbor, dtype, spc)
                recs.append(dict(base, quantity="tc_hertz", **rt))
                recs.append(dict(base, quantity="ximax_hertz", **rx))
                r = case_incline(neighbor, dtype, spc)
                recs.append(dict(base, quantity="a_incline", **r))
                log(f"{dtype} {neighbor:9s} t_c/dt={spc:4d}: " + "  ".join(
                    f"{x['quantity']}[{x['onset']}]={x['error']:.2e} ({1e3 * x['wall_s']:.0f} ms)" for x in recs[-8:]))
    return recs


# ---------------------------------------------------------------------------------
# the micro-sorter channel
# ---------------------------------------------------------------------------------

DT0 = 5e-4
RECORD = 0.25  # time units between records
CHUNK = 1.0  # time units per jitted chunk


def _warm_state(out, log):
    """Cached pour + one drive period (5 Hz: 1/0.09 time units) at dt = 5e-4, float64."""
    spec, p, st = scenes.sorter(250, dt=DT0, dtype="float64", neighbor="cell", log=log)
    nu = float(p.drive.nu)
    n = int(round(1.0 / nu / DT0))
    path = out / f"wp_warm_N250_{n}.npz"
    if path.exists():
        d = np.load(path)
        return {k: d[k] for k in d.files}, n * DT0
    t0 = time.time()
    s, _ = run.simulate(spec, p, st, n, record_every=n, chunk_steps=4000, check_dt_first=False, prepared=True)
    log(f"warm-up: {n} steps ({n * DT0:.2f} time units, one drive period) in {time.time() - t0:.0f} s; "
        f"{int(np.sum(np.asarray(s.active)))} active")
    d = dict(pos=np.asarray(s.pos), vel=np.asarray(s.vel), omega=np.asarray(s.omega), active=np.asarray(s.active),
             key=np.asarray(s.key))
    out.mkdir(parents=True, exist_ok=True)
    np.savez(path, **d)
    return d, n * DT0


def channel_run(warm, dt, dtype, neighbor, window, perturb=0.0, seed=0, onset="touch"):
    from jaxdem.engine.state import replace

    pos = np.array(warm["pos"], np.float64)
    if perturb:
        rng = np.random.default_rng(seed)
        pos = pos + perturb * rng.normal(size=pos.shape) * warm["active"][:, None]
    spec, p, st = scenes.sorter(250, dt=dt, dtype=dtype, neighbor=neighbor, poured_state=(pos, warm["vel"], warm["omega"]),
                                log=lambda *a: None, onset=onset)
    st = replace(st, active=jax.numpy.asarray(warm["active"]), key=jax.numpy.asarray(warm["key"]))
    st = stp.prepare(spec, p, st, extra_capacity=scenes.EXTRA)
    tc, steps = timestep.check_dt(spec, p, st, min_steps=0)
    every = int(round(RECORD / dt))
    assert abs(every * dt - RECORD) < 1e-9, (dt, RECORD)
    n = int(round(window / dt))
    chunk = int(round(CHUNK / dt))
    s, rec, r = harness.simulate_timed(spec, p, st, n, chunk, extra_capacity=scenes.EXTRA, record_every=every,
                                       observables=("t", "flow", "energies", "n_active"))
    wall_per_step = 1e-6 * r["us_per_step_window"]
    f = rec["flow"]
    N = 250
    R_net = float((f[-1, 0] - f[-1, 1]) / (N * window))
    en = rec["energies"]
    ke = float(np.mean((en["kinetic"] + en["rotational"]) / rec["n_active"]))
    return dict(dt=dt, dtype=dtype, neighbor=neighbor, onset=onset, window=window, steps=n, t_c=float(tc),
                steps_per_contact=float(tc / dt), R_net=R_net, n_up=int(f[-1, 0]), n_down=int(f[-1, 1]),
                ke_per_grain=ke, wall_s_per_step=wall_per_step, wall_s=wall_per_step * n,
                perturb=perturb, seed=seed)


def channel(dts, window, neighbors, n_replicas, out, log):
    warm, t_warm = _warm_state(out, log)
    recs = []
    ref = channel_run(warm, DT0 / 8, "float64", "cell", window)
    ref["role"] = "reference"
    recs.append(ref)
    log(f"reference dt={DT0 / 8:.3g} (t_c/dt={ref['steps_per_contact']:.0f}): R_net={ref['R_net']:.4g} "
        f"(up {ref['n_up']}, down {ref['n_down']}) ke={ref['ke_per_grain']:.5g}  {ref['wall_s']:.0f} s")
    for k in range(n_replicas):
        r = channel_run(warm, DT0, "float64", "cell", window, perturb=1e-6, seed=k + 1)
        r["role"] = "replica"
        recs.append(r)
        log(f"replica {k + 1} (1e-6 perturbation, dt={DT0}): R_net={r['R_net']:.4g} ke={r['ke_per_grain']:.5g}")
    combos = [(dtype, neighbor, "touch") for dtype in DTYPES for neighbor in neighbors] + [("float64", "cell", "step")]
    for dtype, neighbor, onset in combos:
        for dt in dts:
            r = channel_run(warm, dt, dtype, neighbor, window, onset=onset)
            r["role"] = "variant"
            recs.append(r)
            log(f"{dtype} {neighbor} {onset} dt={dt:.3g} (t_c/dt={r['steps_per_contact']:.0f}): R_net={r['R_net']:.4g} "
                f"ke={r['ke_per_grain']:.5g}  {1e6 * r['wall_s_per_step']:.0f} us/step")
    for r in recs:
        r["err_R_net"] = abs(r["R_net"] - ref["R_net"])
        r["err_ke"] = abs(r["ke_per_grain"] / ref["ke_per_grain"] - 1.0)
    reps = [r for r in recs if r["role"] in ("replica",)]
    base = [r for r in recs if r["role"] == "variant" and r["dtype"] == "float64" and r["dt"] == DT0
            and r["neighbor"] == "cell" and r["onset"] == "touch"]
    samp = reps + base  # independent samples at dt = 5e-4, float64
    noise = {}
    if len(samp) >= 2:
        rn = np.array([r["R_net"] for r in samp])
        ke = np.array([r["ke_per_grain"] for r in samp])
        noise = dict(n_samples=len(samp), R_net_std=float(np.std(rn, ddof=1)), ke_rel_std=float(np.std(ke, ddof=1) / ke.mean()),
                     R_net_values=rn.tolist(), ke_values=ke.tolist())
    n_ex = ref["n_up"] + ref["n_down"]
    noise["R_net_poisson"] = float(np.sqrt(max(n_ex, 1)) / (250 * window))
    log(f"noise over a {window}-unit window: R_net std {noise.get('R_net_std', float('nan')):.3g} "
        f"(Poisson estimate sqrt(n_exits)/(N T) = {noise['R_net_poisson']:.3g}), "
        f"ke relative std {noise.get('ke_rel_std', float('nan')):.3g}")
    return recs, noise, t_warm


# ---------------------------------------------------------------------------------


def plot(val, ch, noise, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    qs = ["e_hertz_dashpot", "e_linear", "e_tsuji", "tc_hertz", "ximax_hertz", "a_incline"]
    labels = {"e_linear": "|e - e_exact|, linear dashpot_e", "e_tsuji": "|e - e_RK4|, Hertz + Tsuji",
              "e_hertz_dashpot": "|e - e_RK4|, Hertz + dashpot, clamped",
              "tc_hertz": "rel. error t_c, Hertz", "ximax_hertz": "rel. error xi_max, Hertz",
              "a_incline": "rel. error a, incline (lever-corrected 5/7)",
              "R_net": "|R_net - R_net(ref)|, channel", "ke": "rel. error <KE>/grain, channel"}
    panels = qs + (["R_net", "ke"] if ch else [])
    nc = 4 if len(panels) > 6 else 3
    nr = int(np.ceil(len(panels) / nc))
    fig, axs = plt.subplots(nr, nc, figsize=(4.2 * nc, 3.4 * nr))
    axs = np.atleast_1d(axs).ravel()
    sty = {("float64", "cell"): "o-", ("float64", "all_pairs"): "s--", ("float32", "cell"): "^-",
           ("float32", "all_pairs"): "v--"}
    for ax, q in zip(axs, panels):
        if q in qs:
            for (dtype, nbr), st in sty.items():
                for onset in ONSETS:
                    rr = [r for r in val if r["quantity"] == q and r["dtype"] == dtype and r["neighbor"] == nbr
                          and r.get("onset", "touch") == onset]
                    if not rr:
                        continue
                    x = [r["wall_s"] for r in rr]
                    y = [max(r["error"], 1e-17) for r in rr]
                    lab = f"{dtype} {nbr}" + ("" if onset == "touch" else " step (LAMMPS's onset)")
                    ax.loglog(x, y, st if onset == "touch" else st[0] + ":", label=lab, ms=4,
                              alpha=1.0 if onset == "touch" else 0.6)
                    if (dtype, nbr) == ("float64", "cell"):
                        for r, xx, yy in zip(rr, x, y):
                            ax.annotate(str(r["steps_per_contact"]), (xx, yy), fontsize=7, xytext=(3, 3),
                                        textcoords="offset points")
        else:
            key = "err_R_net" if q == "R_net" else "err_ke"
            for (dtype, nbr, onset), st in list(((k[0], k[1], "touch"), v) for k, v in sty.items()) + [
                    (("float64", "cell", "step"), "o:")]:
                rr = [r for r in ch if r["role"] == "variant" and r["dtype"] == dtype and r["neighbor"] == nbr
                      and r.get("onset", "touch") == onset]
                if not rr:
                    continue
                x = [r["wall_s"] for r in rr]
                y = [max(r[key], 1e-9) for r in rr]
                ax.loglog(x, y, st, label=f"{dtype} {nbr}" + ("" if onset == "touch" else " step"), ms=4)
                if (dtype, nbr) == ("float64", "cell"):
                    for r, xx, yy in zip(rr, x, y):
                        ax.annotate(f"{r['steps_per_contact']:.0f}", (xx, yy), fontsize=7, xytext=(3, 3),
                                    textcoords="offset points")
            nz = noise.get("R_net_std" if q == "R_net" else "ke_rel_std")
            if nz:
                ax.axhline(nz, color="gray", ls=":", label="noise (std of replicas)")
        ax.set_title(labels[q], fontsize=9)
        ax.set_xlabel("wall time (s, steady state)", fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    axs[0].legend(fontsize=7)
    if ch:
        axs[len(qs)].legend(fontsize=7)
    for ax in axs[len(panels):]:
        ax.axis("off")
    fig.suptitle("work-precision (labels: t_c/dt); lower left is better", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--only", choices=("validation", "channel"))
    ap.add_argument("--window", type=float, default=None, help="channel window (time units; default 8, --full 20)")
    ap.add_argument("--replicas", type=int, default=None, help="perturbed float64 replicas (default 2, --full 4)")
    ap.add_argument("--quick", action="store_true", help="smoke run: the validation at t_c/10 and t_c/20 only")
    ap.add_argument("--out", default=str(Path(__file__).parent / "out"))
    a = ap.parse_args()
    if a.quick:
        a.only = "validation"
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    log = lambda *x: print(*x, flush=True)  # noqa: E731
    t0 = time.time()
    res = {"args": vars(a)}
    val, ch, noise = [], [], {}
    if a.only != "channel":
        val = validation(STEPS_PER_CONTACT[:2] if a.quick else STEPS_PER_CONTACT, log)
        res["validation"] = val
        log(f"validation done in {time.time() - t0:.0f} s")
    if a.only != "validation":
        # dt = 2e-3 .. 1.25e-4 (about t_c/8 .. t_c/130 at the fastest expected impact); all
        # commensurate with the 0.25 record interval
        dts = (2e-3, 1e-3, 5e-4, 2.5e-4) + ((1.25e-4,) if a.full else ())
        window = a.window or (20.0 if a.full else 8.0)
        reps = a.replicas if a.replicas is not None else (4 if a.full else 2)
        nbrs = ("cell", "all_pairs") if a.full else ("cell",)
        ch, noise, t_warm = channel(dts, window, nbrs, reps, out, log)
        res.update(channel=ch, channel_noise=noise, channel_warmup=t_warm)
    res["wall_s_total"] = time.time() - t0
    harness.write_json(out / "work_precision.json", res)
    try:
        plot(val, ch, noise, out / "work_precision.png")
    except ImportError:  # pragma: no cover
        pass
    log(f"wrote {out / 'work_precision.json'} and .png ({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()

"""Slope estimators for dE[R̂]/dp, p = frequency_hz, A, theta_deg or mu, and the
Lyapunov exponents that say which of them can work.

* :func:`pathwise` - the derivative of one rollout's window average (``jax.jvp``; the
  same number as ``jax.grad`` of :func:`jaxdem.studies.critical.window_rhat`).  Exact for that
  rollout, but the rollout is chaotic: the derivative grows like exp(lambda_1 t) with the
  largest Lyapunov exponent lambda_1 (:func:`lyapunov`), so it estimates the slope of the
  mean only over windows shorter than ~1/lambda_1, which are too short to see the flow.
* :func:`smoothed` - the gradient of the Gaussian-smoothed objective
  E_eps[R(p + sigma eps)] by antithetic pairs with common random numbers (the same start
  state and insertion stream for p + sigma eps and p - sigma eps), one vmapped batch
  (Metz, Freeman, Schoenholz & Kachman 2021, "Gradients are not all you need", Sec. 4).
  No derivative through the chaos; its variance falls as 1/(pairs x window).
* :func:`surrogate` - a Gaussian process fitted (its hyperparameters by optax on the log
  marginal likelihood) to samples at several p, differentiated with JAX: the slope and
  its posterior standard error anywhere in the sampled range.
* least-squares shadowing (LSS / NILSS, Wang 2014; Ni & Wang 2017) needs one tangent
  solution per unstable direction; :func:`lyapunov` counts them.  The measurement and
  what it means for the cost are in experiments/critical_estimators.py.
"""

from __future__ import annotations

import math

import jax
import jax.flatten_util  # noqa: F401  (jax.flatten_util.ravel_pytree)
import jax.numpy as jnp
import numpy as np

from jaxdem.engine.run import rollout
from jaxdem.studies.critical.objective import window_rhat, with_values

#: the float fields of a State that evolve (the phase space a tangent vector lives in)
PHASE = ("pos", "vel", "omega", "force", "torque", "history", "wall_history")


def pathwise(spec, params, st, H, time_unit_s, values, param, n_window, n_warm=0, segment=None):
    """(R̂, dR̂/dparam) over one rollout by forward mode (``jax.jvp``)."""

    def f(x):
        p = with_values(spec, params, {**values, param: x}, time_unit_s)
        return window_rhat(spec, p, st, H, n_warm, n_window, segment)[0]

    x0 = jnp.asarray(values[param], st.pos.dtype)
    r, g = jax.jvp(f, (x0,), (jnp.ones_like(x0),))
    return float(r), float(g)


def pathwise_running(spec, params, st, H, time_unit_s, values, param, n_blocks, every, derivative=True):
    """The window average of R̂ over the first k x ``every`` steps, k = 1..n_blocks, and
    its derivative in ``param`` for every k, from one forward-mode rollout.  Returns
    (averages, derivatives) as numpy arrays (n_blocks,): how the pathwise derivative of a
    window average grows with the window.  ``derivative=False``: the averages only."""
    from jax import lax

    from jaxdem.engine import step as stp
    from jaxdem.studies.critical.objective import rhat

    def f(x):
        p = with_values(spec, params, {**values, param: x}, time_unit_s)

        def one(s, _):
            s = stp.step(spec, p, s)
            return s, rhat(s, spec.n_bodies or spec.n, H)

        def block(s, _):
            s, r = lax.scan(one, s, None, length=every)
            return s, jnp.sum(r)

        _, sums = lax.scan(block, st, None, length=n_blocks)
        return jnp.cumsum(sums) / (every * jnp.arange(1, n_blocks + 1))

    x0 = jnp.asarray(values[param], st.pos.dtype)
    if not derivative:  # the averages only (finite differences with common random numbers)
        return np.asarray(jax.jit(f)(x0)), None
    r, g = jax.jit(lambda x: jax.jvp(f, (x,), (jnp.ones_like(x),)))(x0)
    return np.asarray(r), np.asarray(g)


def _phase(st):
    return {k: getattr(st, k) for k in PHASE if getattr(st, k) is not None}


def lyapunov(spec, params, st, n_steps, k=8, renorm_every=200, seed=0):
    """The k largest Lyapunov exponents (per time unit) by Benettin's method with QR
    re-orthonormalisation (Benettin et al. 1980; Shimada & Nagashima 1979): k tangent
    vectors of the whole evolving state (:data:`PHASE`) are pushed through
    ``renorm_every`` steps with ``jax.linearize`` and re-orthonormalised.
    Returns (exponents sorted high to low, running estimates per interval (n_int, k),
    final state).  The state must be prepared with room enough for n_steps."""
    from jaxdem.engine.state import replace

    x0 = _phase(st)
    flat, unravel = jax.flatten_util.ravel_pytree(x0)
    n = flat.shape[0]
    V = jnp.linalg.qr(jax.random.normal(jax.random.PRNGKey(seed), (n, k), flat.dtype))[0]

    @jax.jit
    def interval(st, V):
        def f(x):
            s = replace(st, **unravel(x))
            s = rollout(spec, params, s, renorm_every)
            return jax.flatten_util.ravel_pytree(_phase(s))[0], s

        y, lin, s = jax.linearize(f, jax.flatten_util.ravel_pytree(_phase(st))[0], has_aux=True)
        W = jax.vmap(lin, in_axes=1, out_axes=1)(V)
        Q, R = jnp.linalg.qr(W)
        d = jnp.diag(R)
        return s, Q * jnp.sign(d)[None, :], jnp.log(jnp.abs(d))

    n_int = n_steps // renorm_every
    logs = []
    dt = float(params.dt)
    for _ in range(n_int):
        st, V, lg = interval(st, V)
        logs.append(np.asarray(lg))
    logs = np.array(logs)
    run = np.cumsum(logs, axis=0) / (renorm_every * dt * np.arange(1, n_int + 1)[:, None])
    return np.sort(run[-1])[::-1], run, st


def smoothed(scene, starts, values, param, sigma, pairs, window, warm=0.0, seed=0):
    """Gaussian-smoothing slope at ``values``: ``pairs`` antithetic pairs p +- sigma eps_i,
    eps_i ~ N(0, 1) (``values`` must hold frequency_hz); both members of pair i start from ``starts[i % len(starts)]`` with
    the same insertion stream (common random numbers), and all 2 x pairs copies run as
    one vmapped batch.  Returns {"slope", "se", "per_pair", "rhat_plus", "rhat_minus",
    "eps", "simulated_time"}: slope = mean_i eps_i (R(p + sigma eps_i) - R(p - sigma eps_i)) / (2 sigma)."""
    from jaxdem.studies.critical.walkers import OBSERVABLES, window_sample
    from jaxdem.studies.sweep.batch import prepare_batch, run_batch, stack_trees

    eps = np.random.default_rng(seed).standard_normal(pairs)
    pts = [{**values, param: values[param] + s * sigma * e} for e in eps for s in (1.0, -1.0)]
    from jaxdem.engine.state import replace

    # the lists are rebuilt with shared capacities for the batch (springs start afresh)
    bare = [replace(s, nbrs=None, pairs=None, wall_lists=None, history=None) for s in starts]
    sts = [bare[(b // 2) % len(bare)] for b in range(len(pts))]
    plist = [with_values(scene.spec, scene.params, p, scene.time_unit_s, t=float(st.t)) for p, st in zip(pts, sts)]
    params_b = stack_trees(plist)
    st_b = prepare_batch(scene.spec, params_b, stack_trees(sts))
    n = scene.chunks(warm + window) * scene.chunk
    _, recs, _ = run_batch(scene.spec, params_b, st_b, n, scene.every, scene.chunk, prepared=True)
    rec = {k: np.concatenate([r[k] for r in recs]) for k in OBSERVABLES}
    r = np.array([window_sample(scene, {k: v[:, b] for k, v in rec.items()}, {"frequency_hz": p["frequency_hz"]},
                                window, b, warm)["rhat"] for b, p in enumerate(pts)])
    rp, rm = r[0::2], r[1::2]
    g = eps * (rp - rm) / (2 * sigma)
    return {"slope": float(g.mean()), "se": float(g.std(ddof=1) / math.sqrt(pairs)) if pairs > 1 else math.nan,
            "per_pair": g.tolist(), "rhat_plus": rp.tolist(), "rhat_minus": rm.tolist(), "eps": eps.tolist(),
            "simulated_time": len(pts) * n * scene.dt}


def surrogate(x, y, T, at, steps=500, lr=0.05):
    """A Gaussian process through samples y_i at x_i (noise variance s^2 / T_i), with the
    kernel amp^2 RBF(ell) + s_lin^2 x x' + s_0^2 (a smooth curve about an uncertain
    line), hyperparameters by optax Adam on the negative log marginal likelihood
    (Rasmussen & Williams 2006, eq. 5.8).  Returns {"slope", "se", "value", "value_se",
    "root", "hyper"} at ``at``: the posterior mean's derivative (``jax.grad``) and its
    posterior standard error (eq. 9.2's derivative process), and the root of the
    posterior mean nearest ``at`` (Newton with ``jax.grad``)."""
    import optax

    x = jnp.asarray(x, jnp.float64)
    y = jnp.asarray(y, jnp.float64)
    T = jnp.asarray(T, jnp.float64)
    xs, ys = float(jnp.std(x)) or 1.0, float(jnp.std(y)) or 1.0
    xm, ym = float(jnp.mean(x)), float(jnp.mean(y))
    u, v = (x - xm) / xs, (y - ym) / ys
    Tn = T / jnp.mean(T)

    def hyp(h):
        return (jnp.exp(2 * h["log_amp"]), jnp.exp(h["log_ell"]), jnp.exp(2 * h["log_lin"]),
                jnp.exp(2 * h["log_c"]), jnp.exp(2 * h["log_noise"]))

    def kern(h, a, b):
        amp, ell, lin, c, _ = hyp(h)
        return amp * jnp.exp(-0.5 * (a[:, None] - b[None, :]) ** 2 / ell**2) + lin * a[:, None] * b[None, :] + c

    def chol(h):
        K = kern(h, u, u) + jnp.diag(hyp(h)[4] / Tn)
        return jnp.linalg.cholesky(K + 1e-9 * jnp.eye(len(u)))

    def nll(h):
        L = chol(h)
        a = jax.scipy.linalg.cho_solve((L, True), v)
        return 0.5 * v @ a + jnp.sum(jnp.log(jnp.diag(L)))

    h = {"log_amp": jnp.array(-1.0), "log_ell": jnp.array(0.0), "log_lin": jnp.array(0.0), "log_c": jnp.array(0.0),
         "log_noise": jnp.array(-1.0)}
    opt = optax.adam(lr)
    ost = opt.init(h)

    @jax.jit
    def step(h, ost):
        upd, ost = opt.update(jax.grad(nll)(h), ost)
        return optax.apply_updates(h, upd), ost

    for _ in range(steps):
        h, ost = step(h, ost)
    L = chol(h)
    alpha = jax.scipy.linalg.cho_solve((L, True), v)
    amp, ell, lin, c, _ = hyp(h)

    def kz(uz):
        return kern(h, jnp.atleast_1d(uz), u)[0]

    def mean(z):  # posterior mean in data units at frequency z
        return ym + ys * kz((z - xm) / xs) @ alpha

    uz = (jnp.asarray(float(at)) - xm) / xs
    k0 = kz(uz)
    dk = jax.jacfwd(kz)(uz)  # d k(z, u_i) / d uz
    var = amp + lin * uz**2 + c - k0 @ jax.scipy.linalg.cho_solve((L, True), k0)
    dvar = amp / ell**2 + lin - dk @ jax.scipy.linalg.cho_solve((L, True), dk)
    z = jnp.asarray(float(at))
    for _ in range(30):
        z = z - mean(z) / jax.grad(mean)(z)
    return {"slope": float(jax.grad(mean)(jnp.asarray(float(at)))), "se": float(ys / xs * jnp.sqrt(jnp.maximum(dvar, 0.0))),
            "value": float(mean(jnp.asarray(float(at)))), "value_se": float(ys * jnp.sqrt(jnp.maximum(var, 0.0))),
            "root": float(z), "hyper": {k: float(val) for k, val in h.items()}}

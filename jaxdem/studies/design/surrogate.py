"""A Gaussian-process surrogate of a noisy objective over a box of design variables, and
the expected improvement that picks the next design.

The variables are mapped to the unit cube; the kernel is ``amp^2 exp(-|u - u'|^2_ell / 2)
+ c^2`` with one length scale per variable (automatic relevance determination: a long
ell marks a variable that does not matter), and each observation carries its own noise
variance ``se_i^2`` (the error the objective reports: for a flow contrast, its standard
error from the seeds) plus a fitted nugget.  The hyperparameters maximise the log
marginal likelihood (Rasmussen & Williams 2006, eq. 5.8) by optax Adam, as the critical
search's surrogate does (:func:`jaxdem.studies.critical.estimators.surrogate`); the
posterior is their eqs. 2.25-2.26.  Expected improvement over the best posterior mean
among the evaluated designs, for maximisation (Jones, Schonlau & Welch 1998, eq. 15):
``EI = (mu - f*) Phi(z) + sigma phi(z)``, ``z = (mu - f*) / sigma``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np


@dataclass(frozen=True)
class GP:
    """A fitted surrogate: unit-cube inputs ``u`` (n, d), standardised targets, the
    Cholesky factor and the hyperparameters (``ell``: per-variable length scales)."""

    u: np.ndarray
    y_mean: float
    y_scale: float
    L: np.ndarray
    alpha: np.ndarray
    amp2: float
    c2: float
    ell: np.ndarray
    nugget: float

    def predict(self, u):
        """(mean, standard deviation) of the objective's latent value at unit-cube points
        ``u`` (m, d), in the objective's units."""
        u = np.atleast_2d(np.asarray(u, dtype=np.float64))
        ks = _kernel(u, self.u, self.amp2, self.c2, self.ell)
        mu = ks @ self.alpha
        w = np.linalg.solve(self.L, ks.T)
        var = np.maximum(self.amp2 + self.c2 - np.sum(w * w, axis=0), 1e-300)
        return self.y_mean + self.y_scale * mu, self.y_scale * np.sqrt(var)


def _kernel(a, b, amp2, c2, ell):
    """amp^2 exp(-|a - b|^2_ell / 2) + c^2 between the rows of a and b (numpy)."""
    d = (a[:, None, :] - b[None, :, :]) / ell
    return amp2 * np.exp(-0.5 * np.sum(d * d, axis=-1)) + c2


#: Adam steps of the hyperparameter fit
FIT_STEPS = 300


def _bucket(n):
    """The padded size the hyperparameter fit compiles for (a power of two, >= 8): the
    fit is traced once per bucket, not once per number of observations."""
    return max(8, 1 << (n - 1).bit_length())


#: how often the hyperparameter fit was traced (once per bucket and dimension)
TRACE_COUNT = {"fit": 0}


@jax.jit
def _fit_hyper(U, v, s2, h0, lr):
    """Adam on the negative log marginal likelihood (padded rows: noise 1e8, no pull)."""
    import optax

    TRACE_COUNT["fit"] += 1

    def parts(h):
        return jnp.exp(2 * h["log_amp"]), jnp.exp(2 * h["log_c"]), jnp.exp(h["log_ell"]), jnp.exp(2 * h["log_nug"])

    def nll(h):
        amp2, c2, ell, nug = parts(h)
        D = (U[:, None, :] - U[None, :, :]) / ell
        K = amp2 * jnp.exp(-0.5 * jnp.sum(D * D, axis=-1)) + c2 + jnp.diag(s2 + nug)
        L = jnp.linalg.cholesky(K + 1e-9 * jnp.eye(len(v)))
        a = jax.scipy.linalg.cho_solve((L, True), v)
        prior = 0.5 * jnp.sum((h["log_ell"] - jnp.log(0.3)) ** 2)  # a weak log-normal prior keeps ell finite
        return 0.5 * v @ a + jnp.sum(jnp.log(jnp.diag(L))) + 0.1 * prior

    opt = optax.adam(lr)

    def body(carry, _):
        h, ost = carry
        upd, ost = opt.update(jax.grad(nll)(h), ost)
        return (optax.apply_updates(h, upd), ost), None

    return jax.lax.scan(body, (h0, opt.init(h0)), None, length=FIT_STEPS)[0][0]


def fit(u, y, se, lr=0.05) -> GP:
    """The surrogate through observations ``y`` (n,) with standard errors ``se`` (n,) at
    unit-cube points ``u`` (n, d)."""
    u = np.asarray(u, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    se = np.asarray(se, dtype=np.float64)
    if u.ndim != 2 or len(u) != len(y) or len(y) != len(se) or len(y) < 2:
        raise ValueError(f"fit needs n >= 2 points: u (n, d), y (n,), se (n,); got {u.shape}, {y.shape}, {se.shape}")
    n, d = u.shape
    ym, ys = float(np.mean(y)), float(np.std(y)) or 1.0
    m = _bucket(n)
    U = np.full((m, d), 0.5)
    U[:n] = u
    v = np.zeros(m)
    v[:n] = (y - ym) / ys
    s2 = np.full(m, 1e8)
    s2[:n] = (se / ys) ** 2
    h0 = {"log_amp": jnp.array(0.0), "log_c": jnp.array(-1.0), "log_ell": jnp.full(d, math.log(0.3)),
          "log_nug": jnp.array(-4.0)}
    h = _fit_hyper(jnp.asarray(U), jnp.asarray(v), jnp.asarray(s2), h0, lr)
    amp2, c2, nug = (float(np.exp(2 * float(h[k]))) for k in ("log_amp", "log_c", "log_nug"))
    ell = np.exp(np.asarray(h["log_ell"], dtype=np.float64))
    K = _kernel(u, u, amp2, c2, ell) + np.diag(s2[:n] + nug) + 1e-9 * np.eye(n)
    L = np.linalg.cholesky(K)
    alpha = np.linalg.solve(L.T, np.linalg.solve(L, v[:n]))
    return GP(u=u, y_mean=ym, y_scale=ys, L=L, alpha=alpha, amp2=amp2, c2=c2, ell=ell, nugget=nug)


def _norm_cdf(z):
    return 0.5 * (1.0 + np.vectorize(math.erf)(z / math.sqrt(2.0)))


def expected_improvement(gp: GP, u, best):
    """EI (for maximisation) at unit-cube points ``u`` over the value ``best``."""
    return _ei(gp, u, best)


def _ei(gp: GP, u, best):
    mu, sd = gp.predict(u)
    z = (mu - best) / sd
    return (mu - best) * _norm_cdf(z) + sd * np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)


def next_design(gp: GP, rng, n_candidates=2000, n_polish=20, avoid=None, radius=0.1, feasible=None):
    """The unit-cube point of largest EI over the best posterior mean at the evaluated
    designs: ``n_candidates`` uniform points and Gaussian steps about the evaluated ones,
    then ``n_polish`` rounds of shrinking local steps about the best candidate.
    ``avoid`` (m, d): points (failed designs) about which the EI is damped by
    ``1 - exp(-|u - a|^2 / (2 radius^2))``; ``feasible(u)``: the probability that a design
    runs, which weights the EI."""
    d = gp.u.shape[1]
    best = float(np.max(gp.predict(gp.u)[0]))
    avoid = np.zeros((0, d)) if avoid is None else np.asarray(avoid, dtype=np.float64).reshape(-1, d)

    def score(u):  # the EI, weighted by the chance that the design runs and damped about the failed ones
        e = _ei(gp, u, best)
        if feasible is not None:
            e = e * feasible(u)
        if len(avoid):
            r2 = np.sum((np.asarray(u)[:, None, :] - avoid[None]) ** 2, axis=-1)
            e = e * np.prod(1.0 - np.exp(-0.5 * r2 / radius**2), axis=1)
        return e

    cand = np.concatenate([rng.uniform(size=(n_candidates, d)),
                           np.clip(gp.u[rng.integers(len(gp.u), size=n_candidates // 2)]
                                   + 0.05 * rng.normal(size=(n_candidates // 2, d)), 0.0, 1.0)])
    ei = score(cand)
    x, e = cand[int(np.argmax(ei))], float(np.max(ei))
    step = 0.05
    for _ in range(n_polish):
        trial = np.clip(x + step * rng.normal(size=(64, d)), 0.0, 1.0)
        et = score(trial)
        if et.max() > e:
            x, e = trial[int(np.argmax(et))], float(et.max())
        else:
            step *= 0.6
    return x, e

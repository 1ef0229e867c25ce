"""The rigid-body rotation step (NO_SQUISH) and the clump <-> sphere maps, against known answers:
the torque-free asymmetric top (energy, angular momentum, the intermediate-axis flip period
in closed form), a constant torque, and momentum balance of the body wrench."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdem.engine import rigid


def _agm(a, b):
    while abs(a - b) > 1e-16 * a:
        a, b = 0.5 * (a + b), math.sqrt(a * b)
    return a


def ellip_k(k2):
    """The complete elliptic integral of the first kind K(k), k2 = k^2 (the AGM)."""
    return math.pi / (2.0 * _agm(1.0, math.sqrt(1.0 - k2)))


def flip_half_period(I, L):
    """Half the period of omega_2 for the torque-free top I1 < I2 < I3 (Landau & Lifshitz,
    Mechanics, sec. 37): omega_2 is an sn of argument lambda t, so its sign flips every 2 K / lambda."""
    I1, I2, I3 = I
    L2 = float(np.sum(L**2))
    E2 = float(np.sum(L**2 / I))  # 2E
    if L2 > E2 * I2:
        lam = math.sqrt((I3 - I2) * (L2 - E2 * I1) / (I1 * I2 * I3))
        k2 = (I2 - I1) * (E2 * I3 - L2) / ((I3 - I2) * (L2 - E2 * I1))
    else:
        lam = math.sqrt((I2 - I1) * (E2 * I3 - L2) / (I1 * I2 * I3))
        k2 = (I3 - I2) * (L2 - E2 * I1) / ((I2 - I1) * (E2 * I3 - L2))
    return 2.0 * ellip_k(k2) / lam


def _free_run(q, L, I, dt, n):
    def body(c, _):
        q, L = rigid.free_rotation(c[0], c[1], I, dt)
        return (q, L), (L, rigid.rotate(q, L), jnp.sum(q * q))

    (q, L), (Ls, Lspace, qn) = jax.lax.scan(body, (q, L), None, length=n)
    return q, L, Ls, Lspace, qn


@pytest.mark.parametrize("omega0", [(0.05, 1.0, -0.1), (0.1, 1.0, 0.05)], ids=["L2-above-2E-I2", "L2-below-2E-I2"])
def test_torque_free_top_conserves_and_flips_at_the_closed_form_period(omega0):
    """Spin about the intermediate axis, slightly off it (I = 1, 2, 3; both sides of the
    separatrix, which swap the roles of axes 1 and 3 in the closed form)."""
    I = jnp.array([1.0, 2.0, 3.0])
    L0 = I * jnp.array(omega0)
    q0 = jnp.array([1.0, 0.0, 0.0, 0.0])
    run = jax.jit(_free_run, static_argnums=4)
    # 1e5 steps of a turn of 2e-4 rad each: energy within 1e-8, L_space and |q| to round-off
    _, _, Ls, Lspace, qn = run(q0, L0, I, 2e-4, 100_000)
    E0 = float(rigid.rotational_energy(L0, I))
    assert np.max(np.abs(np.asarray(rigid.rotational_energy(Ls, I)) - E0)) / E0 < 1e-8
    assert np.max(np.abs(np.asarray(Lspace) - np.asarray(L0))) < 1e-12 * float(jnp.linalg.norm(L0))
    assert np.max(np.abs(np.asarray(qn) - 1.0)) < 1e-14
    # 1e5 steps of 1e-3: the flips of omega_2 (zero crossings, interpolated between steps)
    dt, n = 1e-3, 100_000
    _, _, Ls, _, _ = run(q0, L0, I, dt, n)
    w2 = np.asarray(Ls[:, 1])
    t = dt * (np.arange(n) + 1)
    idx = np.nonzero(np.sign(w2[1:]) != np.sign(w2[:-1]))[0]
    tz = t[idx] - w2[idx] * dt / (w2[idx + 1] - w2[idx])
    assert len(tz) >= 5, "the run must see several flips"
    ref = flip_half_period(np.array(I), np.array(L0))
    assert np.max(np.abs(np.diff(tz) - ref)) / ref < 1e-6


def test_energy_error_is_second_order_in_dt():
    I = jnp.array([1.0, 2.0, 3.0])
    L0 = I * jnp.array([0.3, 1.0, 0.2])
    q0 = jnp.array([1.0, 0.0, 0.0, 0.0])
    err = []
    for dt in (4e-2, 2e-2, 1e-2):
        n = int(round(5.0 / dt))
        _, _, Ls, _, _ = _free_run(q0, L0, I, dt, n)
        E0 = float(rigid.rotational_energy(L0, I))
        err.append(float(np.max(np.abs(np.asarray(rigid.rotational_energy(Ls, I)) - E0))) / E0)
    order = np.log2(np.array(err[:-1]) / np.array(err[1:]))
    assert np.all(np.abs(order - 2.0) < 0.15), (err, order)


def test_a_constant_torque_grows_the_space_angular_momentum_linearly():
    """The kicks are exact: L_space(t) = L_space(0) + tau t, whatever the body does."""
    I = jnp.array([0.7, 1.1, 1.9])
    q = jnp.array([0.9, 0.1, -0.3, 0.2])
    q = q / jnp.linalg.norm(q)
    L = jnp.array([0.2, -0.5, 0.4])
    tau = jnp.array([0.3, 0.1, -0.2])
    Ls0 = rigid.rotate(q, L)
    dt, n = 1e-3, 2000

    def body(c, _):
        return rigid.rotation_step(c[0], c[1], I, lambda q: tau, dt), None

    (q, L), _ = jax.lax.scan(body, (q, L), None, length=n)
    np.testing.assert_allclose(np.asarray(rigid.rotate(q, L)), np.asarray(Ls0 + tau * dt * n), rtol=0, atol=1e-12)


def test_an_isotropic_body_turns_about_omega_to_second_order():
    """I1 = I2 = I3: omega is fixed in space and q turns about it at |omega|.  The split
    rotations about the body axes do not commute, so q is off by O(dt^2); L_space is exact."""
    I = jnp.full(3, 0.4)
    w = jnp.array([0.3, -1.2, 0.5])
    q0 = jnp.array([1.0, 0.0, 0.0, 0.0])
    T = 5.0
    axis = np.asarray(w) / float(jnp.linalg.norm(w))
    ang = float(jnp.linalg.norm(w)) * T
    ref = np.concatenate([[math.cos(ang / 2)], math.sin(ang / 2) * axis])
    err = []
    for dt in (2e-2, 1e-2, 5e-3):
        q, L, *_ = _free_run(q0, I * w, I, dt, int(round(T / dt)))
        err.append(float(np.max(np.abs(np.asarray(q) - ref))))
        np.testing.assert_allclose(np.asarray(rigid.rotate(q, L)), np.asarray(I * w), atol=1e-13)
    order = np.log2(np.array(err[:-1]) / np.array(err[1:]))
    assert np.all(np.abs(order - 2.0) < 0.1), (err, order)
    assert err[-1] < 1e-5


def test_rotation_matrix_and_quaternion_algebra():
    key = jax.random.PRNGKey(0)
    q = jax.random.normal(key, (16, 4))
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    v = jax.random.normal(jax.random.PRNGKey(1), (16, 3))
    R = rigid.rotation_matrix(q)
    np.testing.assert_allclose(np.asarray(jnp.einsum("bij,bkj->bik", R, R)), np.broadcast_to(np.eye(3), (16, 3, 3)),
                               atol=1e-14)
    np.testing.assert_allclose(np.asarray(jnp.linalg.det(R)), 1.0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(rigid.rotate(q, v)), np.asarray(jnp.einsum("bij,bj->bi", R, v)), atol=1e-14)
    np.testing.assert_allclose(np.asarray(rigid.unrotate(q, rigid.rotate(q, v))), np.asarray(v), atol=1e-14)
    # R(a b) = R(a) R(b)
    a, b = q[:8], q[8:]
    np.testing.assert_allclose(np.asarray(rigid.rotation_matrix(rigid.qmul(a, b))),
                               np.asarray(jnp.einsum("bij,bjk->bik", R[:8], R[8:])), atol=1e-14)


def test_body_wrench_balances_momentum():
    """Two dumbbells pressed together by an equal and opposite pair of forces at a contact
    point: the total force is zero and so is the total torque about any point; each body's
    torque is r x f from its centre of mass."""
    pos = jnp.array([[0.0, 0.0, 0.0], [1.5, 0.4, 0.0]])
    q = jnp.array([[1.0, 0.0, 0.0, 0.0], [0.8, 0.0, 0.6, 0.0]])
    offsets = jnp.array([[-0.3, 0, 0], [0.3, 0, 0], [-0.3, 0, 0], [0.3, 0, 0]])
    body = jnp.array([0, 0, 1, 1])
    ps = rigid.component_positions(pos, q, offsets, body)
    np.testing.assert_allclose(np.asarray(ps[1]), [0.3, 0, 0], atol=1e-15)
    f = jnp.zeros((4, 3)).at[1].set(jnp.array([1.0, 0.2, -0.1])).at[2].set(-jnp.array([1.0, 0.2, -0.1]))
    F, T = rigid.body_wrench(f, jnp.zeros((4, 3)), ps, pos, body, 2)
    np.testing.assert_allclose(np.asarray(F.sum(0)), 0.0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(T[0]), np.cross([0.3, 0, 0], [1.0, 0.2, -0.1]), atol=1e-15)
    # the total angular momentum change about the origin: sum (x_b x F_b + T_b), with the two
    # forces applied at their spheres' centres, is (x_1s - x_2s) x f
    tot = jnp.cross(pos, F).sum(0) + T.sum(0)
    np.testing.assert_allclose(np.asarray(tot), np.cross(np.asarray(ps[1] - ps[2]), [1.0, 0.2, -0.1]), atol=1e-14)
    v, w = rigid.component_velocities(jnp.array([[1.0, 0, 0], [0, 0, 0]]), jnp.array([[0, 0, 2.0], [0, 0, 0]]), q,
                                      offsets, body)
    np.testing.assert_allclose(np.asarray(v[1]), [1.0, 0.6, 0.0], atol=1e-15)  # v + omega x r


def test_vmap_equals_a_loop_and_jvp_equals_finite_differences():
    I = jnp.array([1.0, 1.5, 2.5])
    q0 = jnp.array([[1.0, 0, 0, 0], [0.6, 0.8, 0, 0], [0.5, 0.5, 0.5, 0.5]])
    L0 = jnp.array([[0.1, 1.0, 0.2], [0.5, -0.2, 0.1], [0.0, 0.3, 0.9]])

    def run(q, L):
        return _free_run(q, L, I, 1e-2, 200)[:2]

    qb, Lb = jax.vmap(run)(q0, L0)
    for i in range(3):
        qi, Li = run(q0[i], L0[i])
        np.testing.assert_allclose(np.asarray(qb[i]), np.asarray(qi), atol=1e-14)
        np.testing.assert_allclose(np.asarray(Lb[i]), np.asarray(Li), atol=1e-14)
    dL = jnp.array([0.3, -0.1, 0.2])
    _, (tq, tL) = jax.jvp(run, (q0[0], L0[0]), (jnp.zeros(4), dL))
    h = 1e-6
    qp, Lp = run(q0[0], L0[0] + h * dL)
    qm, Lm = run(q0[0], L0[0] - h * dL)
    np.testing.assert_allclose(np.asarray(tq), np.asarray((qp - qm) / (2 * h)), atol=1e-7)
    np.testing.assert_allclose(np.asarray(tL), np.asarray((Lp - Lm) / (2 * h)), atol=1e-7)


def test_float32_smoke():
    I = jnp.array([1.0, 2.0, 3.0], jnp.float32)
    L = I * jnp.array([0.02, 1.0, 0.03], jnp.float32)
    q = jnp.array([1.0, 0.0, 0.0, 0.0], jnp.float32)
    q1, L1, Ls, _, qn = _free_run(q, L, I, 1e-3, 5000)
    assert q1.dtype == jnp.float32 and L1.dtype == jnp.float32
    eps = float(jnp.finfo(jnp.float32).eps)
    assert float(jnp.max(jnp.abs(qn - 1.0))) < 10 * eps
    E0 = float(rigid.rotational_energy(L, I))
    assert float(jnp.max(jnp.abs(rigid.rotational_energy(Ls, I) - E0))) / E0 < 1e-4


def test_the_polynomial_cos_sin_is_the_library_s_to_a_few_ulp():
    """rigid.cos_sin (the rotation's half angles without XLA:CPU's slow float64 trig):
    within 3 ulp of jnp.cos / jnp.sin, relative, for |x| <= 2 and down to 1e-12, and 1 ulp
    for |x| <= 1/2 (a sub-step's half angle in any resolved run)."""
    from jaxdem.engine.rigid import cos_sin

    x = jnp.concatenate([jnp.linspace(-2.0, 2.0, 40001), jnp.logspace(-12, 0, 400)])
    c, s = cos_sin(x)
    ulp = np.finfo(np.float64).eps
    assert float(jnp.max(jnp.abs(c - jnp.cos(x)))) <= 3 * ulp
    nz = jnp.abs(x) > 0
    rel = jnp.where(nz, jnp.abs(s / jnp.where(nz, jnp.sin(x), 1.0) - 1.0), 0.0)
    assert float(jnp.max(rel)) <= 3 * ulp
    small = jnp.abs(x) <= 0.5
    assert float(jnp.max(jnp.where(small, rel, 0.0))) <= ulp
    assert float(jnp.max(jnp.where(small, jnp.abs(c - jnp.cos(x)), 0.0))) <= ulp


def test_the_short_series_is_the_library_s_to_an_ulp_for_small_half_angles():
    """rigid.small_cos_sin: within 1 ulp of jnp.cos / jnp.sin for |x| <= SMALL_HALF_ANGLE."""
    from jaxdem.engine.rigid import SMALL_HALF_ANGLE, small_cos_sin

    x = jnp.concatenate([jnp.linspace(-SMALL_HALF_ANGLE, SMALL_HALF_ANGLE, 40001), jnp.logspace(-12, -1.4, 400)])
    c, s = small_cos_sin(x)
    ulp = np.finfo(np.float64).eps
    assert float(jnp.max(jnp.abs(c - jnp.cos(x)))) <= ulp
    nz = jnp.abs(x) > 0
    rel = jnp.where(nz, jnp.abs(s / jnp.where(nz, jnp.sin(x), 1.0) - 1.0), 0.0)
    assert float(jnp.max(rel)) <= ulp
    # just past the bound the series is no longer good to an ulp: the bound is where it is for a reason
    c2, s2 = small_cos_sin(jnp.array(0.2))
    assert abs(float(s2) / math.sin(0.2) - 1.0) > 10 * ulp


@pytest.mark.parametrize("dt, short", [(1e-3, True), (0.5, False)])
def test_free_rotation_takes_the_short_series_only_where_every_half_angle_is_small(dt, short):
    """Bodies spinning at |omega| ~ 3: a step of 1e-3 turns each sub-step by < 0.04 rad
    (the short series), one of 0.5 by more (the full polynomial, where the short series
    is off by far more than round-off); the step gives the chosen branch's result."""
    rng = np.random.default_rng(0)
    I = jnp.asarray(rng.uniform(0.5, 2.0, (16, 3)))
    L = I * jnp.asarray(rng.normal(size=(16, 3)) * 2.0)
    q = jnp.asarray(rng.normal(size=(16, 4)))
    q = q / jnp.linalg.norm(q, axis=1, keepdims=True)
    assert bool(rigid.small_angles(L, I, dt)) is short
    got = jax.jit(rigid.free_rotation)(q, L, I, dt)
    want = rigid._free_rotation(q, L, I, dt, rigid.small_cos_sin if short else rigid.cos_sin)
    other = rigid._free_rotation(q, L, I, dt, rigid.cos_sin if short else rigid.small_cos_sin)
    for g, w, o in zip(got, want, other):
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=0, atol=1e-14 * float(jnp.max(jnp.abs(w))))
        gap = float(jnp.max(jnp.abs(w - o)))
        assert gap < 1e-14 if short else gap > 1e-8

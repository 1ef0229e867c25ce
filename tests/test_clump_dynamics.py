"""Rigid clumps in the engine (spec.n_bodies > 0), against known answers: a one-sphere clump
is the sphere, a dumbbell dropped flat rebounds as one grain of half its mass, a tilted one
as the rigid-body impulse analysis says, a clump rolls and slides down an incline as the
rigid body does, and a clump gas keeps its momentum.  Each on both paths (the ``kernel``
fixture, tests/conftest.py): the XLA step, and the fused kernels (the pair pass and the
bodies' rotation, placement and wrench)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdem as jd
from jaxdem.engine import clump_step, rigid, run
from jaxdem.engine import step as stp
from jaxdem.engine import walls as wl
from jaxdem.engine.contact.geometry import hertz_prefactor
from jaxdem.engine.state import inertia, replace
from jaxdem.scene.clumps import Template, line_template
from jaxdem.verify import analytic as an

DUMBBELL = Template.from_spheres([[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0]], [0.5, 0.5])  # two touching unit spheres
RHO = 6.0 / math.pi


def _run(spec, p, st, n):
    st, _ = run.simulate(spec, p, st, n, record_every=n, check_dt_first=False)
    return st


def _scan(spec, p, st, n, obs):
    """n steps from a prepared state, recording obs(st) each step (one jitted scan)."""
    def body(s, _):
        s = stp.step(spec, p, s)
        return s, obs(s)

    return jax.jit(lambda s: jax.lax.scan(body, s, None, length=n))(stp.prepare(spec, p, st))


def test_a_one_sphere_clump_is_the_sphere(kernel):
    """Four spheres with friction on a tilted floor, colliding with it and each other: as
    free spheres and as four one-sphere clumps the runs agree to 1e-12."""
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    pos = np.array([[0.0, 0.0, 0.6], [1.05, 0.1, 0.55], [2.2, -0.1, 0.9], [0.4, 1.0, 1.4]])
    vel = np.array([[0.5, 0.0, -0.3], [-0.4, 0.1, 0.0], [-0.2, 0.0, -0.5], [0.0, -0.3, -0.2]])
    om = np.array([[0.0, 1.0, 0.0], [2.0, 0.0, -1.0], [0.0, 0.0, 0.5], [1.0, 1.0, 0.0]])
    kw = dict(normal="hertz", damping="dashpot", tangential="viscous", walls=(ws,), kernel=kernel)
    sphere = jd.SceneSpec(n=4, **kw)
    clump = jd.SceneSpec(n=4, n_bodies=4, **kw)
    p = jd.make_params(sphere, dt=2e-4, gravity=jd.gravity_incline(np.deg2rad(15.0)), hertz_k=1e5, gamma_n=20.0,
                       mu=0.4, gamma_t=5.0, walls=(wp,))
    one = Template.from_spheres([[0.0, 0.0, 0.0]], [0.5])
    st_c = clump_step.make_clump_state(clump, [one], [0, 0, 0, 0], pos, vel=vel, omega=om, density=RHO)
    st_s = jd.make_state(sphere, pos, vel=vel, omega=om, mass=np.asarray(st_c.mass))
    st_s = replace(st_s, radius=st_c.radius)
    np.testing.assert_allclose(np.asarray(st_c.bodies.moments[:, 0]), np.asarray(inertia(st_s)),
                               rtol=1e-14)
    a = _run(sphere, p, st_s, 3000)
    b = _run(clump, p, st_c, 3000)
    assert float(jnp.max(jnp.abs(a.vel))) > 0.1 and int(a.guard.code) == 0
    for f in ("pos", "vel", "omega"):
        np.testing.assert_allclose(np.asarray(getattr(b, f)), np.asarray(getattr(a, f)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(b.bodies.pos), np.asarray(a.pos), rtol=0, atol=1e-12)


def _drop(q, v0, hertz_k, gamma_n=0.0, n=4000, dt=None, kernel="xla"):
    """A dumbbell falling at v0 onto the plane z = 0, no gravity; returns (state, K_wall, dt)."""
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    spec = jd.SceneSpec(n=2, n_bodies=1, normal="hertz", damping="dashpot", tangential="none", walls=(ws,),
                        kernel=kernel)
    p = jd.make_params(spec, dt=1.0, gravity=(0.0, 0.0, 0.0), hertz_k=hertz_k, gamma_n=gamma_n, walls=(wp,))
    K = float(hertz_prefactor(p, 0, 0, 0.5))
    M = RHO * DUMBBELL.volume
    if dt is None:
        dt = float(an.hertz_contact_duration(M / 2, K, v0)) / 400
    p = p.replace(dt=jnp.asarray(dt))
    lowest = min(float(rigid.rotate(jnp.asarray(q), jnp.asarray(o))[2]) for o in DUMBBELL.offsets)
    pos = [[0.0, 0.0, 0.5 - lowest + 3 * v0 * dt]]
    st = clump_step.make_clump_state(spec, [DUMBBELL], [0], pos, q=[q], vel=[[0.0, 0.0, -v0]], density=RHO)
    return spec, p, st, K, M, dt


@pytest.mark.parametrize("gamma_n", [0.0, 20.0])
def test_a_dumbbell_dropped_flat_rebounds_as_one_grain_of_half_its_mass(gamma_n, kernel):
    """Both spheres touch at once: M xi'' = -2 (K xi^1.5 + gamma_n M xi'), each contact's
    effective mass being the body's, M.  That is the one-contact equation of a grain of
    mass M/2 with gamma_n doubled.  e, the contact time and the peak overlap against its
    integral; no rotation, by symmetry."""
    v0 = 0.5
    spec, p, st, K, M, dt = _drop([1.0, 0.0, 0.0, 0.0], v0, 1e5, gamma_n, kernel=kernel)
    obs = lambda s: (jnp.any(s.wall_force != 0), jnp.min(s.pos[:, 2]))  # noqa: E731  (the force, clamped, ends first)
    n = int(round(3.0 * float(an.hertz_contact_duration(M / 2, K, v0)) / dt))
    st, (touching, zmin) = _scan(spec, p, st, n, obs)
    ref = an.restitution_hertz_dashpot(v0, M / 2, K, 2 * gamma_n, clamp=True)
    e = float(st.bodies.vel[0, 2]) / v0
    assert e == pytest.approx(ref.e, rel=2e-4)
    assert float(np.sum(np.asarray(touching))) * dt == pytest.approx(ref.t_contact, rel=5e-3)  # to a step in 400
    assert 0.5 - float(np.min(np.asarray(zmin))) == pytest.approx(ref.xi_max, rel=1e-4)
    np.testing.assert_allclose(np.asarray(st.bodies.L), 0.0, atol=1e-12)


def _impulse(q, v0, e=1.0):
    """Rigid-body impact of the tilted dumbbell's lower sphere on z = 0, frictionless:
    J = (1 + e) v_c / (1/M + (r x n) . I^-1 (r x n)), v' = v + J n / M, omega' = I^-1 (r x J n)."""
    q = jnp.asarray(q)
    offs = [np.asarray(rigid.rotate(q, jnp.asarray(o))) for o in DUMBBELL.offsets]
    r = min(offs, key=lambda o: o[2]) - np.array([0.0, 0.0, 0.5])  # centre of mass to the contact point
    n = np.array([0.0, 0.0, 1.0])
    M = RHO * DUMBBELL.volume
    R = np.asarray(rigid.rotation_matrix(q))
    I_inv = R @ np.diag(1.0 / (RHO * np.asarray(DUMBBELL.moments))) @ R.T
    rn = np.cross(r, n)
    J = (1.0 + e) * v0 / (1.0 / M + rn @ I_inv @ rn)
    return np.array([0.0, 0.0, -v0]) + J * n / M, I_inv @ (J * rn)


def test_a_tilted_dumbbell_leaves_as_the_impulse_analysis_says(kernel):
    """Elastic, frictionless, tilted by 30 degrees: one sphere hits.  The rigid-body impulse
    result is the limit of an instantaneous contact; the body turns by omega t_c during the
    contact, so the error falls with t_c (a stiffer contact, 1/10 the time: about 1/10 the error)."""
    th = np.deg2rad(30.0)
    q = [math.cos(th / 2), 0.0, math.sin(th / 2), 0.0]
    v0 = 0.5
    v_ref, w_ref = _impulse(q, v0)
    errs = []
    for k in (1e5, 1e5 * 10**2.5):  # t_c ~ k^(-2/5): a factor 10
        spec, p, st, K, M, dt = _drop(q, v0, k, kernel=kernel)
        n = int(round(4.0 * float(an.hertz_contact_duration(M / 2, K, v0)) / dt))
        st = _run(spec, p, st, n)
        assert float(jnp.min(st.pos[:, 2])) > 0.5  # the contact is over, and the other sphere has not hit
        v, w = np.asarray(st.bodies.vel[0]), np.asarray(rigid.angular_velocity(st.bodies.q, st.bodies.L,
                                                                                 st.bodies.moments)[0])
        scale = np.linalg.norm(v_ref) + np.linalg.norm(w_ref)
        errs.append((np.linalg.norm(v - v_ref) + np.linalg.norm(w - w_ref)) / scale)
        # energy: elastic, so the kinetic energy after equals before
        ke, rot, _ = clump_step.energy(spec, p, st)
        assert float(ke + rot) == pytest.approx(0.5 * M * v0**2, rel=1e-6)
    assert errs[1] < 0.02 and errs[1] < 0.2 * errs[0], errs


@pytest.mark.parametrize("tangential,mu,kw", [("none", 0.0, {}), ("viscous", 0.5, dict(gamma_t=200.0)),
                                               ("history", 0.5, dict(gamma_t=50.0, k_t=1e4))])
def test_a_line_clump_across_an_incline_slides_or_rolls_as_the_rigid_body(tangential, mu, kw, kernel):
    """An aspect-2 clump lying across the slope (its axis along y): frictionless it slides
    at g sin(theta); with friction it rolls at g sin(theta) / (1 + I_axis / (M (r - xi)^2)),
    I_axis its moment about its own axis (the union's, not a sphere's), r its spheres'
    radius and xi the static overlap (the contact point's lever, as for a sphere:
    tests/test_validation_incline.py).  The history law keeps one spring per sphere-wall
    contact."""
    rolling = tangential != "none"
    theta = np.deg2rad(10.0)
    t = line_template(2.0, n=3)
    r = t.radii[0]
    ws, wp = wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    spec = jd.SceneSpec(n=3, n_bodies=1, normal="hertz", damping="dashpot", tangential=tangential, walls=(ws,),
                        kernel=kernel)
    p = jd.make_params(spec, dt=1e-4, gravity=jd.gravity_incline(theta), hertz_k=1e7, gamma_n=20.0, mu=mu,
                       walls=(wp,), **kw)
    M = RHO * t.volume
    K = float(hertz_prefactor(p, 0, 0, r))
    xi = (M * math.cos(theta) / 3 / K) ** (2.0 / 3.0)  # each of the three spheres carries M g cos / 3
    q = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]  # the body's x axis along space y
    st = clump_step.make_clump_state(spec, [t], [0], [[0.0, 0.0, r - xi]], q=[q], density=RHO)
    n = 20000
    ts = p.dt * (np.arange(n) + 1)
    st, vx = _scan(spec, p, st, n, lambda s: s.bodies.vel[0, 0])
    vx = np.asarray(vx)
    fit = ts > 1.0
    a = -np.polyfit(ts[fit], vx[fit], 1)[0]
    I_axis = RHO * t.moments[0]
    ref = math.sin(theta) / (1.0 + I_axis / (M * (r - xi) ** 2)) if rolling else math.sin(theta)
    assert a == pytest.approx(ref, rel=1e-3)
    if tangential == "history":
        assert st.wall_history is not None and float(jnp.max(jnp.abs(st.wall_history))) > 0
    if rolling:  # it rolls about its own axis, not about any other
        w = np.asarray(rigid.angular_velocity(st.bodies.q, st.bodies.L, st.bodies.moments)[0])
        assert abs(w[1]) > 10 * max(abs(w[0]), abs(w[2]))


def _gas(n_side=2, dtype="float64", tangential="viscous", kernel="xla"):
    t = line_template(2.0, n=3)
    B = n_side**3
    spec = jd.SceneSpec(n=3 * B, n_bodies=B, normal="hertz", damping="dashpot", tangential=tangential, dtype=dtype,
                        max_overlap=None, kernel=kernel)
    p = jd.make_params(spec, dt=2e-4, gravity=(0.0, 0.0, 0.0), hertz_k=1e5, gamma_n=10.0, mu=0.5, gamma_t=5.0)
    g = np.stack(np.meshgrid(*[np.arange(n_side)] * 3, indexing="ij"), -1).reshape(-1, 3) * 1.6
    rng = np.random.default_rng(3)
    q = rng.normal(size=(B, 4))
    vel = rng.normal(scale=1.0, size=(B, 3))
    om = rng.normal(scale=1.0, size=(B, 3))
    st = clump_step.make_clump_state(spec, [t], [0] * B, g, q=q, vel=vel, omega=om, density=RHO)
    return spec, p, st


def test_a_clump_gas_keeps_its_momentum(kernel):
    """Eight aspect-2 clumps colliding with friction and damping, no walls, no gravity: the
    contact forces on two spheres are equal and opposite and the torques follow from them
    about each body's centre of mass, so the total linear and angular momentum hold to
    round-off while the collisions dissipate energy."""
    spec, p, st = _gas(kernel=kernel)
    st0 = stp.prepare(spec, p, st)
    P0, L0 = clump_step.momentum(st0)
    st2, (P, L) = _scan(spec, p, st, 5000, clump_step.momentum)
    e0, e1 = (float(sum(clump_step.energy(spec, p, s))) for s in (st0, st2))
    assert e1 < 0.99 * e0  # the clumps collided (damped contacts)
    np.testing.assert_allclose(np.asarray(P), np.broadcast_to(np.asarray(P0), P.shape), rtol=0, atol=1e-12)
    assert float(jnp.max(jnp.abs(L - L0))) < 1e-11 * float(jnp.linalg.norm(L0))


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_vmap_equals_each_run_and_float32_runs(kernel):
    spec, p, st = _gas(kernel=kernel)
    st = stp.prepare(spec, p, st)
    st_b = jax.tree.map(lambda a: jnp.stack([a, a]), st)
    p_b = jax.tree.map(lambda a: jnp.stack([a, a]), p)
    p_b = p_b.replace(dt=jnp.array([2e-4, 1e-4]))
    go = jax.jit(lambda s: jax.lax.scan(lambda q, _: (stp.batched_step(spec, p_b, q), None), s, None, length=500)[0])
    out = go(st_b)
    for k, dt in enumerate((2e-4, 1e-4)):
        pk = p.replace(dt=jnp.asarray(dt))
        one = jax.jit(lambda s: jax.lax.scan(lambda q, _: (stp.step(spec, pk, q), None), s, None, length=500)[0])(st)
        np.testing.assert_allclose(np.asarray(out.bodies.pos[k]), np.asarray(one.bodies.pos), rtol=0, atol=1e-13)
        np.testing.assert_allclose(np.asarray(out.bodies.L[k]), np.asarray(one.bodies.L), rtol=0, atol=1e-12)
    spec32, p32, st32 = _gas(dtype="float32", kernel=kernel)
    s = _run(spec32, p32, st32, 500)
    assert s.bodies.pos.dtype == jnp.float32 and s.bodies.q.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(s.bodies.pos), np.asarray(out.bodies.pos[0]), atol=1e-4)


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_jvp_through_clump_steps_matches_finite_differences(kernel):
    """d(final centre of mass)/d(initial velocity of one clump) over a short horizon with
    contacts, forward mode against central differences."""
    spec, p, st = _gas(tangential="none", kernel=kernel)
    st = stp.prepare(spec, p, st)

    def final(dv):
        b = st.bodies
        s = replace(st, bodies=replace(b, vel=b.vel.at[0].add(dv)))
        s = jax.lax.scan(lambda q, _: (stp.step(spec, p, q), None), s, None, length=300)[0]
        return s.bodies.pos

    dv = jnp.array([0.1, -0.2, 0.05])
    _, tangent = jax.jit(lambda d: jax.jvp(final, (jnp.zeros(3),), (d,)))(dv)
    h = 1e-6
    fd = (jax.jit(final)(h * dv) - jax.jit(final)(-h * dv)) / (2 * h)
    np.testing.assert_allclose(np.asarray(tangent), np.asarray(fd), atol=1e-6)

"""Clump templates: the union's mass properties against closed forms (one sphere, the lens
of two, disjoint spheres), the two quadratures against each other, and the principal frame."""

import math

import numpy as np
import pytest

from jaxdem.scene import clumps


def _sphere_inertia(m, R):
    return 0.4 * m * R * R


def test_one_sphere_is_exact():
    mp = clumps.mass_properties([[0.3, -0.2, 0.1]], [0.5], density=2.0)
    V = 4.0 / 3.0 * math.pi * 0.125
    assert mp.volume == pytest.approx(V, rel=1e-14) and mp.mass == pytest.approx(2 * V, rel=1e-14)
    np.testing.assert_allclose(mp.com, [0.3, -0.2, 0.1], atol=1e-15)
    np.testing.assert_allclose(mp.inertia, _sphere_inertia(2 * V, 0.5) * np.eye(3), rtol=1e-13, atol=1e-16)
    assert mp.accuracy == 0.0


@pytest.mark.parametrize("d", [0.2, 0.6, 0.95])
def test_two_overlapping_spheres_have_the_lens_taken_once(d):
    """V = 2 (4/3 pi R^3) - pi (4R + d)(2R - d)^2 / 12 (the lens of two equal spheres d apart)."""
    R = 0.5
    mp = clumps.mass_properties([[0, 0, 0], [d, 0, 0]], [R, R])
    lens = math.pi * (4 * R + d) * (2 * R - d) ** 2 / 12.0
    assert mp.volume == pytest.approx(2 * 4 / 3 * math.pi * R**3 - lens, rel=1e-13)
    np.testing.assert_allclose(mp.com, [d / 2, 0, 0], atol=1e-14)
    # the sum over spheres counts the lens twice: the union is lighter and its moments smaller
    m_sum = 2 * 4 / 3 * math.pi * R**3
    assert mp.mass < m_sum and mp.principal_moments[0] < 2 * _sphere_inertia(m_sum / 2, R)


def test_disjoint_spheres_are_the_sum_and_the_ray_quadrature_meets_its_stated_accuracy():
    """Three spheres that do not touch, not on a line: the union is the sum (parallel axes),
    a closed form; the ray grid (the general method) must come within its reported accuracy."""
    c = np.array([[0.0, 0.0, 0.0], [1.2, 0.1, 0.0], [0.2, 1.3, 0.4]])
    R = np.array([0.5, 0.4, 0.45])
    m = 4.0 / 3.0 * math.pi * R**3
    com = (m[:, None] * c).sum(0) / m.sum()
    I = np.zeros((3, 3))
    for mi, ci, Ri in zip(m, c, R):
        r = ci - com
        I += _sphere_inertia(mi, Ri) * np.eye(3) + mi * (r @ r * np.eye(3) - np.outer(r, r))
    mp = clumps.mass_properties(c, R, rtol=1e-4)
    assert mp.method.startswith("rays")
    assert 0 < mp.accuracy < 1e-4
    assert abs(mp.volume - m.sum()) / m.sum() < 3 * mp.accuracy
    np.testing.assert_allclose(mp.com, com, atol=3 * mp.accuracy)
    assert np.max(np.abs(mp.inertia - I)) / np.max(np.abs(I)) < 3 * mp.accuracy


def test_the_exact_and_the_ray_quadratures_agree_on_a_line_clump():
    c = np.array([[-0.4, 0, 0], [0.0, 0, 0], [0.45, 0, 0]])
    R = np.array([0.3, 0.35, 0.25])
    ex = clumps.mass_properties(c, R)
    assert ex.method.startswith("collinear")
    V, com, inertia = clumps._rays(c, R, 512)
    assert abs(V - ex.volume) / ex.volume < 1e-4
    np.testing.assert_allclose(com, ex.com, atol=1e-4)
    assert np.max(np.abs(inertia - ex.inertia)) / np.max(np.abs(ex.inertia)) < 1e-4


def test_a_tilted_line_gives_the_same_principal_moments():
    c = np.array([[-0.4, 0, 0], [0.0, 0, 0], [0.45, 0, 0]])
    R = np.array([0.3, 0.35, 0.25])
    u = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    ex = clumps.mass_properties(c, R)
    tilted = clumps.mass_properties(np.array([0.1, 0.2, 0.3]) + np.outer(c[:, 0], u), R)
    np.testing.assert_allclose(tilted.principal_moments, ex.principal_moments, rtol=1e-12)
    np.testing.assert_allclose(np.abs(tilted.principal_axes[:, 0]), np.abs(u), atol=1e-12)


@pytest.mark.parametrize("aspect", [1.5, 2.0])
def test_line_template_has_the_aspect_the_volume_and_a_principal_frame(aspect):
    t = clumps.line_template(aspect, n=3, diameter=1.0)
    off, r = np.array(t.offsets), np.array(t.radii)
    assert t.volume == pytest.approx(math.pi / 6.0, rel=1e-12)
    length = off[:, 0].max() - off[:, 0].min() + 2 * r[0]
    assert length / (2 * r[0]) == pytest.approx(aspect, rel=1e-12)
    np.testing.assert_allclose(off[:, 1:], 0.0, atol=1e-15)  # along the first principal axis
    assert abs(off[:, 0].sum()) < 1e-14  # about the centre of mass
    mp = clumps.mass_properties(off, r)
    np.testing.assert_allclose(np.diag(mp.inertia), t.moments, rtol=1e-12)
    assert t.moments[0] < t.moments[1] == pytest.approx(t.moments[2])


def test_a_one_sphere_template_is_the_sphere():
    t = clumps.line_template(1.0, diameter=0.8)
    assert t.offsets == ((0.0, 0.0, 0.0),) and t.radii == (0.4,)
    m = math.pi / 6 * 0.8**3
    np.testing.assert_allclose(t.moments, _sphere_inertia(m, 0.4), rtol=1e-13)


@pytest.mark.parametrize("bad", [dict(centres=[[0, 0, 0]], radii=[-1.0]), dict(centres=[[0, 0, 0], [1, 0, 0]], radii=[1.0])])
def test_bad_templates_are_refused(bad):
    with pytest.raises(ValueError, match="radius"):
        clumps.mass_properties(bad["centres"], bad["radii"])


@pytest.mark.parametrize("flat", [1.5, 2.0, 3.0])
def test_disc_template_is_flat_in_its_principal_plane(flat):
    t = clumps.disc_template(flat)
    off, r = np.array(t.offsets), np.array(t.radii)
    assert t.volume == pytest.approx(math.pi / 6.0, rel=1e-12)  # scaled to the unit grain's volume
    np.testing.assert_allclose(off[:, 2], 0.0, atol=1e-12)  # in the x-y plane of its principal frame
    width = 2 * (np.linalg.norm(off[:, :2], axis=1).max() + r[0])
    assert width / (2 * r[0]) == pytest.approx(flat, rel=1e-4)  # measured from the centre of mass
    assert t.moments[2] > t.moments[1] * (1 + 1e-3) and t.moments[0] == pytest.approx(t.moments[1], rel=1e-3)
    assert 0 < t.accuracy < 1e-4
    assert clumps.disc_template(1.0).radii == (0.5,)

"""The limb points' helpers: the fitted limb's normals and where a photometric offset profile is read."""

from __future__ import annotations

import numpy as np

from opnav.camera import Camera
from opnav.geometry import Ellipse
from opnav.limb.points import (
    LimbOffsetProfile,
    LimbPoints,
    correct_limb_points,
    distorted_pixels,
    ellipse_normals,
    ideal_pixels,
)


def _points(uv: np.ndarray, normal: np.ndarray) -> LimbPoints:
    n = len(uv)
    return LimbPoints(uv, uv.copy(), normal, np.ones(n), np.ones(n), "du")


def test_ellipse_normals_are_the_ellipses_own_normals():
    e = Ellipse(np.array([300.2, 210.7]), np.array([120.0, 80.0]), 0.4)
    t = np.linspace(0.0, 2.0 * np.pi, 37)
    on = e.points(t=t)
    n = ellipse_normals(e, on)
    tangent = e.points(t=t + 1e-6) - e.points(t=t - 1e-6)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.max(np.abs(np.einsum("ij,ij->i", n, tangent) / np.linalg.norm(tangent, axis=1))) < 1e-6
    assert np.all(np.einsum("ij,ij->i", n, on - e.center_px) > 0)  # outward
    # off the ellipse (a limb point 0.5 px inside or out) the level curve's normal: radial on a circle
    c = Ellipse(np.array([50.0, 60.0]), np.array([40.0, 40.0]), 0.0)
    uv = np.array([[50.0 + 39.5, 60.0], [50.0, 60.0 - 40.5], [50.0 + 28.0, 60.0 + 28.5]])
    radial = (uv - c.center_px) / np.linalg.norm(uv - c.center_px, axis=1, keepdims=True)
    assert np.allclose(ellipse_normals(c, uv), radial, atol=1e-12)


def test_a_profile_with_its_ellipse_is_read_and_applied_at_the_ellipses_normal():
    """The operator's normal may tilt (towards the brighter side where the limb dims along the arc); the profile is
    read at, and moves the point along, the fitted limb's normal."""
    c = Ellipse(np.array([0.0, 0.0]), np.array([40.0, 40.0]), 0.0)
    az = np.radians([10.0, 60.0, 75.0])
    uv = 40.0 * np.stack([np.cos(az), np.sin(az)], axis=1)
    tilted = np.stack([np.cos(az + np.radians(4.0)), np.sin(az + np.radians(4.0))], axis=1)
    pts = _points(uv, tilted)
    phi = np.radians([0.0, 90.0])
    steep = LimbOffsetProfile(phi, np.array([-0.2, -0.6]), ellipse=c)  # −0.2 − 0.4 φ/(π/2) px
    expected = -0.2 - 0.4 * az / (np.pi / 2)
    assert np.allclose(steep.offsets(pts), expected)
    assert np.allclose(steep.normals(pts), uv / 40.0)
    moved = correct_limb_points(pts, steep)
    assert np.allclose(np.linalg.norm(moved.uv_px, axis=1), 40.0 - expected)  # moved radially by −δ
    # without an ellipse (a profile tabulated on the points' own normals) the points' normals are used
    own = LimbOffsetProfile(phi, np.array([-0.2, -0.6]))
    assert np.allclose(own.offsets(pts), -0.2 - 0.4 * (az + np.radians(4.0)) / (np.pi / 2))
    assert np.allclose(own.normals(pts), tilted)


def test_distorted_pixels_invert_ideal_pixels():
    camera = Camera(fx=900.0, fy=910.0, cx=512.3, cy=498.7, width=1024, height=1024, dist=(-0.2, 0.05, 0.001, -0.0005, 0.0))
    uv = np.random.default_rng(3).uniform(20.0, 1000.0, size=(50, 2))
    ideal = ideal_pixels(camera, uv)
    assert np.max(np.abs(ideal - uv)) > 1.0  # the lens moves them
    np.testing.assert_allclose(distorted_pixels(camera, ideal), uv, atol=1e-8)
    plain = Camera(fx=900.0, fy=910.0, cx=512.3, cy=498.7, width=1024, height=1024)
    np.testing.assert_array_equal(distorted_pixels(plain, uv), uv)

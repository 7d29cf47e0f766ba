"""The animation's default camera distance (rh_ddp.viz.camera.camera_distance) against its definition: from that
distance, on the −y side and `elevation` degrees up, every corner of the scene's box projects inside the picture
less its margins (5 % of the half-width at the sides, 10 % of the half-height at the top and bottom), and the
nearest such camera touches a margin with some corner; checked by projecting the corners here."""

from __future__ import annotations

import math

import numpy as np

from rh_ddp.viz.camera import FRAME_MARGINS, camera_distance


def _projections(half_extent, aspect, fov, elevation, distance):
    """Each corner's |across| / half-width and |up| / half-height in the picture of a pinhole camera at ``distance``
    on the −y side ``elevation`` degrees up, looking at the origin (and its depth)."""
    up = math.radians(elevation)
    to_camera = np.array([0.0, -math.cos(up), math.sin(up)])
    right, upward = np.array([1.0, 0.0, 0.0]), np.array([0.0, math.sin(up), math.cos(up)])
    t = math.tan(math.radians(fov) / 2)
    out = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            for sz in (-1, 1):
                p = np.array([sx, sy, sz]) * np.asarray(half_extent, dtype=float)
                depth = distance - p @ to_camera
                out.append((abs(p @ right) / (t * aspect * depth), abs(p @ upward) / (t * depth), depth))
    return np.array(out)


def test_the_default_margins_are_five_and_ten_percent():
    assert FRAME_MARGINS == (0.05, 0.10)


def test_every_corner_is_inside_the_margins_and_the_nearest_camera_touches_one():
    rng = np.random.default_rng(7)
    for k in range(50):
        half = rng.uniform(0.05, 3.0, 3) * (0.01 if k % 5 == 0 else 1.0)  # some boxes seen from a few cm
        aspect, fov, elevation = rng.uniform(0.5, 2.5), rng.uniform(20.0, 80.0), rng.uniform(0.0, 45.0)
        d = camera_distance(half, aspect, fov, elevation)
        proj = _projections(half, aspect, fov, elevation, d)
        assert np.all(proj[:, 2] > 0)  # every corner in front of the camera
        across, up = proj[:, 0] / (1 - 0.05), proj[:, 1] / (1 - 0.10)
        assert max(across.max(), up.max()) <= 1 + 1e-12
        assert math.isclose(max(across.max(), up.max()), 1.0, rel_tol=1e-9)  # the nearest: a corner on a margin
        nearer = _projections(half, aspect, fov, elevation, 0.99 * d)
        assert (nearer[:, 2] <= 0).any() or max((nearer[:, 0] / 0.95).max(), (nearer[:, 1] / 0.90).max()) > 1


def test_other_margins_are_the_callers():
    half, aspect, fov, elevation = np.array([1.0, 0.5, 0.8]), 1.6, 45.0, 10.0
    for margins in ((0.0, 0.0), (0.2, 0.3)):
        d = camera_distance(half, aspect, fov, elevation, margins=margins)
        proj = _projections(half, aspect, fov, elevation, d)
        assert math.isclose(max((proj[:, 0] / (1 - margins[0])).max(), (proj[:, 1] / (1 - margins[1])).max()), 1.0,
                            rel_tol=1e-9)
    assert camera_distance(half, aspect, fov, elevation, margins=(0.2, 0.3)) > camera_distance(
        half, aspect, fov, elevation, margins=(0.0, 0.0))


class _Recorder:
    """A stand-in for meshcat.Visualizer that records set_property calls per path."""

    def __init__(self):
        self.properties = {}

    def __getitem__(self, path):
        recorder = self

        class _Node:
            def set_property(self, key, value):
                recorder.properties[(path, key)] = value

        return _Node()


def test_the_camera_is_put_where_the_distance_says_seen_through_meshcats_rotated_frame():
    """frame_camera writes the camera's position in Meshcat's /Cameras/default/rotated frame (+90° about x, three.js
    is y-up): the world offset distance·(0, −cos e, sin e) is (x, z, −y) there; the far plane holds the whole box."""
    from rh_ddp.viz.camera import frame_camera, light_background

    half, aspect, fov = np.array([1.2, 0.4, 0.5]), 16 / 9, 40.0
    for elevation in (0.0, 20.0, 35.0):
        vis = _Recorder()
        frame_camera(vis, half, aspect, fov, elevation)
        camera = "/Cameras/default/rotated/<object>"
        distance = camera_distance(half, aspect, fov, elevation)
        e = math.radians(elevation)
        world = distance * np.array([0.0, -math.cos(e), math.sin(e)])
        np.testing.assert_allclose(vis.properties[(camera, "position")], [world[0], world[2], -world[1]], atol=1e-12)
        assert vis.properties[(camera, "fov")] == fov
        assert vis.properties[(camera, "far")] > distance + np.linalg.norm(half)
    vis = _Recorder()
    light_background(vis)
    assert vis.properties[("/Grid", "visible")] is False and vis.properties[("/Axes", "visible")] is False
    top, bottom = vis.properties[("/Background", "top_color")], vis.properties[("/Background", "bottom_color")]
    assert min(top) > 0.8 and min(bottom) > 0.8   # light: every channel near white

"""The default camera and background of an animation: on the −y side, a few degrees up, as near as the scene's box
allows."""

from __future__ import annotations

import math

import meshcat
import numpy as np

#: Free space the camera leaves around the scene, as a fraction of the half-width and half-height of the picture:
#: more at the top and bottom, where the page puts Meshcat's "Open Controls" bar (20 px) and the time readout.
FRAME_MARGINS = (0.05, 0.10)


def camera_distance(half_extent, aspect: float, field_of_view: float, elevation: float,
                    margins=FRAME_MARGINS) -> float:
    """The distance from the origin at which a camera ``elevation`` degrees up on the −y side, looking at the
    origin, sees every corner of the box ±half_extent inside the picture's margins (the HTML page computes the same
    in JavaScript for its window's aspect ratio).

    A corner p lies at depth D − p·u (u: the unit vector to the camera) and at p·r across and p·w up in the
    picture (r = +x, w: the picture's up); it is inside when |p·r| ≤ (1 − mx) tan(fov/2) aspect (D − p·u) and
    |p·w| ≤ (1 − my) tan(fov/2) (D − p·u): each corner gives a lower bound on D, the nearest camera takes their
    maximum. Unlike a frame fitted at the box's centre, it keeps the labels standing in front of the robots (nearer
    to the camera, so larger in the picture) inside the window."""
    t = math.tan(math.radians(field_of_view) / 2)
    up = math.radians(elevation)
    u = np.array([0.0, -math.cos(up), math.sin(up)])
    w = np.array([0.0, math.sin(up), math.cos(up)])
    mx, my = margins
    distance = 0.0
    for corner in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * np.asarray(half_extent):
        depth_offset = corner @ u
        distance = max(distance, depth_offset + abs(corner[0]) / ((1 - mx) * t * aspect),
                       depth_offset + abs(corner @ w) / ((1 - my) * t))
    return distance


def frame_camera(vis: meshcat.Visualizer, half_extent: np.ndarray, aspect: float, field_of_view: float,
                  elevation: float) -> None:
    """Put the default camera on the −y side, ``elevation`` degrees up, near enough to fill the window with the
    box ±half_extent about the origin and far enough to see all of it (:func:`camera_distance`).

    Meshcat's camera sits in /Cameras/default/rotated, a frame turned +90° about x (three.js is y-up), so a world
    offset (0, −c, s) is written there as (0, s, c).
    """
    distance = camera_distance(half_extent, aspect, field_of_view, elevation)
    up = math.radians(elevation)
    camera = vis["/Cameras/default/rotated/<object>"]
    camera.set_property("fov", float(field_of_view))
    camera.set_property("far", float(10 * distance + 100))
    camera.set_property("position", [0.0, distance * math.sin(up), distance * math.cos(up)])


def light_background(vis: meshcat.Visualizer) -> None:
    """A light background and no default grid or axes (each lane has its own ground tile)."""
    vis["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
    vis["/Background"].set_property("bottom_color", [0.86, 0.88, 0.91])
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)

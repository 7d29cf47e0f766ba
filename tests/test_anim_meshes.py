"""Visual meshes as triangle buffers (rh_ddp.viz.mesh_buffers): the shape kept, the budget held, the materials'
shades kept apart, and a real 3-D robot drawn in headless Chromium.

ANYmal (example-robot-data) is the robot: its Collada base (124 882 triangles in 33 parts of different materials)
once drew as nothing in the viewer's own loader, and its foot is a file trimesh cannot read (drawn from
Pinocchio's mesh instead). In the browser, two ANYmals standing are compared with the same page with the robots
hidden: each robot's silhouette must hold its base, a bar across the whole robot between the legs.
"""

from __future__ import annotations

import numpy as np
import pytest

from browser import chromium_or_skip, screenshot
from rh_ddp.viz import mesh_buffers as mb
from rh_ddp.viz import meshcat as mc

WINDOW = (800, 450)


@pytest.fixture(scope="module")
def anymal():
    example_robot_data = pytest.importorskip("example_robot_data")
    pytest.importorskip("trimesh")
    return example_robot_data.load("anymal")


@pytest.fixture(scope="module")
def buffers(anymal):
    return mb.robot_buffers(anymal.visual_model)


def test_every_mesh_has_a_buffer_with_the_shape_pinocchio_loaded(anymal, buffers):
    meshes = [g for g in anymal.visual_model.geometryObjects if mb.mesh_path(g)]
    assert meshes and {g.name for g in meshes} <= set(buffers)
    for g in meshes:
        buffer = buffers[g.name]
        g.geometry.computeLocalAABB()  # Coal's copy, through assimp, the URDF's scale in its vertices
        scale = np.asarray(g.meshScale)
        lo, hi = np.asarray(g.geometry.aabb_local.min_) / scale, np.asarray(g.geometry.aabb_local.max_) / scale
        diagonal = np.linalg.norm(hi - lo)
        assert np.allclose(buffer.vertices.min(axis=0), np.minimum(lo, hi), atol=0.05 * diagonal), g.name
        assert np.allclose(buffer.vertices.max(axis=0), np.maximum(lo, hi), atol=0.05 * diagonal), g.name
        assert buffer.faces.max() < len(buffer.vertices) and buffer.faces.dtype == np.uint32


def test_the_robot_is_drawn_within_its_triangle_budget(anymal, buffers):
    drawn = sum(len(buffers[g.name].faces) for g in anymal.visual_model.geometryObjects if g.name in buffers)
    original = sum(mb.triangle_count(mb.mesh_path(g)) for g in anymal.visual_model.geometryObjects
                   if mb.mesh_path(g))
    files = len({mb.mesh_path(g) for g in anymal.visual_model.geometryObjects if mb.mesh_path(g)})
    assert original > 10 * mb.ROBOT_TRIANGLES
    assert drawn <= 1.25 * mb.ROBOT_TRIANGLES + len(buffers) * mb.MIN_MESH_TRIANGLES + files * 4


def test_parts_of_different_materials_keep_different_shades(anymal, buffers):
    base = next(buffers[g.name] for g in anymal.visual_model.geometryObjects if "anymal_base" in g.meshPath)
    assert base.shade is not None and len(base.shade) == len(base.vertices)
    lo, hi = mb.SHADE_RANGE
    assert base.shade.min() == round(255 * lo) and base.shade.max() == round(255 * hi)
    foot = next(buffers[g.name] for g in anymal.visual_model.geometryObjects if "anymal_foot" in g.meshPath)
    assert len(foot.faces) > 0  # read from Pinocchio's own mesh: trimesh reads no triangle from this file


@pytest.fixture(scope="module")
def chromium() -> str:
    return chromium_or_skip()


@pytest.mark.slow
def test_anymal_is_drawn_with_its_base(chromium, anymal, tmp_path):
    xs = np.tile(np.asarray(anymal.model.referenceConfigurations["standing"]), (3, 1))
    vis = mc.animate_cases(anymal, {"m": {"a": xs, "b": xs}}, 0.01, title=None, layout="grid")
    vis["rh_ddp/headers"].set_property("visible", False)
    drawn = screenshot(chromium, mc.write_html(tmp_path / "drawn.html", vis), window=WINDOW)
    for kind, path, _ in list(vis.window.commands):
        if kind == "set_object" and "/visuals/" in path:
            vis[path].set_property("visible", False)
    hidden = screenshot(chromium, mc.write_html(tmp_path / "hidden.html", vis), window=WINDOW)
    robot = np.abs(drawn - hidden).max(axis=2) > 40
    occupied = np.flatnonzero(robot.sum(axis=0) > 2)
    runs = np.split(occupied, np.flatnonzero(np.diff(occupied) > 10) + 1)
    assert len(runs) == 2, [(r[0], r[-1]) for r in runs]
    for run in runs:
        silhouette = robot[:, run[0]:run[-1] + 1]
        width = silhouette.shape[1]
        assert silhouette.sum() > 0.1 * width * width  # a body, not a few lines
        # the base: some row of the silhouette spans most of the robot's length (the legs alone leave gaps)
        rows = [np.flatnonzero(r) for r in silhouette if r.any()]
        assert max(r[-1] - r[0] + 1 for r in rows) > 0.6 * width
        assert max(r.size for r in rows) > 0.6 * width

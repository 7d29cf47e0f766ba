"""Collada meshes whose parts disagree on texture coordinates (ANYmal's base) are drawn, not dropped.

Meshcat's viewer merges a .dae file's geometries into one, which fails when only some parts have texture
coordinates: the object then has no mesh. The tests: the edit itself on a small two-part file (texture coordinates
gone from the index lists, every other index kept in order; files that agree, or share the texture's offset, left
as they are), and in headless Chromium that a robot made of that file has its mesh (none without the edit), and,
with example-robot-data, that ANYmal's base does.
"""

from __future__ import annotations

import asyncio
import json
import re

import numpy as np
import pytest

from browser import chromium_or_skip, open_page
from rh_ddp.viz import meshcat as mc
from rh_ddp.viz.collada import viewer_loadable_collada

# Two triangles of a square, each its own geometry; only the first has texture coordinates (at offset 2).
_DAE = """<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="meter" meter="1"/><up_axis>Z_UP</up_axis></asset>
  <library_geometries>
    <geometry id="a" name="a"><mesh>
      <source id="a-pos"><float_array id="a-pos-array" count="9">0 0 0 0.2 0 0 0 0.2 0</float_array>
        <technique_common><accessor source="#a-pos-array" count="3" stride="3">
          <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/></accessor>
        </technique_common></source>
      <source id="a-nrm"><float_array id="a-nrm-array" count="3">0 0 1</float_array>
        <technique_common><accessor source="#a-nrm-array" count="1" stride="3">
          <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/></accessor>
        </technique_common></source>
      <source id="a-uv"><float_array id="a-uv-array" count="6">0 0 1 0 0 1</float_array>
        <technique_common><accessor source="#a-uv-array" count="3" stride="2">
          <param name="S" type="float"/><param name="T" type="float"/></accessor>
        </technique_common></source>
      <vertices id="a-vtx"><input semantic="POSITION" source="#a-pos"/></vertices>
      <triangles count="1">
        <input semantic="VERTEX" source="#a-vtx" offset="0"/>
        <input semantic="NORMAL" source="#a-nrm" offset="1"/>
        <input semantic="TEXCOORD" source="#a-uv" offset="2" set="0"/>
        <p>0 0 2 1 0 1 2 0 0</p>
      </triangles>
    </mesh></geometry>
    <geometry id="b" name="b"><mesh>
      <source id="b-pos"><float_array id="b-pos-array" count="9">0.2 0 0 0.2 0.2 0 0 0.2 0</float_array>
        <technique_common><accessor source="#b-pos-array" count="3" stride="3">
          <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/></accessor>
        </technique_common></source>
      <source id="b-nrm"><float_array id="b-nrm-array" count="3">0 0 1</float_array>
        <technique_common><accessor source="#b-nrm-array" count="1" stride="3">
          <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/></accessor>
        </technique_common></source>
      <vertices id="b-vtx"><input semantic="POSITION" source="#b-pos"/></vertices>
      <triangles count="1">
        <input semantic="VERTEX" source="#b-vtx" offset="0"/>
        <input semantic="NORMAL" source="#b-nrm" offset="1"/>
        <p>0 0 1 0 2 0</p>
      </triangles>
    </mesh></geometry>
  </library_geometries>
  <library_visual_scenes>
    <visual_scene id="scene" name="scene">
      <node id="na" name="na"><instance_geometry url="#a"/></node>
      <node id="nb" name="nb"><instance_geometry url="#b"/></node>
    </visual_scene>
  </library_visual_scenes>
  <scene><instance_visual_scene url="#scene"/></scene>
</COLLADA>
"""

_URDF = """<?xml version="1.0"?>
<robot name="square">
  <link name="base"/>
  <link name="plate"><visual><geometry><mesh filename="square.dae"/></geometry></visual></link>
  <joint name="hinge" type="revolute">
    <parent link="base"/><child link="plate"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
</robot>
"""


def primitives(text: str) -> list[tuple[list[tuple[str, str]], list[int]]]:
    """(inputs as (semantic, offset), indices) of each <triangles> block."""
    out = []
    for block in re.findall(r"<triangles\b.*?</triangles>", text, flags=re.DOTALL):
        inputs = re.findall(r'<input semantic="(\w+)" source="[^"]*" offset="(\d+)"', block)
        indices = [int(n) for n in re.search(r"<p>(.*?)</p>", block, flags=re.DOTALL).group(1).split()]
        out.append((inputs, indices))
    return out


def test_texture_coordinates_are_dropped_only_where_the_parts_disagree():
    fixed = viewer_loadable_collada(_DAE)
    (a_inputs, a_indices), (b_inputs, b_indices) = primitives(fixed)
    assert a_inputs == b_inputs == [("VERTEX", "0"), ("NORMAL", "1")]
    assert a_indices == [0, 0, 1, 0, 2, 0]  # (vertex, normal) of each corner, the texture column gone
    assert b_indices == [0, 0, 1, 0, 2, 0]
    assert "TEXCOORD" not in fixed and fixed.count("<triangles") == 2
    # outside the edited primitive nothing changes (the uv source stays, unused)
    assert fixed.split("<triangles")[0] == _DAE.split("<triangles")[0]
    # a file whose parts agree is returned as it is, so the page's shared copy of it stays shared
    assert viewer_loadable_collada(fixed) == fixed
    agreeing = _DAE.replace('<input semantic="TEXCOORD" source="#a-uv" offset="2" set="0"/>\n', "").replace(
        "<p>0 0 2 1 0 1 2 0 0</p>", "<p>0 0 1 0 2 0</p>")
    assert viewer_loadable_collada(agreeing) == agreeing


def test_a_texture_sharing_an_offset_keeps_the_index_list():
    shared = _DAE.replace('offset="2" set="0"', 'offset="0" set="0"').replace("<p>0 0 2 1 0 1 2 0 0</p>",
                                                                               "<p>0 0 1 0 2 0</p>")
    (a_inputs, a_indices), _ = primitives(viewer_loadable_collada(shared))
    assert a_inputs == [("VERTEX", "0"), ("NORMAL", "1")] and a_indices == [0, 0, 1, 0, 2, 0]


@pytest.fixture(scope="module")
def chromium() -> str:
    return chromium_or_skip()


_MESHES = """(function () {
  var visuals = viewer.scene_tree.find(["meshcat", "rh_ddp", "rows", "0_m", "0_c", "visuals"]);
  var out = {};
  Object.keys(visuals.children).forEach(function (name) {
    var n = 0;
    visuals.children[name].object.traverse(function (o) { if (o.isMesh) n += 1; });
    out[name] = n;
  });
  return JSON.stringify(out);
})()"""


async def meshes_drawn(chromium: str, url: str) -> dict:
    async with open_page(chromium, url) as page:
        await page.wait_for("typeof viewer !== 'undefined' && viewer.animator.actions.length > 0", timeout=120,
                            what="the page did not load its animation")
        await asyncio.sleep(0.5)
        return json.loads(await page.evaluate(_MESHES))


@pytest.mark.slow
def test_a_mixed_collada_mesh_is_drawn(chromium, tmp_path, monkeypatch):
    (tmp_path / "square.dae").write_text(_DAE)
    (tmp_path / "square.urdf").write_text(_URDF)
    robot = mc.RobotVisual.from_urdf(tmp_path / "square.urdf")
    qs = np.zeros((3, 1))
    page = mc.write_html(tmp_path / "square.html", mc.animate_cases(robot, {"m": {"c": qs}}, 0.01, title=None, meshes="files"))
    assert list(asyncio.run(meshes_drawn(chromium, page.resolve().as_uri())).values()) == [1]
    # the same file sent as it is: the viewer draws nothing for it
    from rh_ddp.viz import scene

    monkeypatch.setattr(scene, "_viewer_loadable_collada", lambda text: text)  # (where the recorder converts)
    raw = mc.write_html(tmp_path / "raw.html", mc.animate_cases(robot, {"m": {"c": qs}}, 0.01, title=None, meshes="files"))
    assert list(asyncio.run(meshes_drawn(chromium, raw.resolve().as_uri())).values()) == [0]


@pytest.mark.slow
def test_anymal_base_is_drawn(chromium, tmp_path):
    """Slow (marked slow, run in CI): headless Chromium renders ANYmal's COLLADA meshes and the screenshot is
    checked."""
    example_robot_data = pytest.importorskip("example_robot_data")
    robot = example_robot_data.load("anymal")
    q = np.asarray(robot.model.referenceConfigurations["standing"])
    page = mc.write_html(tmp_path / "anymal.html",
                         mc.animate_cases(robot, {"m": {"c": np.tile(q, (2, 1))}}, 0.01, title=None))
    drawn = asyncio.run(meshes_drawn(chromium, page.resolve().as_uri()))
    assert len(drawn) == len(robot.visual_model.geometryObjects) and all(n >= 1 for n in drawn.values()), drawn

"""The Meshcat animation in a real browser (headless Chromium) and the live viewer's network exposure.

The walker is solved briefly (HS-DDP and RH-DDP, a few iterations: enough for distinct closed-loop motions), then
animated under d = 0 and the four vertices and exported as HTML. From screenshots: the robots are drawn (the
picture differs clearly from an empty scene and from the same scene with the robots hidden), and the animation
moves (two moments, chosen with the page's ``#t=`` fragment, differ). Through the DevTools protocol: the page
starts playing by itself and plays at real time. The live viewer listens on 127.0.0.1 only and stops cleanly.

Under CI (CI=true) a missing Chromium is a failure, elsewhere a skip.
"""

from __future__ import annotations

import asyncio
import base64
import gzip
import json
import os
import re
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import umsgpack

from browser import chromium_or_skip, open_page, screenshot
from rh_ddp import SolverOptions, solve
from rh_ddp.errors import ShapeError
from rh_ddp.robots import two_link_walker as walker
from rh_ddp.viz import meshcat as mc

WINDOW = (960, 540)
#: A pixel "differs" when one channel moves by more than this (of 255): ignores antialiasing noise.
PIXEL_THRESHOLD = 40


@pytest.fixture(scope="module")
def chromium() -> str:
    return chromium_or_skip()


@pytest.fixture(scope="module")
def solved():
    """The paper's walker task, solved briefly by both methods."""
    step = walker.natural_step_x0()
    problem = walker.make_walker_problem(x0=step.x0)
    options = SolverOptions(max_iter=5)
    results = {"hs-ddp": solve(walker.make_walker_problem(x0=step.x0, robust=False), options=options),
               "rh-ddp": solve(problem, options=options)}
    return problem, results


@pytest.fixture(scope="module")
def exported(solved, tmp_path_factory):
    """The animation, the same scene with every robot hidden, and an empty scene, each as an HTML file."""
    problem, results = solved
    directory = tmp_path_factory.mktemp("html")
    vis = mc.animate_results(problem, results, walker.visual(), layout="grid")  # each case's robot apart
    animation = mc.write_html(directory / "animation.html", vis)
    for kind, path, _ in list(vis.window.commands):
        if kind == "set_object" and "/visuals/" in path:
            vis[path].set_property("visible", False)
    hidden = mc.write_html(directory / "robots_hidden.html", vis)
    empty = mc.write_html(directory / "empty.html", mc.offline_visualizer())
    return {"animation": animation, "hidden": hidden, "empty": empty, "directory": directory}


def changed_fraction(a: np.ndarray, b: np.ndarray) -> float:
    return float((np.abs(a - b).max(axis=2) > PIXEL_THRESHOLD).mean())


# -- the file --------------------------------------------------------------------------------------------------
def test_export_is_one_self_contained_file(exported):
    page = exported["animation"].read_text(encoding="utf-8")
    assert "Content-Security-Policy" in page and "default-src 'none'" in page
    # nothing is loaded from anywhere: no external script, stylesheet, image or frame
    assert not re.search(r"""<(script|link|img|iframe)[^>]+(src|href)\s*=""", page, flags=re.IGNORECASE)
    # the scene is embedded as packed commands, the animation last
    commands = re.findall(r'^    "([A-Za-z0-9+/=]+)",?$', page, flags=re.MULTILINE)
    assert len(commands) > 100
    last = umsgpack.unpackb(base64.b64decode(commands[-1]))
    assert last["type"] == "set_animation" and last["options"]["play"] is True
    assert not list(exported["directory"].glob(".*.tmp"))  # the atomic write left no temporary file


def test_write_html_replaces_atomically_and_rejects_a_missing_directory(tmp_path):
    vis = mc.offline_visualizer()
    target = tmp_path / "scene.html"
    target.write_text("old")
    mc.write_html(target, vis)
    assert target.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    assert [p.name for p in tmp_path.iterdir()] == ["scene.html"]
    with pytest.raises(FileNotFoundError):
        mc.write_html(tmp_path / "missing" / "scene.html", vis)


def test_animate_cases_rejects_bad_input():
    robot = walker.visual()
    with pytest.raises(ShapeError):
        mc.animate_cases(robot, {"m": {"c": np.zeros((10, 3))}}, 0.003)  # nx < nq = 4
    with pytest.raises(ShapeError):
        mc.animate_cases(robot, {}, 0.003)
    with pytest.raises(ShapeError):
        mc.animate_cases(robot, {"m": {"c": np.zeros((10, 8))}}, 0.0)


def test_display_undoes_the_relabelling_after_the_impact(solved):
    """Each drawn leg is one physical leg: no jump of the leg angles at the reset, as there is in the raw state."""
    problem, results = solved
    robot = walker.visual()
    shown = mc.display_trajectories(problem, {"rh-ddp": results["rh-ddp"]}, robot)["rh-ddp"]
    assert list(shown)[0] == mc.NOMINAL_LABEL and len(shown) == 5
    m = problem.reset_steps[0]
    for xs in shown.values():
        raw = walker.RELABEL @ xs[m + 1, :4]  # what the solver's state says after the reset
        assert np.abs(raw[2:] - xs[m, 2:4]).max() > 0.1  # relabelled: the leg angles jump
        assert np.abs(xs[m + 1, :4] - xs[m, :4]).max() < 1e-9  # shown: q is continuous through the impact


# -- in the browser --------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_robots_are_drawn(chromium, exported):
    with_robots = screenshot(chromium, exported["animation"], "#t=0.3")
    without_robots = screenshot(chromium, exported["hidden"], "#t=0.3")
    empty = screenshot(chromium, exported["empty"])
    assert changed_fraction(with_robots, empty) > 0.05
    # the robots alone: 10 walkers of thin legs cover about 1-2 % of this picture
    assert changed_fraction(with_robots, without_robots) > 0.004  # measured: 1.7 %
    # and each case's colour appears where the robots are (the headers, in the same colours, are in both)
    for rgb in mc.CASE_COLORS[:4]:
        target = np.array(rgb) * 255
        near = lambda image: int((np.abs(image - target).max(axis=2) < 60).sum())
        assert near(with_robots) - near(without_robots) > 300, rgb  # measured: about 1300


@pytest.mark.slow
def test_animation_moves(chromium, exported):
    early = screenshot(chromium, exported["animation"], "#t=0.05")
    late = screenshot(chromium, exported["animation"], "#t=0.6")
    assert changed_fraction(early, late) > 0.005  # measured: 2.6 %


async def _devtools_samples(chromium: str, url: str, samples: int, interval: float) -> list[dict]:
    """Open ``url`` in headless Chromium and read the animator's state ``samples`` times through the DevTools
    protocol."""
    async with open_page(chromium, url, WINDOW) as page:
        await page.wait_for("typeof viewer !== 'undefined' && viewer.animator.actions.length > 0",
                            what="the page did not load its animation")
        state = ("JSON.stringify({playing: viewer.animator.playing, time: viewer.animator.time, "
                 "duration: viewer.animator.duration, now: performance.now() / 1000})")
        out = []
        for _ in range(samples):
            out.append(json.loads(await page.evaluate(state)))
            await asyncio.sleep(interval)
        return out


@pytest.mark.slow
def test_page_autoplays_at_real_time(chromium, exported):
    # the first sample only shows it started (the first frame after loading can take long to render)
    samples = asyncio.run(_devtools_samples(chromium, exported["animation"].resolve().as_uri(), 4, 0.35))
    assert all(s["playing"] for s in samples)
    first = samples[1]
    # the animation lasts the horizon (0.9 s) plus the held final pose, and loops
    assert first["duration"] == pytest.approx(walker.PAPER_HORIZON * walker.DT + 0.8, abs=0.01)
    # Animation time against the page's own clock over the samples' span (each interval is shorter than the loop,
    # so the modulo unwraps it). Real time is a rate of 1; a loaded machine drops frames and lags (0.7 seen with
    # other jobs running), a paused or frame-stepped player is far off, so the band is [0.5, 1.5].
    wall = samples[-1]["now"] - first["now"]
    played = sum((b["time"] - a["time"]) % first["duration"] for a, b in zip(samples[1:], samples[2:]))
    assert wall > 0.5 and 0.5 < played / wall < 1.5, (played, wall)


# -- the live viewer ---------------------------------------------------------------------------------------------
def listening_addresses(pid: int) -> list[str]:
    """The local 'address:port' of every TCP socket that process ``pid`` listens on (from /proc, as ss -ltnp)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with_target = os.readlink(fd) if fd.is_symlink() else ""
        match = re.fullmatch(r"socket:\[(\d+)\]", with_target)
        if match:
            inodes.add(match.group(1))
    addresses = []
    for table, width in (("tcp", 8), ("tcp6", 32)):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if state != "0A" or inode not in inodes:  # 0A: LISTEN
                continue
            host_hex, port_hex = local.split(":")
            raw = bytes.fromhex(host_hex)
            if width == 8:
                host = ".".join(str(b) for b in raw[::-1])
            else:  # four little-endian 32-bit words
                words = [raw[i:i + 4][::-1] for i in range(0, 16, 4)]
                host = ":".join(b"".join(words).hex()[i:i + 4] for i in range(0, 32, 4))
            addresses.append(f"{host}:{int(port_hex, 16)}")
    return addresses


def port_is_listening(port: int) -> bool:
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and int(fields[1].split(":")[1], 16) == port:
                return True
    return False


def test_live_viewer_listens_on_loopback_only(exported):
    vis = mc.offline_visualizer()
    with mc.start_live_viewer(vis) as viewer:
        addresses = listening_addresses(viewer.pid)
        assert len(addresses) == 2, addresses  # the page (HTTP + WebSocket) and the ZeroMQ command socket
        assert all(a.startswith("127.0.0.1:") for a in addresses), addresses
        assert viewer.url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(viewer.url, timeout=10) as response:
            assert response.status == 200 and b"MeshCat" in response.read()
        ports = [int(a.rsplit(":", 1)[1]) for a in addresses]
    assert viewer.process.poll() is not None
    assert not any(port_is_listening(p) for p in ports)


def test_serve_stops_cleanly_on_ctrl_c():
    code = "from rh_ddp.viz import meshcat as mc; mc.serve(mc.offline_visualizer())"
    process = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True)
    try:
        # the URL line, after whatever warnings the imports print first
        seen = []
        for _ in range(50):
            line = process.stderr.readline()
            seen.append(line)
            match = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
            if match or not line:
                break
        assert match, "".join(seen)
        port = int(match.group(1))
        assert port_is_listening(port)
        process.send_signal(signal.SIGINT)
        assert process.wait(15) == 0
        deadline = time.monotonic() + 10
        while port_is_listening(port):  # the server subprocess was terminated with it
            assert time.monotonic() < deadline, f"port {port} still listening after Ctrl-C"
            time.sleep(0.1)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        process.stderr.close()


# -- meshes shared across the robots of the grid ---------------------------------------------------------------
def page_commands(page: str) -> tuple[list[bytes], list[bytes]]:
    """(payloads, commands) as the page's script rebuilds them: each command's exact bytes."""
    def block(name):
        return json.loads(re.search(rf"var {name} = (\[.*?\n  \]);", page, flags=re.DOTALL).group(1))

    payloads = [gzip.decompress(base64.b64decode(p)) for p in block("payloads")]
    commands = [base64.b64decode(c) if isinstance(c, str)
                else b"".join(payloads[p] if isinstance(p, int) else base64.b64decode(p) for p in c)
                for c in block("commands")]
    return payloads, commands


@pytest.fixture(scope="module")
def solo_grid(tmp_path_factory):
    """Solo12 (STL meshes, drawn as triangle buffers) standing still in a grid of 1 and of 3 identical robots,
    written shared and whole."""
    example_robot_data = pytest.importorskip("example_robot_data")
    robot = example_robot_data.load("solo12")
    q = np.asarray(robot.model.referenceConfigurations["standing"])
    xs = np.tile(q, (5, 1))
    directory = tmp_path_factory.mktemp("shared")
    grids = {}
    for count in (1, 3):
        vis = mc.animate_cases(robot, {"m": {f"case {i}": xs for i in range(count)}}, 0.01, title=None)
        grids[count] = {"vis": vis, "shared": mc.write_html(directory / f"shared{count}.html", vis)}
        whole = directory / f"whole{count}.html"
        whole.write_text(mc.scene_html(vis.window, share_payloads=False), encoding="utf-8")
        grids[count]["whole"] = whole
    return grids


def test_each_mesh_is_embedded_once(solo_grid):
    vis, page = solo_grid[3]["vis"], solo_grid[3]["shared"].read_text(encoding="utf-8")
    payloads, commands = page_commands(page)
    # the page hands the viewer exactly the recorded bytes, so nothing drawn can differ
    assert commands == [data for _, _, data in vis.window.commands]
    meshes = {}
    for _, path, data in vis.window.commands:
        for geometry in umsgpack.unpackb(data).get("object", {}).get("geometries", []):
            if geometry.get("type") == "BufferGeometry":  # each mesh file, as a triangle buffer
                for array in [*geometry["data"]["attributes"].values(), geometry["data"]["index"]]:
                    if len(array["array"].data) >= 1024:  # (smaller arrays are kept in their command)
                        meshes.setdefault(array["array"].data, []).append(path)
    assert meshes and all(len(paths) >= 3 for paths in meshes.values())  # each mesh: one per robot at least
    assert set(meshes) <= set(payloads) and len(payloads) == len(set(payloads))  # stored once each
    # and nowhere else: the whole commands and the other pieces carry no copy
    listed = json.loads(re.search(r"var commands = (\[.*?\n  \]);", page, flags=re.DOTALL).group(1))
    pieces = [base64.b64decode(p) for c in listed for p in ([c] if isinstance(c, str) else c) if isinstance(p, str)]
    assert not any(mesh in piece for mesh in meshes for piece in pieces)
    # each further robot adds only its transforms and keyframes, where without sharing it adds a whole copy of the
    # meshes too (in base64, 4/3 of their size)
    mesh_bytes = sum(len(m) for m in meshes)
    size = {(n, kind): solo_grid[n][kind].stat().st_size for n in (1, 3) for kind in ("shared", "whole")}
    added = {kind: (size[3, kind] - size[1, kind]) / 2 for kind in ("shared", "whole")}
    assert added["whole"] - added["shared"] > mesh_bytes


@pytest.mark.slow
def test_shared_meshes_look_the_same(chromium, solo_grid):
    shared = screenshot(chromium, solo_grid[3]["shared"])
    whole = screenshot(chromium, solo_grid[3]["whole"])
    empty = screenshot(chromium, mc.write_html(solo_grid[3]["shared"].with_name("empty.html"), mc.offline_visualizer()))
    assert changed_fraction(shared, empty) > 0.05  # the robots are drawn
    # the same picture, but for a few hundred pixels: a playing page draws each mesh's lighter level of detail, and
    # whether the 0.04 s animation still plays when Chromium takes the picture depends on the machine's load (0.13 %
    # of the pixels differed once in CI); paused (#t=), the full meshes of three robots take software rendering
    # more than a minute. A mesh the shared page lost or garbled would change far more than 0.5 %.
    assert changed_fraction(shared, whole) < 0.005

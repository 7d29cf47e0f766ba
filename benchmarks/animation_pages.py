"""How large the animation pages of the zoo's robots are and how long headless Chromium takes to draw them.

For each robot, ten robots (two methods × five cases, as a plan's page of a landing holds: d = 0 and four
vertices) standing in the reference posture for 73 rows at dt = 0.01 s (the length of the zoo's landings) are
exported with :func:`rh_ddp.viz.meshcat.write_html`, then opened in headless Chromium with software rendering
(SwiftShader, what a laptop without a GPU gets) at 1280×720. Printed: the page's size, the time until its scene is
loaded (the animation set) and until the first frame after that is drawn, and the triangles drawn and one frame's
time while the animation plays (the lighter level of detail, ``animate_cases(playing_detail=True)``) and paused.

    python -m benchmarks.animation_pages [robot ...] [--meshes buffers|files] [--triangles N] [--layout L]
    python -m benchmarks.animation_pages --zoo [CONFIG.toml ...] [--layout L]

``--triangles N``: decimate each robot to about N triangles instead of
:data:`rh_ddp.viz.mesh_buffers.ROBOT_TRIANGLES` (what a lighter level of detail would save per frame).

``--zoo``: the page ``rh-ddp plan CONFIG --html`` writes for each config (every one of examples/zoo/ by default),
built as the plan builds it (:func:`rh_ddp.viz.meshcat.animate_results`: the robot's name, the config's ground
height, the base and feet paths, what d does), but from the config's warm start (both methods' closed loops from a
solve of no iteration), not from a solve of minutes: the same robots, meshes, cases and number of keyframes. The
machine's cores, its load average and Chromium's version are printed with the table.

Needs Chromium (Debian's ``chromium``) and the ``viz`` extra. Wall-clock times depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROBOTS = ("solo12", "go1", "anymal", "hyq", "bolt", "talos_legs", "a1", "g1")
ROWS, DT = 73, 0.01

_READY = "typeof viewer !== 'undefined' && viewer.animator.actions.length > 0"
_FRAME = """new Promise(function (done) { var t0 = performance.now();
  viewer.set_dirty(); requestAnimationFrame(function () { requestAnimationFrame(function () {
    done(performance.now() - t0); }); }); })"""
_TRIANGLES = """(function () { var n = 0; viewer.scene.traverse(function (o) {
  var shown = o.visible; for (var p = o.parent; p; p = p.parent) shown = shown && p.visible;
  if (o.isMesh && shown) n += (o.geometry.index ? o.geometry.index.count : o.geometry.attributes.position.count) / 3;
}); return n; })()"""


def export(robot_name: str, directory: Path, meshes: str, triangles: int | None = None,
           layout: str | None = None) -> Path:
    import functools

    import example_robot_data

    from rh_ddp.viz import mesh_buffers
    from rh_ddp.viz import meshcat as mc

    if triangles is not None:  # the animation's own converter, at another target
        mc.robot_buffers = functools.partial(mesh_buffers.robot_buffers, max_triangles=triangles)

    robot = example_robot_data.load(robot_name)
    xs = np.tile(np.asarray(robot.q0, dtype=float), (ROWS, 1))
    cases = {f"case {i}": xs for i in range(5)}
    vis = mc.animate_cases(robot, {"hs-ddp": cases, "rh-ddp": cases}, DT, title=robot_name, meshes=meshes,
                           layout=layout)
    return mc.write_html(directory / f"{robot_name}.html", vis)


def export_config(config_path: Path, directory: Path, layout: str | None = None) -> tuple[Path, int]:
    """(the page, the robots it draws) of ``rh-ddp plan config_path --html``, from the config's warm start."""
    from rh_ddp import SolverOptions, solve
    from rh_ddp.config import load_config
    from rh_ddp.viz import meshcat as mc

    config = load_config(config_path)
    start = solve(config.nominal_problem, warm_start=config.warm_start(config.problem),
                  options=SolverOptions(max_iter=0))
    robot = config.visual()
    name = mc.robot_name(config.robot_label, robot)
    vis = mc.animate_results(config.problem, {"hs-ddp": start, "rh-ddp": start}, robot, dt=config.dt,
                             ground_height=config.ground_height,
                             title=f"{name}: closed loop under each impact disturbance d", layout=layout)
    return mc.write_html(directory / f"{config_path.stem}.html", vis, title=f"rh-ddp plan: {name}"), page_robots(vis)


def machine() -> str:
    """The cores, the load average and Chromium's version: what the times depend on."""
    import os
    import subprocess

    version = subprocess.run(["chromium", "--version"], capture_output=True, text=True).stdout.strip()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return f"{os.cpu_count()} cores, load average {load} (1, 5, 15 min); {version}; software rendering (SwiftShader)"


async def draw_times(chromium: str, page: Path) -> tuple[float, float, float, float, int, int]:
    """(seconds until loaded, seconds until the first frame after it is drawn, ms per frame while playing and while
    paused, triangles drawn while playing and while paused)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from browser import open_page  # the tests' DevTools client

    async with open_page(chromium, page.resolve().as_uri(), (1280, 720)) as tab:
        start = time.monotonic()
        await tab.wait_for(_READY, timeout=900, what=f"{page.name} did not load in 900 s")
        loaded = time.monotonic() - start
        await tab.call("Runtime.evaluate", expression=_FRAME, awaitPromise=True, returnByValue=True)
        drawn = time.monotonic() - start
        frames, triangles = [], []
        for state in ("play", "pause"):
            await tab.evaluate(f"viewer.animator.{state}(); 0")
            await tab.call("Runtime.evaluate", expression=_FRAME, awaitPromise=True, returnByValue=True)
            frame = await tab.call("Runtime.evaluate", expression=_FRAME, awaitPromise=True, returnByValue=True)
            frames.append(frame["result"]["value"] / 2)
            triangles.append(int(await tab.evaluate(_TRIANGLES)))
        return loaded, drawn, frames[0], frames[1], triangles[0], triangles[1]


def main(argv=None) -> None:
    import shutil

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("robots", nargs="*", help=f"robots (default: {' '.join(ROBOTS)}); with --zoo, configs")
    parser.add_argument("--meshes", choices=("buffers", "files"), default="buffers")
    parser.add_argument("--triangles", type=int, default=None, metavar="N",
                        help="triangles a robot (default: rh_ddp.viz.mesh_buffers.ROBOT_TRIANGLES)")
    parser.add_argument("--zoo", action="store_true",
                        help="the plans' pages of zoo configs (the positional arguments: configs, default "
                             "examples/zoo/*.toml) from their warm starts")
    parser.add_argument("--layout", choices=("overlay", "grid"), default=None,
                        help="the page's layout (default: rh_ddp.viz.layout.DEFAULT_LAYOUT)")
    args = parser.parse_args(argv)
    chromium = shutil.which("chromium")
    if chromium is None:
        sys.exit("benchmarks.animation_pages: Chromium is not installed")
    if args.zoo:
        return zoo_pages(chromium, args.robots or sorted(ZOO.glob("*.toml")), args.layout)
    print(f"{'robot':<12}{'page [MB]':>10}{'export [s]':>11}{'loaded [s]':>11}{'drawn [s]':>10}{'playing':>10}"
          f"{'[ms]':>7}{'paused':>10}{'[ms]':>7}   (triangles and ms per frame)")
    with tempfile.TemporaryDirectory() as directory:
        for name in args.robots or ROBOTS:
            start = time.monotonic()
            page = export(name, Path(directory), args.meshes, args.triangles, args.layout)
            exported = time.monotonic() - start
            loaded, drawn, playing, paused, playing_triangles, paused_triangles = asyncio.run(draw_times(chromium, page))
            print(f"{name:<12}{page.stat().st_size / 1e6:>10.2f}{exported:>11.1f}{loaded:>11.1f}{drawn:>10.1f}"
                  f"{playing_triangles:>10d}{playing:>7.0f}{paused_triangles:>10d}{paused:>7.0f}", flush=True)



ZOO = Path(__file__).resolve().parent.parent / "examples" / "zoo"


def zoo_pages(chromium: str, configs, layout: str | None) -> None:
    print(machine())
    print(f"{'config':<22}{'robots':>7}{'page [MB]':>10}{'export [s]':>11}{'loaded [s]':>11}{'drawn [s]':>10}"
          f"{'playing':>10}{'[ms]':>7}{'paused':>10}{'[ms]':>7}", flush=True)
    with tempfile.TemporaryDirectory() as directory:
        for config in map(Path, configs):
            start = time.monotonic()
            page, robots = export_config(config, Path(directory), layout)
            exported = time.monotonic() - start
            loaded, drawn, playing, paused, playing_triangles, paused_triangles = asyncio.run(draw_times(chromium, page))
            print(f"{config.stem:<22}{robots:>7d}{page.stat().st_size / 1e6:>10.2f}{exported:>11.1f}{loaded:>11.1f}"
                  f"{drawn:>10.1f}{playing_triangles:>10d}{playing:>7.0f}{paused_triangles:>10d}{paused:>7.0f}",
                  flush=True)
    print(machine())


def page_robots(vis) -> int:
    """The robots a page draws: its nodes rows/<lane>/<case> that hold visuals."""
    import re

    found = (re.match(r".*/rh_ddp/rows/[^/]+/[^/]+/visuals/", path) for _, path, _ in vis.window.commands)
    return len({match.group(0) for match in found if match})


if __name__ == "__main__":
    main()

"""How large the animation pages of the zoo's robots are and how long headless Chromium takes to draw them.

For each robot, ten robots (two methods × five cases, as a plan's page of a landing holds: d = 0 and four
vertices) standing in the reference posture for 73 rows at dt = 0.01 s (the length of the zoo's landings) are
exported with :func:`rh_ddp.viz.meshcat.write_html`, then opened in headless Chromium with software rendering
(SwiftShader, what a laptop without a GPU gets) at 1280×720. Printed: the page's size, the time until its scene is
loaded (the animation set) and until the first frame after that is drawn, and the triangles drawn and one frame's
time while the animation plays (the lighter level of detail, ``animate_cases(playing_detail=True)``) and paused.

    python -m benchmarks.animation_pages [robot ...] [--meshes buffers|files] [--triangles N]

``--triangles N``: decimate each robot to about N triangles instead of
:data:`rh_ddp.viz.mesh_buffers.ROBOT_TRIANGLES` (what a lighter level of detail would save per frame).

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


def export(robot_name: str, directory: Path, meshes: str, triangles: int | None = None) -> Path:
    import functools

    import example_robot_data

    from rh_ddp.viz import mesh_buffers
    from rh_ddp.viz import meshcat as mc

    if triangles is not None:  # the animation's own converter, at another target
        mc.robot_buffers = functools.partial(mesh_buffers.robot_buffers, max_triangles=triangles)

    robot = example_robot_data.load(robot_name)
    xs = np.tile(np.asarray(robot.q0, dtype=float), (ROWS, 1))
    cases = {f"case {i}": xs for i in range(5)}
    vis = mc.animate_cases(robot, {"hs-ddp": cases, "rh-ddp": cases}, DT, title=robot_name, meshes=meshes)
    return mc.write_html(directory / f"{robot_name}.html", vis)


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
    parser.add_argument("robots", nargs="*", default=list(ROBOTS))
    parser.add_argument("--meshes", choices=("buffers", "files"), default="buffers")
    parser.add_argument("--triangles", type=int, default=None, metavar="N",
                        help="triangles a robot (default: rh_ddp.viz.mesh_buffers.ROBOT_TRIANGLES)")
    args = parser.parse_args(argv)
    chromium = shutil.which("chromium")
    if chromium is None:
        sys.exit("benchmarks.animation_pages: Chromium is not installed")
    print(f"{'robot':<12}{'page [MB]':>10}{'export [s]':>11}{'loaded [s]':>11}{'drawn [s]':>10}{'playing':>10}"
          f"{'[ms]':>7}{'paused':>10}{'[ms]':>7}   (triangles and ms per frame)")
    with tempfile.TemporaryDirectory() as directory:
        for name in args.robots:
            start = time.monotonic()
            page = export(name, Path(directory), args.meshes, args.triangles)
            exported = time.monotonic() - start
            loaded, drawn, playing, paused, playing_triangles, paused_triangles = asyncio.run(draw_times(chromium, page))
            print(f"{name:<12}{page.stat().st_size / 1e6:>10.2f}{exported:>11.1f}{loaded:>11.1f}{drawn:>10.1f}"
                  f"{playing_triangles:>10d}{playing:>7.0f}{paused_triangles:>10d}{paused:>7.0f}", flush=True)


if __name__ == "__main__":
    main()

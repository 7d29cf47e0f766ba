"""An offline ``meshcat.Visualizer``: the scene's commands recorded in memory instead of sent to a server.

Why: a ``meshcat.Visualizer`` normally needs a running server, and ``Visualizer.static_html`` asks that server for
the page. A visualizer backed by :class:`SceneRecorder` keeps the commands, so an HTML export
(:mod:`rh_ddp.viz.html_page`) needs no server, no port and no subprocess; the live viewer
(:mod:`rh_ddp.viz.live_viewer`) replays the same commands into a server.
"""

from __future__ import annotations

import functools

import meshcat
import umsgpack


class SceneRecorder:
    """Takes the place of ``meshcat.visualizer.ViewerWindow``: keeps every command, packed as the server would
    receive it, in order. :func:`write_html` embeds them; :func:`start_live_viewer` sends them to a server."""

    web_url = None

    def __init__(self):
        self.commands: list[tuple[str, str, bytes]] = []   # (type, path, msgpack of the lowered command)
        #: What the HTML page needs beyond the commands (set by animate_cases): the scene's box and camera angles,
        #: to frame the camera for the browser window's own aspect ratio, and when the motion ends, for the time
        #: readout. None for a scene animate_cases did not draw.
        self.view: dict | None = None

    def send(self, command) -> None:
        data = _loadable_meshes(command.lower())
        self.commands.append((data["type"], data["path"], umsgpack.packb(data)))

    def get_scene(self) -> str:
        from .html_page import scene_html  # (the page module reads recorders: imported here, no circle)

        return scene_html(self)

    def close(self) -> None:
        pass


def _loadable_meshes(value):
    """The lowered command with each Collada mesh file in it made one the viewer can merge
    (:func:`rh_ddp.viz.collada.viewer_loadable_collada`: ANYmal's base has texture coordinates in only some parts,
    and the viewer would draw it as nothing)."""
    if isinstance(value, dict):
        if value.get("format") == "dae" and isinstance(value.get("data"), str):
            return {**value, "data": _viewer_loadable_collada(value["data"])}
        return {key: _loadable_meshes(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_loadable_meshes(item) for item in value]
    return value


@functools.lru_cache(maxsize=8)
def _viewer_loadable_collada(text: str) -> str:
    # cached: every robot of the grid sends the same files again (ANYmal's base alone is 9 MB of text)
    from .collada import viewer_loadable_collada

    return viewer_loadable_collada(text)


def offline_visualizer() -> meshcat.Visualizer:
    """A ``meshcat.Visualizer`` that records into memory (a :class:`SceneRecorder`) instead of a server."""
    return meshcat.Visualizer(window=SceneRecorder())


def recorder_of(vis: meshcat.Visualizer) -> SceneRecorder:
    if not isinstance(vis.window, SceneRecorder):
        raise TypeError("this visualizer sends to a live server; only one made by animate_cases() or "
                        "offline_visualizer() holds a recorded scene.")
    return vis.window

"""One self-contained HTML page of a recorded scene (:func:`write_html`): Meshcat's viewer script inlined, the
scene as embedded commands, a Content-Security-Policy that forbids every network request; a mesh that several
robots use is stored once. ``file.html#t=0.4`` opens it paused at t = 0.4 s."""

from __future__ import annotations

import base64
import gzip
import html
import json
import os
import re
from pathlib import Path
from typing import Sequence

import meshcat
import umsgpack

from .scene import SceneRecorder, recorder_of

#: Everything the page needs is inline; the policy makes the browser refuse any other request.
_CONTENT_SECURITY_POLICY = ("default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval'; "
                            "style-src 'unsafe-inline'; img-src data: blob:; connect-src data: blob:")

_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{csp}">
<title>{title}</title>
<style>
  body {{ margin: 0; background: #ffffff; }}
  #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
  #rh-ddp-time {{ position: fixed; top: 8px; left: 10px; font: 15px/1.3 "DejaVu Sans", sans-serif;
                  color: #202020; background: rgba(255, 255, 255, 0.75); padding: 2px 6px; border-radius: 3px;
                  font-variant-numeric: tabular-nums; pointer-events: none; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="rh-ddp-time" hidden></div>
<script>
{viewer_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  // The recorded scene, one msgpack command each, applied in order (synchronously, so the animation is set
  // after the objects it moves exist).
  // A command is either one base64 string, or a list of pieces whose bytes are joined: a string is base64 of
  // its own bytes, a number n stands for payloads[n] (a mesh file that several robots embed, stored once,
  // gzip-compressed, in base64).
  var payloads = [
{payloads}
  ];
  var commands = [
{commands}
  ];
  // The scene's box and camera angles (see camera_distance in rh_ddp/viz/camera.py), or null.
  var view = {view};
  function decode(text) {{
    var binary = atob(text);
    var bytes = new Uint8Array(binary.length);
    for (var j = 0; j < binary.length; j++) bytes[j] = binary.charCodeAt(j);
    return bytes;
  }}
  function gunzip(bytes) {{
    var stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
    return new Response(stream).arrayBuffer().then(function (buffer) {{ return new Uint8Array(buffer); }});
  }}
  function command_bytes(command, inflated) {{
    if (typeof command === "string") return decode(command);
    var pieces = command.map(function (piece) {{
      return typeof piece === "number" ? inflated[piece] : decode(piece);
    }});
    var length = pieces.reduce(function (total, piece) {{ return total + piece.length; }}, 0);
    var bytes = new Uint8Array(length), offset = 0;
    pieces.forEach(function (piece) {{ bytes.set(piece, offset); offset += piece.length; }});
    return bytes;
  }}
  function run(inflated) {{
    for (var i = 0; i < commands.length; i++) {{
      // A mesh the viewer cannot parse (three.js throws on some Collada files) must not blank the whole scene.
      try {{
        viewer.handle_command_bytearray(command_bytes(commands[i], inflated));
      }} catch (error) {{
        console.error("rh-ddp: scene command " + i + " failed: " + error);
      }}
    }}
    playing_detail();
    // file.html#t=0.4 shows the animation paused at t = 0.4 s; otherwise it plays (set_animation autoplays).
    var match = /(?:^#|&)t=([0-9]*\\.?[0-9]+)/.exec(window.location.hash);
    if (match) {{
      viewer.animator.pause();
      viewer.animator.seek(parseFloat(match[1]));
      viewer.animator.display_progress(parseFloat(match[1]));  // the controls' time field too
    }}
    if (view) {{
      frame_camera();
      show_time();
    }}
  }}
  // While the animation plays, a mesh that has a lighter level of detail (its node's "while_playing" child, hidden)
  // draws that instead; paused or seeking, its full one: software rendering's frame time grows with the triangles.
  function playing_detail() {{
    var nodes = [];
    viewer.scene.traverse(function (o) {{ if (o.name === "while_playing") nodes.push(o); }});
    var swaps = nodes.map(function (node) {{
      // meshcat's node of a mesh is a group holding the mesh and, beside it, the group of each child node
      var light = null, full = null;
      node.traverse(function (o) {{ if (!light && o.isMesh) light = o; }});
      (node.parent ? node.parent.children : []).forEach(function (o) {{ if (!full && o.isMesh) full = o; }});
      node.visible = false;
      return light && full ? {{mesh: full, full: [full.geometry, full.material],
                               light: [light.geometry, light.material]}} : null;
    }}).filter(Boolean);
    if (swaps.length === 0) return;
    var drawn = null;
    (function update() {{
      var playing = viewer.animator.playing;
      if (playing !== drawn) {{
        swaps.forEach(function (s) {{
          var use = playing ? s.light : s.full;
          s.mesh.geometry = use[0];
          s.mesh.material = use[1];
        }});
        drawn = playing;
        viewer.set_dirty();
      }}
      requestAnimationFrame(update);
    }})();
  }}
  // The camera distance that fits the scene's box in this window (Python framed it for an assumed 16:9 one);
  // again on resizing, until the user moves the camera.
  var camera_moved = false;
  function frame_camera() {{
    var aspect = window.innerWidth / Math.max(1, window.innerHeight);
    var t = Math.tan(view.field_of_view * Math.PI / 360), up = view.elevation * Math.PI / 180;
    var u = [0, -Math.cos(up), Math.sin(up)], w = [0, Math.sin(up), Math.cos(up)], h = view.half_extent;
    var distance = 0;
    [-1, 1].forEach(function (sx) {{ [-1, 1].forEach(function (sy) {{ [-1, 1].forEach(function (sz) {{
      var p = [sx * h[0], sy * h[1], sz * h[2]];
      var depth = p[1] * u[1] + p[2] * u[2];
      distance = Math.max(distance, depth + Math.abs(p[0]) / ((1 - view.margins[0]) * t * aspect),
                          depth + Math.abs(p[1] * w[1] + p[2] * w[2]) / ((1 - view.margins[1]) * t));
    }}); }}); }});
    var camera = ["Cameras", "default", "rotated", "<object>"];
    viewer.set_property(camera, "far", 10 * distance + 100);
    viewer.set_property(camera, "position", [0, distance * Math.sin(up), distance * Math.cos(up)]);
    viewer.set_dirty();
  }}
  viewer.controls.addEventListener("start", function () {{ camera_moved = true; }});
  window.addEventListener("resize", function () {{ if (view && !camera_moved) frame_camera(); }});
  // The animation's time, top left; after the motion's last step the final pose is held before the loop repeats.
  // Read from the clips themselves (all of the same length, looping together): the animator's own `time` field
  // follows playback only, not a seek.
  function show_time() {{
    var readout = document.getElementById("rh-ddp-time");
    readout.hidden = false;
    var shown = null;
    (function update() {{
      var actions = viewer.animator.actions;
      var time = actions.length > 0 ? actions[0].time : 0;
      var text = "t = " + Math.min(time, view.motion_end).toFixed(3) + " s" +
                 (time > view.motion_end + 1e-9 ? " (final pose held)" : "");
      if (text !== shown) readout.textContent = shown = text;
      requestAnimationFrame(update);
    }})();
  }}
  // Decompression is asynchronous: every payload is inflated first, then the commands run in order.
  if (payloads.length === 0) run([]);
  else Promise.all(payloads.map(function (text) {{ return gunzip(decode(text)); }})).then(run);
}})();
</script>
</body>
</html>
"""


def _viewer_js() -> str:
    path = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    # A literal "</script" inside the inlined script would end it early.
    return re.sub(r"</(script)", r"<\\/\1", path.read_text(encoding="utf-8"), flags=re.IGNORECASE)


#: A byte string in a command at least this long that occurs in more than one command is stored once in the page.
_SHARED_PAYLOAD_MIN_BYTES = 1024


def _large_payloads(value) -> list[bytes]:
    """The raw bytes of every large string, byte string or msgpack extension (meshcat's typed arrays) inside a
    decoded command: mesh files (STL as a Uint8Array, OBJ and DAE as text), texture data URLs."""
    if isinstance(value, dict):
        return [p for item in value.values() for p in _large_payloads(item)]
    if isinstance(value, (list, tuple)):
        return [p for item in value for p in _large_payloads(item)]
    raw = (value.data if isinstance(value, umsgpack.Ext) else value.encode("utf-8") if isinstance(value, str)
           else value if isinstance(value, bytes) else b"")
    return [raw] if len(raw) >= _SHARED_PAYLOAD_MIN_BYTES else []


def shared_payload_commands(commands: Sequence[bytes]) -> tuple[list[bytes], list[list[bytes | int]]]:
    """Split packed commands into pieces so that a payload several commands carry (each robot of the grid sends
    the same mesh files again) is kept once: returns ``(payloads, pieces)``, where joining a command's pieces,
    an int n standing for ``payloads[n]``, gives back its bytes exactly. A command without a repeated payload is
    one piece.

    Why at the byte level: meshcat's viewer parses every ``set_object`` on its own (three.js geometries are shared
    by uuid only within one object's JSON), so the page rebuilds each command's exact bytes and hands them to the
    viewer's own loader; what is drawn cannot change. A msgpack string, binary or extension value is its header
    followed by its raw bytes, so each payload is one contiguous run of the packed command."""
    found = [_large_payloads(umsgpack.unpackb(data)) for data in commands]
    seen_in: dict[bytes, int] = {}
    for payloads in found:
        for payload in set(payloads):
            seen_in[payload] = seen_in.get(payload, 0) + 1
    index: dict[bytes, int] = {}
    pieces_of: list[list[bytes | int]] = []
    for data, payloads in zip(commands, found):
        pieces: list[bytes | int] = []
        start = cursor = 0  # start: the first byte not yet in a piece; cursor: the end of the last payload
        for payload in payloads:  # in the order they are packed (msgpack keeps the dicts' order)
            at = data.find(payload, cursor)
            if at < 0:  # not where msgpack puts it (cannot happen for meshcat's values): keep it inline
                continue
            cursor = at + len(payload)
            if seen_in[payload] > 1:
                pieces += [data[start:at], index.setdefault(payload, len(index))]
                start = cursor
        pieces.append(data[start:])
        pieces_of.append([p for p in pieces if not isinstance(p, bytes) or p] or [b""])
    return list(index), pieces_of


def _base64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def scene_html(recorder: SceneRecorder, title: str = "rh-ddp animation", *, share_payloads: bool = True) -> str:
    """The self-contained page of a recorded scene (what :func:`write_html` writes).

    A mesh that several robots use is embedded once (see :func:`shared_payload_commands`), gzip-compressed (mesh
    files are mostly text or float arrays: ANYmal's Collada meshes shrink about 3.3 times), and the page inflates
    it with the browser's DecompressionStream; ``share_payloads=False`` embeds every command whole, as meshcat's
    own static page does (the same picture, a larger file)."""
    data = [data for _, _, data in recorder.commands]
    payloads, pieces_of = shared_payload_commands(data) if share_payloads else ([], [[d] for d in data])
    lines = []
    for pieces in pieces_of:
        if len(pieces) == 1 and isinstance(pieces[0], bytes):
            lines.append(f'    "{_base64(pieces[0])}"')
        else:
            lines.append("    [" + ", ".join(str(p) if isinstance(p, int) else f'"{_base64(p)}"' for p in pieces) + "]")
    return _PAGE.format(csp=_CONTENT_SECURITY_POLICY, title=html.escape(title), viewer_js=_viewer_js(),
                        view=json.dumps(recorder.view),
                        payloads=",\n".join(f'    "{_base64(gzip.compress(p, mtime=0))}"' for p in payloads),
                        commands=",\n".join(lines))


def write_html(path: str | os.PathLike, vis: meshcat.Visualizer, *, title: str = "rh-ddp animation",
               force: bool = True, outputs=None, create_folder: bool = False) -> Path:
    """Write the scene of ``vis`` (from :func:`animate_cases` / :func:`animate_results`) as one HTML file that plays
    offline in any browser. The file appears complete or not at all (:mod:`rh_ddp.outputs`: a temporary file in
    the same directory, then published). An existing file is replaced unless ``force`` is False (the command line
    passes its ``--force``); ``outputs``: a :class:`rh_ddp.outputs.StagedOutputs` to stage the file in, published
    with the run's other files. A missing directory raises :class:`rh_ddp.outputs.OutputFolderMissing` (a
    FileNotFoundError) unless ``create_folder``. Returns the path."""
    from ..outputs import write_atomically

    page = scene_html(recorder_of(vis), title).encode("utf-8")
    publish = write_atomically if outputs is None else outputs.add
    return publish(path, lambda handle: handle.write(page), force=force, what="HTML file", create_folder=create_folder)

"""A live Meshcat server bound to 127.0.0.1 only (:func:`start_live_viewer`, :func:`serve`).

Why the server is started here and not by ``meshcat.Visualizer()``: meshcat 0.3.2's server binds its ZeroMQ
socket to 127.0.0.1 but calls tornado's ``listen(port)`` with no address, which listens on every interface
(0.0.0.0 and ::), exposing the viewer to the network. :func:`start_live_viewer` runs the same server class with
its HTTP listener forced onto 127.0.0.1.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import selectors
import subprocess
import sys
import time

import meshcat

from .scene import recorder_of

#: The only address the live viewer listens on.
LOOPBACK = "127.0.0.1"


class LiveViewer:
    """A running Meshcat server on 127.0.0.1 (a subprocess) and a visualizer connected to it.

    ``url`` is the page to open; ``visualizer`` sends further commands to it. :meth:`close` (or leaving a ``with``
    block) stops the server. The server also exits by itself if this process dies.
    """

    def __init__(self, process: subprocess.Popen, zmq_url: str, url: str, visualizer: meshcat.Visualizer):
        self.process, self.zmq_url, self.url, self.visualizer = process, zmq_url, url, visualizer

    @property
    def pid(self) -> int:
        return self.process.pid

    def close(self, timeout: float = 5.0) -> None:
        socket = getattr(self.visualizer.window, "zmq_socket", None)
        if socket is not None and not socket.closed:
            socket.close(linger=0)
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        if self.process.stdout is not None:
            self.process.stdout.close()

    def __enter__(self) -> "LiveViewer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def start_live_viewer(vis: meshcat.Visualizer | None = None, *, port: int | None = None,
                      startup_timeout: float = 30.0) -> LiveViewer:
    """Start a Meshcat server bound to 127.0.0.1 only and send it the recorded scene of ``vis`` (if given).

    ``port`` is the HTTP port (by default the first free one from 7000, as meshcat does); the ZeroMQ port is the
    first free one from 6000, also on 127.0.0.1. Returns a :class:`LiveViewer`; close it when done.
    """
    code = f"from rh_ddp.viz.live_viewer import run_loopback_server; run_loopback_server({port!r}, {os.getpid()})"
    process = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                               stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        zmq_url, web_url = _read_server_urls(process, startup_timeout)
        import zmq
        from meshcat.visualizer import ViewerWindow

        with contextlib.redirect_stdout(io.StringIO()):  # ViewerWindow prints the URL; the caller decides
            window = ViewerWindow(zmq_url=zmq_url, start_server=False, server_args=[])
        window.zmq_socket.setsockopt(zmq.RCVTIMEO, int(1000 * startup_timeout))
        viewer = LiveViewer(process, zmq_url, web_url, meshcat.Visualizer(window=window))
    except BaseException:
        process.kill()
        process.wait()
        raise
    if vis is not None:
        try:
            for kind, path, data in recorder_of(vis).commands:
                window.zmq_socket.send_multipart([kind.encode("utf-8"), path.encode("utf-8"), data])
                window.zmq_socket.recv()
        except BaseException:
            viewer.close()
            raise
    return viewer


def _read_server_urls(process: subprocess.Popen, timeout: float) -> tuple[str, str]:
    """The 'zmq_url=' and 'web_url=' lines the server prints once it listens.

    Read from the raw descriptor: a buffered readline could swallow both lines while select() waits for more.
    """
    urls: dict[str, str] = {}
    pending = b""
    fd = process.stdout.fileno()
    deadline = time.monotonic() + timeout
    with selectors.DefaultSelector() as selector:
        selector.register(fd, selectors.EVENT_READ)
        while len(urls) < 2:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not selector.select(remaining):
                raise RuntimeError(f"the Meshcat server did not start within {timeout:g} s.")
            chunk = os.read(fd, 4096)
            if not chunk:
                process.wait()
                raise RuntimeError(f"the Meshcat server exited with status {process.returncode} before it "
                                   "listened (is the port in use?).")
            pending += chunk
            *lines, pending = pending.split(b"\n")
            for line in lines:
                key, _, value = line.decode("utf-8", "replace").strip().partition("=")
                if key in ("zmq_url", "web_url"):
                    urls[key] = value
    return urls["zmq_url"], urls["web_url"]


def run_loopback_server(port: int | None, parent_pid: int) -> None:
    """The server subprocess: meshcat's ZMQ–WebSocket bridge with every socket on 127.0.0.1."""
    import tornado.ioloop
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class LoopbackBridge(ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            # meshcat calls app.listen(port) with no address, i.e. every interface; pin it to loopback.
            app.listen = functools.partial(app.listen, address=LOOPBACK)
            return app

    bridge = LoopbackBridge(host=LOOPBACK, port=port)
    print(f"zmq_url={bridge.zmq_url}")
    print(f"web_url={bridge.web_url}", flush=True)
    # Nobody reads our output any more; a full pipe must not block the server.
    sys.stdout = sys.stderr = open(os.devnull, "w")

    def exit_if_orphaned():
        if os.getppid() != parent_pid:
            tornado.ioloop.IOLoop.current().stop()

    tornado.ioloop.PeriodicCallback(exit_if_orphaned, 1000).start()
    with contextlib.suppress(KeyboardInterrupt):
        bridge.run()


def serve(vis: meshcat.Visualizer, *, port: int | None = None, stream=None) -> None:
    """Serve ``vis`` live on 127.0.0.1 until Ctrl-C (KeyboardInterrupt), then stop the server.

    Prints the URL to ``stream`` (stderr by default, so that stdout stays free for machine-readable output).
    From another machine, tunnel the port over SSH (``ssh -L 7000:127.0.0.1:7000 host``); never expose it.
    """
    stream = sys.stderr if stream is None else stream
    # Ctrl-C may come at any moment, even while the URL is being printed: the whole session is inside the try, and
    # the context manager stops the server on the way out.
    try:
        with start_live_viewer(vis, port=port) as viewer:
            print(f"Meshcat viewer at {viewer.url}  (Ctrl-C to stop)", file=stream, flush=True)
            while viewer.process.poll() is None:
                time.sleep(0.2)
    except KeyboardInterrupt:
        print("stopping the Meshcat viewer", file=stream, flush=True)
        return
    raise RuntimeError(f"the Meshcat server stopped unexpectedly (status {viewer.process.returncode}).")

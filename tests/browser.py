"""Headless Chromium for the browser tests: a screenshot of a page, and a page driven through the DevTools protocol.

Under CI (CI=true) a missing Chromium is a failure, elsewhere a skip (the ``chromium`` fixture of each test file
calls :func:`chromium_or_skip`).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--disable-quic", "--no-first-run"]


def chromium_or_skip() -> str:
    path = shutil.which("chromium")
    if path is None:
        message = "Debian's chromium is not installed (.ci/run installs it)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message)
        pytest.skip(message)
    return path


#: Headless Chromium here sometimes never writes its screenshot and hangs (on a loaded 2-core machine, about one run
#: in two at worst, whatever the page): a run that has not finished in this many seconds is stopped, with every
#: process it started, and tried again, up to SCREENSHOT_ATTEMPTS times.
SCREENSHOT_SECONDS = 60
SCREENSHOT_ATTEMPTS = 4


def screenshot(chromium: str, html: Path, fragment: str = "", budget_ms: int = 500,
               window: tuple[int, int] = (960, 540)) -> np.ndarray:
    """Render ``html`` headless and return the picture as an (h, w, 3) int array."""
    import signal

    from PIL import Image

    for _ in range(SCREENSHOT_ATTEMPTS):
        with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:  # Chromium's helpers may outlive it
            png = Path(profile) / "shot.png"
            run = subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}/user",
                                    f"--window-size={window[0]},{window[1]}", f"--screenshot={png}",
                                    f"--virtual-time-budget={budget_ms}", html.resolve().as_uri() + fragment],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
            try:
                code = run.wait(timeout=SCREENSHOT_SECONDS)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(run.pid, signal.SIGKILL)  # the renderer and GPU processes too
                run.wait()
                continue
            if code != 0:
                raise subprocess.CalledProcessError(code, chromium)
            return np.asarray(Image.open(png).convert("RGB")).astype(int)
    pytest.fail(f"headless Chromium did not render {html.name} in {SCREENSHOT_ATTEMPTS} attempts of "
                f"{SCREENSHOT_SECONDS} s")


class Page:
    """A page open in headless Chromium: :meth:`evaluate` runs JavaScript in it and returns the value."""

    def __init__(self, connection):
        self._connection = connection
        self._next_id = 0

    async def call(self, method: str, **params) -> dict:
        self._next_id += 1
        self._connection.write_message(json.dumps({"id": self._next_id, "method": method, "params": params}))
        while True:
            message = json.loads(await self._connection.read_message())
            if message.get("id") == self._next_id:
                return message.get("result", {})

    async def evaluate(self, expression: str):
        result = await self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return result.get("result", {}).get("value")

    async def wait_for(self, expression: str, timeout: float = 60.0, what: str = "the page did not get ready"):
        deadline = time.monotonic() + timeout
        while not await self.evaluate(expression):
            assert time.monotonic() < deadline, what
            await asyncio.sleep(0.2)


@contextlib.asynccontextmanager
async def open_page(chromium: str, url: str, window: tuple[int, int] = (960, 540)):
    """Open ``url`` in headless Chromium with a ``window`` (width, height) CSS-pixel viewport and yield a
    :class:`Page` (tornado, a meshcat dependency, is the WebSocket client); Chromium is stopped on the way out."""
    import tornado.websocket

    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:  # Chromium's helpers may outlive it
        process = subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                                    f"--window-size={window[0]},{window[1]}", "--remote-debugging-address=127.0.0.1",
                                    "--remote-debugging-port=0", "about:blank"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            port_file = Path(profile) / "DevToolsActivePort"
            deadline = time.monotonic() + 30
            while not (port_file.exists() and port_file.read_text().count("\n") >= 1):
                assert time.monotonic() < deadline, "Chromium did not open its DevTools port"
                await asyncio.sleep(0.1)
            port = int(port_file.read_text().splitlines()[0])
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as response:
                target = next(t for t in json.load(response) if t["type"] == "page")
            connection = await tornado.websocket.websocket_connect(target["webSocketDebuggerUrl"],
                                                                   max_message_size=1 << 26)
            page = Page(connection)
            # --window-size is the headless window's outer size (the page gets less): set the viewport itself.
            await page.call("Emulation.setDeviceMetricsOverride", width=window[0], height=window[1],
                            deviceScaleFactor=1, mobile=False)
            await page.call("Page.navigate", url=url)
            try:
                yield page
            finally:
                connection.close()
        finally:
            process.terminate()
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()

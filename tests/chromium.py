"""A small headless-Chromium driver for the browser tests, over the DevTools protocol (CDP).

Why not ``chromium --screenshot --virtual-time-budget``: with software WebGL the virtual-time
budget makes Chromium render every frame of the budget (150 frames for 2.5 s) before it writes
the picture, which took 6-35 s here and more than 150 s on a busy CI machine. Over CDP the page
runs in real time and the picture is taken as soon as the page has loaded and drawn a few frames.

One browser is started per :class:`Chromium` (a fresh profile in a temporary folder, its own
process group, killed on exit); each :meth:`Chromium.screenshot` opens a new tab.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import websocket  # websocket-client

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars", "--mute-audio", "--enable-unsafe-swiftshader"]


def find_chromium() -> str | None:
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    return "/usr/bin/chromium" if os.access("/usr/bin/chromium", os.X_OK) else None


class BrowserError(RuntimeError):
    """Chromium did not start, or a page did not load or draw in time (message has its log)."""


class Chromium:
    """Headless Chromium driven over CDP; use as a context manager."""

    def __init__(self, executable: str, *, start_timeout: float = 60.0) -> None:
        self._dir = Path(tempfile.mkdtemp(prefix="wbcvfi-chromium-"))
        self._log = open(self._dir / "chromium.log", "wb")  # noqa: SIM115 (closed in close())
        cmd = [executable, *FLAGS, f"--user-data-dir={self._dir / 'profile'}", "--remote-debugging-port=0",
               "about:blank"]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                      stderr=self._log, start_new_session=True)
        port_file = self._dir / "profile" / "DevToolsActivePort"
        deadline = time.monotonic() + start_timeout
        while not (port_file.is_file() and len(port_file.read_text().split()) >= 2):
            if self._proc.poll() is not None or time.monotonic() > deadline:
                self.close()
                raise BrowserError(f"Chromium did not open its DevTools port: {self.log_tail()}")
            time.sleep(0.05)
        port, path = port_file.read_text().split()[:2]
        self._ws = websocket.create_connection(f"ws://127.0.0.1:{port}{path}", timeout=start_timeout,
                                               suppress_origin=True)
        self._next_id = 0
        self.last_value: object = None

    # ----------------------------------------------------------------------------- protocol
    def _send(self, method: str, params: dict | None = None, *, session: str | None = None,
              timeout: float = 60.0) -> dict:
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session is not None:
            message["sessionId"] = session
        self._ws.send(json.dumps(message))
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise BrowserError(f"no answer to {method} within {timeout} s: {self.log_tail()}")
            self._ws.settimeout(remaining)
            try:
                reply = json.loads(self._ws.recv())
            except websocket.WebSocketTimeoutException:
                continue
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise BrowserError(f"{method} failed: {reply['error']}")
                return reply.get("result", {})

    def screenshot(self, url: str, out: Path | None, *, size: tuple[int, int] = (960, 600), frames: int = 10,
                   timeout: float = 240.0, script: str | None = None, evaluate: str | None = None,
                   errors: list[str] | None = None) -> Path | None:
        """PNG of ``url`` at ``size`` (w, h) once it has loaded and drawn ``frames`` frames.

        ``script``: JavaScript run (awaited if it returns a promise) once the page has drawn, then
        ``frames`` more frames are drawn before the picture. ``evaluate``: an expression whose JSON
        value is stored in :attr:`last_value` (after the picture). ``errors``: gets the page's
        uncaught errors (``window.onerror``). ``out=None``: no picture.
        """
        target = self._send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self._send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        wait = ("new Promise(done => { const go = () => { let n = 0; const f = () => "
                f"(++n >= {frames} ? done(n) : requestAnimationFrame(f)); requestAnimationFrame(f); }};"
                " if (document.readyState === 'complete') go(); else addEventListener('load', go); })")
        try:
            self._send("Emulation.setDeviceMetricsOverride", {"width": size[0], "height": size[1],
                       "deviceScaleFactor": 1, "mobile": False}, session=session)
            self._send("Page.addScriptToEvaluateOnNewDocument", {"source": (
                "window.__errors = []; addEventListener('error', e => window.__errors.push(String(e.message)));")},
                session=session)
            self._send("Page.navigate", {"url": url}, session=session, timeout=timeout)
            self._send("Runtime.evaluate", {"expression": wait, "awaitPromise": True}, session=session,
                       timeout=timeout)
            if script is not None:
                self._eval(f"Promise.resolve((() => {{ {script} }})()).then(() => {wait})", session, timeout)
            if out is not None:
                data = self._send("Page.captureScreenshot", {"format": "png"}, session=session, timeout=timeout)
                out.write_bytes(base64.b64decode(data["data"]))
            if evaluate is not None:
                self.last_value = self._eval(evaluate, session, timeout)
            if errors is not None:
                errors += self._eval("window.__errors", session, timeout) or []
            return out
        finally:
            with contextlib.suppress(Exception):
                self._send("Target.closeTarget", {"targetId": target}, timeout=30)

    def _eval(self, expression: str, session: str, timeout: float) -> object:
        reply = self._send("Runtime.evaluate", {"expression": expression, "awaitPromise": True, "returnByValue": True},
                           session=session, timeout=timeout)
        if "exceptionDetails" in reply:
            raise BrowserError(f"{expression[:80]!r} failed: {reply['exceptionDetails']}")
        return reply.get("result", {}).get("value")

    def log_tail(self, chars: int = 1500) -> str:
        self._log.flush()
        return (self._dir / "chromium.log").read_text(errors="replace")[-chars:]

    # ----------------------------------------------------------------------------- lifetime
    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._ws.close()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self._proc.pid, signal.SIGKILL)  # our browser's own process group only
        self._proc.wait()
        self._log.close()
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""Live meshcat viewing: :class:`LiveSession` (``wbcvfi run ... --view``) and :func:`view_run`
(``wbcvfi view RUN_DIR``).

A session starts a meshcat server (``python -m wbcvfi.viz.meshcat_server``: meshcat's own, with
the request after ``wait`` answered and the web port bound to 127.0.0.1 too; ZMQ port 6000+, web
port 7000+) or connects to a running one (``zmq_url="tcp://127.0.0.1:6000"``, meshcat's own works),
draws one robot instance per case with the same scene tree as ``replay.html``
(:mod:`wbcvfi.viz.meshcat_scene`) and streams configurations to it. Open :attr:`LiveSession.url`
in a browser; the server keeps the scene, so a browser opened later sees the current state.

A server the session started ends with it on every path: :meth:`LiveSession.close` (also at
interpreter exit), SIGTERM (turned into ``SystemExit`` while the session is open, so ``finally``
blocks run) and even SIGKILL of this process (the server watches its parent).
"""

from __future__ import annotations

import atexit
import contextlib
import io
import os
import queue
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import zmq

from wbcvfi.errors import UnknownNameError, WbcvfiError
from wbcvfi.robots import Robot
from wbcvfi.viz.meshcat_server import DEFAULT_HOST
from wbcvfi.viz.meshcat_scene import (SCENE_ROOT, GeometryKind, Layout, add_env_object, build_scene, env_object,
                                      env_objects, meshcat, pose_matrix)
from wbcvfi.viz.run_files import load_run

#: How long a ZMQ request to the server may take before it counts as dead (s).
REQUEST_TIMEOUT = 10.0


class MeshcatServerError(WbcvfiError, RuntimeError):
    """The meshcat server could not be started or stopped answering."""


def start_meshcat_server(timeout: float = 20.0, host: str = DEFAULT_HOST) -> tuple[subprocess.Popen[bytes], str, str]:
    """Start a meshcat server (:mod:`wbcvfi.viz.meshcat_server`) on ``host``; returns (process, zmq_url, web_url).

    Both ports bind to ``host`` (default 127.0.0.1; "0.0.0.0" for every interface). Raises
    :class:`MeshcatServerError` (with the server's stderr) when it does not report both URLs
    within ``timeout`` seconds.
    """
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen([sys.executable, "-u", "-m", "wbcvfi.viz.meshcat_server", "--host", host,
                             "--parent", str(os.getpid())],  # the server also ends when this process dies
                            stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=log, start_new_session=True)
    lines: queue.Queue[str | None] = queue.Queue()

    def drain() -> None:  # keeps reading so the pipe never fills
        assert proc.stdout is not None
        for raw in proc.stdout:
            lines.put(raw.decode("utf-8", "replace").strip())
        lines.put(None)

    threading.Thread(target=drain, daemon=True).start()
    urls: dict[str, str] = {}
    deadline = time.monotonic() + timeout
    while len(urls) < 2:
        try:
            line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            line = None
        if line is None:
            stop_process(proc)
            log.seek(0)
            err = log.read().decode("utf-8", "replace")[-2000:]
            raise MeshcatServerError(f"meshcat-server did not start within {timeout:g} s "
                                     f"(exit code {proc.poll()}); stderr:\n{err}")
        key, _, value = line.partition("=")
        if key in ("zmq_url", "web_url"):
            urls[key] = value
    return proc, urls["zmq_url"], urls["web_url"]


def stop_process(proc: subprocess.Popen[bytes], timeout: float = 5.0) -> None:
    """Terminate ``proc`` (kill it if it does not exit within ``timeout`` s)."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout)


class _Window(meshcat.visualizer.ViewerWindow):
    """meshcat's window whose ZMQ requests time out instead of hanging on a dead server."""

    def __init__(self, zmq_url: str, timeout: float) -> None:
        self.timeout_ms = int(1000 * timeout)
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL itself
            super().__init__(zmq_url, False, [])

    def connect_zmq(self) -> None:
        old = getattr(self, "zmq_socket", None)
        if old is not None:  # meshcat reconnects once after asking the URL; do not leak sockets
            old.close(linger=0)
        super().connect_zmq()
        self.zmq_socket.setsockopt(zmq.RCVTIMEO, self.timeout_ms)
        self.zmq_socket.setsockopt(zmq.LINGER, 0)


class LiveSession:
    """A live meshcat viewer of one robot instance per case.

    Args:
        robot: the robot drawn for every case.
        cases: case names (one robot instance each, laid out as in ``replay.html``).
        obstacles: environment-object specs (:mod:`wbcvfi.viz.meshcat_scene`): one list for
            every case, or case -> list.
        zmq_url: connect to this running server instead of starting one.
        geometry, layout, spacing: as in :func:`wbcvfi.viz.replay.write_replay_html`.
        max_fps: :meth:`display` drops updates that come faster than this (per case).
        clear: first delete what earlier sessions drew on the server (``/meshcat/wbcvfi``).
        labels: the text floating above each case's robot (case -> text; default the case name).
        host: address a started server binds its ZMQ and web ports to (default 127.0.0.1,
            this machine only; "0.0.0.0" for every interface).
        timeout: seconds to wait for a started server.
        request_timeout: seconds a server may take to answer a request before
            :class:`MeshcatServerError` is raised.
        quiet: do not print the viewer URL.
    """

    def __init__(self, robot: Robot, *, cases: Sequence[str] = ("robot",),
                 obstacles: Sequence[Any] | Mapping[str, Sequence[Any]] | None = None, zmq_url: str | None = None,
                 geometry: GeometryKind = "visual", layout: Layout = "side_by_side", spacing: float | None = None,
                 max_fps: float = 30.0, clear: bool = True, labels: Mapping[str, str] | None = None,
                 host: str = DEFAULT_HOST, timeout: float = 20.0, request_timeout: float = REQUEST_TIMEOUT,
                 quiet: bool = False) -> None:
        self.robot = robot
        self.request_timeout = float(request_timeout)
        self.vis: meshcat.Visualizer | None = None
        self.max_fps = float(max_fps)
        self._proc: subprocess.Popen[bytes] | None = None
        self._old_sigterm: Any = None
        if zmq_url is None:
            self._proc, zmq_url, _ = start_meshcat_server(timeout, host)
            atexit.register(self.close)
            self._catch_sigterm()
        self.zmq_url = zmq_url
        try:
            try:
                self.vis = meshcat.Visualizer(window=_Window(zmq_url, self.request_timeout))
            except zmq.Again as exc:
                raise MeshcatServerError(f"no meshcat server answers at {zmq_url}") from exc
            self.url: str = self.vis.url()
            if clear:
                self._call(self.vis[SCENE_ROOT].delete)
            self.scene = self._call(build_scene, self.vis, robot, list(cases), obstacles=obstacles,
                                    geometry=geometry, layout=layout, spacing=spacing,
                                    labels=True if labels is None else labels)
        except BaseException:
            self.close()
            raise
        self.cases = {c.name: c for c in self.scene.cases}
        self._last: dict[str, float] = {}
        if not quiet:
            print(f"meshcat viewer: {self.url}", flush=True)

    def _catch_sigterm(self) -> None:
        """SIGTERM raises SystemExit (so ``finally`` blocks and :meth:`close` run) while this session is open."""
        if threading.current_thread() is not threading.main_thread():
            return
        if signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, None):
            return  # someone else handles it

        def on_sigterm(signum: int, frame: Any) -> None:
            raise SystemExit(128 + signum)

        self._old_sigterm = signal.signal(signal.SIGTERM, on_sigterm)

    @property
    def started_server(self) -> bool:
        """True when this session started (and :meth:`close` will stop) the server."""
        return self._proc is not None

    @property
    def server_process(self) -> subprocess.Popen[bytes] | None:
        """The server process this session started, if any."""
        return self._proc

    def _call(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        if self.vis is None:
            raise MeshcatServerError("this live session is closed")
        try:
            return fn(*args, **kwargs)
        except zmq.Again as exc:
            self.vis.window.connect_zmq()  # a REQ socket is unusable after a timeout
            raise MeshcatServerError(f"meshcat server at {self.zmq_url} did not answer "
                                     f"within {self.request_timeout:g} s") from exc

    def _case(self, case: str | None) -> Any:
        name = next(iter(self.cases)) if case is None else case
        if name not in self.cases:
            raise UnknownNameError("case", name, self.cases, where="this live session")
        return self.cases[name]

    def display(self, q: np.ndarray, case: str | None = None, *, force: bool = False) -> bool:
        """Show configuration ``q`` (nq,) for ``case`` (default: the first case).

        Returns False (and sends nothing) when the previous update of that case is less than
        ``1 / max_fps`` s old, unless ``force``.
        """
        target = self._case(case)
        now = time.perf_counter()
        if not force and now - self._last.get(target.name, -np.inf) < 1.0 / self.max_fps:
            return False
        self._call(target.robot.display, q)
        self._last[target.name] = now
        return True

    def update_obstacle(self, name: str, pose: Any, case: str | None = None) -> None:
        """Move environment object ``name`` to ``pose`` (any format of :func:`pose_matrix`).

        ``case=None``: in every case that has such an object.
        """
        targets = list(self.cases.values()) if case is None else [self._case(case)]
        targets = [c for c in targets if name in c.env]
        if not targets:
            raise UnknownNameError("environment object", name,
                                   {n for c in self.cases.values() for n in c.env}, where="this live session")
        T = pose_matrix(pose)
        for c in targets:
            self._call(c.vis["env"][name].set_transform, T)

    def set_obstacle(self, name: str, shape: Mapping[str, Any], pose: Any = None, case: str | None = None) -> None:
        """Draw environment object ``name`` (spec ``shape`` at ``pose``) or move it if already drawn.

        ``shape``: an environment-object spec without name (e.g. ``{"type": "sphere", "radius": 0.1}``);
        it is (re)drawn only when it changes, so calling this every frame is cheap.
        ``case=None``: in every case.
        """
        spec = {**shape, "name": name}
        if pose is not None:
            spec.pop("trajectory", None)
            spec["pose"] = pose
        obj = env_object(spec)
        for c in list(self.cases.values()) if case is None else [self._case(case)]:
            old = c.env.get(obj.name)
            if (old is not None and old.kind == obj.kind and np.array_equal(old.size, obj.size)
                    and np.array_equal(old.color, obj.color)):
                self._call(c.vis["env"][obj.name].set_transform, obj.pose)
            else:
                self._call(add_env_object, c.vis["env"], obj)
            c.env[obj.name] = obj

    def browsers(self) -> int | None:
        """How many browsers show the scene now; None when the server cannot tell (meshcat's own)."""
        answer = self._call(self._request, b"browsers")
        return int(answer) if answer.isdigit() else None

    def _request(self, message: bytes) -> str:
        assert self.vis is not None
        self.vis.window.zmq_socket.send(message)
        return self.vis.window.zmq_socket.recv().decode("utf-8", "replace")

    def wait_for_browser(self, timeout: float | None = None) -> bool:
        """Block until a browser shows the scene (``timeout`` s, None = forever); True if one did.

        With the server of :mod:`wbcvfi.viz.meshcat_server` this polls its ``browsers`` count, so
        giving up leaves the server usable. meshcat's own server only has the blocking ``wait``:
        there a timeout leaves that server unable to answer until a browser connects.
        """
        if self.vis is None:
            raise MeshcatServerError("this live session is closed")
        deadline = None if timeout is None else time.monotonic() + timeout
        count = self.browsers()
        if count is not None:
            while count == 0:
                if deadline is not None and time.monotonic() >= deadline:
                    return False
                time.sleep(0.05)
                count = self.browsers()
            return True
        sock = self.vis.window.zmq_socket
        sock.setsockopt(zmq.RCVTIMEO, -1 if timeout is None else int(1000 * timeout))
        try:
            self.vis.wait()
        except zmq.Again:
            self.vis.window.connect_zmq()  # a new socket, with the request timeout
            return False
        # meshcat's own server answers "wait" outside its ZMQ stream handler and then never reads the
        # next request of this socket (wbcvfi.viz.meshcat_server, fix 1); a new socket is read.
        self.vis.window.connect_zmq()
        return True

    def wait_for_browser_or_enter(self, stream: Any = sys.stdout) -> str:
        """Wait for a browser when stdin is a terminal (Enter skips the wait); returns what ended it.

        ``"browser"``, ``"enter"``, or ``"no-tty"`` (stdin is not a terminal: no wait, a message says so).
        """
        if not _stdin_is_tty():
            print(f"stdin is not a terminal: not waiting for a browser (viewer at {self.url})", file=stream, flush=True)
            return "no-tty"
        print(f"open {self.url} in a browser; the run starts when it shows the scene (Enter: start now)",
              file=stream, flush=True)
        while not self.wait_for_browser(timeout=0.25):
            if select.select([sys.stdin], [], [], 0)[0]:
                sys.stdin.readline()
                return "enter"
        return "browser"

    def hold(self, stream: Any = sys.stdout) -> bool:
        """Keep the viewer up until Enter or Ctrl-C when stdin is a terminal; True if it waited.

        Without a terminal nothing could end the wait, so it returns at once (with a message).
        """
        if not _stdin_is_tty():
            print("stdin is not a terminal: closing the viewer now", file=stream, flush=True)
            return False
        print(f"the viewer stays at {self.url}; press Enter or Ctrl-C to close it", file=stream, flush=True)
        try:
            sys.stdin.readline()
        except KeyboardInterrupt:
            pass
        return True

    def static_html(self) -> str:
        """The server's self-contained snapshot of the current scene (meshcat's ``static_html``)."""
        return str(self._call(self.vis.static_html))

    def close(self) -> None:
        """Disconnect, and stop the server if this session started it (idempotent)."""
        vis = self.vis
        if vis is not None:
            vis.window.zmq_socket.close(linger=0)
            self.vis = None
        if self._proc is not None:
            stop_process(self._proc)
            self._proc = None
            atexit.unregister(self.close)
        if self._old_sigterm is not None and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, self._old_sigterm)
            self._old_sigterm = None

    def __enter__(self) -> LiveSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _stdin_is_tty() -> bool:
    try:
        return sys.stdin is not None and sys.stdin.isatty()
    except (AttributeError, ValueError, OSError):  # closed, or replaced (pytest's capture)
        return False


# --------------------------------------------------------------------------------- playback
@dataclass(frozen=True)
class PlaybackStats:
    """What :func:`play` did: updates sent, wall-clock time (s), simulated time covered (s)."""

    updates: int
    wall_time: float
    sim_time: float


def play(session: LiveSession, trajectories: Mapping[str, tuple[np.ndarray, np.ndarray]], *,
         obstacles: Mapping[str, Sequence[Any]] | None = None, speed: float = 1.0,
         loop: bool = False) -> PlaybackStats:
    """Stream the case trajectories (``case -> (t, q)``) to ``session`` at ``speed`` x real time.

    Moving obstacles (case -> specs with trajectories; default: those the session was built
    with) are updated too, where the session has an object of that name. Updates are sent at
    up to ``max_fps``; with ``loop`` playback starts over at the end (until interrupted).
    """
    if not speed > 0:
        raise ValueError(f"speed must be > 0, got {speed}")
    t0 = min(float(t[0]) for t, _ in trajectories.values())
    t_end = max(float(t[-1]) for t, _ in trajectories.values())
    if obstacles is None:
        obstacles = {c.name: list(c.env.values()) for c in session.cases.values()}
    moving = [(case, obj) for case, specs in obstacles.items() if case in session.cases
              for obj in env_objects(specs) if obj.times is not None and obj.name in session.cases[case].env]
    updates, begin = 0, time.perf_counter()
    start = begin
    while True:
        sim = min(t0 + (time.perf_counter() - start) * speed, t_end)
        for case, (t, q) in trajectories.items():
            i = int(np.clip(np.searchsorted(t, sim, side="right") - 1, 0, len(t) - 1))
            session.display(q[i], case, force=True)
        for case, obj in moving:
            session.update_obstacle(obj.name, obj.pose_at(sim), case)
        updates += 1
        if sim >= t_end:
            if not loop:
                break
            start = time.perf_counter()
        time.sleep(max(0.0, 1.0 / session.max_fps - (time.perf_counter() - begin) % (1.0 / session.max_fps)))
    return PlaybackStats(updates, time.perf_counter() - begin, t_end - t0)


def view_run(run_dir: str | os.PathLike[str], *, speed: float = 1.0, loop: bool = False,
             cases: Sequence[str] | None = None, zmq_url: str | None = None, geometry: GeometryKind = "visual",
             robot: Robot | str | None = None, wait_for_browser: bool | None = None, hold: bool | None = None,
             session: LiveSession | None = None, max_fps: float = 30.0, host: str = DEFAULT_HOST) -> PlaybackStats:
    """Replay a finished run (``RUN_DIR/timeseries.npz`` + ``metrics.json``) in a live viewer.

    The run-directory format is described in :func:`wbcvfi.viz.run_files.load_run`. A server is
    started (and stopped at the end) unless ``zmq_url`` or an open ``session`` is given.
    ``wait_for_browser``: start playing once a browser shows the scene (default: unless a
    ``session`` is given); ``hold``: after playing, keep the server this call started until
    Ctrl-C (default: when it started one). So ``view_run(RUN_DIR)`` suits the command line
    and ``view_run(RUN_DIR, session=s)`` returns when done. Ctrl-C ends quietly; the server this
    call started ends on every exit path (Ctrl-C, SIGTERM, an error). ``host``: the address a
    started server binds to (default 127.0.0.1).
    """
    run = load_run(run_dir, robot=robot)
    names = list(run.trajectories) if cases is None else list(cases)
    for name in names:
        if name not in run.trajectories:
            raise UnknownNameError("case", name, run.trajectories, where=f"run {run.run_dir}")
    trajectories = {c: run.trajectories[c] for c in names}
    own = session is None
    wait_for_browser = own if wait_for_browser is None else wait_for_browser
    hold = (own and zmq_url is None) if hold is None else hold
    if session is None:
        session = LiveSession(run.get_robot(), cases=names, obstacles={c: run.obstacles.get(c, []) for c in names},
                              zmq_url=zmq_url, geometry=geometry, max_fps=max_fps, host=host)
    stats = PlaybackStats(0, 0.0, 0.0)
    try:
        if wait_for_browser:
            print("waiting for a browser to open the viewer ...", flush=True)
            session.wait_for_browser()
        stats = play(session, trajectories, obstacles=run.obstacles, speed=speed, loop=loop)
        if hold:
            print(f"replay done ({stats.sim_time:.2f} s, {stats.updates} updates); the viewer stays at {session.url} until Ctrl-C", flush=True)
        while hold:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        if own:
            session.close()
    return stats

"""The live viewer against the real meshcat server and a real websocket client (issue 9 §3).

* The first ``display()`` after ``wait_for_browser()`` is answered (meshcat 0.3.2's own server
  leaves it unread: :mod:`wbcvfi.viz.meshcat_server`, fix 1), and what it sends reaches the browser.
* Both ports listen on 127.0.0.1 only (read from /proc/net/tcp).
* The server ends on every exit path of a process that started it: normal exit, an exception,
  SIGTERM, Ctrl-C (SIGINT), even SIGKILL (the server watches its parent); nothing keeps the ports.
* ``wbcvfi run --view``: without a terminal it neither waits for a browser nor holds, saying so;
  on a terminal (a pty) Enter starts the run and Enter closes the viewer after it.
* The live scene of a run draws the environment and labels each robot "robot: case".
"""

from __future__ import annotations

import base64
import os
import re
import select
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
import umsgpack
import websocket  # websocket-client

from sigint import default_sigint
from wbcvfi.robots import load_robot
from wbcvfi.viz.live import LiveSession, MeshcatServerError

#: Every test that starts a meshcat server runs in one xdist worker (this group in test_viz.py and
#: test_replay_browser.py too): a port checked free after a server ended is not taken by a parallel one.
pytestmark = pytest.mark.xdist_group("meshcat")
ROOT = Path(__file__).resolve().parents[1]
WBCVFI = str(Path(sys.executable).with_name("wbcvfi"))


def _ports(url: str, zmq_url: str) -> tuple[int, int]:
    return int(url.split(":")[2].split("/")[0]), int(zmq_url.rsplit(":", 1)[1])


def _listeners(port: int) -> list[str]:
    """Local addresses listening on TCP ``port`` (IPv4 and IPv6), from /proc/net/tcp*."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hexport = local.split(":")
            if state == "0A" and int(hexport, 16) == port:  # 0A: LISTEN
                found.append(addr)
    return found


def _servers_of(parent: int) -> list[int]:
    """Live (non-zombie) meshcat servers started by process ``parent`` (``--parent PID`` on their command line)."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
            state = (proc / "stat").read_text().split(")")[1].split()[0]
        except OSError:
            continue
        if b"wbcvfi.viz.meshcat_server" in argv and b"--parent" in argv and state != "Z":
            if argv[argv.index(b"--parent") + 1] == str(parent).encode():
                found.append(int(proc.name))
    return found


def _released(ports: list[int] | tuple[int, ...], parent: int, timeout: float = 10.0) -> bool:
    """No server of ``parent`` is left, and none of ``ports`` is held by one (other people's servers
    may take the same port numbers at once on a shared machine: only ours count)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not _servers_of(parent):
            return True
        time.sleep(0.1)
    return not any(_listeners(p) for p in ports)


def _gone(pid: int, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        if Path(f"/proc/{pid}/stat").read_text().split(")")[1].split()[0] == "Z":  # a zombie holds nothing
            return True
        time.sleep(0.1)
    return False


class _Browser:
    """A websocket client that connects to the viewer after ``delay`` s and collects binary frames."""

    def __init__(self, port: int, delay: float) -> None:
        self.received: list[bytes] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, args=(port, delay), daemon=True)
        self.thread.start()

    def _run(self, port: int, delay: float) -> None:
        if self.stop.wait(delay):
            return
        ws = websocket.create_connection(f"ws://127.0.0.1:{port}/", timeout=10)
        ws.settimeout(0.2)
        deadline = time.monotonic() + 20
        try:
            while time.monotonic() < deadline and not self.stop.is_set():
                try:
                    self.received.append(ws.recv())
                except websocket.WebSocketTimeoutException:
                    continue
                except websocket.WebSocketConnectionClosedException:
                    return
        finally:
            ws.close()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(10)


def _paths(frames: list[bytes]) -> list[str]:
    return [umsgpack.unpackb(f).get("path", "") for f in frames if isinstance(f, bytes)]


@pytest.fixture(scope="module")
def chain():
    return load_robot("chain", n=3)


def _session(robot, **kwargs) -> LiveSession:
    try:
        return LiveSession(robot, geometry="collision", quiet=True, timeout=30, **kwargs)
    except MeshcatServerError as exc:  # pragma: no cover - environment problem, not a code path
        pytest.skip(f"the meshcat server could not start here: {exc}")


def test_first_display_after_a_browser_connects_is_answered(chain):
    with _session(chain, cases=["a"], request_timeout=3) as s:
        web, _ = _ports(s.url, s.zmq_url)
        browser = _Browser(web, 0.5)
        received = browser.received
        tic = time.monotonic()
        assert s.wait_for_browser(timeout=10)
        assert 0.4 < time.monotonic() - tic < 5
        tic = time.monotonic()
        assert s.display([0.3, 0.2, 0.1], force=True)  # timed out after 10 s with meshcat's server
        assert time.monotonic() - tic < 1.0
        deadline = time.monotonic() + 5
        joint = chain.model.names[chain.model.njoints - 1]
        while time.monotonic() < deadline and not any(p.endswith(f"/a/robot/{joint}") for p in _paths(received)[-5:]):
            time.sleep(0.05)
        paths = _paths(received)
        assert any("/meshcat/wbcvfi/a/robot/" in p for p in paths[:-3]), "the browser got no scene on connecting"
        assert paths and paths[-1].endswith(f"/a/robot/{joint}"), "the display update did not reach the browser"
        s.vis.wait()  # meshcat's own "wait" command, answered by our server through its stream (fix 1)
        tic = time.monotonic()
        assert s.display([0.1, 0.2, 0.3], force=True)
        assert time.monotonic() - tic < 1.0
        assert s.browsers() == 1
        browser.close()


def test_giving_up_waiting_leaves_the_server_usable(chain):
    with _session(chain, cases=["a"], request_timeout=3) as s:
        tic = time.monotonic()
        assert not s.wait_for_browser(timeout=0.3)
        assert 0.3 <= time.monotonic() - tic < 2 and s.browsers() == 0
        tic = time.monotonic()
        assert s.display([0.3, 0.2, 0.1], force=True)
        assert time.monotonic() - tic < 1.0


def test_stock_meshcat_server_needs_a_new_socket_after_wait(chain, tmp_path):
    """The cause, shown on meshcat's own server: the request after "wait" is never read on that socket."""
    with socket.socket() as sock:  # a free port for meshcat's ZMQ socket
        sock.bind(("127.0.0.1", 0))
        url = f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    proc = subprocess.Popen([sys.executable, "-u", "-m", "meshcat.servers.zmqserver", "--zmq-url", url],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        assert select.select([proc.stdout], [], [], 20)[0], "meshcat's server did not start"
        proc.stdout.readline()  # zmq_url=...
        web = int(proc.stdout.readline().decode().strip().split(":")[2].split("/")[0])
        raw = LiveSession(chain, cases=["b"], zmq_url=url, geometry="collision", quiet=True, request_timeout=1)
        browser = _Browser(web, 0.3)
        raw.vis.wait()  # meshcat's own wait: the server answers it from a timer, outside its stream handler
        with pytest.raises(MeshcatServerError, match="did not answer within 1 s"):
            raw.display([0.2, 0.2, 0.2], force=True)  # meshcat 0.3.2's bug; if this passes, meshcat was fixed
        raw.close()
        with LiveSession(chain, cases=["b"], zmq_url=url, geometry="collision", quiet=True, request_timeout=3) as s:
            assert s.wait_for_browser(timeout=10)  # the browser is already there
            tic = time.monotonic()
            assert s.display([0.1, 0.1, 0.1], force=True)  # our session reconnects after "wait"
            assert time.monotonic() - tic < 1.0
    finally:
        browser.close() if "browser" in locals() else None
        proc.terminate()
        proc.wait(10)


def test_ports_listen_on_localhost_only(chain):
    with _session(chain) as s:
        for port in _ports(s.url, s.zmq_url):
            listeners = _listeners(port)
            assert listeners and all(a == "0100007F" for a in listeners), (port, listeners)  # 127.0.0.1


def test_server_ends_when_a_session_block_raises(chain):
    with pytest.raises(RuntimeError, match="boom"):
        with _session(chain) as s:
            proc, ports = s.server_process, _ports(s.url, s.zmq_url)
            raise RuntimeError("boom")
    assert proc.poll() is not None and _gone(proc.pid) and ports  # the process holding the ports has ended


_CHILD = textwrap.dedent("""
    import sys, time
    from wbcvfi.robots import load_robot
    from wbcvfi.viz.live import LiveSession
    s = LiveSession(load_robot("chain", n=3), geometry="collision", quiet=True)
    print(s.server_process.pid, s.url, s.zmq_url, flush=True)
    if sys.argv[1] == "exit":
        sys.exit(0)
    time.sleep(60)
""")


@pytest.mark.parametrize("how", ["exit", signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_no_orphan_server_on_any_exit_path(how):
    child = subprocess.Popen([sys.executable, "-c", _CHILD, "exit" if how == "exit" else "wait"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT, preexec_fn=default_sigint)
    try:
        assert select.select([child.stdout], [], [], 60)[0], "the child did not start a session"
        pid, url, zmq_url = child.stdout.readline().decode().split()
        ports = _ports(url, zmq_url)
        if how != "exit":
            assert all(_listeners(p) for p in ports)
            child.send_signal(how)
        child.wait(20)
        assert _gone(int(pid)), f"meshcat server {pid} outlived its parent ({how})"
        assert _released(ports, child.pid), f"a server of the child still runs after {how}"
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)


_EXPERIMENT = """
experiment: tiny_view
robot: ur5
time: {dt: 0.01, duration: 0.05}
controller: {type: velocity, eta: 1.0, damping: 0.01, backend: proxqp}
task: {type: position, frame: tool0, target: [0.3, 0.3, 0.4]}
obstacles:
  ball: {motion: {type: static, position: [0.4, 0.1, 0.6]}, shape: {type: sphere, radius: 0.05}}
  table: {kind: plane, motion: {type: static, position: [0.5, 0.0, 0.0]}, normal: [0, 0, 1]}
  block: {motion: {type: static, position: [0.5, -0.3, 0.1]}, shape: {type: box, size: [0.2, 0.2, 0.2]}}
cases:
  one: {}
  two: {}
"""


def _run_view(tmp_path: Path, *, tty: bool) -> tuple[int, str, int]:
    """(exit code, output, pid) of ``wbcvfi run tiny.yaml --view`` without or with a terminal (a pty)."""
    exp = tmp_path / "tiny.yaml"
    exp.write_text(_EXPERIMENT)
    cmd = [WBCVFI, "run", str(exp), "--view", "--no-figures", "--no-replay", "--out", str(tmp_path / "out")]
    if not tty:
        child = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                 cwd=tmp_path)
        try:
            text = child.communicate(timeout=120)[0].decode()
        finally:
            if child.poll() is None:
                child.kill()
                child.wait(10)
        return child.returncode, text, child.pid
    import pty

    master, slave = pty.openpty()
    child = subprocess.Popen(cmd, stdin=slave, stdout=slave, stderr=slave, cwd=tmp_path, start_new_session=True)
    os.close(slave)
    out = b""
    try:
        def read_until(pattern: bytes, timeout: float) -> None:
            nonlocal out
            deadline = time.monotonic() + timeout
            while pattern not in out:
                assert time.monotonic() < deadline, f"no {pattern!r} in {out.decode(errors='replace')}"
                if select.select([master], [], [], 0.2)[0]:
                    try:
                        out += os.read(master, 4096)
                    except OSError:  # EIO: the child closed the terminal (it ended)
                        raise AssertionError(f"the run ended before {pattern!r}: {out.decode(errors='replace')}")
        read_until(b"(Enter: start now)", 60)
        os.write(master, b"\n")
        read_until(b"press Enter or Ctrl-C to close it", 60)
        time.sleep(0.5)
        assert child.poll() is None, "the viewer did not stay up after the run"
        os.write(master, b"\n")
        child.wait(30)
        with __import__("contextlib").suppress(OSError):
            while select.select([master], [], [], 0.2)[0]:
                chunk = os.read(master, 4096)
                if not chunk:
                    break
                out += chunk
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)
        os.close(master)
    return child.returncode, out.decode(errors="replace"), child.pid


def _url_ports(text: str) -> list[int]:
    return [int(p) for p in re.findall(r"http://127\.0\.0\.1:(\d+)/static/", text)]


def test_run_view_without_a_terminal_says_so_and_cleans_up(tmp_path):
    code, text, pid = _run_view(tmp_path, tty=False)
    assert code == 0, text
    assert "stdin is not a terminal: not waiting for a browser" in text
    assert "stdin is not a terminal: closing the viewer now" in text
    assert (tmp_path / "out" / "metrics.json").is_file()
    assert _url_ports(text) and _released(_url_ports(text), pid)


def test_run_view_on_a_terminal_waits_for_enter(tmp_path):
    code, text, pid = _run_view(tmp_path, tty=True)
    assert code == 0, text
    assert _url_ports(text) and _released(_url_ports(text), pid)


def test_live_scene_of_a_run_draws_the_environment_and_labels(tmp_path):
    from wbcvfi.runner.config import expand_cases, load_experiment
    from wbcvfi.runner.run import _start_live

    exp = tmp_path / "tiny.yaml"
    exp.write_text(_EXPERIMENT)
    cfg = load_experiment(exp)
    live = _start_live(cfg, list(expand_cases(cfg)))
    try:
        html = live.static_html()
    finally:
        live.close()
    commands = [umsgpack.unpackb(base64.b64decode(s)) for s in re.findall(r"base64,([A-Za-z0-9+/=]+)\"", html)]
    objects = {c["path"]: c["object"] for c in commands if c["type"] == "set_object"}
    for case in ("one", "two"):
        kinds = {name: objects[f"/meshcat/wbcvfi/{case}/env/{name}"]["geometries"][0]["type"]
                 for name in ("ball", "table", "block")}
        assert kinds == {"ball": "SphereGeometry", "table": "BoxGeometry", "block": "BoxGeometry"}
        label = objects[f"/meshcat/wbcvfi/{case}/label"]["textures"][0]
        assert label["text"] == f"ur5: {case}"


def test_wbcvfi_view_streams_once_a_browser_connects_and_ends_on_sigterm(tmp_path):
    """The reported failure: `wbcvfi view RUN_DIR` exited with code 2 10 s after a browser connected."""
    import json

    import numpy as np

    run = tmp_path / "run"
    run.mkdir()
    t = np.linspace(0, 0.5, 51)
    np.savez(run / "timeseries.npz", **{"x/t": t, "x/q": np.outer(t, [1.0, 0.5, 0.2])})
    (run / "metrics.json").write_text(json.dumps({"experiment": "demo", "robot": {"name": "chain", "options": {"n": 3}}}))
    child = subprocess.Popen([WBCVFI, "view", str(run)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, cwd=tmp_path)
    out = b""
    browser = None
    try:
        deadline = time.monotonic() + 60
        while b"replay done" not in out:
            assert time.monotonic() < deadline and child.poll() is None, out.decode(errors="replace")
            if select.select([child.stdout], [], [], 0.2)[0]:
                out += os.read(child.stdout.fileno(), 4096)
            ports = _url_ports(out.decode(errors="replace"))
            if ports and browser is None and b"waiting for a browser" in out:
                browser = _Browser(ports[0], 0.0)
        assert browser is not None
        # every playback update reached the browser: one transform per joint and update (~15 updates of the 0.5 s
        # replay at 30 fps on a quiet machine, fewer under load: the count the viewer reports is the bar)
        updates = int(re.search(rb"replay done \([0-9.]+ s, (\d+) updates\)", out).group(1))
        time.sleep(0.3)  # (the last update in flight; then: it holds the viewer after the replay)
        msgs = [umsgpack.unpackb(f) for f in browser.received if isinstance(f, bytes)]
        joints = [m["path"] for m in msgs if m.get("type") == "set_transform"
                  and re.search(r"/wbcvfi/x/robot/joint_[123]$", m.get("path", ""))]
        assert updates >= 2 and len(joints) >= 3 * updates, (updates, joints)
        assert child.poll() is None  # holds the viewer after the replay
        child.send_signal(signal.SIGTERM)
        assert child.wait(20) != 2
        assert _released(ports, child.pid)
    finally:
        if browser is not None:
            browser.close()
        if child.poll() is None:
            child.kill()
            child.wait(10)

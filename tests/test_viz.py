"""Tests of wbcvfi.viz: self-contained replay pages, live meshcat sessions, figure helpers."""

from __future__ import annotations

import base64
import json
import re
import socket
import time
import urllib.request
from pathlib import Path

import matplotlib.image
import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from wbcvfi import dq
from wbcvfi.errors import ConfigError, UnknownNameError
from wbcvfi.robots import load_robot
from wbcvfi.viz import figures
from wbcvfi.viz.meshcat_scene import env_object, mesh_bytes, pose_matrix
from wbcvfi.viz.replay import VIEWER_ROOT, choose_geometry, frame_indices, write_replay_html
from wbcvfi.viz.run_files import load_run, write_run_replay

CASES = ("no_vfi", "sovfi")


# ------------------------------------------------------------------------------- helpers
def _commands_of_replay(html: str) -> list[dict]:
    block = re.search(r"var wbcvfi_commands = \[(.*?)\];", html, re.S).group(1)
    return [umsgpack.unpackb(base64.b64decode(s)) for s in re.findall(r'"([A-Za-z0-9+/=]+)"', block)]


def _commands_of_server_html(html: str) -> list[dict]:
    return [umsgpack.unpackb(base64.b64decode(s)) for s in re.findall(r"base64,([A-Za-z0-9+/=]+)\"", html)]


def _transform(commands: list[dict], path_suffix: str) -> np.ndarray:
    matrices = [c["matrix"] for c in commands if c["type"] == "set_transform" and c["path"].endswith(path_suffix)]
    assert matrices, f"no set_transform for {path_suffix}"
    return np.array(matrices[-1], dtype=float).reshape(4, 4).T


def _demo(robot, duration=2.0, rate=100.0):
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate)
    trajs = {c: (t, robot.q0 + 0.4 * np.sin((1 + k) * t)[:, None] * np.ones(robot.nq)) for k, c in enumerate(CASES)}
    obstacles = [{"name": "ball", "type": "sphere", "size": 0.06,
                  "trajectory": {"t": t, "pose": np.c_[0.23 + 0 * t, 0.24 - 0.1 * t, 0.8 + 0 * t]}},
                 {"name": "table", "type": "plane", "size": [0.8, 0.8], "normal": [0, 0, 1], "offset": 0.0}]
    return trajs, obstacles


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


@pytest.fixture(scope="module")
def ur5_replay(ur5, tmp_path_factory):
    trajs, obstacles = _demo(ur5)
    path = tmp_path_factory.mktemp("replay") / "replay.html"
    info = write_replay_html(path, ur5, trajs, obstacles=obstacles, title="demo")
    return path, info, path.read_text(encoding="utf-8")


# ------------------------------------------------------------------------------- replays
def test_replay_is_self_contained(ur5_replay):
    path, info, html = ur5_replay
    assert info.path == path and info.size_bytes == path.stat().st_size
    assert not re.search(r"<script[^>]*\bsrc\s*=", html, re.I)
    assert not re.search(r"<link\b", html, re.I)
    assert not re.search(r"""(?:src|href)\s*=\s*["']?(?:https?:)?//""", html, re.I)
    assert "viewer.connect(" not in html  # no websocket: works without a server
    viewer_js = (Path(VIEWER_ROOT) / "main.min.js").read_text(encoding="utf-8")
    assert viewer_js[:2000] in html and viewer_js[-2000:] in html
    assert "new MeshCat.Viewer(" in html


def test_replay_embeds_meshes_once_and_animates_every_case(ur5, ur5_replay):
    _, info, html = ur5_replay
    commands = _commands_of_replay(html)
    meshes = [c for c in commands if c["type"] == "set_object" and "/robot/" in c["path"]]
    assert info.geometry == "visual"
    assert len(meshes) == len(CASES) * ur5.visual_model.ngeoms  # once per case, not per frame
    for case in CASES:
        assert any(c["path"].startswith(f"/meshcat/wbcvfi/{case}/env/ball") for c in commands)
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    moving_joints = [n for n in list(ur5.model.names)[1:]]
    for case in CASES:
        for joint in moving_joints:
            assert f"/meshcat/wbcvfi/{case}/robot/{joint}" in clips
        assert f"/meshcat/wbcvfi/{case}/env/ball" in clips
        assert f"/meshcat/wbcvfi/{case}/robot/universe" not in clips  # fixed nodes are not animated
    # keyframes: <= 30 fps over 2 s, with the recorded poses (single precision)
    fps = info.fps
    clip = clips[f"/meshcat/wbcvfi/{CASES[1]}/robot/{moving_joints[2]}"]
    keys = {tr["name"]: tr["keys"] for tr in clip["tracks"]}
    assert len(keys[".position"]) <= info.frames[CASES[1]] <= 2.0 * 30 + 2
    trajs, _ = _demo(ur5)
    t, q = trajs[CASES[1]]
    data = ur5.model.createData()
    for key in keys[".position"][::10]:
        i = int(np.argmin(np.abs(t - key["time"] / fps)))
        pin.forwardKinematics(ur5.model, data, q[i])
        np.testing.assert_allclose(key["value"], data.oMi[3].translation, atol=1e-5)
    ball = {tr["name"]: tr["keys"] for tr in clips[f"/meshcat/wbcvfi/{CASES[0]}/env/ball"]["tracks"]}
    last = ball[".position"][-1]
    np.testing.assert_allclose(last["value"], [0.23, 0.24 - 0.1 * last["time"] / fps, 0.8], atol=1e-5)


def test_replay_size_does_not_grow_with_sample_rate(ur5, tmp_path):
    sizes = []
    for rate in (100.0, 1000.0):
        trajs, obstacles = _demo(ur5, duration=2.0, rate=rate)
        sizes.append(write_replay_html(tmp_path / f"r{rate:g}.html", ur5, trajs, obstacles=obstacles).size_bytes)
    assert abs(sizes[1] - sizes[0]) < 0.01 * sizes[0]
    viewer_js = (Path(VIEWER_ROOT) / "main.min.js").stat().st_size
    mesh_payload = 4 / 3 * mesh_bytes(ur5, "visual")  # once: the cases share their meshes
    assert sizes[0] < viewer_js + 1.1 * mesh_payload + 200_000  # animation data is small


def test_replay_shares_meshes_between_cases_and_stays_under_10_mb(tmp_path):
    robot = load_robot("talos")
    t = np.arange(0.0, 15.0, 0.01)
    cases = ("a", "b", "c", "d")
    trajs = {c: (t, np.tile(robot.q0, (len(t), 1)) + 0.1 * np.sin((k + 1) * t)[:, None]) for k, c in enumerate(cases)}
    info = write_replay_html(tmp_path / "talos.html", robot, trajs)
    assert info.geometry == "visual" and info.size_bytes <= 10_000_000, info.size_bytes
    commands = _commands_of_replay(info.path.read_text(encoding="utf-8"))
    geoms = [g for c in commands if c["type"] == "set_object" and "/robot/" in c["path"]
             for g in c["object"]["geometries"] if g["type"] == "BufferGeometry"]
    assert len(geoms) % len(cases) == 0 and len(geoms) > 20 * len(cases)
    shared = [g for g in geoms if "wbcvfi_share" in g]
    refs = [g for g in geoms if "wbcvfi_ref" in g]
    assert len(shared) + len(refs) == len(geoms) and len(shared) <= robot.visual_model.ngeoms
    assert all("data" not in g for g in refs) and {g["wbcvfi_ref"] for g in refs} <= {g["wbcvfi_share"] for g in shared}


def _elements_replay(ur5, tmp_path):
    from wbcvfi.viz.elements import constraint_elements

    t = np.linspace(0.0, 2.0, 201)
    trajs = {c: (t, ur5.q0 + 0.3 * np.sin((k + 1) * t)[:, None]) for k, c in enumerate(CASES)}
    ball = np.c_[0.4 + 0 * t, 0.2 - 0.1 * t, 0.5 + 0 * t]
    obstacles = [{"name": "ball", "type": "sphere", "size": 0.05, "trajectory": {"t": t, "pose": ball}}]
    case_cfg = {"enforced": ["near", "tilt", "wall"], "task": {},
                "obstacles": {"ball": {"motion": {"type": "sinusoidal_linear", "start": [0.4, 0.2, 0.5]}}},
                "constraints": {
                    "near": {"type": "point_point", "robot": {"frame": "tool0"}, "obstacle": "ball", "d_safe": 0.15},
                    "tilt": {"type": "tilt_cone", "frame": "tool0", "axis": "z", "reference": [0, 0, 1], "phi_safe": 0.3},
                    "wall": {"type": "point_plane", "robot": {"frame": "tool0"},
                             "plane": {"point": [0.6, 0, 0], "normal": [-1, 0, 0]}, "d_safe": 0.05},
                    "off": {"type": "point_point", "robot": {"frame": "tool0"}, "obstacle": "ball", "d_safe": 0.3}}}
    elements = {c: constraint_elements(case_cfg) for c in CASES}
    contacts = {CASES[0]: [(float(x), "wrist_3_link_0", "ball") for x in t[(t >= 1.0) & (t <= 1.5)]]}
    info = write_replay_html(tmp_path / "elements.html", ur5, trajs, obstacles=obstacles, elements=elements,
                             contacts=contacts, geometry="collision", loop=False)
    return info, trajs, ball, t


def test_replay_draws_enforced_constraints_and_contacts(ur5, tmp_path):
    info, trajs, ball, t = _elements_replay(ur5, tmp_path)
    html = info.path.read_text(encoding="utf-8")
    commands = _commands_of_replay(html)
    objects = {c["path"]: c["object"] for c in commands if c["type"] == "set_object"}
    root = f"/meshcat/wbcvfi/{CASES[0]}/constraints/"
    drawn = sorted(p[len(root):] for p in objects if p.startswith(root))
    assert drawn == sorted(["near (d_safe 0.15 m)", "tilt (phi_safe 0.3 rad)", "tilt (axis)", "wall (plane)"])
    assert objects[root + "near (d_safe 0.15 m)"]["geometries"][0]["radius"] == pytest.approx(0.15)
    assert not any("off" in p for p in objects) and "off (d_safe" not in html  # not enforced: not drawn
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    clips = {a["path"]: {tr["name"]: tr for tr in a["clip"]["tracks"]} for a in anim["animations"]}
    fps = info.fps
    sphere = clips[root + "near (d_safe 0.15 m)"][".position"]["keys"]  # follows the ball
    for key in sphere[::7]:
        np.testing.assert_allclose(key["value"], ball[int(round(key["time"] / fps * 100))], atol=1e-5)
    cone = clips[root + "tilt (phi_safe 0.3 rad)"]  # apex on tool0, axis fixed along the reference (world z)
    data = ur5.model.createData()
    fid = ur5.model.getFrameId("tool0")
    for pos, quat in list(zip(cone[".position"]["keys"], cone[".quaternion"]["keys"]))[::9]:
        i = int(round(pos["time"] / fps * 100))
        pin.framesForwardKinematics(ur5.model, data, trajs[CASES[0]][1][i])
        np.testing.assert_allclose(pos["value"], data.oMf[fid].translation, atol=1e-5)
        np.testing.assert_allclose(pin.Quaternion(np.array(quat["value"])).matrix()[:, 2], [0, 0, 1], atol=1e-5)
    wall = _transform(commands, root + "wall (plane)")
    np.testing.assert_allclose(wall[:3, 2], [-1, 0, 0], atol=1e-12)
    assert wall[0, 3] == pytest.approx(0.55)  # shifted by d_safe along the normal
    red = [0.9, 0.08, 0.08]
    for path in (f"/meshcat/wbcvfi/{CASES[0]}/robot/wrist_3_joint/wrist_3_link_0/<object>",
                 f"/meshcat/wbcvfi/{CASES[0]}/env/ball/<object>"):
        track = clips[path][".material.color"]
        assert track["type"] == "color" and track["interpolation"] == 2300  # discrete: no blending
        keys = track["keys"]
        assert len(keys) == 3  # grey, red from the first contact frame, grey after the last
        assert not np.allclose(keys[0]["value"], red) and keys[0]["time"] == 0
        assert np.allclose(keys[1]["value"], red, atol=1e-6) and not np.allclose(keys[2]["value"], red)
        assert 1.0 - 0.5 / fps - 1e-6 <= keys[1]["time"] / fps <= 1.0 + 0.5 / fps + 1e-6
        assert 1.5 < keys[2]["time"] / fps <= 1.5 + 1.5 / fps + 1e-6
    assert not any(p.startswith(f"/meshcat/wbcvfi/{CASES[1]}/") and "<object>" in p for p in clips)  # no contact
    assert 'id="wbcvfi-playbar"' in html and 'id="wbcvfi-toggles"' in html
    assert "near (d_safe 0.15 m)" in re.search(r'<div id="wbcvfi-toggles">(.*?)</div>', html, re.S).group(1)


def test_frame_indices_subsample_to_fps():
    t = np.arange(0, 3.0001, 0.001)
    idx = frame_indices(t, 30)
    assert idx[0] == 0 and idx[-1] == len(t) - 1 and np.all(np.diff(idx) > 0)
    assert np.all(np.diff(t[idx]) <= 1 / 30 + 1e-3) and len(idx) <= 3 * 30 + 2
    coarse = np.arange(0, 3.0001, 0.1)  # coarser than fps: every sample kept
    np.testing.assert_array_equal(frame_indices(coarse, 30), np.arange(len(coarse)))
    with pytest.raises(ConfigError):
        frame_indices(np.array([]), 30)


def test_geometry_choice_and_layouts(ur5, tmp_path):
    assert choose_geometry(ur5, 3) == "visual"
    assert choose_geometry(ur5, 3, max_mesh_bytes=1000) == "collision"
    chain = load_robot("chain", n=3)
    t = np.linspace(0, 1, 11)
    trajs = {"a": (t, np.outer(t, np.ones(3))), "b": (t[:6], np.outer(1 - t[:6], np.ones(3)))}
    info = write_replay_html(tmp_path / "overlay.html", chain, trajs, layout="overlay", geometry="collision")
    commands = _commands_of_replay(info.path.read_text(encoding="utf-8"))
    for case in trajs:
        np.testing.assert_allclose(_transform(commands, f"/wbcvfi/{case}"), np.eye(4))
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    durations = {max(k["time"] for tr in a["clip"]["tracks"] for k in tr["keys"]) for a in anim["animations"]}
    assert durations == {30.0}  # one time line: the shorter case holds its last pose
    side = _commands_of_replay(write_replay_html(tmp_path / "side.html", chain, trajs, spacing=2.0)
                               .path.read_text(encoding="utf-8"))
    assert _transform(side, "/wbcvfi/b")[1, 3] - _transform(side, "/wbcvfi/a")[1, 3] == pytest.approx(2.0)
    with pytest.raises(ConfigError):
        write_replay_html(tmp_path / "bad.html", chain, {"a": (t, np.zeros((11, 4)))})


def test_env_object_specs():
    T = pose_matrix([0.1, 0.2, 0.3])
    np.testing.assert_allclose(T[:3, 3], [0.1, 0.2, 0.3])
    x = dq.from_axis_angle(np.array([0, 0, 1.0]), np.pi / 2, np.array([1.0, 2, 3]))
    Rz = pose_matrix(x)
    np.testing.assert_allclose(Rz[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    s2 = np.sqrt(0.5)  # XYZQUAT (Pinocchio order): the same rotation
    np.testing.assert_allclose(pose_matrix([1, 2, 3, 0, 0, s2, s2]), Rz, atol=1e-12)
    np.testing.assert_allclose(pose_matrix(Rz), Rz)
    plane = env_object({"type": "plane", "normal": [0, 1, 0], "offset": 0.5})
    np.testing.assert_allclose(plane.pose[:3, 2], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(plane.pose[:3, 3], [0, 0.5, 0], atol=1e-12)
    assert np.isclose(np.linalg.det(plane.pose[:3, :3]), 1.0)
    moving = env_object({"name": "b", "trajectory": {"t": [0, 1], "position": [[0, 0, 0], [1, 0, 0]]}})
    np.testing.assert_allclose(moving.pose_at(0.5)[:3, 3], 0)  # sample and hold
    np.testing.assert_allclose(moving.pose_at(5.0)[:3, 3], [1, 0, 0])
    assert env_object({"type": "box", "size": 0.2}).size.tolist() == [0.2] * 3
    flat = env_object({"name": "o", "type": "sphere", "radius": 0.1, "t": [0, 1], "positions": [[0, 0, 0], [1, 0, 0]]})
    assert flat.size.tolist() == [0.1] and flat.poses.shape == (2, 4, 4)  # the runner's flat form
    for bad in ({"type": "torus"}, {"type": "box", "size": [1, 2]}, {"pose": [1, 2]}, {"pose": np.zeros((5, 3))},
                {"trajectory": {"pose": [[0, 0, 0]]}}, {"t": [0, 1], "positions": [[0, 0, 0]]}):
        with pytest.raises(ConfigError):
            env_object(bad)


# ----------------------------------------------------------------------------- run folders
def _write_run(run_dir: Path, robot_spec, arrays: dict, **metrics) -> Path:
    run_dir.mkdir(parents=True, exist_ok=True)
    np.savez(run_dir / "timeseries.npz", **arrays)
    (run_dir / "metrics.json").write_text(json.dumps({"experiment": "demo", "robot": robot_spec, **metrics}))
    return run_dir


def test_load_run_minimal_and_tolerant_formats(tmp_path):
    t = np.linspace(0, 1, 11)
    q = np.zeros((11, 3))
    run = load_run(_write_run(tmp_path / "a", {"name": "chain", "options": {"n": 3}},
                              {"x/t": t, "x/q": q, "y/t": t, "y/q": q + 1, "y/obstacles/ball": np.c_[t, t, t]},
                              cases={"y": {}, "x": {}},
                              obstacles=[{"name": "ball", "type": "sphere", "size": 0.1}]))
    assert list(run.trajectories) == ["y", "x"] and run.get_robot().nq == 3
    (ball,) = run.obstacles["y"]
    assert ball["size"] == 0.1 and env_object(ball).poses.shape == (11, 4, 4)
    assert run.obstacles["x"][0].get("trajectory") is None
    bare = load_run(_write_run(tmp_path / "b", "chain", {"q": np.zeros((4, 50))}, dt=0.5))
    (case,) = bare.trajectories
    np.testing.assert_allclose(bare.trajectories[case][0], [0, 0.5, 1.0, 1.5])
    (tmp_path / "c").mkdir()
    np.savez(tmp_path / "c" / "timeseries.npz", **{"x/t": t, "x/q": q})
    with pytest.raises(ConfigError, match="robot"):
        load_run(tmp_path / "c")
    assert load_run(tmp_path / "c", robot=load_robot("chain", n=3)).experiment == "c"
    with pytest.raises(ConfigError, match="timeseries.npz"):
        load_run(tmp_path / "missing")
    info = write_run_replay(tmp_path / "a", geometry="collision")
    assert info.path == tmp_path / "a" / "replay.html" and set(info.frames) == {"x", "y"}


# ------------------------------------------------------------------------------- live view
@pytest.fixture(scope="module")
def live(ur5):
    from wbcvfi.viz.live import LiveSession, MeshcatServerError

    try:
        session = LiveSession(ur5, cases=CASES, obstacles=[{"name": "ball", "size": 0.05, "pose": [0.3, 0.2, 0.5]}],
                              geometry="collision", quiet=True, timeout=30)
    except MeshcatServerError as exc:
        pytest.skip(f"meshcat-server (python -m meshcat.servers.zmqserver) could not start here: {exc}")
    yield session
    session.close()


@pytest.mark.xdist_group("meshcat")  # servers: one worker (see test_live_viewer.py)
def test_live_session_serves_the_viewer_and_accepts_display(ur5, live):
    assert live.started_server and live.url.startswith("http://127.0.0.1:")
    page = urllib.request.urlopen(live.url, timeout=10).read().decode()
    assert "MeshCat.Viewer" in page and "main.min.js" in page
    q = ur5.q0 + 0.3
    fps, live.max_fps = live.max_fps, 1.0  # (a 1 s window: under load one update alone took over 1/30 s)
    try:
        assert live.display(q, CASES[1], force=True)
        assert not live.display(q, CASES[1])  # faster than max_fps: dropped
    finally:
        live.max_fps = fps
    live.update_obstacle("ball", [0.3, 0.2, 0.9])
    commands = _commands_of_server_html(live.static_html())
    data = ur5.model.createData()
    pin.forwardKinematics(ur5.model, data, q)
    joint = ur5.model.names[4]
    np.testing.assert_allclose(_transform(commands, f"/{CASES[1]}/robot/{joint}"), data.oMi[4].homogeneous,
                               atol=1e-9)
    np.testing.assert_allclose(_transform(commands, f"/{CASES[0]}/env/ball")[:3, 3], [0.3, 0.2, 0.9])
    live.set_obstacle("wall", {"type": "box", "size": [0.05, 1.0, 1.0]}, [1.0, 0.0, 0.5])
    live.set_obstacle("wall", {"type": "box", "size": [0.05, 1.0, 1.0]}, [1.2, 0.0, 0.5], case=CASES[0])
    commands = _commands_of_server_html(live.static_html())
    np.testing.assert_allclose(_transform(commands, f"/{CASES[0]}/env/wall")[:3, 3], [1.2, 0.0, 0.5])
    np.testing.assert_allclose(_transform(commands, f"/{CASES[1]}/env/wall")[:3, 3], [1.0, 0.0, 0.5])
    with pytest.raises(UnknownNameError):
        live.display(q, "nope")
    with pytest.raises(UnknownNameError):
        live.update_obstacle("nope", [0, 0, 0])


@pytest.mark.xdist_group("meshcat")  # servers: one worker (see test_live_viewer.py)
def test_second_session_connects_to_running_server(ur5, live):
    from wbcvfi.viz.live import LiveSession

    with LiveSession(ur5, cases=["other"], zmq_url=live.zmq_url, geometry="collision", quiet=True,
                     clear=False) as other:
        assert not other.started_server and other.url == live.url
        assert other.display(ur5.q0, force=True)
    assert live.server_process.poll() is None  # closing a client leaves the server running
    paths = {c["path"] for c in _commands_of_server_html(live.static_html())}
    assert any(p.startswith("/meshcat/wbcvfi/other/robot/") for p in paths)


@pytest.mark.xdist_group("meshcat")  # servers: one worker (see test_live_viewer.py)
def test_view_run_replays_at_real_time_speed(ur5, live, tmp_path):
    from wbcvfi.viz.live import view_run

    t = np.linspace(0, 1.0, 1001)
    q = ur5.q0 + np.outer(t, np.ones(ur5.nq)) * 0.5
    arrays = {k: v for c in CASES for k, v in ((f"{c}/t", t), (f"{c}/q", q))}
    arrays[f"{CASES[0]}/obstacles/ball"] = np.c_[0.3 + 0 * t, 0.2 + 0 * t, t]
    run = _write_run(tmp_path / "run", "ur5", arrays, obstacles=[{"name": "ball", "size": 0.05}])
    stats = view_run(run, speed=4.0, session=live)
    assert 0.2 <= stats.wall_time < 1.5 and stats.sim_time == pytest.approx(1.0) and stats.updates >= 3
    commands = _commands_of_server_html(live.static_html())
    data = ur5.model.createData()
    pin.forwardKinematics(ur5.model, data, q[-1])
    np.testing.assert_allclose(_transform(commands, f"/{CASES[0]}/robot/{ur5.model.names[6]}"),
                               data.oMi[6].homogeneous, atol=1e-9)
    np.testing.assert_allclose(_transform(commands, f"/{CASES[0]}/env/ball")[:3, 3], [0.3, 0.2, 1.0])
    with pytest.raises(UnknownNameError):
        view_run(run, cases=["nope"], session=live)


@pytest.mark.xdist_group("meshcat")  # servers: one worker (see test_live_viewer.py)
def test_live_session_reports_a_missing_server():
    from wbcvfi.viz.live import LiveSession, MeshcatServerError

    with socket.socket() as sock:  # a free port nobody serves
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with pytest.raises(MeshcatServerError, match="no meshcat server"):
        LiveSession(load_robot("chain", n=3), zmq_url=f"tcp://127.0.0.1:{port}", request_timeout=0.3, quiet=True)


@pytest.mark.xdist_group("meshcat")  # servers: one worker (see test_live_viewer.py)
def test_live_session_close_stops_its_server(ur5):
    from wbcvfi.viz.live import LiveSession, MeshcatServerError

    try:
        session = LiveSession(load_robot("chain", n=3), quiet=True, timeout=30)
    except MeshcatServerError as exc:
        pytest.skip(f"meshcat-server could not start here: {exc}")
    proc, port = session.server_process, int(session.url.split(":")[2].split("/")[0])
    session.display(np.zeros(3), force=True)
    session.close()
    session.close()  # idempotent
    assert proc.poll() is not None
    with pytest.raises(MeshcatServerError, match="closed"):
        session.display(np.zeros(3), force=True)
    time.sleep(0.2)
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=2).close()


# --------------------------------------------------------------------------------- figures
def _legend_texts(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def _dashed_at(ax, value):
    return [ln for ln in ax.lines if ln.get_linestyle() == "--" and np.allclose(ln.get_ydata(), value)]


def test_plot_timeseries_png_labels_limits(tmp_path):
    t = np.linspace(0, 2, 201)
    path = tmp_path / "sub" / "distance.png"
    ax = figures.plot_timeseries(path, t, {"QP": 0.3 + 0.1 * np.sin(t), "CQP": 0.25 + 0 * t},
                                 ylabel="distance [m]", limit=0.22, limit_label="d_safe", title="hand-table")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = matplotlib.image.imread(path)
    w, h = ax.figure.get_size_inches() * figures.DPI
    assert image.shape[:2] == (round(h), round(w))
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_title()) == ("time [s]", "distance [m]", "hand-table")
    assert _legend_texts(ax) == ["QP", "CQP", "d_safe"]
    assert len(_dashed_at(ax, 0.22)) == 1
    colors = [ln.get_color() for ln in ax.lines[:2]]
    assert colors == [figures.CASE_COLORS[0], figures.CASE_COLORS[1]]


def test_plot_timeseries_components_and_axes_target(tmp_path):
    fig, axes = figures.new_figure(1, 2)
    t = np.linspace(0, 1, 11)
    ax = figures.plot_timeseries(axes[0, 0], t, {"QP": np.c_[t, 2 * t]}, ylabel="q [rad]",
                                 component_labels=["q1", "q2"], limit={"upper": 1.5, "lower": -1.5})
    assert ax is axes[0, 0] and _legend_texts(ax) == ["q1", "q2", "upper", "lower"]
    two = figures.plot_timeseries(axes[0, 1], {"a": t, "b": t[:5]}, {"a": np.c_[t, t], "b": np.c_[t[:5], t[:5]]},
                                  ylabel="q [rad]")
    assert _legend_texts(two) == ["a", "b"] and len(two.lines) == 4
    assert figures.save_figure(fig, tmp_path / "two.png").stat().st_size > 1000


def test_plot_panels_and_bars(tmp_path):
    t = np.linspace(0, 1, 11)
    fig = figures.plot_panels(tmp_path / "panels.png", t, [
        figures.Panel({"QP": t, "CQP": t ** 2}, "distance [m]", limit=0.5),
        {"series": {"QP": 2 * t}, "ylabel": "angle [rad]", "title": "tilt"},
        {"series": {"QP": t}, "ylabel": "effort [N m]"}], title="cup on table", ncols=2)
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == 3 and (tmp_path / "panels.png").is_file()
    assert [ax.get_xlabel() for ax in visible] == ["", "time [s]", "time [s]"]
    assert fig._suptitle.get_text() == "cup on table" and visible[1].get_title() == "tilt"
    ax = figures.plot_bars(tmp_path / "effort.png", {"QP": 1.25, "CQP": 0.75}, ylabel="control effort [N m s]")
    assert [tx.get_text() for tx in ax.get_xticklabels()] == ["QP", "CQP"]
    assert sorted(tx.get_text() for tx in ax.texts) == ["0.75", "1.25"]
    assert figures.case_colors(["x", "y"]) == {"x": figures.CASE_COLORS[0], "y": figures.CASE_COLORS[1]}


def test_elements_of_the_cup_experiment():
    from wbcvfi.runner.config import expand_cases, load_experiment
    from wbcvfi.viz.elements import constraint_elements, environment_specs

    cfg = load_experiment(Path(__file__).resolve().parents[1] / "experiments" / "cup_on_table_velocity.yaml")
    cases = expand_cases(cfg)
    qp = constraint_elements(cases["qp"])
    assert [e.name for e in qp] == ["cup"]  # nothing enforced, but the held cup is drawn
    cqp = {e.name: e for e in constraint_elements(cases["cqp"])}
    cup = cqp["cup"]
    assert cup.frame == "gripper_left_base_link" and cup.size == (pytest.approx(0.035), pytest.approx(0.12))
    np.testing.assert_allclose(cup.placement[:3, 2], [1, 0, 0])  # along the cup axis (gripper x)
    np.testing.assert_allclose(cup.placement[:3, 3], [-0.06, 0, 0])  # from the gripper to the cup bottom
    cone = cqp["tilt (phi_safe 0.1 rad)"]
    assert cone.kind == "cone" and cone.size[1] == pytest.approx(0.1)
    np.testing.assert_allclose(cone.world_rotation[:, 2], [0, 0, 1])
    plane = cqp["plane_1 (plane)"]
    np.testing.assert_allclose(plane.placement[:3, 2], [1, 0, 0])
    assert plane.placement[0, 3] == pytest.approx(0.31)  # point 0.30 + d_safe 0.01 along the normal
    line = cqp["torso_arm (d_safe 0.07 m)"]
    assert line.kind == "cylinder" and line.frame == "torso_2_link" and line.size[0] == pytest.approx(0.07)
    env = {s["name"]: s for s in environment_specs(cfg)}
    assert env["table_top"]["type"] == "box" and env["table_top"]["size"] == [0.8, 1.2, 0.05]
    table = env_object(env["table"])
    assert table.kind == "plane" and np.allclose(table.pose[:3, 2], [0, 0, 1]) and np.allclose(table.pose[:3, 3], [0.5, 0.3, 0.75])


def test_simplify_keys_keeps_what_interpolation_needs():
    from wbcvfi.viz.replay import simplify_keys

    t = np.linspace(0, 10, 301)
    held = np.c_[np.where(t < 5, np.sin(t), np.sin(5.0)), 0 * t]  # moves, then holds its pose
    tol = np.array([1e-3, 1e-3])
    keep = simplify_keys(t, held, tol)
    assert keep[0] == 0 and keep[-1] == len(t) - 1 and np.all(np.diff(keep) > 0)
    rebuilt = np.stack([np.interp(t, t[keep], held[keep, d]) for d in range(2)], axis=1)
    assert np.max(np.abs(rebuilt - held)) <= 1e-3
    assert np.sum(t[keep] > 5.1) <= 1 and len(keep) < 0.25 * len(t)  # the held half costs one key
    assert len(simplify_keys(t, np.zeros((len(t), 2)), tol)) == 2


def test_replay_elements_skip_the_cdts_absolute_frame():
    """The CDTS absolute frame is no model frame: no element (cone, cup) is attached to it (a run of
    bimanual_cdts used to fail writing its replay)."""
    from pathlib import Path

    from wbcvfi.robots import load_robot
    from wbcvfi.runner.config import expand_cases, load_experiment
    from wbcvfi.viz.elements import case_elements

    path = Path(__file__).resolve().parents[1] / "experiments" / "bimanual_cdts.yaml"
    cases = expand_cases(load_experiment(path), file=str(path))
    robot = load_robot("talos_bimanual")
    q = robot.q0[None, :]
    els = case_elements(cases, robot, {c: (np.zeros(1), q) for c in cases})
    assert all(e.frame != "cdts_absolute" for lst in els.values() for e in lst)

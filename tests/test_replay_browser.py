"""Render replay pages (and the live viewer) in real headless Chromium and check the pictures.

Chromium is driven over the DevTools protocol (tests/chromium.py). Approach: every check compares a screenshot of a page with a screenshot of the *same* page
with the wbcvfi scene removed (same viewer, background, camera and legend: the "blank"). The
blank must not be uniform (WebGL drew the background gradient and grid), the scene must
change enough pixels, the case colours must show up on the expected side (cases are laid out
along +y, which is screen right), and two moments of the animation must differ.
"""

from __future__ import annotations

import base64
import re
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
import umsgpack
from chromium import Chromium, find_chromium

from wbcvfi.robots import load_robot
from wbcvfi.viz import CASE_COLORS
from wbcvfi.viz.replay import write_replay_html


CHROMIUM = find_chromium()
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no Chromium browser found (chromium on PATH or "
                                "/usr/bin/chromium); install it with `apt-get install chromium` (.ci/run does)")
SIZE = (960, 600)
CHANGED = 0.08  # a pixel "changed" when a channel moved by more than this (0..1)


@pytest.fixture(scope="module")
def browser():
    with Chromium(CHROMIUM) as running:
        yield running


def screenshot(browser: Chromium, url: str, out: Path) -> np.ndarray:
    """RGB image (H, W, 3) in [0, 1] of ``url`` once it has loaded and drawn a few frames."""
    browser.screenshot(url, out, size=SIZE)
    return matplotlib.image.imread(out)[..., :3].astype(float)


def without_scene(html: str) -> str:
    """The same page with every wbcvfi scene command removed (viewer, camera, legend stay)."""
    def keep(match: re.Match[str]) -> str:
        command = umsgpack.unpackb(base64.b64decode(match.group(1)))
        dropped = command["type"] == "set_animation" or command["path"].startswith("/meshcat/wbcvfi")
        return '""' if dropped else match.group(0)

    head, sep, rest = html.partition("var wbcvfi_commands = [")
    block, end, tail = rest.partition("];")
    block = re.sub(r'"([A-Za-z0-9+/=]+)"', keep, block)
    return head + sep + block + end + tail.replace("for (const c of wbcvfi_commands) {",
                                                   "for (const c of wbcvfi_commands.filter(Boolean)) {")


def distinct_colors(image: np.ndarray) -> int:
    return len(np.unique((image * 255).astype(np.uint8).reshape(-1, 3), axis=0))


def color_mask(image: np.ndarray, hex_color: str, tol: float = 0.22) -> np.ndarray:
    """Pixels whose hue is close to ``hex_color`` (the shaded robot tint; brightness ignored)."""
    target = np.array([int(hex_color[i:i + 2], 16) for i in (1, 3, 5)]) / 255.0
    norm = lambda x: x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-6)  # noqa: E731
    chroma = image - image.mean(axis=-1, keepdims=True)
    wanted = target - target.mean()
    return (np.sum(norm(chroma) * norm(wanted), axis=-1) > 1 - tol) & (np.linalg.norm(chroma, axis=-1) > 0.08)


@pytest.fixture(scope="module")
def pages(tmp_path_factory):
    robot = load_robot("ur5")
    t = np.linspace(0.0, 2.0, 201)
    wave = np.sin(np.pi * t)[:, None] * np.array([1.2, -0.6, 0.9, 0.5, 0.8, 0.0])
    trajs = {"no_vfi": (t, robot.q0 + wave), "sovfi": (t, robot.q0 - wave)}
    obstacles = [{"name": "ball", "type": "sphere", "size": 0.07, "color": [0.55, 0.2, 0.7],
                  "trajectory": {"t": t, "pose": np.c_[0.35 + 0 * t, 0.2 - 0.1 * t, 0.6 + 0 * t]}}]
    folder = tmp_path_factory.mktemp("browser")
    info = write_replay_html(folder / "replay.html", robot, trajs, obstacles=obstacles, loop=False)
    (folder / "blank.html").write_text(without_scene(info.path.read_text(encoding="utf-8")), encoding="utf-8")
    return folder, info


def test_replay_renders_the_robots(browser, pages):
    folder, info = pages
    blank = screenshot(browser, (folder / "blank.html").as_uri(), folder / "blank.png")
    shot = screenshot(browser, info.path.as_uri(), folder / "replay.png")
    assert blank.shape == shot.shape == (SIZE[1], SIZE[0], 3)
    assert distinct_colors(blank) > 30, "blank viewer page is uniform: WebGL did not render in Chromium"
    changed = np.abs(shot - blank).max(axis=-1) > CHANGED
    assert changed.mean() > 0.02, f"only {changed.mean():.2%} of the pixels show the scene"
    assert distinct_colors(shot) > distinct_colors(blank) + 300
    half = SIZE[0] // 2
    for i, side in enumerate((slice(0, half), slice(half, None))):  # case 0 left, case 1 right
        mine = (color_mask(shot, CASE_COLORS[i]) & changed)[:, side].sum()
        other = (color_mask(shot, CASE_COLORS[1 - i]) & changed)[:, side].sum()
        assert mine > 1500 and mine > 5 * other, f"case {i}: {mine} own-colour vs {other} other-colour pixels"


def test_replay_animation_moves(browser, pages):
    folder, info = pages
    early = screenshot(browser, info.path.as_uri() + "?t=0.5", folder / "early.png")  # the page pauses at ?t=
    late = screenshot(browser, info.path.as_uri() + "?t=1.5", folder / "late.png")
    moved = np.abs(early - late).max(axis=-1) > CHANGED
    assert moved.mean() > 0.005, f"animation frames look the same ({moved.mean():.3%} pixels differ)"
    again = screenshot(browser, info.path.as_uri() + "?t=0.5", folder / "again.png")
    assert (np.abs(early - again).max(axis=-1) > CHANGED).mean() < 0.001  # seeking is deterministic


@pytest.mark.xdist_group("meshcat")  # servers: one worker (see test_live_viewer.py)
def test_live_viewer_renders_in_chromium(browser, tmp_path):
    from wbcvfi.viz.live import LiveSession, MeshcatServerError

    robot = load_robot("ur5")
    try:
        session = LiveSession(robot, cases=["live"], geometry="collision", quiet=True, timeout=30)
    except MeshcatServerError as exc:
        pytest.skip(f"meshcat-server could not start here: {exc}")
    with session:
        session.display(robot.q0 + 0.3, force=True)
        shot = screenshot(browser, session.url, tmp_path / "live.png")
    robot_pixels = color_mask(shot, CASE_COLORS[0]).sum()
    assert robot_pixels > 3000, f"the live viewer shows only {robot_pixels} robot-coloured pixels"


# ---------------------------------------------------------------- constraints, contacts, controls
def contact_red(image: np.ndarray) -> np.ndarray:
    """Pixels of the contact red (replay_overlays.CONTACT_RGB, shaded): strongly red, little green or blue
    (orange seen through the pink safe-sphere wires is not)."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return (r > 0.4) & (g < 0.2) & (b < 0.2) & (r > 3 * np.maximum(g, b))


@pytest.fixture(scope="module")
def elements_page(tmp_path_factory):
    """Two UR5 cases; case 0 touches the ball for t in [1.0, 1.5] s; a safe sphere, a tilt cone and a wall drawn."""
    from wbcvfi.viz.elements import constraint_elements

    robot = load_robot("ur5")
    t = np.linspace(0.0, 2.0, 201)
    wave = np.sin(np.pi * t)[:, None] * np.array([0.6, -0.3, 0.4, 0.2, 0.3, 0.0])
    trajs = {"touch": (t, robot.q0 + wave), "free": (t, robot.q0 - wave)}
    obstacles = [{"name": "ball", "type": "sphere", "size": 0.08, "pose": [0.45, 0.0, 0.45]}]
    case_cfg = {"enforced": ["near", "tilt", "wall"], "task": {},
                "obstacles": {"ball": {"motion": {"type": "static", "position": [0.45, 0.0, 0.45]}}},
                "constraints": {
                    "near": {"type": "point_point", "robot": {"frame": "tool0"}, "obstacle": "ball", "d_safe": 0.2},
                    "tilt": {"type": "tilt_cone", "frame": "tool0", "axis": "z", "reference": [0, 0, 1],
                             "phi_safe": 0.4},
                    "wall": {"type": "point_plane", "robot": {"frame": "tool0"},
                             "plane": {"point": [-0.5, 0, 0], "normal": [1, 0, 0]}, "d_safe": 0.0}}}
    elements = {c: constraint_elements(case_cfg) for c in trajs}
    contacts = {"touch": [(float(x), "forearm_link_0", "ball") for x in t[(t >= 1.0) & (t <= 1.5)]]}
    folder = tmp_path_factory.mktemp("elements")
    info = write_replay_html(folder / "elements.html", robot, trajs, obstacles=obstacles, elements=elements,
                             contacts=contacts, loop=False)
    return folder, info


def test_playback_controls_are_visible_and_drive_the_animation(browser, elements_page):
    folder, info = elements_page
    errors: list[str] = []
    script = ("const A = viewer.animator; window.__max = 0; window.__wrapped = false;"
              " document.getElementById('wbcvfi-play').click();"
              "return new Promise(done => { const t0 = performance.now(); const f = () => {"
              " const t = A.actions[0].time; window.__max = Math.max(window.__max, t);"
              " if (t < 0.499) window.__wrapped = true;"
              " if (window.__max > 0.7 || window.__wrapped || performance.now() - t0 > 20000) done();"
              " else requestAnimationFrame(f); };"
              " requestAnimationFrame(f); });")
    state = ("(() => { const r = e => e.getBoundingClientRect(); const bar = r(document.getElementById('wbcvfi-playbar'));"
             " const slider = document.getElementById('wbcvfi-time');"
             " return {bar: [bar.left, bar.top, bar.right, bar.bottom], w: innerWidth, h: innerHeight,"
             " t: viewer.animator.actions[0].time, slider: parseFloat(slider.value), max: parseFloat(slider.max),"
             " played: window.__max, wrapped: window.__wrapped, playing: viewer.animator.playing,"
             " clock: document.getElementById('wbcvfi-clock').textContent,"
             " boxes: [...document.querySelectorAll('[data-wbcvfi-group]')].map(b => b.parentElement.textContent.trim())};"
             " })()")
    browser.screenshot(info.path.as_uri() + "?t=0.5", None, script=script, evaluate=state, errors=errors)
    s = browser.last_value
    assert not errors, errors
    left, top, right, bottom = s["bar"]
    assert 0 <= left < right <= s["w"] and 0 <= top < bottom <= s["h"] and right - left > 300  # on screen at load
    assert s["max"] == pytest.approx(info.duration, abs=0.01)
    # "play" from the paused ?t=0.5 moved the clock: past 0.5 s, or round past the end back to the start (the loop
    # waits for 0.7 s; on a loaded machine a software-WebGL frame can jump from ~0.502 s past the end, where the
    # animator starts again)
    assert s["played"] > 0.5001 or s["wrapped"], s
    assert s["clock"].endswith(f"/ {info.duration:.2f} s")
    assert s["boxes"] == ["robots", "obstacle ball", "near (d_safe 0.2 m)", "tilt (phi_safe 0.4 rad)",
                          "tilt (axis)", "wall (plane)", "labels"]
    browser.screenshot(info.path.as_uri() + "?t=1.2", None, evaluate=state)
    assert browser.last_value["clock"].startswith("1.20 /") and browser.last_value["slider"] == pytest.approx(1.2)


def test_links_and_obstacles_turn_red_in_contact(browser, elements_page):
    folder, info = elements_page
    before = screenshot(browser, info.path.as_uri() + "?t=0.6", folder / "before.png")
    during = screenshot(browser, info.path.as_uri() + "?t=1.25", folder / "during.png")
    half = SIZE[0] // 2
    red_before, red_during = contact_red(before), contact_red(during)
    gained = red_during[:, :half].sum() - red_before[:, :half].sum()  # (meshcat's x axis is red too)
    assert gained > 1500, f"only {gained} more red pixels in contact"
    assert red_during[:, half:].sum() < red_before[:, half:].sum() + 300  # the other case touches nothing


def test_toggles_hide_constraints_and_robots(browser, elements_page):
    folder, info = elements_page
    shown = screenshot(browser, info.path.as_uri() + "?t=0.6", folder / "shown.png")
    click = ("for (const b of document.querySelectorAll('[data-wbcvfi-group]'))"
             " if (['robots', 'near (d_safe 0.2 m)'].includes(b.parentElement.textContent.trim())) b.click();")
    out = folder / "hidden.png"
    browser.screenshot(info.path.as_uri() + "?t=0.6", out, size=SIZE, script=click)
    hidden = matplotlib.image.imread(out)[..., :3].astype(float)
    scene = (slice(90, 540), slice(180, None))  # below the legend, above the playbar, right of the toggles
    robot_shown = sum(color_mask(shown, CASE_COLORS[i])[scene].sum() for i in range(2))
    robot_hidden = sum(color_mask(hidden, CASE_COLORS[i])[scene].sum() for i in range(2))
    assert robot_shown > 3000 and robot_hidden < 0.05 * robot_shown, (robot_shown, robot_hidden)
    sphere = color_mask(shown, "#f259bf", tol=0.1)[scene].sum()  # elements.COLORS["sphere"]: a pink wire cage
    assert sphere > 500 and color_mask(hidden, "#f259bf", tol=0.1)[scene].sum() < 0.2 * sphere, sphere


def test_camera_frames_the_scene_at_load(browser, pages):
    folder, info = pages
    blank = screenshot(browser, (folder / "blank.html").as_uri(), folder / "blank2.png")
    shot = screenshot(browser, info.path.as_uri() + "?t=1.0", folder / "framed.png")
    robots = color_mask(shot, CASE_COLORS[0]) | color_mask(shot, CASE_COLORS[1])
    rows, cols = np.nonzero(robots & (np.abs(shot - blank).max(axis=-1) > CHANGED))
    assert rows.size > 3000
    assert cols.min() > 10 and cols.max() < SIZE[0] - 10 and rows.min() > 10 and rows.max() < SIZE[1] - 10
    assert cols.max() - cols.min() > 0.3 * SIZE[0]  # not a speck in the distance

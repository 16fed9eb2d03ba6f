"""Experiment figures on small synthetic CaseResults (issue 9 §6): every joint, units, phases, hand–ball.

The CaseResults are built by hand (no simulation), so each test runs in well under a second
apart from robot loading; what the figures show is checked on the matplotlib objects.
"""

from __future__ import annotations

import matplotlib.image
import numpy as np
import pinocchio as pin
import pytest
from matplotlib.figure import Figure

from wbcvfi.robots import load_robot
from wbcvfi.runner import figures as rf
from wbcvfi.runner.loop import CaseResult
from wbcvfi.viz import case_color
from wbcvfi.viz.figures import plot_panels


def _result(case: str, t: np.ndarray, q: np.ndarray, *, mode: str = "velocity", phases=None, e=None) -> CaseResult:
    n = len(t)
    signals = {"t": t, "q": q, "v": np.zeros_like(q), "u": np.ones((n, q.shape[1])), "a": np.zeros_like(q),
               "e": np.c_[np.linspace(1, 0, n)] if e is None else e, "row:d": 0.3 + 0 * t, "dist:d": 0.3 + 0 * t,
               "viol:d": 0 * t}
    metrics = {"control_effort": 1.5 + len(case) * 0.1}
    if phases is not None:
        metrics["phases"] = phases
    return CaseResult(case, f"label {case}", signals, metrics, ["d"], {"d": "m"}, {"d": 0.2}, [], {"dist": ["d"]}, mode)


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


def test_joint_coordinates_cover_every_joint_with_units(talos):
    mobile = load_robot("mobile_holonomic_ur5")
    coords = {c.name: c for c in rf.joint_coordinates(mobile.model)}
    assert len(coords) == mobile.nq  # every 1-DOF joint
    assert coords["base_x_joint"].unit == coords["base_y_joint"].unit == "m"  # prismatic base
    assert coords["base_yaw_joint"].unit == coords["shoulder_pan_joint"].unit == "rad"
    lim = coords["shoulder_pan_joint"].limits
    assert lim == [mobile.model.lowerPositionLimit[3], mobile.model.upperPositionLimit[3]]
    talos_coords = rf.joint_coordinates(talos.model)
    assert len(talos_coords) == talos.nv  # free-flyer: 3 positions + 3 angles; 28 revolute joints
    units = [c.unit for c in talos_coords]
    assert units[:6] == ["m"] * 3 + ["rad"] * 3 and set(units[6:]) == {"rad"}
    qs = np.stack([pin.randomConfiguration(talos.model, -np.ones(talos.nq), np.ones(talos.nq)) for _ in range(5)])
    for k in range(3):  # roll, pitch, yaw against Pinocchio's matrixToRpy of the base rotation
        got = talos_coords[3 + k].value(qs)
        want = [pin.rpy.matrixToRpy(pin.XYZQUATToSE3(q[:7]).rotation)[k] for q in qs]
        np.testing.assert_allclose(got, want, atol=1e-9)
    np.testing.assert_array_equal(talos_coords[7].value(qs), qs[:, talos.model.joints[3].idx_q])


def test_joints_figures_show_all_joints_on_pages(tmp_path, monkeypatch):
    robot = load_robot("mobile_holonomic_ur5")
    monkeypatch.setattr(rf, "JOINTS_PER_PAGE", 4)  # 9 coordinates: pages of 4, 4 and 1
    t = np.linspace(0, 1, 30)
    q = np.tile(robot.q0, (30, 1)) + 0.2 * t[:, None]
    results = {c: _result(c, t, q) for c in ("a", "b")}
    paths = rf._joints_figures({"experiment": "x", "robot": "mobile_holonomic_ur5"}, results, tmp_path / "joints.png")
    assert [p.name for p in paths] == ["joints.png", "joints_2.png", "joints_3.png"]
    heights = [matplotlib.image.imread(p).shape[0] for p in paths]
    assert heights[0] == heights[1] > heights[2]  # two rows of panels, then one


def test_phase_boundaries_and_task_units(tmp_path):
    t = np.linspace(0, 3, 31)
    q = np.zeros((31, 3))
    phases = [{"name": "contact", "start": 0.0, "end": 1.0}, {"name": "area", "start": 1.0, "end": 2.0},
              {"name": "reach", "start": 2.0, "end": 3.01}]
    results = {"a": _result("a", t, q, phases=phases, e=np.c_[1 + t]),
               "b": _result("b", t, q, phases=phases[:1] + [{"name": "reach", "start": 1.0, "end": 3.01}], e=np.c_[t])}
    cfg = {"experiment": "multi", "robot": "chain",
           "phases": {"contact": {"task": {"type": "plane_plane"}}, "area": {"task": {"type": "support_area"}},
                      "reach": {"task": {"type": "point_point"}}}}
    panels = rf._task_error_panels(cfg, results)
    assert [p.ylabel for p in panels] == [rf.TASK_UNITS["plane_plane"], rf.TASK_UNITS["support_area"],
                                          rf.TASK_UNITS["point_point"]]
    area = panels[1].series["label a"]
    np.testing.assert_array_equal(np.isfinite(area), (t >= 1.0) & (t < 2.0))  # only the area phase's samples
    np.testing.assert_allclose(area[np.isfinite(area)], 1 + t[(t >= 1.0) & (t < 2.0)])
    assert np.all(np.isnan(panels[1].series["label b"]))  # case b has no area phase
    fig = plot_panels(tmp_path / "task.png", {r.label: t for r in results.values()}, panels, events=rf._events(results))
    assert isinstance(fig, Figure)
    for ax in fig.axes[:3]:
        vertical = [(ln.get_xdata()[0], ln.get_color()) for ln in ax.lines if ln.get_linestyle() == ":"]
        assert sorted(vertical) == sorted([(1.0, case_color(0)), (2.0, case_color(0)), (1.0, case_color(1))])
        assert ax.get_ylabel()
    labels = {a.get_text() for a in fig.axes[0].texts}
    assert {"area", "reach"} <= labels  # phase names written in the first panel


def test_hand_ball_distance_panel(tmp_path):
    robot = load_robot("talos_upper_body")
    t = np.linspace(0, 1, 11)
    q = robot.q0 + np.outer(t, np.linspace(0.1, 0.5, robot.nq))
    ball = np.array([0.6, 0.3, 1.0])
    cfg = {"experiment": "multi", "robot": "talos_upper_body",
           "obstacles": {"ball": {"motion": {"type": "static", "position": ball.tolist()}}},
           "phases": {"reach": {"task": {"type": "point_point", "frame": "gripper_left_base_link",
                                         "offset": [0, 0, -0.16], "obstacle": "ball", "distance": 0.04}}}}
    panel = rf._hand_ball_panel(cfg, {"a": _result("a", t, q)})
    assert panel is not None and panel.limit == 0.04 and panel.ylabel == "distance [m]"
    data = robot.model.createData()
    fid = robot.model.getFrameId("gripper_left_base_link")
    for k in (0, 5, 10):
        pin.forwardKinematics(robot.model, data, q[k])
        M = pin.updateFramePlacement(robot.model, data, fid)
        want = np.linalg.norm(M.translation + M.rotation @ np.array([0, 0, -0.16]) - ball)
        assert panel.series["label a"][k] == pytest.approx(want, abs=1e-12)
    assert rf._hand_ball_panel({**cfg, "phases": {}}, {"a": _result("a", t, q)}) is None


@pytest.mark.parametrize(("experiment", "mode", "title", "unit"), [
    ("cup_on_table_velocity", "velocity", "control effort (Table 6.1)", "∫‖q̇‖ dt [rad]"),
    ("sovfi_dynamic_obstacle", "torque", "control effort", "∫‖τ‖ dt [N·m·s]")])
def test_effort_units_and_title(tmp_path, experiment, mode, title, unit):
    t = np.linspace(0, 1, 5)
    results = {c: _result(c, t, np.zeros((5, 2)), mode=mode) for c in ("a", "bb")}
    ax = rf._effort_axes({"experiment": experiment}, results, tmp_path / "effort.png")
    assert ax.get_title() == title and ax.get_ylabel() == unit
    assert [b.get_height() for b in ax.patches] == [results["a"].metrics["control_effort"],
                                                   results["bb"].metrics["control_effort"]]
    assert (tmp_path / "effort.png").is_file()
    mobile = rf._effort_axes({"experiment": experiment, "robot": "mobile_holonomic_ur5"}, results, tmp_path / "e2.png")
    assert mobile.get_ylabel() == unit.replace("]", "; m for translations]" if mode == "velocity" else "; N·s for forces]")
    ur5 = rf._effort_axes({"experiment": experiment, "robot": "ur5"}, results, tmp_path / "e3.png")
    assert ur5.get_ylabel() == unit  # revolute joints only


def test_experiment_figures_write_every_file(tmp_path):
    t = np.linspace(0, 1, 20)
    results = {c: _result(c, t, np.zeros((20, 6)) + 0.1 * t[:, None]) for c in ("a", "b")}
    cfg = {"experiment": "sovfi_dynamic_obstacle", "robot": "ur5", "task": {"type": "position"}}
    paths = rf.experiment_figures(cfg, results, tmp_path)
    assert [p.name for p in paths] == ["distances.png", "task.png", "joints.png", "effort.png"]
    assert all(p.is_file() for p in paths)


def test_cost_and_accuracy_figures(tmp_path):
    """cost_scaling.png: integer n ticks at the sizes, no overlapping minor labels; Fig. 6.21 bars linear and labelled."""
    from wbcvfi.reports import accuracy, cost

    fig = Figure()
    ax = fig.subplots()
    sizes = np.array([2, 4, 8, 16])
    ax.loglog(sizes, sizes ** 2.0)
    cost._log_axes(ax, sizes)
    fig.canvas.draw()
    assert [tk.get_text() for tk in ax.get_xticklabels()] == ["2", "4", "8", "16"]
    assert all(not tk.get_text() for tk in ax.yaxis.get_minorticklabels())
    times = {"dqgp": {"mean": 120.0, "std": 5.0}, "dqgp_batched": {"per_sample": 2.5}, "rnea": {"mean": 10.0, "std": 1.0}}
    joints = [{"name": "j1", "mean_pct_error": 1e-6, "std_pct_error": 1e-7, "median_pct_error": 1e-6}]
    names = accuracy._figures(tmp_path, joints, times)
    assert names == ["fig6_20_error.png", "fig6_21_time.png"]
    image = matplotlib.image.imread(tmp_path / "fig6_21_time.png")[..., :3]
    cyan = np.all(np.abs(image - np.array([0x17, 0xBE, 0xCF]) / 255) < 0.05, axis=-1).sum()  # the 2.5 µs bar
    gray = np.all(np.abs(image - np.array([0x7F, 0x7F, 0x7F]) / 255) < 0.05, axis=-1).sum()  # the 10 µs bar
    assert cyan > 150, f"the 2.5 µs bar shows only {cyan} pixels"
    assert 2.5 < gray / cyan < 6  # linear bars: areas in proportion to 10 / 2.5 (error bars and edges aside)

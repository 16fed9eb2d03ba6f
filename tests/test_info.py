"""``wbcvfi info ROBOT --frames [FILTER]`` (poses at q0, checked against the DQ kinematics) and
``--pairs FILTER --count N``."""

from __future__ import annotations

import re

import numpy as np

from wbcvfi.cli import main
from wbcvfi.dq import to_matrix
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot

VEC = r"\[([-+0-9., ]+)\]"


def _frame_lines(out: str) -> dict[str, list[np.ndarray]]:
    rows = {}
    for line in out.splitlines():
        vecs = re.findall(VEC, line)
        if len(vecs) == 4:
            rows[line.split()[0]] = [np.array([float(x) for x in v.split(",")]) for v in vecs]
    return rows


def test_frames_give_position_and_axes_at_q0(capsys) -> None:
    assert main(["info", "ur5", "--frames", "--count", "0"]) == 0
    rows = _frame_lines(capsys.readouterr().out)
    ur5 = load_robot("ur5")
    assert set(rows) == {f.name for f in ur5.model.frames}
    kin = Kinematics(ur5.model).update(ur5.q0)
    for name in ("tool0", "wrist_2_link", "shoulder_link"):
        T = to_matrix(kin.poses(name))  # the DQ forward kinematics, not Pinocchio
        position, *axes = rows[name]
        assert np.allclose(position, T[:3, 3], atol=6e-4)  # printed to 3 decimals
        for k in range(3):
            assert np.allclose(axes[k], T[:3, k], atol=6e-4)


def test_frames_filter_glob_substring_count_and_suggestion(capsys) -> None:
    assert main(["info", "talos_upper_body", "--frames", "gripper_left*link", "--count", "0"]) == 0
    names = set(_frame_lines(capsys.readouterr().out))
    robot = load_robot("talos_upper_body")
    expected = {f.name for f in robot.model.frames if f.name.startswith("gripper_left") and f.name.endswith("link")}
    assert names == expected and names
    assert main(["info", "talos_upper_body", "--frames", "GRIPPER_LEFT", "--count", "3"]) == 0
    out = capsys.readouterr().out
    n_sub = sum("gripper_left" in f.name for f in robot.model.frames)
    assert len(_frame_lines(out)) == 3 and f"... {n_sub - 3} more" in out
    assert main(["info", "ur5", "--frames", "tool9"]) == 0
    assert "no frame matches 'tool9'; did you mean tool0?" in capsys.readouterr().out


def test_pairs_filter_and_count(capsys) -> None:
    robot = load_robot("talos_upper_body")
    pairs = robot.collision_pair_names()
    want = [p for p in pairs if "arm_left_7" in p[0] or "arm_left_7" in p[1]]
    assert main(["info", "talos_upper_body", "--pairs", "arm_left_7", "--count", "0"]) == 0
    out = capsys.readouterr().out
    assert f"filter 'arm_left_7': {len(want)} pair(s)" in out
    for a, b in want:
        assert re.search(rf"^\s+{a}\s+{b}$", out, re.M)
    assert main(["info", "talos_upper_body", "--pairs"]) == 0  # default: at most 50 of the 754
    out = capsys.readouterr().out
    assert f"... {len(pairs) - 50} more" in out and len(out.splitlines()) < 300


def test_count_must_be_a_non_negative_integer(capsys) -> None:
    assert main(["info", "ur5", "--pairs", "--count", "-1"]) == 2
    assert "expected an integer >= 0" in capsys.readouterr().err
    assert main(["info", "ur5", "--frames", "--count", "x"]) == 2

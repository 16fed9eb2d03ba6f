"""Unknown names: "did you mean ..." (difflib) first, and a short list when there are many names."""

from __future__ import annotations

import difflib

import pytest

from wbcvfi.cli import main
from wbcvfi.errors import UnknownNameError, close_matches
from wbcvfi.robots import load_robot


def test_few_names_are_all_listed_close_ones_first() -> None:
    err = UnknownNameError("benchmark", "geometri", ["qp", "dynamics", "geometry", "control"])
    assert str(err) == ("unknown benchmark 'geometri'; did you mean 'geometry'? "
                        "valid choices: geometry, control, dynamics, qp")
    assert str(UnknownNameError("x", "zzz", ["b", "a"])) == "unknown x 'zzz'; valid choices: a, b"
    assert err.choices == ["control", "dynamics", "geometry", "qp"] and err.close == ["geometry"]


def test_a_talos_frame_typo_names_the_frame_meant_and_not_121_names() -> None:
    robot = load_robot("talos_upper_body")
    frames = [f.name for f in robot.model.frames]
    assert len(frames) > 100
    with pytest.raises(UnknownNameError) as info:
        robot.frame_id("gripper_rigth_base_link")
    text = str(info.value)
    assert "did you mean 'gripper_right_base_link'" in text
    assert f"({len(frames)} in all)" in text
    listed = text.split("the closest: ", 1)[1].rstrip(", .").split(", ")
    assert 1 <= len(listed) <= 5 and set(listed) <= set(frames)
    # the same ranking as difflib's own on the frame names
    assert listed[0] == difflib.get_close_matches("gripper_rigth_base_link", frames, n=1)[0]


def test_many_names_without_a_close_one_list_the_first_20() -> None:
    names = [f"name_{i:03d}" for i in range(50)]
    text = str(UnknownNameError("thing", "qqqqqqqqqqqqqq", names))
    assert text.endswith(", ".join(names[:20]) + ", ... (50 in all)")


def test_close_matches_case_and_substring() -> None:
    assert close_matches("TOOL0", ["tool0", "base"]) == ["tool0"]
    assert close_matches("wrist", ["wrist_1_link", "wrist_2_link", "base"])[:2] == ["wrist_1_link", "wrist_2_link"]
    assert close_matches("xy", ["xyz_long_name"]) == []  # too short for substring matches, too far for difflib


def test_cli_robot_typo_suggests(capsys) -> None:
    assert main(["info", "talos_uper_body"]) == 2
    assert "did you mean 'talos_upper_body'" in capsys.readouterr().err

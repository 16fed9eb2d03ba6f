"""The README's Python API examples run as written: a finite torque, an inspectable QP, and a closed loop
that keeps the end-effector outside the 0.22 m safe sphere of the falling ball (checked here with Pinocchio's
frame placement and the ball's closed-form position, not with the controller's own monitor)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pinocchio as pin

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_examples_run():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert len(blocks) >= 3, "README lost its Python API examples"
    scope: dict = {}
    exec(compile(blocks[0], str(README), "exec"), scope)  # noqa: S102 - our own README
    tau, problem = scope["tau"], scope["problem"]
    assert tau.shape == (6,) and np.all(np.isfinite(tau))
    assert problem.n == 6 and "ee_ball" in problem.row_names()  # the QP can be inspected, rows named
    assert np.all(np.isfinite(problem.lb)) and np.all(np.isfinite(problem.ub))  # joint limits held by default
    exec(compile(blocks[1], str(README), "exec"), scope)  # noqa: S102 - continues the first example
    ur5, plant, ball = scope["ur5"], scope["plant"], scope["ball"]
    s = plant.state
    data = ur5.model.createData()
    pin.framesForwardKinematics(ur5.model, data, s.q)
    p = data.oMf[ur5.model.getFrameId("tool0")].translation
    assert np.linalg.norm(p - ball.position(s.t)[0]) >= 0.22 - 1e-3
    assert scope["closest"] >= 0.22 - 1e-3
    exec(compile(blocks[2], str(README), "exec"), scope)  # noqa: S102
    assert np.all(np.isfinite(scope["tau_numpy"]))

"""The README's library example runs as written and gives a finite torque (Pinocchio plant units)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert blocks, "README has no python example"
    scope: dict = {}
    exec(compile(blocks[0], str(README), "exec"), scope)  # noqa: S102 - our own README
    tau, problem = scope["tau"], scope["problem"]
    assert tau.shape == (6,) and np.all(np.isfinite(tau))
    assert problem.n == 6 and problem.n_in == 1  # the QP can be inspected: 6 accelerations, one VFI row
    assert len(blocks) >= 2, "README lost its compiled-controller example"
    exec(compile(blocks[1], str(README), "exec"), scope)  # noqa: S102 - continues the first example
    qdd, fast = scope["qdd"], scope["fast"]
    assert qdd.shape == (6,) and np.all(np.isfinite(qdd)) and fast.last_backend == "active_set"
    assert fast.build(scope["ur5"].q0, np.zeros(6)).row_names() == ["tilt_cone_tool0", "ee_ball"]

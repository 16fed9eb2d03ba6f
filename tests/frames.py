"""Frame placements of a Pinocchio model for the experiments' outcome tests (Pinocchio's own forward
kinematics: the independent reference for where a held frame went)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin


class FramePlacements:
    """``placement(q, frame)`` = oMf [SE3] and ``change(q0, q1, frame)`` = max |log6(oMf(q0)⁻¹ oMf(q1))|
    [m or rad]: how far a frame moved between two configurations."""

    def __init__(self, model: Any) -> None:
        self.model, self.data = model, model.createData()

    def placement(self, q: np.ndarray, frame: str) -> Any:
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.model.getFrameId(frame)].copy()

    def change(self, q0: np.ndarray, q1: np.ndarray, frame: str) -> float:
        return float(np.abs(pin.log6(self.placement(q0, frame).inverse() * self.placement(q1, frame)).vector).max())

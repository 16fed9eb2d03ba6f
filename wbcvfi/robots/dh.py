"""Build a serial robot from Denavit-Hartenberg parameters.

A row is ``(theta_offset, d, a, alpha)`` (rad, m, m, rad) per joint (``layout="rows"``, an (n, 4)
array). DQ Robotics' matrices (``DQ_SerialManipulatorDH(A)``) have one *column* per joint, rows
theta, d, a, alpha and optionally the joint type (0 revolute, 1 prismatic): pass them with
``layout="dqrobotics"`` (4 x n or 5 x n). A 4 x 4 or 5 x 4 matrix reads both ways, so for those shapes
the layout must be given; other shapes are checked against the layout. Joint types are ``"R"``/``"P"``
or dqrobotics' integers 0/1 (``DQ_JointType.REVOLUTE`` / ``PRISMATIC``, formerly
``JOINT_ROTATIONAL`` / ``JOINT_PRISMATIC``). Robotics Toolbox for Python: ``RevoluteDH(d, a, alpha,
offset)`` is the row ``(offset, d, a, alpha)`` with ``convention="standard"``; ``RevoluteMDH`` the
same with ``convention="modified"``; ``PrismaticDH(theta, a, alpha, offset)`` is ``(theta, offset,
a, alpha)`` with type ``"P"``.

- standard: ``T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``; joint i moves about / along
  ``z_{i-1}``.  Pinocchio joint i sits at DH frame i-1 rotated by ``Rz(theta_offset_i)``, and
  the DH link frame i is a body frame ``link{i}`` at ``Tz(d_i) Tx(a_i) Rx(alpha_i)`` in it.
- modified (Craig): row i holds ``(theta_i, d_i, a_{i-1}, alpha_{i-1})`` and
  ``T_i = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)``; the joint frame is the link frame.

For a revolute joint ``theta_i = theta_offset_i + q_i``; for a prismatic one ``d_i + q_i``.
In both conventions the frame ``link{i}`` coincides with DH frame i, and link inertias are
given in it.  Frame ``base`` is DH frame 0 (at ``base`` in the world), frame ``tool`` is at
``tool`` in the last link frame.  Each link gets a capsule joining its joint to the next one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Union

import numpy as np
import pinocchio as pin

from wbcvfi.errors import ConfigError, ShapeError
from wbcvfi.robots.build import (
    JointLimits,
    ModelBuilder,
    capsule_between,
    inertia_from_parameters,
    remove_pairs_in_contact,
)
from wbcvfi.robots.robot import Robot
from wbcvfi.robots.sources import setup_collision_pairs

#: A link inertia: a pinocchio.Inertia, (mass, com, inertia3x3) or {"mass", "com", "inertia"}.
LinkInertia = Union[pin.Inertia, Sequence[Any], Mapping[str, Any]]
#: Placeholder inertia when none is given: 1 kg at the link frame origin, 0.01 kg m^2 isotropic.
DEFAULT_INERTIA = (1.0, np.zeros(3), 0.01 * np.eye(3))
DEFAULT_LIMITS = {
    "R": JointLimits(-np.pi, np.pi, velocity=2.0, effort=100.0),  # rad, rad/s, N m
    "P": JointLimits(-1.0, 1.0, velocity=1.0, effort=100.0),  # m, m/s, N
}


def _rot(axis: str, angle: float) -> pin.SE3:
    r = {"x": pin.utils.rotate("x", angle), "z": pin.utils.rotate("z", angle)}[axis]
    return pin.SE3(r, np.zeros(3))


def _trans(axis: str, length: float) -> pin.SE3:
    return pin.SE3(np.eye(3), length * np.eye(3)[{"x": 0, "z": 2}[axis]])


def _se3(value: pin.SE3 | np.ndarray | None, what: str) -> pin.SE3:
    if value is None:
        return pin.SE3.Identity()
    if isinstance(value, pin.SE3):
        return value.copy()
    mat = np.asarray(value, dtype=float)
    if mat.shape != (4, 4):
        raise ShapeError(f"{what} must be a pinocchio.SE3 or a 4x4 homogeneous matrix, got shape {mat.shape}")
    return pin.SE3(mat)


def _inertia(value: LinkInertia | None, i: int) -> pin.Inertia:
    if value is None:
        value = DEFAULT_INERTIA
    if isinstance(value, pin.Inertia):
        return value.copy()
    if isinstance(value, Mapping):
        value = (value["mass"], value["com"], value["inertia"])
    mass, com, inertia = value
    return inertia_from_parameters(float(mass), com, np.asarray(inertia, dtype=float), what=f"link{i}")


#: Accepted layouts of the DH array (see the module docstring).
LAYOUTS = ("rows", "dqrobotics")
#: dqrobotics' joint-type integers (DQ_JointType; DQ_SerialManipulatorDH.JOINT_ROTATIONAL = 0, JOINT_PRISMATIC = 1).
DQROBOTICS_TYPES = {0: "R", 1: "P"}
_DQ_OTHER = {2: "SPHERICAL", 3: "CYLINDRICAL", 4: "PLANAR", 5: "SIX_DOF", 6: "HELICAL"}


def _joint_type(t: Any, i: int) -> str:
    """'R' / 'P' from a letter or a dqrobotics integer (0 revolute, 1 prismatic), for joint ``i``."""
    if isinstance(t, str):
        if t.upper() in ("R", "P"):
            return t.upper()
    elif isinstance(t, (int, float, np.integer, np.floating)) and not isinstance(t, bool) and float(t).is_integer():
        k = int(t)
        if k in DQROBOTICS_TYPES:
            return DQROBOTICS_TYPES[k]
        if k in _DQ_OTHER:
            raise ValueError(f"joint_types[{i}] = {k}: dqrobotics' {_DQ_OTHER[k]} joint has no DH row; "
                             "DH robots take 0 (revolute) or 1 (prismatic)")
    raise ValueError(f"joint_types[{i}] = {t!r}: give 'R' or 'P', or dqrobotics' 0 (revolute) / 1 (prismatic)")


def _joint_types(joint_types: str | Sequence[str | int] | np.ndarray | None, n: int) -> list[str]:
    types = ["R"] * n if joint_types is None else [_joint_type(t, i) for i, t in enumerate(joint_types)]
    if len(types) != n:
        raise ValueError(f"joint_types must give one type per joint ({n}), got {len(types)}: {joint_types!r}")
    return types


def _dh_table(dh: Any, layout: str | None) -> tuple[np.ndarray, np.ndarray | None]:
    """(n, 4) rows (theta_offset, d, a, alpha) and the dqrobotics type row (or None) of ``dh``."""
    m = np.asarray(dh, dtype=float)
    rows_help = "one row (theta_offset, d, a, alpha) per joint"
    dq_help = "dqrobotics: one column per joint, rows theta, d, a, alpha[, type]"
    if m.ndim != 2 or m.size == 0:
        raise ShapeError(f"dh_rows must be a 2-D array ({rows_help}; or {dq_help}), got shape {m.shape}")
    if layout is None:
        if m.shape[1] == 4 and m.shape[0] in (4, 5):
            raise ShapeError(
                f"a {m.shape[0]}x4 DH matrix reads two ways: {m.shape[0]} joints ({rows_help}) or 4 joints "
                f"({dq_help}); pass layout='rows' or layout='dqrobotics'")
        if m.shape[1] != 4 and m.shape[0] in (4, 5):
            raise ShapeError(f"dh_rows of shape {m.shape} has dqrobotics' layout ({dq_help}): pass "
                             f"layout='dqrobotics', or give {rows_help} (its transpose)")
        layout = "rows"
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    if layout == "rows":
        if m.shape[1] != 4:
            raise ShapeError(f"dh_rows with layout='rows' must have shape (n, 4) ({rows_help}), got {m.shape}")
        return m, None
    if m.shape[0] not in (4, 5):
        raise ShapeError(f"a DH matrix with layout='dqrobotics' must have shape (4, n) or (5, n) ({dq_help}), "
                         f"got {m.shape}")
    return m[:4].T.copy(), (m[4] if m.shape[0] == 5 else None)


def _per_joint(values: Sequence[Any] | None, n: int, what: str) -> list[Any]:
    values = [None] * n if values is None else list(values)
    if len(values) != n:
        raise ShapeError(f"{what} must have one entry per joint ({n}), got {len(values)}")
    return values


def robot_from_dh(
    dh_rows: Sequence[Sequence[float]] | np.ndarray,
    *,
    convention: str = "standard",
    joint_types: str | Sequence[str | int] | np.ndarray | None = None,
    layout: str | None = None,
    inertias: Sequence[LinkInertia | None] | None = None,
    name: str = "dh_robot",
    base: pin.SE3 | np.ndarray | None = None,
    tool: pin.SE3 | np.ndarray | None = None,
    position_limits: Sequence[tuple[float, float]] | None = None,
    velocity_limits: Sequence[float] | None = None,
    effort_limits: Sequence[float] | None = None,
    link_radius: float = 0.03,
) -> Robot:
    """A fixed-base serial :class:`Robot` from DH rows (see the module docstring for conventions).

    Args:
        dh_rows: (n, 4) rows ``(theta_offset rad, d m, a m, alpha rad)``, or with ``layout="dqrobotics"``
            dqrobotics' (4, n) / (5, n) matrix (rows theta, d, a, alpha[, type]; one column per joint).
        convention: ``"standard"`` or ``"modified"`` (Craig; dqrobotics' ``DQ_SerialManipulatorMDH``).
        joint_types: ``"R"`` (revolute) or ``"P"`` (prismatic) per joint, e.g. ``"RRP"``, or dqrobotics'
            integers ``[0, 0, 1]`` (0 revolute, 1 prismatic); all R by default (or the 5th row of a
            dqrobotics matrix, which must then agree with ``joint_types`` if both are given).
        layout: ``"rows"`` or ``"dqrobotics"``; ``None`` reads an (n, 4) array as rows and asks for the
            layout when the shape is ambiguous (4 x 4, 5 x 4) or dqrobotics-shaped.
        inertias: per link, a :class:`pinocchio.Inertia` or ``(mass kg, com (3,) m, inertia (3, 3)
            kg m^2 about the CoM)``, all in the DH link frame; ``None`` entries (or ``None``) give
            :data:`DEFAULT_INERTIA`.
        base: pose of DH frame 0 in the world (SE3 or 4x4). tool: pose of frame ``tool`` in the last link frame.
        position_limits / velocity_limits / effort_limits: per joint; defaults :data:`DEFAULT_LIMITS`.
        link_radius: capsule radius of the link geometry (m).
    """
    rows, type_row = _dh_table(dh_rows, layout)
    if convention not in ("standard", "modified"):
        raise ValueError(f"convention must be 'standard' or 'modified', got {convention!r}")
    n = rows.shape[0]
    types = _joint_types(joint_types if joint_types is not None else type_row, n)
    if type_row is not None and joint_types is not None and _joint_types(type_row, n) != types:
        raise ValueError(f"joint_types {''.join(types)} disagree with the DH matrix's type row "
                         f"{''.join(_joint_types(type_row, n))}")
    links = [_inertia(v, i + 1) for i, v in enumerate(_per_joint(inertias, n, "inertias"))]
    pos_lim = _per_joint(position_limits, n, "position_limits")
    vel_lim = _per_joint(velocity_limits, n, "velocity_limits")
    eff_lim = _per_joint(effort_limits, n, "effort_limits")

    b = ModelBuilder(name)
    b.add_frame("base", 0, _se3(base, "base"))
    pre = _se3(base, "base")  # fixed transform from the parent joint frame up to the joint's own offset
    parent, link_frames = 0, []
    for i, ((theta, d, a, alpha), kind) in enumerate(zip(rows, types)):
        if convention == "standard":
            placement = pre * _rot("z", theta)
            link = _trans("z", d) * _trans("x", a) * _rot("x", alpha)
        else:
            placement = pre * _rot("x", alpha) * _trans("x", a) * _rot("z", theta) * _trans("z", d)
            link = pin.SE3.Identity()
        default = DEFAULT_LIMITS[kind]
        lo, hi = pos_lim[i] if pos_lim[i] is not None else (default.lower, default.upper)
        limits = JointLimits(float(lo), float(hi), float(vel_lim[i] if vel_lim[i] is not None else default.velocity),
                             float(eff_lim[i] if eff_lim[i] is not None else default.effort))
        joint_model = pin.JointModelRZ() if kind == "R" else pin.JointModelPZ()
        parent = b.add_joint(f"joint{i + 1}", joint_model, placement, limits, parent=parent)
        link_frames.append(b.add_body(f"link{i + 1}", parent, links[i], link))
        pre = link if convention == "standard" else pin.SE3.Identity()
    tool_in_joint = pre * _se3(tool, "tool")
    b.add_frame("tool", parent, tool_in_joint)

    _add_link_capsules(b, link_frames, tool_in_joint, link_radius)
    q0 = np.clip(np.zeros(b.model.nq), b.model.lowerPositionLimit, b.model.upperPositionLimit)
    setup_collision_pairs(b.model, b.collision, extra_disabled=[(f"link{i}", f"link{i + 1}") for i in range(1, n)])
    remove_pairs_in_contact(b.model, b.collision, q0)
    return Robot(name=name, model=b.model, collision_model=b.collision, visual_model=b.visual, q0=q0,
                 description=f"{n}-joint {convention}-DH robot ({''.join(types)})",
                 key_frames={"base": "base", "tool": "tool"})


def _add_link_capsules(b: ModelBuilder, link_frames: list[int], tool_in_joint: pin.SE3, radius: float) -> None:
    """Capsule from each joint origin to the next joint origin (the last one to the tool)."""
    model = b.model
    for k, frame in enumerate(link_frames):
        joint = model.frames[frame].parentJoint
        end = model.jointPlacements[joint + 1].translation if k + 1 < len(link_frames) else tool_in_joint.translation
        segment = capsule_between(np.zeros(3), end, radius)
        if segment is not None:
            in_link = model.frames[frame].placement.inverse() * segment[1]
            b.add_geometry(f"{model.frames[frame].name}_capsule", frame, segment[0], in_link)


def robot_from_dh_file(path: str | Path) -> Robot:
    """A DH robot from a YAML file with keys ``rows`` (one list per joint; ``layout: dqrobotics`` for
    dqrobotics' one list per parameter) and optionally ``name``, ``convention``,
    ``joint_types``, ``position_limits``, ``velocity_limits``, ``effort_limits``, ``inertias``
    (list of ``{mass, com, inertia}``), ``base`` and ``tool`` (4x4 lists). See ``models/ur5_dh.yaml``.
    """
    import yaml

    spec = yaml.safe_load(Path(path).read_text())
    if not isinstance(spec, dict) or "rows" not in spec:
        raise ConfigError(f"{path}: a DH file needs a 'rows' list of [theta_offset, d, a, alpha]")
    kwargs = {k: spec[k] for k in ("convention", "joint_types", "inertias", "position_limits",
                                   "velocity_limits", "effort_limits", "layout") if k in spec}
    kwargs.setdefault("layout", "rows")  # a file's 'rows' are one list per joint unless it says otherwise
    for key in ("base", "tool"):
        if key in spec:
            kwargs[key] = np.asarray(spec[key], dtype=float)
    return robot_from_dh(spec["rows"], name=spec.get("name", Path(path).stem), **kwargs)

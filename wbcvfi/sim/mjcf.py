"""MJCF (MuJoCo) models generated from Pinocchio models, for the independent simulator of Table 6.4.

:func:`mjcf_from_pinocchio` writes an MJCF string with the same bodies, masses, CoM inertias,
joints and gravity as a fixed-base Pinocchio model; :func:`diffdrive_mjcf` replaces the planar
base joints of a differential-drive model by a free-floating chassis on two real wheels.

Modelling choices (each one deliberate; see also the validate-sim report):

- **Bodies.** One MuJoCo ``body`` per Pinocchio joint ``j``, child of the body of ``parents[j]``,
  placed at ``jointPlacements[j]`` (``pos`` in m, ``quat`` = w x y z). Pinocchio has already merged
  the fixed links of each body into ``model.inertias[j]``. A massless joint body (the base x and y
  joints) whose only child sits at the identity placement is merged with that child: the joints
  then share one MuJoCo body, where MuJoCo composes them in order about the successively moved
  frame, exactly as Pinocchio composes identity-placed joints (MuJoCo refuses moving massless bodies).
- **Inertia.** Pinocchio's ``Inertia`` holds the mass (kg), the CoM ``lever`` (m, body frame) and
  the rotational inertia *about the CoM, in the body frame* (kg m^2). MJCF ``inertial`` takes
  ``pos`` = lever and ``fullinertia`` = "ixx iyy izz ixy ixz iyz" of the same tensor, also about the
  CoM in the body frame (MuJoCo diagonalises it into ``body_inertia`` + ``body_iquat``).
  ``compiler inertiafromgeom="false"``: geoms never add mass; ``balanceinertia`` stays off.
- **Joints.** Revolute about x/y/z or an unaligned axis -> ``hinge``; prismatic -> ``slide``; axis in
  the joint frame, at the body origin. No ``range`` is written, so joints are unlimited (Pinocchio's
  forward dynamics ignores position limits too). MJCF ``armature``, ``damping``, ``frictionloss`` and
  ``stiffness`` stay at 0; Pinocchio's ``armature``, ``damping`` and ``friction`` are 0 in these models
  and a non-zero value raises :class:`MjcfError`. Joints with nq != 1 or nv != 1 (free flyer,
  spherical, continuous "unbounded" joints) are rejected with a clear error.
- **Gravity** = ``model.gravity.linear`` (m/s^2). No other forces: no air, no joint friction.
- **Contacts.** Fixed-base models have no geoms at all, so nothing collides. The differential drive
  has a ground plane, two wheels and two caster spheres (below).
- **Integrator.** ``RK4`` by default (4th order, no numerical damping; MuJoCo's ``Euler`` would make
  the finite difference of the logged velocities equal to the logged ``qacc`` by construction).
  Time step ``timestep`` (s): the generators default to 1 ms (fixed base) and 0.5 ms (wheels);
  validate-sim chooses per model (``wbcvfi.reports.validate_sim.SETTINGS``: 0.25 ms for the chain).
  Applied torques are computed by MuJoCo's control callback at every RK4 stage
  (:mod:`wbcvfi.sim.mujoco_sim`).

Differential drive (:func:`diffdrive_mjcf`, thesis (5.47)/(5.48)):

- The chassis is a ``freejoint`` body whose frame is Pinocchio's yaw-joint frame (on the ground,
  on the rotation axis). Base coordinates are read as x, y = free-joint position, yaw =
  atan2(R[1, 0], R[0, 0]) of the chassis rotation (unwrapped over time), rates from the world-frame
  linear velocity and the world z component of the angular velocity (:func:`diffdrive_state`).
- Wheel radius r = chassis bottom height = ``BASE_CENTER_HEIGHT - BASE_SIZE[2] / 2`` = 0.10 m; the
  wheels sit beside the box on the yaw axis (so that the base origin has no lateral velocity, the
  constraint (5.48)), track = ``BASE_SIZE[1] + wheel width`` = 0.55 m. Each wheel has the inertia of a
  solid cylinder of ``mass`` kg, on a passive hinge (no motor, no damping); its contact shape is a
  crowned tyre, an ellipsoid of semi-axes (r, width / 2, r): one contact point, as (5.48) assumes (a
  flat cylinder touches the ground along a line, and turning then scrubs the tyre: with friction 1
  the scrub moment of the two wheels, about mu N width / 2 each, exceeds the applied yaw moments and
  the base sticks and slips). The chassis inertia is the
  Pinocchio body inertia *minus* the two wheels, so the rigid assembly (wheels locked) has exactly
  Pinocchio's mass, CoM and inertia. The wheels' spin inertia I = m r^2 / 2 is the one
  physical addition: rolling adds 2 I / r^2 (kg) to the forward mass and 2 I (t/2)^2 / r^2 to the
  yaw inertia, both in :data:`WheelSpec` terms (:func:`wheel_spin_inertia`).
- Wheel-ground contact: ``condim`` 3 (sliding friction, coefficient ``friction``), elliptic friction
  cone with ``impratio`` 10 (stiffer friction, less creep); contact ``solref`` (time constant, damping
  ratio) ``solref``. Two massless caster spheres (front and back) are fixed to the chassis with
  frictionless contacts (``condim`` 1): passive ball casters that only carry weight. The ground plane
  has ``condim`` 1 too, because MuJoCo gives a contact the larger ``condim`` of its two geoms.
- The base is driven by the generalized forces (tau_x, tau_y, tau_yaw) of the Pinocchio model,
  applied to the chassis as a world force (tau_x, tau_y, 0) N with a moment (0, 0, tau_yaw) N m at the
  chassis frame origin (``mujoco.mj_applyFT``): the same virtual work as in Pinocchio.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

__all__ = ["mjcf_from_pinocchio", "diffdrive_mjcf", "WheelSpec", "joint_maps", "diffdrive_state",
           "apply_base_wrench", "wheel_spin_inertia", "MjcfError"]


class MjcfError(ValueError):
    """A Pinocchio model that this generator cannot translate faithfully."""


_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _f(x: float) -> str:
    return repr(float(x))


def _vec(v: np.ndarray) -> str:
    return " ".join(_f(x) for x in np.asarray(v, dtype=float).ravel())


def _quat(R: np.ndarray) -> str:
    q = pin.Quaternion(np.asarray(R))
    return _vec([q.w, q.x, q.y, q.z])


def _joint_xml(model: pin.Model, j: int) -> str:
    """``<joint>`` of Pinocchio joint ``j`` (hinge/slide, axis in the joint frame)."""
    jm = model.joints[j]
    kind = jm.shortname()
    if jm.nq != 1 or jm.nv != 1:
        raise MjcfError(f"joint {model.names[j]!r} ({kind}) has nq={jm.nq}, nv={jm.nv}: only 1-DOF revolute "
                        "or prismatic joints are supported")
    if kind.startswith("JointModelR"):
        typ = "hinge"
    elif kind.startswith("JointModelP"):
        typ = "slide"
    else:
        raise MjcfError(f"joint {model.names[j]!r}: unsupported joint type {kind}")
    letter = kind[len("JointModelR"):]
    axis = _AXES[letter] if letter in _AXES else np.asarray(jm.axis, dtype=float)
    iv = jm.idx_v
    for attr in ("armature", "damping", "friction"):
        if abs(float(getattr(model, attr)[iv])) > 0.0:
            raise MjcfError(f"joint {model.names[j]!r}: non-zero {attr} is not translated")
    return f'<joint name="{model.names[j]}" type="{typ}" axis="{_vec(axis)}"/>'


def _inertial_xml(inertia: pin.Inertia) -> str:
    """``<inertial>`` of a Pinocchio inertia: pos = CoM, fullinertia about the CoM, body frame."""
    I = inertia.inertia
    full = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    return f'<inertial pos="{_vec(inertia.lever)}" mass="{_f(inertia.mass)}" fullinertia="{_vec(full)}"/>'


def _children(model: pin.Model) -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {j: [] for j in range(model.njoints)}
    for j in range(1, model.njoints):
        kids[model.parents[j]].append(j)
    return kids


def _body_groups(model: pin.Model, kids: dict[int, list[int]], j: int) -> list[int]:
    """Joint ``j`` and the identity-placed single children merged into its MuJoCo body (docstring)."""
    group = [j]
    while (model.inertias[group[-1]].mass <= 0.0 and len(kids[group[-1]]) == 1
           and model.jointPlacements[kids[group[-1]][0]].isIdentity(1e-14)):
        group.append(kids[group[-1]][0])
    return group


def _bodies_xml(model: pin.Model, j: int, kids: dict[int, list[int]], indent: str,
                skip_joints: int = 0, inertia: pin.Inertia | None = None, extra: str = "",
                placement: bool = True) -> list[str]:
    """The body subtree of Pinocchio joint ``j``; the first ``skip_joints`` joints of its group are
    left out (the free-floating chassis), ``inertia`` overrides the body inertia, ``extra`` is
    inserted in the body."""
    group = _body_groups(model, kids, j)
    last = group[-1]
    body_inertia = model.inertias[last] if inertia is None else inertia
    if body_inertia.mass <= 0.0:
        raise MjcfError(f"body of joint {model.names[last]!r} is massless and cannot be merged")
    M = model.jointPlacements[j]
    where = f' pos="{_vec(M.translation)}" quat="{_quat(M.rotation)}"' if placement else ""
    lines = [f'{indent}<body name="{model.names[last]}_body"{where}>']
    inner = indent + "  "
    lines += [inner + _joint_xml(model, g) for g in group[skip_joints:]]
    lines.append(inner + _inertial_xml(body_inertia))
    if extra:
        lines += [inner + s for s in extra.strip().splitlines()]
    for c in kids[last]:
        lines += _bodies_xml(model, c, kids, inner)
    lines.append(f"{indent}</body>")
    return lines


def _header(name: str, model: pin.Model, timestep: float, integrator: str, extra_option: str = "",
            flags: str = "") -> list[str]:
    if integrator not in ("RK4", "Euler", "implicit", "implicitfast"):
        raise MjcfError(f"integrator {integrator!r}: choose RK4, Euler, implicit or implicitfast")
    if not timestep > 0:
        raise MjcfError(f"timestep must be > 0 s, got {timestep}")
    return [
        f'<mujoco model="{name}">',
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true" balanceinertia="false"/>',
        f'  <option timestep="{_f(timestep)}" integrator="{integrator}" gravity="{_vec(model.gravity.linear)}"'
        f'{extra_option}>' + (f"<flag {flags}/>" if flags else "") + "</option>",
    ]


def mjcf_from_pinocchio(model: pin.Model, *, timestep: float = 1e-3, integrator: str = "RK4") -> str:
    """MJCF text of a fixed-base Pinocchio model of 1-DOF joints (module docstring).

    MuJoCo's joint names are Pinocchio's; qpos/qvel follow Pinocchio's joint order.
    """
    kids = _children(model)
    lines = _header(model.name or "pinocchio", model, timestep, integrator, flags='contact="disable"')
    lines.append("  <worldbody>")
    for c in kids[0]:
        lines += _bodies_xml(model, c, kids, "    ")
    lines += ["  </worldbody>", "</mujoco>"]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class WheelSpec:
    """Wheels and casters of the differential drive (module docstring); lengths m, masses kg."""

    radius: float
    width: float
    track: float
    mass: float = 0.5
    caster_radius: float = 0.05
    caster_offset: float = 0.3
    friction: float = 1.0
    solref: tuple[float, float] = (0.004, 1.0)

    @classmethod
    def from_mobile(cls, **overrides: float) -> WheelSpec:
        """Wheels derived from the chassis of :mod:`wbcvfi.robots.mobile` (radius = chassis bottom height)."""
        from wbcvfi.robots.mobile import BASE_CENTER_HEIGHT, BASE_SIZE

        width = float(overrides.pop("width", 0.05))
        radius = BASE_CENTER_HEIGHT - 0.5 * float(BASE_SIZE[2])
        caster_r = float(overrides.pop("caster_radius", 0.5 * radius))
        return cls(radius=radius, width=width, track=float(BASE_SIZE[1]) + width, caster_radius=caster_r,
                   caster_offset=0.5 * float(BASE_SIZE[0]) - caster_r, **overrides)

    def inertia(self, side: float) -> pin.Inertia:
        """Solid cylinder (axis y) at (0, side * track / 2, radius) in the chassis frame."""
        r, w, m = self.radius, self.width, self.mass
        I = np.diag([m * (3 * r * r + w * w) / 12, 0.5 * m * r * r, m * (3 * r * r + w * w) / 12])
        local = pin.Inertia(m, np.zeros(3), I)
        return pin.SE3(np.eye(3), np.array([0.0, side * 0.5 * self.track, r])).act(local)


def wheel_spin_inertia(spec: WheelSpec) -> tuple[float, float]:
    """Inertia added by the rolling wheels: forward mass 2 I / r^2 (kg) and yaw inertia
    2 I (t / 2)^2 / r^2 (kg m^2), I = m r^2 / 2 the spin inertia of one wheel."""
    spin = 0.5 * spec.mass * spec.radius**2
    return 2 * spin / spec.radius**2, 2 * spin * (0.5 * spec.track) ** 2 / spec.radius**2


def diffdrive_mjcf(model: pin.Model, spec: WheelSpec, *, timestep: float = 5e-4, integrator: str = "RK4",
                   base_joints: tuple[str, str, str] = ("base_x_joint", "base_y_joint", "base_yaw_joint")) -> str:
    """MJCF text of a differential-drive Pinocchio model: a free chassis on two wheels and two casters.

    The base joints ``base_joints`` (prismatic x, prismatic y, revolute z, identity placements)
    become a free joint ``chassis_free`` of the chassis body; the rest of the tree is as in
    :func:`mjcf_from_pinocchio`. The chassis inertia is the yaw body's minus the wheels'.
    """
    ids = [model.getJointId(n) for n in base_joints]
    if any(i >= model.njoints for i in ids) or [model.parents[i] for i in ids] != [0, ids[0], ids[1]]:
        raise MjcfError(f"diffdrive_mjcf: the model must start with the joints {base_joints} in a chain")
    kids = _children(model)
    if _body_groups(model, kids, ids[0]) != ids:
        raise MjcfError("diffdrive_mjcf: the base joints must be identity-placed with massless x and y bodies")
    chassis = model.inertias[ids[2]] - spec.inertia(+1.0) - spec.inertia(-1.0)
    if chassis.mass <= 0 or np.linalg.eigvalsh(chassis.inertia)[0] <= 0:
        raise MjcfError("diffdrive_mjcf: the wheels are heavier than the chassis body")
    r, hw = spec.radius, 0.5 * spec.width
    sr = _vec(spec.solref)
    wheels = []
    for side, label in ((1.0, "left"), (-1.0, "right")):
        wheels += [
            f'<body name="wheel_{label}" pos="0 {_f(side * 0.5 * spec.track)} {_f(r)}">',
            '  <joint name="wheel_{0}_joint" type="hinge" axis="0 1 0"/>'.format(label),
            "  " + _inertial_xml(pin.Inertia(spec.mass, np.zeros(3), spec.inertia(side).inertia)),
            f'  <geom name="wheel_{label}_geom" type="ellipsoid" size="{_f(r)} {_f(hw)} {_f(r)}" '
            f'condim="3" friction="{_f(spec.friction)} 0 0" solref="{sr}"/>',
            "</body>",
        ]
    cr = spec.caster_radius
    for side, label in ((1.0, "front"), (-1.0, "back")):
        wheels.append(f'<geom name="caster_{label}" type="sphere" size="{_f(cr)}" '
                      f'pos="{_f(side * spec.caster_offset)} 0 {_f(cr)}" condim="1" solref="{sr}"/>')
    lines = _header(model.name or "diffdrive", model, timestep, integrator, ' cone="elliptic" impratio="10"')
    lines += ["  <worldbody>", f'    <geom name="ground" type="plane" size="0 0 1" condim="1" friction="{_f(spec.friction)} 0 0" '
              f'solref="{sr}"/>']
    body = _bodies_xml(model, ids[0], kids, "    ", skip_joints=3, inertia=chassis,
                       extra='<freejoint name="chassis_free"/>\n' + "\n".join(wheels), placement=False)
    body[0] = body[0].replace(f'{model.names[ids[2]]}_body', "chassis")
    lines += body + ["  </worldbody>", "</mujoco>"]
    return "\n".join(lines) + "\n"


def joint_maps(mj_model, model: pin.Model, names: list[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(qpos addresses, dof addresses) in MuJoCo of the Pinocchio joints ``names`` (default: all)."""
    import mujoco

    names = list(model.names)[1:] if names is None else names
    qa, da = [], []
    for n in names:
        jid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, n)
        if jid < 0:
            raise MjcfError(f"joint {n!r} is not in the MuJoCo model")
        qa.append(mj_model.jnt_qposadr[jid])
        da.append(mj_model.jnt_dofadr[jid])
    return np.array(qa), np.array(da)


def diffdrive_state(mj_data, arm_qpos: np.ndarray, arm_dof: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pinocchio coordinates of a MuJoCo differential drive: q = (x, y, yaw, arm), v, and MuJoCo's
    qacc in the same coordinates (m, rad; m/s, rad/s; m/s^2, rad/s^2). Yaw is not unwrapped here.

    Free joint: qpos[0:3] position, qpos[3:7] quaternion (w x y z); qvel[0:3] world linear velocity of
    the chassis origin, qvel[3:6] angular velocity in the chassis frame; qacc their time derivatives.
    The yaw rate and yaw acceleration are the world z components, R omega and R omega_dot
    (d/dt (R omega) = R omega_dot since R [omega]x omega = 0).
    """
    R = _rotation(mj_data.qpos[3:7])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    w = R @ mj_data.qvel[3:6]
    dw = R @ mj_data.qacc[3:6]
    q = np.concatenate([mj_data.qpos[0:2], [yaw], mj_data.qpos[arm_qpos]])
    v = np.concatenate([mj_data.qvel[0:2], [w[2]], mj_data.qvel[arm_dof]])
    a = np.concatenate([mj_data.qacc[0:2], [dw[2]], mj_data.qacc[arm_dof]])
    return q, v, a


def _rotation(quat_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = quat_wxyz / np.linalg.norm(quat_wxyz)
    return pin.Quaternion(w, x, y, z).toRotationMatrix()


def apply_base_wrench(mj_model, mj_data, tau_base: np.ndarray) -> None:
    """Add the Pinocchio base generalized forces (tau_x N, tau_y N, tau_yaw N m) to ``qfrc_applied``
    as a world force (tau_x, tau_y, 0) and moment (0, 0, tau_yaw) at the chassis frame origin."""
    import mujoco

    body = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, "chassis")
    force = np.array([tau_base[0], tau_base[1], 0.0])
    torque = np.array([0.0, 0.0, tau_base[2]])
    mujoco.mj_applyFT(mj_model, mj_data, force, torque, mj_data.xpos[body].copy(), body, mj_data.qfrc_applied)

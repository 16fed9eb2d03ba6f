"""Compiled DQ site kinematics on every joint type against Pinocchio (the oracle) and finite differences.

On every catalogue robot (free-flyer Talos, the mobile bases, the chain, the arms) and on a hand-built
model holding every supported joint type (free-flyer, planar, spherical, translation, revolute and
revolute-unbounded about unaligned axes, prismatic and helical), at random q and v:

- point and direction values vs Pinocchio's frame placements;
- Jacobians vs ``getFrameJacobian`` LOCAL_WORLD_ALIGNED (linear rows for points, omega x l for directions);
- rates vs J v and second derivatives at v_dot = 0 vs Pinocchio's classical accelerations, both also
  vs central finite differences along q(t) = integrate(q, v t);
- the centre of mass of :func:`com_sites` / :func:`com_jet` vs ``centerOfMass`` / ``jacobianCenterOfMass``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.errors import ShapeError, WbcvfiError
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.compiled import CompiledSites, com_jet, com_sites
from wbcvfi.robots import load_robot
from wbcvfi.vfi import DistancePair, RobotPrimitive, StaticObstacle, distance_terms, plane_state
from wbcvfi.vfi.compiled import RowProgram

LWA = pin.LOCAL_WORLD_ALIGNED
ROBOTS = ["talos", "mobile_holonomic_ur5", "mobile_diffdrive_ur5", "mobile_diffdrive_talos_bimanual", "chain",
          "ur5", "panda", "talos_upper_body", "talos_bimanual"]


def _all_joints_model() -> pin.Model:
    """A tree with every supported joint type, random placements, one body and one frame per joint."""
    rng = np.random.default_rng(11)
    m = pin.Model()

    def axis() -> np.ndarray:
        a = rng.normal(size=3)
        return a / np.linalg.norm(a)

    joints = [pin.JointModelFreeFlyer(), pin.JointModelPlanar(), pin.JointModelSpherical(),
              pin.JointModelTranslation(), pin.JointModelRevoluteUnaligned(axis()), pin.JointModelRUBY(),
              pin.JointModelRUBZ(), pin.JointModelPrismaticUnaligned(axis()),
              pin.JointModelPZ(), pin.JointModelHelicalUnaligned(axis(), 0.07), pin.JointModelHX(-0.05),
              pin.JointModelRX(), pin.JointModelSpherical(), pin.JointModelPlanar()]
    parents = [0, 1, 2, 3, 4, 5, 6, 7, 2, 9, 10, 1, 12, 12]  # two branches off the base, one off joint 2
    for k, (jm, par) in enumerate(zip(joints, parents)):
        place = pin.SE3(pin.exp3(rng.normal(size=3)), rng.uniform(-0.3, 0.3, 3))
        jid = m.addJoint(par, jm, place, f"j{k}")
        inertia = pin.Inertia(rng.uniform(0.5, 2.0), rng.uniform(-0.1, 0.1, 3), np.diag(rng.uniform(0.01, 0.1, 3)))
        m.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        fplace = pin.SE3(pin.exp3(rng.normal(size=3)), rng.uniform(-0.2, 0.2, 3))
        m.addFrame(pin.Frame(f"f{k}", jid, 0, fplace, pin.FrameType.OP_FRAME))
    return m


def _model(name: str) -> pin.Model:
    return _all_joints_model() if name == "all_joints" else load_robot(name).model


def _random_state(m: pin.Model, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    q = pin.randomConfiguration(m, np.maximum(m.lowerPositionLimit, -1.5), np.minimum(m.upperPositionLimit, 1.5))
    return q, rng.uniform(-1.0, 1.0, m.nv)


def _sites(m: pin.Model, rng: np.random.Generator) -> tuple[list, list, list, list]:
    """Points (at an offset [m] in the frame) and directions (random unit axes) on up to 14 frames spread over
    the tree; returns sites, kinds, axes and (frame id, offset) per site."""
    kin = Kinematics(m)
    sites, kinds, axes, where = [], [], [], []
    for f in np.unique(np.linspace(1, m.nframes - 1, min(14, m.nframes - 1)).round().astype(int)).tolist():
        a, off = rng.normal(size=3), rng.uniform(-0.1, 0.1, 3)
        sites += [kin.site(f, off), kin.site(f)]
        kinds += ["point", "direction"]
        axes += [None, a / np.linalg.norm(a)]
        where += [(f, off), (f, np.zeros(3))]
    return sites, kinds, axes, where


def _values(m: pin.Model, d: pin.Data, q: np.ndarray, kinds: list, axes: list, where: list) -> np.ndarray:
    """Site points / directions (S, 3) from Pinocchio's frame placements."""
    pin.framesForwardKinematics(m, d, q)
    return np.array([d.oMf[f].act(off) if kind == "point" else d.oMf[f].rotation @ a
                     for kind, a, (f, off) in zip(kinds, axes, where)])


@pytest.mark.parametrize("name", [*ROBOTS, "all_joints"])
def test_site_jets_match_pinocchio_on_every_joint_type(name: str) -> None:
    m = _model(name)
    d = m.createData()
    rng = np.random.default_rng(5)
    sites, kinds, axes, where = _sites(m, rng)
    cs = CompiledSites(m, sites, kinds, axes)
    for _ in range(2):
        q, v = _random_state(m, rng)
        jets = cs(q, v).copy()
        pin.forwardKinematics(m, d, q, v, np.zeros(m.nv))
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        for s, (kind, a, (f, off)) in enumerate(zip(kinds, axes, where)):
            J6 = pin.getFrameJacobian(m, d, f, LWA)
            vel = pin.getFrameVelocity(m, d, f, LWA)
            acc = pin.getFrameClassicalAcceleration(m, d, f, LWA)
            w, wd = vel.angular, acc.angular
            if kind == "point":  # the offset point p = o + r, r = R off: J = J_lin - [r]x J_ang
                r = d.oMf[f].rotation @ off
                value = d.oMf[f].translation + r
                J = J6[:3] - pin.skew(r) @ J6[3:]
                rate = vel.linear + np.cross(w, r)
                ddot = acc.linear + np.cross(wd, r) + np.cross(w, np.cross(w, r))
            else:
                value = d.oMf[f].rotation @ a
                J = -pin.skew(value) @ J6[3:]
                rate = np.cross(w, value)
                ddot = np.cross(wd, value) + np.cross(w, rate)
            assert np.allclose(jets[s, :, 0], value, atol=1e-12)
            assert np.allclose(jets[s, :, 3:], J, atol=1e-12)
            assert np.allclose(jets[s, :, 1], rate, atol=1e-11)
            assert np.allclose(jets[s, :, 1], J @ v, atol=1e-11)
            assert np.allclose(jets[s, :, 2], ddot, atol=1e-10)
        # central finite differences along q(t) = integrate(q, v t), Richardson-extrapolated (error O(h^4))
        rate, ddot = _fd(lambda t: _values(m, d, pin.integrate(m, q, t * v), kinds, axes, where))
        assert np.allclose(jets[:, :, 1], rate, rtol=0.0, atol=1e-8)
        assert np.allclose(jets[:, :, 2], ddot, rtol=0.0, atol=1e-7)


def _fd(f, h: float = 2e-3) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """First and second time derivatives of f(t) at t = 0 by central differences, Richardson-extrapolated."""
    def central(k: float) -> tuple[np.ndarray, np.ndarray]:
        fp, f0, fm = f(k), f(0.0), f(-k)
        return (fp - fm) / (2 * k), (fp - 2 * f0 + fm) / k**2

    (r1, a1), (r2, a2) = central(h), central(h / 2)
    return (4 * r2 - r1) / 3, (4 * a2 - a1) / 3


@pytest.mark.parametrize("name", ["talos", "mobile_holonomic_ur5", "ur5", "all_joints"])  # ur5: universe mass 4 kg
def test_com_jet_matches_pinocchio(name: str) -> None:
    m = _model(name)
    d = m.createData()
    sites, masses = com_sites(m)
    assert np.isclose(masses.sum(), pin.computeTotalMass(m))
    cs = CompiledSites(m, sites, ["point"] * len(sites))
    rng = np.random.default_rng(2)
    for _ in range(2):
        q, v = _random_state(m, rng)
        jet = com_jet(cs(q, v), masses)
        pin.centerOfMass(m, d, q, v, np.zeros(m.nv))
        assert np.allclose(jet[:, 0], d.com[0], atol=1e-12)
        assert np.allclose(jet[:, 1], d.vcom[0], atol=1e-12)
        assert np.allclose(jet[:, 2], d.acom[0], atol=1e-11)
        assert np.allclose(jet[:, 3:], pin.jacobianCenterOfMass(m, d, q), atol=1e-12)
        rate, ddot = _fd(lambda t: pin.centerOfMass(m, d, pin.integrate(m, q, t * v)).copy())
        assert np.allclose(jet[:, 1], rate, rtol=0.0, atol=1e-8)
        assert np.allclose(jet[:, 2], ddot, rtol=0.0, atol=1e-7)
    out = np.zeros((3, 3 + m.nv))
    assert com_jet(cs(q, v), masses, out) is out
    tool = Kinematics(m).site(m.nframes - 1)  # the CoM block after another site
    both = CompiledSites(m, [tool, *sites], ["point"] * (1 + len(sites)))
    assert np.allclose(com_jet(both(q, v), masses, first=1), out, atol=1e-14)
    with pytest.raises(ShapeError, match="masses from site 2"):
        com_jet(both(q, v), masses, first=2)


def test_unnormalised_quaternions_and_angles_give_the_same_jets() -> None:
    m = _all_joints_model()
    rng = np.random.default_rng(4)
    sites, kinds, axes, _ = _sites(m, rng)
    cs = CompiledSites(m, sites, kinds, axes)
    q, v = _random_state(m, rng)
    ref = cs(q, v).copy()
    q2 = q.copy()
    for i in range(1, m.njoints):  # scale every quaternion and (cos, sin) pair: same rotation
        jm = m.joints[i]
        short = jm.shortname()
        if "FreeFlyer" in short:
            q2[jm.idx_q + 3 : jm.idx_q + 7] *= 1.7
        elif short == "JointModelSpherical":
            q2[jm.idx_q : jm.idx_q + 4] *= 0.6
        elif short == "JointModelPlanar":
            q2[jm.idx_q + 2 : jm.idx_q + 4] *= 1.3
        elif jm.nq == 2:
            q2[jm.idx_q : jm.idx_q + 2] *= 0.8
    assert not np.allclose(q2, q)
    assert np.allclose(cs(q2, v), ref, atol=1e-12)


@pytest.mark.parametrize("joint", [pin.JointModelSphericalZYX(), pin.JointModelUniversal(np.array([1.0, 0, 0]),
                                                                                            np.array([0, 1.0, 0]))])
def test_unsupported_joints_raise(joint: pin.JointModel) -> None:
    m = pin.Model()
    m.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "base")
    m.addJoint(1, joint, pin.SE3.Identity(), "bad")
    with pytest.raises(WbcvfiError, match=r"joint 'bad' is JointModel\w+, which is not supported.*valid choices: "
                                          r"JointModelFreeFlyer"):
        CompiledSites(m, [], [])


def test_row_program_on_the_free_flyer_matches_the_numpy_path() -> None:
    robot = load_robot("talos")
    m = robot.model
    kin = Kinematics(m)
    hand = RobotPrimitive("point", "gripper_left_base_link", [-0.12, 0.0, 0.0])
    pairs = [DistancePair("table", hand, StaticObstacle("plane", plane_state([0, 0, 0.75], [0, 0, 1]).value)),
             DistancePair("foot_hand", RobotPrimitive("point", "left_sole_link"), hand)]
    prog = RowProgram(kin).add_pairs(pairs).add_tilt_cone("gripper_left_base_link", phi_safe=0.1, name="tilt")
    rng = np.random.default_rng(9)
    q, v = _random_state(m, rng)
    got = prog.terms(q, v)
    ref = distance_terms(kin.update(q, v), pairs, second_order=True)
    assert np.allclose(got.d[:2], ref.d, atol=1e-12)
    assert np.allclose(got.J[:2], ref.J, atol=1e-12)
    assert np.allclose(got.Jdot_qdot[:2] + got.zeta_dot[:2], ref.Jdot_qdot + ref.zeta_dot, atol=1e-11)

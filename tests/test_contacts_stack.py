"""A step's contact equalities in one compiled call (wbcvfi.engine.contact_equalities.stack_equalities) and the
forward pass the contact items share with the model's coal rows, on Talos's full body (free-flyer, 34 DOF), at
seeded random states: the stacked rows against the numpy oracle (wbcvfi.engine.contacts_numpy, DQ pose Jacobians)
and central finite differences; the shared pass against Pinocchio's frame placements."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.control.controllers import Equality
from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.primitives import plane_from_point_normal
from wbcvfi.engine import contacts
from wbcvfi.engine.contact_equalities import stack_equalities
from wbcvfi.engine.contacts_compiled import ContactKinematics, numpy_path
from wbcvfi.engine.contacts_numpy import pose_error
from wbcvfi.vfi.compiled import PointKinematics
from wbcvfi.kinematics import Kinematics

from test_contacts_compiled import SEEDS, _state, robot  # noqa: F401 (robot: the module's Talos fixture)

H = 1e-5


def _items(robot, second_order: bool, held: contacts.ContactSet | None = None) -> list:
    """Two held frames (one with a reference pose taken at half sitting and a gain, one without gain) around a
    sliding plane with a tilted reference plane and a gain."""
    q0 = robot.reference_configurations["half_sitting"]
    kin0 = Kinematics(robot.model).update(q0)
    foot = contacts.HeldFrame("left_sole_link", "foot", gain=2.0, second_order=second_order, contacts=held)
    foot.reference = ContactKinematics(robot.model).at(q0, None).pose(kin0.site("left_sole_link"))
    normal = np.array([0.1, 0.0, 1.0]) / np.linalg.norm([0.1, 0.0, 1.0])
    hand = contacts.SlidingPlane("gripper_left_base_link", "hand", "z", gain=1.5, second_order=second_order,
                                 contacts=held)
    hand.reference = plane_from_point_normal([0.4, 0.3, 0.7], normal)
    arm = contacts.HeldFrame("arm_right_7_link", "arm", gain=0.0, second_order=second_order, contacts=held)
    arm.reference = np.zeros(8)  # (unused: gain 0)
    return [foot, hand, arm]


def _affine(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(projector AᵀA, least-norm solution Aᵀb) of orthonormal rows A u = b: independent of the basis' sign."""
    return A.T @ A, A.T @ b


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("second_order", [False, True])
def test_stacked_rows_against_the_numpy_oracle(robot, seed, second_order):
    """E, f of one compiled call: the held frames' rows equal the oracle's fixed_frame_equality (J_ξ (5.2), b of
    (4.58)–(4.60)), the sliding plane's rows the oracle's row space of (4.61) (same projector and solution); the
    returned equalities are the rows of E, f in order."""
    q, v = _state(robot, seed)
    kin = Kinematics(robot.model).update(q, v if second_order else None)
    items = _items(robot, second_order)
    E, f, eqs = stack_equalities(kin, items)
    assert E.shape == (6 + 3 + 6, robot.model.nv) and f.shape == (15,)
    assert [e.name for e in eqs] == ["foot", "hand", "arm"] and [e.A.shape[0] for e in eqs] == [6, 3, 6]
    assert np.array_equal(np.vstack([e.A for e in eqs]), E) and np.array_equal(np.concatenate([e.b for e in eqs]), f)
    with numpy_path():
        foot = contacts.fixed_frame_equality(kin, "left_sole_link", "foot", items[0].reference, 2.0, second_order)
        hand = contacts.sliding_plane_equality(kin, "gripper_left_base_link", "z", "hand", items[1].reference, 1.5,
                                               second_order)
        arm = contacts.fixed_frame_equality(kin, "arm_right_7_link", "arm", None, 0.0, second_order)
    assert np.allclose(E[:6], foot.A, atol=1e-12) and np.allclose(f[:6], foot.b, atol=1e-10)
    for a, b in zip(_affine(E[6:9], f[6:9]), _affine(hand.A, hand.b)):
        assert np.allclose(a, b, atol=1e-10)
    assert np.allclose(E[9:], arm.A, atol=1e-12) and np.allclose(f[9:], arm.b, atol=1e-10)
    if not second_order:  # the foot's b = −g e with e the pose error, whose rate along q̇ is J_ξ q̇
        e0 = pose_error(kin.poses("left_sole_link"), items[0].reference)
        assert np.allclose(f[:6], -2.0 * e0, atol=1e-10)


@pytest.mark.parametrize("seed", SEEDS)
def test_stacked_rows_against_finite_differences(robot, seed):
    """J_ξ q̇ of the stacked held rows is the rate of the pose error against the pose at t = 0 along
    q(t) = integrate(q, v t), and the
    sliding rows annihilate the rate of the plane's compact rows [n; d] (central differences)."""
    q, v = _state(robot, seed)
    items = _items(robot, False)

    def at(qq):
        return stack_equalities(Kinematics(robot.model).update(qq), items)

    def along(t):
        return pin.integrate(robot.model, q, v * t)

    _, _, eqs = at(q)
    ref = Kinematics(robot.model).update(q).poses("left_sole_link")  # the pose at t = 0: ė = J_ξ q̇ there
    rate = (pose_error(Kinematics(robot.model).update(along(H)).poses("left_sole_link"), ref)
            - pose_error(Kinematics(robot.model).update(along(-H)).poses("left_sole_link"), ref)) / (2 * H)
    assert np.allclose(eqs[0].A @ v, rate, atol=1e-8)

    def plane_rows(qq):
        return contacts.plane_from_pose(Kinematics(robot.model).update(qq).poses("gripper_left_base_link"), "z")[1:5]

    plane_rate = (plane_rows(along(H)) - plane_rows(along(-H))) / (2 * H)
    A = eqs[1].A  # orthonormal rows spanning J_π's row space
    assert np.allclose(A @ A.T, np.eye(3), atol=1e-12)
    w = v - A.T @ (A @ v)  # a velocity the sliding rows allow (A w = 0): the plane does not move
    plane_rate_w = (plane_rows(pin.integrate(robot.model, q, w * H))
                    - plane_rows(pin.integrate(robot.model, q, -w * H))) / (2 * H)
    assert np.allclose(plane_rate_w, 0.0, atol=1e-7) and not np.allclose(plane_rate, 0.0, atol=1e-3)


def test_references_taken_at_the_first_call_and_the_contact_set_marks(robot):
    """Items without a reference take it at the first stacked call (the pose up to the DQ sign, the plane; then
    b = 0); the contact set lists the items of the step and starts over at a new configuration."""
    q, _ = _state(robot, 0)
    kin = Kinematics(robot.model).update(q)
    held = contacts.ContactSet()
    hf = contacts.HeldFrame("left_sole_link", "lf", gain=1.0, contacts=held)
    sl = contacts.SlidingPlane("gripper_left_base_link", "s", gain=1.0, contacts=held)
    _, f, _ = stack_equalities(kin, [hf, sl])
    xr = kin.poses("left_sole_link")
    assert np.allclose(hf.reference * np.sign(hf.reference[0]), xr * np.sign(xr[0]), atol=1e-12)
    assert np.allclose(sl.reference, contacts.plane_from_pose(kin.poses("gripper_left_base_link"), "z"), atol=1e-12)
    assert np.allclose(f, 0.0, atol=1e-12)
    assert held.active == [hf, sl]
    q2, _ = _state(robot, 1)
    stack_equalities(Kinematics(robot.model).update(q2), [sl])
    assert held.active == [sl]
    hf(Kinematics(robot.model).update(q2))  # the same configuration: added
    assert held.active == [sl, hf]


def test_a_changed_axis_gain_or_reference_is_read_at_the_next_call(robot):
    """The stack's reference rows, gains and plane axis follow the items between calls (the oracle's rows at each
    setting)."""
    q, _ = _state(robot, 1)
    kin = Kinematics(robot.model).update(q)
    items = _items(robot, False)
    stack_equalities(kin, items)
    hand = items[1]
    hand.axis = "x"  # the axis alone
    E, f, _ = stack_equalities(kin, items)
    with numpy_path():
        ref = contacts.sliding_plane_equality(kin, "gripper_left_base_link", "x", "hand", hand.reference, 1.5)
    for a, b in zip(_affine(E[6:9], f[6:9]), _affine(ref.A, ref.b)):
        assert np.allclose(a, b, atol=1e-10)
    hand.gain = 0.7
    hand.reference = contacts.plane_from_pose(kin.poses("gripper_left_base_link"), "x") + np.r_[0, 0, 0, 0, 0.01,
                                                                                               0, 0, 0]
    items[0].gain = 0.0
    E, f, _ = stack_equalities(kin, items)
    with numpy_path():
        ref = contacts.sliding_plane_equality(kin, "gripper_left_base_link", "x", "hand", hand.reference, 0.7)
        foot = contacts.fixed_frame_equality(kin, "left_sole_link", "foot")
    for a, b in zip(_affine(E[6:9], f[6:9]), _affine(ref.A, ref.b)):
        assert np.allclose(a, b, atol=1e-10)
    assert np.allclose(E[:6], foot.A, atol=1e-12) and np.array_equal(f[:6], np.zeros(6))
    assert not np.allclose(f[6:9], 0.0)


def test_other_lists_are_called_and_stacked(robot):
    """A list with another equality (or with mixed orders) is called item by item and stacked as copies; no
    items: (None, None, [])."""
    q, v = _state(robot, 2)
    kin = Kinematics(robot.model).update(q, v)
    n = robot.model.nv
    other = Equality(np.eye(n)[:2], np.array([1.0, -1.0]), "other")
    foot = contacts.HeldFrame("left_sole_link", "foot", gain=0.0)
    E, f, eqs = stack_equalities(kin, [foot, lambda k: other])
    with numpy_path():
        ref = contacts.fixed_frame_equality(kin, "left_sole_link", "foot")
    assert np.allclose(E[:6], ref.A, atol=1e-12) and np.array_equal(E[6:], other.A) and np.array_equal(f[6:], other.b)
    assert eqs[1] is other
    so = contacts.HeldFrame("right_sole_link", "r", gain=0.0, second_order=True)
    E2, f2, _ = stack_equalities(kin, [foot, so])
    with numpy_path():
        r2 = contacts.fixed_frame_equality(kin, "right_sole_link", "r", None, 0.0, True)
    assert np.allclose(E2[6:], r2.A, atol=1e-12) and np.allclose(f2[6:], r2.b, atol=1e-10)
    assert stack_equalities(kin, []) == (None, None, [])
    with pytest.raises(Exception, match="velocit"):
        stack_equalities(Kinematics(robot.model).update(q), [so])


def test_the_forward_pass_shared_with_coal_follows_other_users(robot):
    """The contact kinematics read the model's shared PointKinematics pass (the coal rows'): after another user
    moved it to another state, a call at the first state gives that state's poses again (Pinocchio's frame
    placements), and a state the other user already computed costs no second pass."""
    model = robot.model
    q1, _ = _state(robot, 0)
    q2, _ = _state(robot, 1)
    kin = Kinematics(model).update(q1)
    site = kin.site("gripper_left_base_link")
    fid = model.getFrameId("gripper_left_base_link")
    data = model.createData()

    def placement(qq):
        pin.framesForwardKinematics(model, data, qq)
        return data.oMf[fid].homogeneous.copy()

    ck = ContactKinematics(model)
    pk = PointKinematics.shared(model)
    assert ck.cs is pk._cs
    x1 = ck.at(q1, None).pose(site)
    pk.forward(q2, None)  # another user (the coal rows) at another state
    x1b = ck.at(q1, None).pose(site)
    assert np.array_equal(x1, x1b)
    kin1 = Kinematics(model).update(q1)
    H1 = placement(q1)
    assert np.allclose(dqa.translation(x1)[1:], H1[:3, 3], atol=1e-12)
    assert np.allclose(np.abs(x1), np.abs(kin1.poses(site)), atol=1e-12)
    pk.forward(q2, None)
    key = pk._key
    step = ck.step
    ck.at(q2, None)  # already computed by the other user: no pass (the key object kept), a new state here
    assert pk._key is key and ck.step == step + 1
    H2 = placement(q2)
    assert np.allclose(dqa.translation(ck.pose(site))[1:], H2[:3, 3], atol=1e-12)

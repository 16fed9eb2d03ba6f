"""The fused kernels of wbcvfi.engine.contacts_kernels against independent references: numpy's SVD and
pseudo-inverse (the row-space reduction), Pinocchio's frame placements (the compiled forward pass's cache on
(q, v)), numpy's least squares (the unactuated-base force split, rank-deficient contacts)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.engine.contacts import unactuated_base_map
from wbcvfi.engine.contacts_compiled import ContactKinematics
from wbcvfi.engine.contacts_kernels import row_space
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot


def _low_rank(rng: np.random.Generator, m: int, n: int, r: int) -> np.ndarray:
    return rng.normal(size=(m, r)) @ rng.normal(size=(r, n))


def _talos_with_support(seed: int) -> tuple:
    """Talos at half sitting with its joints moved by up to 0.2 rad, random joint velocities, and the support
    polygon of both soles (corners from the numpy kinematics at half sitting) with the left hand in contact."""
    from wbcvfi.engine import contacts

    robot = load_robot("talos")
    rng = np.random.default_rng(seed)
    q0 = robot.reference_configurations["half_sitting"]
    q = q0.copy()
    q[7:] += rng.uniform(-0.2, 0.2, robot.model.nq - 7)
    v = rng.normal(0.0, 0.5, robot.model.nv)
    sp = contacts.SupportPolygon(Kinematics(robot.model).update(q0), ["left_sole_link", "right_sole_link"],
                                 [0.2, 0.12], {"hand": "gripper_left_fingertip_1_link"})
    sp.vertices()
    sp.activate(["hand"])
    return robot, q, v, sp


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("m, r", [(4, 4), (4, 3), (6, 2), (3, 1)])
def test_row_space_against_numpy_svd_and_pinv(seed, m, r):
    """A[:k] u = b[:k] has orthonormal rows spanning J's row space (rank k = numpy's), and its least-norm
    solution Aᵀ b is J⁺ c (numpy.linalg.pinv): the same solutions as the SVD's Vᵀ_r u = S_r⁻¹ U_rᵀ c."""
    rng = np.random.default_rng(seed)
    n = 34
    J = _low_rank(rng, m, n, r)
    c = rng.normal(size=m)  # in general not in J's range: the least-squares solutions
    A, b = np.empty((m, n)), np.empty(m)
    k = row_space(J, c, A, b)
    A, b = A[:k], b[:k]
    assert k == np.linalg.matrix_rank(J) == r
    assert np.allclose(A @ A.T, np.eye(k), atol=1e-12)
    _, s, Vt = np.linalg.svd(J)
    V = Vt[:r].T
    assert np.allclose(A.T @ A, V @ V.T, atol=1e-10)
    assert np.allclose(A.T @ b, np.linalg.pinv(J, rcond=1e-9) @ c, atol=1e-9 * (1 + np.abs(c).max() / s[r - 1]))


def test_row_space_of_a_zero_matrix_is_empty():
    A, b = np.empty((3, 5)), np.empty(3)
    assert row_space(np.zeros((3, 5)), np.ones(3), A, b) == 0


@pytest.mark.parametrize("seed", [0, 1])
def test_rank_deficient_base_columns_are_refused(seed):
    """Contacts whose base columns have rank < 6 (here 5: one base direction unheld) cannot carry the base;
    rank 6 with the same joint columns can, and its torques have no base component."""
    rng = np.random.default_rng(seed)
    m, n = 12, 20
    E = rng.normal(size=(m, n))
    E[:, :6] = _low_rank(rng, m, 6, 5)
    with pytest.raises(Exception, match="rank 5 < 6"):
        unactuated_base_map(E, 6)
    E[:, :6] = rng.normal(size=(m, 6))
    P, F = unactuated_base_map(E, 6)
    h = rng.normal(size=n)
    assert np.abs((P @ h)[:6]).max() < 1e-10 * np.abs(h).max()
    # λ = F h satisfies the base rows E_bᵀ λ = h_b and is the least-squares split of the joint rows among those
    lam = F @ h
    assert np.allclose(E[:, :6].T @ lam, h[:6], atol=1e-10)
    lam_p = np.linalg.lstsq(E[:, :6].T, h[:6], rcond=None)[0]
    N = np.linalg.svd(E[:, :6].T)[2][6:].T  # null space of E_bᵀ
    z = np.linalg.lstsq(E[:, 6:].T @ N, h[6:] - E[:, 6:].T @ lam_p, rcond=None)[0]
    assert np.allclose(lam, lam_p + N @ z, atol=1e-6 * np.abs(lam).max())


def test_forward_pass_cache_follows_in_place_changes_of_q_and_v():
    """ContactKinematics.at caches on the bytes of (q, v): an array changed in place gives a new pass (the pose
    against Pinocchio's frame placement), the same values give none."""
    robot = load_robot("talos")
    model = robot.model
    q = robot.reference_configurations["half_sitting"].copy()
    kin = Kinematics(model).update(q)
    site = kin.site("gripper_left_base_link")
    fid = model.getFrameId("gripper_left_base_link")
    data = model.createData()
    ck = ContactKinematics(model)

    def placement(qq):
        pin.framesForwardKinematics(model, data, qq)
        return data.oMf[fid].translation.copy()

    def translation(x):  # p = 2 D P* (vector part) of a unit DQ
        P, D = x[:4], x[4:]
        w = np.array([P[0], -P[1], -P[2], -P[3]])
        t = np.array([D[0] * w[0] - D[1] * w[1] - D[2] * w[2] - D[3] * w[3],
                      D[0] * w[1] + D[1] * w[0] + D[2] * w[3] - D[3] * w[2],
                      D[0] * w[2] - D[1] * w[3] + D[2] * w[0] + D[3] * w[1],
                      D[0] * w[3] + D[1] * w[2] - D[2] * w[1] + D[3] * w[0]])
        return 2.0 * t[1:]

    ck.at(q, None)
    assert np.allclose(translation(ck.pose(site)), placement(q), atol=1e-12)
    step = ck.step
    ck.at(q.copy(), None)
    assert ck.step == step  # the same state: no pass
    q[model.joints[model.getJointId("arm_left_2_joint")].idx_q] += 0.3  # in place
    ck.at(q, None)
    assert ck.step == step + 1
    assert np.allclose(translation(ck.pose(site)), placement(q), atol=1e-12)
    v = np.zeros(model.nv)
    ck.at(q, v)
    assert ck.step == step + 2 and ck.v is not None  # v None → zeros: a new state (second-order data)
    v[10] = 1.0
    ck.at(q, v)
    assert ck.step == step + 3 and ck.v[10] == 1.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_com_support_jets_against_the_numpy_oracle_terms(seed):
    """ComSupport.jets (the engine's per-step path, one compiled call) equals terms_to_jets of the numpy oracle's
    DistanceTerms (contacts_numpy.com_terms on the numpy Kinematics), first and second order, hand contact in."""
    from wbcvfi.engine import contacts
    from wbcvfi.engine.contacts_compiled import numpy_path
    from wbcvfi.engine.items import terms_to_jets

    robot, q, v, sp = _talos_with_support(seed)
    com = contacts.ComSupport("com", sp, 0.02)
    for vv in (None, v):
        kin = Kinematics(robot.model).update(q, vv)
        got = com.jets(kin, 0.0, vv)
        with numpy_path():
            ref = terms_to_jets(com.evaluate(kin, 0.0, vv is not None), vv)
        assert got.shape == ref.shape and got.shape[0] >= 4
        assert np.allclose(got, ref, atol=1e-10)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("m, n, r", [(12, 34, 12), (18, 34, 15), (4, 34, 3), (3, 5, 2), (6, 6, 6), (1, 34, 1)])
def test_equality_null_space_against_numpy_svd(seed, m, n, r):
    """u_p = E⁺ f (numpy.linalg.pinv) and Z an orthonormal basis of ker E: Z Zᵀ = I − V_r V_rᵀ from numpy's SVD,
    rank deficient and inconsistent f included."""
    from wbcvfi.control.null_space import equality_null_space

    rng = np.random.default_rng(seed)
    E = _low_rank(rng, m, n, r)
    f = rng.normal(size=m)
    up, Z = equality_null_space(E, f)
    s, Vt = np.linalg.svd(E)[1:]
    assert Z.shape == (n, n - r) and Z.flags.c_contiguous
    assert np.allclose(Z.T @ Z, np.eye(n - r), atol=1e-13)
    assert np.allclose(Z @ Z.T, Vt[r:].T @ Vt[r:], atol=1e-12)
    cond = s[0] / s[r - 1]  # over the retained spectrum
    ref = np.linalg.pinv(E, rcond=1e-10) @ f
    assert np.allclose(up, ref, atol=1e-14 * cond**2 * (1.0 + np.abs(ref).max()))


def test_equality_null_space_refuses_nan():
    from wbcvfi.control.null_space import equality_null_space
    from wbcvfi.errors import NonFiniteError

    E = np.eye(3, 5)
    E[1, 2] = np.nan
    with pytest.raises(NonFiniteError):
        equality_null_space(E, np.zeros(3))


@pytest.mark.parametrize("seed", [0, 1])
def test_contact_task_jets_against_the_numpy_oracle(seed):
    """The jets [e, ė, ë₀, J] the engine reads from the contact tasks (PlaneContactTask, PointDistanceTask with a
    moving ball, SupportAreaTask; compiled kernels) equal the numpy oracle's TaskTerms (contacts_numpy, the DQ
    distance terms, support_polygon_area) with ė = J q̇ + ρ, ë₀ = J̇ q̇ + ρ̇, first and second order."""
    from wbcvfi.dq.primitives import plane_from_point_normal
    from wbcvfi.engine import contacts
    from wbcvfi.engine.contacts_compiled import numpy_path
    from wbcvfi.vfi import DistancePair, RobotPrimitive, SinusoidalLinearObstacle, StaticObstacle

    robot, q, v, sp = _talos_with_support(seed)
    normal = np.array([0.1, 0.0, 1.0]) / np.linalg.norm([0.1, 0.0, 1.0])
    table = StaticObstacle("plane", plane_from_point_normal([0.45, 0.4, 0.65], normal))
    ball = SinusoidalLinearObstacle([1.2, -0.1, 0.9], a=0.2, b=0.1, omega=1.3, axis=[0.0, 1.0, 0.0])
    tasks = [contacts.PlaneContactTask("gripper_left_base_link", "z", table),
             contacts.PointDistanceTask(DistancePair("t", RobotPrimitive("point", "gripper_right_base_link",
                                                                         [0.0, 0.0, -0.16]), ball), 0.04),
             contacts.SupportAreaTask(sp)]
    t0 = 0.7
    for task in tasks:
        for vv in (None, v):
            kin = Kinematics(robot.model).update(q, vv)
            got = task.jets(kin, t0, vv)
            with numpy_path():
                terms = task.evaluate(kin, t0, vv is not None)
            ref = np.empty_like(got)
            ref[:, 0], ref[:, 3:] = terms.e, terms.J
            ref[:, 1] = terms.rho if vv is None else terms.J @ vv + terms.rho
            ref[:, 2] = 0.0 if vv is None else terms.Jdot_qdot + terms.rho_dot
            assert np.allclose(got, ref, atol=1e-10), type(task).__name__

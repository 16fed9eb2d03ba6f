"""Axiom and identity tests of the DQ algebra (thesis Appendix A), against independent references:
closed-form quaternion products, rotation matrices (scipy), pinocchio.SE3."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

import wbcvfi.dq as dq
from wbcvfi.errors import NotUnitError, ShapeError

finite = st.floats(-3, 3, allow_nan=False, allow_infinity=False)
vec8 = arrays(np.float64, (8,), elements=finite)
vec4 = arrays(np.float64, (4,), elements=finite)
vec3 = arrays(np.float64, (3,), elements=finite)
SETTINGS = settings(max_examples=60, deadline=None)


def unit_dq(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=seed).as_matrix()
    return dq.from_matrix(R, rng.uniform(-2, 2, 3))


def ref_qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product written out from i^2 = j^2 = k^2 = ijk = -1 (A.1)."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


@SETTINGS
@given(vec4, vec4)
def test_quaternion_product_matches_unit_rules(a, b):
    assert np.allclose(dq.qmul(a, b), ref_qmul(a, b), atol=1e-12)


@SETTINGS
@given(vec8, vec8, vec8)
def test_product_is_associative_and_distributive(a, b, c):
    assert np.allclose(dq.mul(dq.mul(a, b), c), dq.mul(a, dq.mul(b, c)), atol=1e-9)
    assert np.allclose(dq.mul(a, b + c), dq.mul(a, b) + dq.mul(a, c), atol=1e-9)


@SETTINGS
@given(vec8, vec8)
def test_dual_product_rule_and_eps_nilpotent(a, b):
    ref = np.concatenate([ref_qmul(a[:4], b[:4]), ref_qmul(a[:4], b[4:]) + ref_qmul(a[4:], b[:4])])
    assert np.allclose(dq.mul(a, b), ref, atol=1e-12)
    assert np.allclose(dq.mul(dq.E_, dq.E_), 0.0)


@SETTINGS
@given(vec8, vec8)
def test_hamilton_operators_A6(a, b):
    ab = dq.mul(a, b)
    assert np.allclose(dq.hamiplus8(a) @ b, ab, atol=1e-12)
    assert np.allclose(dq.haminus8(b) @ a, ab, atol=1e-12)
    assert np.allclose(dq.hamiplus4(a[:4]) @ b[:4], ref_qmul(a[:4], b[:4]), atol=1e-12)
    assert np.allclose(dq.haminus4(b[:4]) @ a[:4], ref_qmul(a[:4], b[:4]), atol=1e-12)


@SETTINGS
@given(vec8, vec8)
def test_conjugate_identities(a, b):
    assert np.allclose(dq.conj(dq.mul(a, b)), dq.mul(dq.conj(b), dq.conj(a)), atol=1e-9)
    assert np.allclose(dq.C8 @ a, dq.conj(a))
    assert np.allclose(dq.C4 @ a[:4], dq.qconj(a[:4]))


@SETTINGS
@given(vec3, vec3)
def test_cross_dot_S_on_pure_quaternions(u, w):
    a, b = dq.pure3(u), dq.pure3(w)
    assert np.allclose(dq.qcross(a, b)[1:], np.cross(u, w), atol=1e-12)
    assert np.isclose(dq.qdot(a, b), np.dot(u, w))
    assert np.allclose(-0.5 * (dq.qmul(a, b) + dq.qmul(b, a))[0], np.dot(u, w))  # (A.9)
    assert np.allclose(dq.crossmatrix4(a) @ b, dq.qcross(a, b), atol=1e-12)
    assert np.allclose(dq.crossmatrix4(b).T @ a, dq.qcross(a, b), atol=1e-12)


@pytest.mark.parametrize("seed", range(20))
def test_unit_norm_preserved_and_inverse(seed):
    x, y = unit_dq(seed), unit_dq(seed + 100)
    xy = dq.mul(x, y)
    assert dq.is_unit(xy)
    assert np.allclose(dq.norm(xy), dq.identity())
    assert np.allclose(dq.mul(x, dq.conj(x)), dq.identity(), atol=1e-12)
    h = 1.7 * x + 0.3 * dq.E_  # non-unit, invertible
    assert np.allclose(dq.mul(h, dq.inv(h)), dq.identity(), atol=1e-12)
    assert dq.is_unit(dq.normalize(h))


@pytest.mark.parametrize("seed", range(20))
def test_pose_composition_matches_se3(seed):
    rng = np.random.default_rng(seed)
    A, B = pin.SE3.Random(), pin.SE3.Random()
    x = dq.mul(dq.from_se3(A), dq.from_se3(B))
    assert np.allclose(dq.to_matrix(x), (A * B).homogeneous, atol=1e-12)
    assert np.allclose(dq.translation(x)[1:], (A * B).translation, atol=1e-12)
    p = rng.normal(size=3)
    # Ad(r) p rotates p (A.11)
    assert np.allclose(dq.qrotate(dq.rotation(x), p), (A * B).rotation @ p, atol=1e-12)
    assert np.allclose(dq.to_se3(x).homogeneous, (A * B).homogeneous, atol=1e-12)


def test_rotation_constructors_agree_with_scipy():
    rots = Rotation.random(500, random_state=3)
    R = rots.as_matrix()
    r = dq.quat_from_matrix(R)
    assert np.allclose(dq.quat_to_matrix(r), R, atol=1e-12)
    # 180-degree rotations (trace = -1) are the hard case of matrix -> quaternion
    axes = np.eye(3)
    R180 = Rotation.from_rotvec(np.pi * axes).as_matrix()
    assert np.allclose(dq.quat_to_matrix(dq.quat_from_matrix(R180)), R180, atol=1e-12)
    rv = rots.as_rotvec()
    ang = np.linalg.norm(rv, axis=1)
    x = dq.from_axis_angle(rv / ang[:, None], ang, np.zeros((500, 3)))
    assert np.allclose(dq.to_matrix(x)[:, :3, :3], R, atol=1e-12)


@pytest.mark.parametrize("seed", range(20))
def test_log_exp_inverse_and_pow(seed):
    x = unit_dq(seed)
    g = dq.log(x)
    assert np.allclose(g[[0, 4]], 0.0)  # pure
    y = dq.exp(g)
    assert np.allclose(y, x, atol=1e-12) or np.allclose(y, -x, atol=1e-12)
    # Def. A.21-A.23 (as in DQ Robotics): x^lam rotates by lam*phi about n and translates by lam*p
    # (not a screw motion), so check exactly that against scipy's rotation vector
    lam = 0.37
    xl = dq.pow(x, lam)
    T, Tl = dq.to_matrix(x), dq.to_matrix(xl)
    rv = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    assert np.allclose(Rotation.from_matrix(Tl[:3, :3]).as_rotvec(), lam * rv, atol=1e-10)
    assert np.allclose(Tl[:3, 3], lam * T[:3, 3], atol=1e-12)
    assert dq.is_unit(xl)
    r = dq.from_rotation(dq.rotation(x))
    assert np.allclose(dq.mul(dq.pow(r, 0.5), dq.pow(r, 0.5)), r, atol=1e-10)
    assert np.allclose(dq.pow(x, 1.0), x, atol=1e-12)
    # log of a pure translation is eps p / 2; of the identity, zero
    assert np.allclose(dq.log(dq.from_translation([0.2, -0.4, 1.0]))[5:], [0.1, -0.2, 0.5])
    assert np.allclose(dq.log(dq.identity()), 0.0)


def test_Ad_matches_rotation_matrix_on_lines_and_twists():
    x = unit_dq(7)
    T = dq.to_matrix(x)
    R, t = T[:3, :3], T[:3, 3]
    # a line through point p with direction u, transformed by x, is the line through R p + t along R u
    p, u = np.array([0.3, -0.2, 0.5]), np.array([0.0, 0.6, 0.8])
    line = dq.line_from_point_direction(p, u)
    moved = dq.Ad(x, line)
    ref = dq.line_from_point_direction(R @ p + t, R @ u)
    assert np.allclose(moved, ref, atol=1e-12)


def test_line_and_plane_invariants():
    rng = np.random.default_rng(5)
    for seed in range(10):
        x = unit_dq(seed)
        line = dq.line_from_pose(x, "z")
        l_dir, m = dq.line_direction(line), dq.line_moment(line)
        assert np.isclose(np.linalg.norm(l_dir), 1.0)
        assert np.isclose(np.dot(l_dir, m), 0.0, atol=1e-12)  # Plücker condition
        T = dq.to_matrix(x)
        assert np.allclose(l_dir[1:], T[:3, 2])
        # the moment is the same for every point on the line
        s = rng.normal()
        assert np.allclose(dq.line_from_point_direction(T[:3, 3] + s * T[:3, 2], T[:3, 2]), line, atol=1e-12)
        plane = dq.plane_from_pose(x, "x")
        n, d = dq.plane_normal(plane), dq.plane_offset(plane)
        # every point of the plane satisfies <p, n> = d
        y = T[:3, 3] + rng.normal() * T[:3, 1] + rng.normal() * T[:3, 2]
        assert np.isclose(np.dot(y, n[1:]), d)


def test_batches_broadcast():
    xs = np.stack([unit_dq(s) for s in range(6)]).reshape(2, 3, 8)
    out = dq.mul(xs, dq.conj(xs))
    assert out.shape == (2, 3, 8)
    assert np.allclose(out, dq.identity((2, 3)), atol=1e-12)
    assert dq.hamiplus8(xs).shape == (2, 3, 8, 8)
    assert dq.log(xs).shape == (2, 3, 8)


def test_bad_input_is_named():
    with pytest.raises(ShapeError, match="shape"):
        dq.as_dq(np.zeros(7), "x")
    with pytest.raises(NotUnitError, match="pose"):
        dq.check_unit(2 * dq.identity(), "pose")
    with pytest.raises(NotUnitError):
        dq.line_from_pose(np.ones(8))
    with pytest.raises(ShapeError, match="axis"):
        dq.line_from_pose(dq.identity(), "w")
    with pytest.raises(ShapeError):
        dq.from_rt(np.array([1.0, 0, 0, 0]), np.zeros(2))

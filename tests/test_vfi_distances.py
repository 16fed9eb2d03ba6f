"""Distance functions, Jacobians, residuals and second-order terms against finite differences.

References are independent of the code under test: primitives come from Pinocchio's frame placements
(``pin.updateFramePlacements``), distances from elementary vector geometry (closest points by least
squares for line-line), obstacles from closed-form Cartesian trajectories written here. Along
q(t) = q0 + v t + a t²/2 with the obstacle moving, FD in t (central, Richardson-extrapolated) must match

    ḋ = J q̇ + ζ   and   d̈ = J q̈ + J̇ q̇ + ζ̇        (relative error < 1e-6).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.primitives import line_from_pose
from wbcvfi.errors import ShapeError, UnknownNameError
from wbcvfi.kinematics import Kinematics, line_jacobian, line_jacobian_derivative
from wbcvfi.vfi import distances as D
from wbcvfi.vfi.distances import DistancePair, RobotPrimitive, distance_terms
from wbcvfi.vfi.obstacles import (
    PrimitiveState, SinusoidalLinearObstacle, StaticObstacle, TrajectoryObstacle, line_state, plane_state,
    point_state,
)

ERD = Path(pin.__file__).resolve()
while not (ERD / "cmeel.prefix").exists():
    ERD = ERD.parent
ERD = ERD / "cmeel.prefix/share/example-robot-data/robots"
AX = {"x": 0, "y": 1, "z": 2}
TOL = 1e-6
FLOOR = 1e-6  # absolute floor of the relative error for quantities that vanish (point on a line)


def _model(name: str) -> pin.Model:
    path = {"ur5": "ur_description/urdf/ur5_robot.urdf", "panda": "panda_description/urdf/panda.urdf"}[name]
    return pin.buildModelFromUrdf(str(ERD / path))


MODELS = {name: _model(name) for name in ("ur5", "panda")}


# ------------------------------------------------------------------ independent reference geometry
def _placement(model: pin.Model, data: pin.Data, prim: RobotPrimitive) -> tuple[np.ndarray, np.ndarray]:
    """(origin (3,), rotation (3, 3)) of a robot primitive's site, from Pinocchio."""
    M = data.oMf[model.getFrameId(prim.frame)]
    if prim.offset is not None:
        M = M * pin.SE3(np.eye(3), np.asarray(prim.offset, float))
    return np.array(M.translation), np.array(M.rotation)


def _geom(model, data, prim):  # noqa: ANN001, ANN202
    p, R = _placement(model, data, prim)
    return prim.kind, p, R[:, AX[prim.axis]]


def _ref_distance(a: tuple, b: tuple) -> float:
    """Distance between (kind, point, direction/normal) tuples: squared (point/line pairs) or signed (plane)."""
    (ka, pa, ua), (kb, pb, ub) = a, b
    kinds = (ka, kb)
    if kinds == ("point", "point"):
        return float(np.sum((pa - pb) ** 2))
    if kinds in (("point", "line"), ("line", "point")):
        p, (c, u) = (pa, (pb, ub)) if ka == "point" else (pb, (pa, ua))
        return float(np.sum(np.cross(p - c, u) ** 2))
    if kinds == ("line", "line"):  # closest points by least squares (also right for parallel lines)
        A = np.stack([ua, -ub], axis=1)
        st = np.linalg.lstsq(A, pb - pa, rcond=1e-10)[0]
        return float(np.sum((A @ st - (pb - pa)) ** 2))
    if kinds in (("point", "plane"), ("plane", "point")):
        p, (c, n) = (pa, (pb, ub)) if ka == "point" else (pb, (pa, ua))
        return float(np.dot(p - c, n))
    raise AssertionError(kinds)


class Moving:
    """A reference moving primitive: point c(t) and unit direction u(t) = R(t) u0 with R a rotation about
    ``spin`` at rate w (closed-form derivatives), plus its DQ state for the code under test."""

    def __init__(self, kind: str, c0, c1, c2, u0, spin=(0, 0, 1), w=0.0) -> None:  # noqa: ANN001
        self.kind, self.c = kind, [np.asarray(x, float) for x in (c0, c1, c2)]
        self.u0 = np.asarray(u0, float) / np.linalg.norm(u0)
        self.k = np.asarray(spin, float) / np.linalg.norm(spin)
        self.w = w

    def _u(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k, u0, w = self.k, self.u0, self.w
        par, perp, side = k * (k @ u0), u0 - k * (k @ u0), np.cross(k, u0)
        c, s = np.cos(w * t), np.sin(w * t)
        u = par + c * perp + s * side
        return u, w * (-s * perp + c * side), -w * w * (c * perp + s * side)

    def geometry(self, t: float) -> tuple:
        c0, c1, c2 = self.c
        return self.kind, c0 + c1 * t + 0.5 * c2 * t * t, self._u(t)[0]

    def state(self, t: float) -> PrimitiveState:
        c0, c1, c2 = self.c
        p, pd, pdd = c0 + c1 * t + 0.5 * c2 * t * t, c1 + c2 * t, c2
        u, ud, udd = self._u(t)
        if self.kind == "point":
            return point_state(p, pd, pdd)
        make = line_state if self.kind == "line" else plane_state
        return make(p, u, pd, pdd, ud, udd)


def _fd(f, h: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """First and second derivative at 0 by central differences, Richardson-extrapolated (O(h⁴))."""
    def cd(h: float) -> tuple[np.ndarray, np.ndarray]:
        fp, f0, fm = f(h), f(0.0), f(-h)
        return (fp - fm) / (2 * h), (fp - 2 * f0 + fm) / h**2
    (d1, dd1), (d2, dd2) = cd(h), cd(h / 2)
    return (4 * d2 - d1) / 3, (4 * dd2 - dd1) / 3


def _rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b) / np.maximum(np.abs(b), FLOOR)


def _check_pairs(model_name: str, pairs: list[DistancePair], refs: dict, seed: int = 0,
                 q0: np.ndarray | None = None) -> dict[str, float]:
    """Compare distance_terms with FD of the reference along a trajectory; return the worst errors."""
    model = MODELS[model_name]
    data = model.createData()
    kin = Kinematics(model)
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(-1.5, 1.5, model.nq) if q0 is None else q0
    v, a = rng.uniform(-1, 1, model.nv), rng.uniform(-1, 1, model.nv)

    def ref(t: float) -> np.ndarray:
        pin.framesForwardKinematics(model, data, q0 + v * t + 0.5 * a * t * t)
        out = []
        for p in pairs:
            other = _geom(model, data, p.other) if isinstance(p.other, RobotPrimitive) else refs[p.name].geometry(t)
            out.append(_ref_distance(_geom(model, data, p.robot), other))
        return np.array(out)

    kin.update(q0, v)
    T = distance_terms(kin, pairs, t=0.0, second_order=True)
    d1, d2 = _fd(ref)
    e0 = _rel(T.d, ref(0.0))
    e1 = _rel(T.J @ v + T.zeta, d1)
    e2 = _rel(T.J @ a + T.Jdot_qdot + T.zeta_dot, d2)
    for i, name in enumerate(T.names):
        assert e0[i] < 1e-12 and e1[i] < TOL and e2[i] < TOL, (
            f"{model_name} {name}: rel. errors d {e0[i]:.2e}, d_dot {e1[i]:.2e}, d_ddot {e2[i]:.2e}")
    return {"d_dot": float(e1.max()), "d_ddot": float(e2.max())}


def _pairs_from(spec: list[tuple[str, RobotPrimitive, object]]) -> tuple[list[DistancePair], dict]:
    refs = {name: o for name, _, o in spec if isinstance(o, Moving)}
    return [DistancePair(name, r, o) for name, r, o in spec], refs


# ------------------------------------------------------------------------------------------- tests
def test_all_pairs_ur5_moving_obstacles() -> None:
    rot_line = Moving("line", [0.3, -0.2, 0.4], [0.1, 0.05, -0.2], [0.3, -0.1, 0.2], [1, 0.3, 0.2], spin=[0.2, 1, 0.4], w=0.7)
    plane = Moving("plane", [0.1, 0.2, -0.1], [0.0, 0.1, 0.2], [0.1, 0.0, -0.3], [0.2, 0.1, 1], spin=[1, 0, 0.3], w=0.5)
    point = Moving("point", [0.4, 0.3, 0.5], [-0.2, 0.1, 0.3], [0.5, -0.4, 0.1], [1, 0, 0])
    spec = [
        ("pt-pt", RobotPrimitive("point", "tool0"), point),
        ("pt-line", RobotPrimitive("point", "wrist_2_link", offset=[0.01, 0.03, 0.05]), rot_line),
        ("line-pt", RobotPrimitive("line", "forearm_link", axis="x"), point),
        ("line-line", RobotPrimitive("line", "wrist_1_link", axis="y"), rot_line),
        ("pt-plane", RobotPrimitive("point", "tool0", offset=[0, 0, 0.1]), plane),
        ("plane-pt", RobotPrimitive("plane", "wrist_3_link", axis="y"), point),
        ("self pt-line", RobotPrimitive("point", "tool0"), RobotPrimitive("line", "upper_arm_link", axis="x")),
        ("self line-line", RobotPrimitive("line", "forearm_link"), RobotPrimitive("line", "shoulder_link", axis="y")),
    ]
    pairs, refs = _pairs_from(spec)
    for seed in range(3):
        worst = _check_pairs("ur5", pairs, refs, seed)
    print("ur5 worst relative errors:", worst)


def test_sinusoidal_obstacle_panda() -> None:
    obs = SinusoidalLinearObstacle([0.23, 0.24, 0.8], a=0.1, b=0.2, omega=0.6, axis=[0.3, -0.2, 1.0])

    class Ref:  # reference geometry of the §4.1 obstacle, written independently
        @staticmethod
        def geometry(t: float) -> tuple:
            ax = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
            return "point", np.array([0.23, 0.24, 0.8]) - (0.2 * np.sin(0.6 * t) ** 2 + 0.1 * t) * ax, None

    for t0 in (0.0, 0.7, 2.1):  # several phases of sin²: shift the obstacle clock
        shifted = TrajectoryObstacle("point", lambda t, t0=t0: obs.state(t + t0))
        ref = type("R", (), {"geometry": staticmethod(lambda t, t0=t0: Ref.geometry(t + t0))})
        pairs = [DistancePair("hand", RobotPrimitive("point", "panda_hand_tcp"), shifted),
                 DistancePair("link4", RobotPrimitive("point", "panda_link4", offset=[0.05, 0, 0]), shifted)]
        _check_pairs("panda", pairs, {"hand": ref, "link4": ref}, seed=int(10 * t0))


@pytest.mark.parametrize("direction", [1.0, -1.0], ids=["parallel", "antiparallel"])
def test_parallel_lines(direction: float) -> None:
    """Robot line on shoulder_link (its z axis stays the world z: pan joint) vs a moving z-parallel line."""
    env = Moving("line", [0.3, -0.2, 0.0], [0.1, 0.2, 0.3], [-0.2, 0.1, 0.5], [0, 0, direction])
    pairs = [DistancePair("par", RobotPrimitive("line", "shoulder_link", offset=[0.1, 0.05, 0.0]), env)]
    errs = _check_pairs("ur5", pairs, {"par": env}, seed=3)
    print(f"{direction:+.0f} parallel lines:", errs)


@pytest.mark.parametrize("angle", [1e-3, 1e-2, 0.05])
def test_nearly_parallel_lines(angle: float) -> None:
    """Skew branch with a tiny angle: the env line is tilted by ``angle`` from the robot line (world z)."""
    env = Moving("line", [0.3, -0.2, 0.0], [0.1, 0.2, 0.3], [-0.2, 0.1, 0.5], [np.sin(angle), 0, np.cos(angle)])
    pairs = [DistancePair("near", RobotPrimitive("line", "shoulder_link", offset=[0.1, 0.05, 0.0]), env)]
    _check_pairs("ur5", pairs, {"near": env}, seed=4)


def test_point_on_line_distance_zero() -> None:
    """The moving line passes through the robot point at t = 0: D = 0, Ḋ = 0, D̈ = 2||ė||² > 0."""
    model = MODELS["ur5"]
    data = model.createData()
    q0 = np.array([0.3, -1.0, 1.2, -0.4, 0.8, 0.1])
    pin.framesForwardKinematics(model, data, q0)
    p0 = np.array(data.oMf[model.getFrameId("tool0")].translation)
    env = Moving("line", p0, [0.2, -0.1, 0.3], [0.1, 0.4, -0.2], [0.3, 1, 0.5], spin=[1, 0.2, 0], w=0.9)
    pairs = [DistancePair("on", RobotPrimitive("point", "tool0"), env)]
    kin = Kinematics(model).update(q0, np.zeros(6))
    T = distance_terms(kin, pairs, second_order=True)
    assert abs(T.d[0]) < 1e-28 and np.abs(T.J).max() < 1e-14
    _check_pairs("ur5", pairs, {"on": env}, seed=5, q0=q0)


def test_named_functions_jacobians_fd() -> None:
    """Named functions: J columns vs FD in q of the reference; J̇ vs FD in t of J along the trajectory."""
    model = MODELS["ur5"]
    data = model.createData()
    kin = Kinematics(model)
    rng = np.random.default_rng(7)
    q0, v = rng.uniform(-1.5, 1.5, 6), rng.uniform(-1, 1, 6)
    line = Moving("line", [0.3, -0.2, 0.4], [0.1, 0.05, -0.2], [0.3, -0.1, 0.2], [1, 0.3, 0.2], spin=[0.2, 1, 0.4], w=0.7)
    site = kin.site("wrist_1_link")

    def robot_line(q: np.ndarray, with_dot: bool = False):  # noqa: ANN202
        kin.update(q, v)
        x, J, xd, Jd = kin.pose_jacobian_derivatives([site])
        out = (line_from_pose(x[0]), line_jacobian(x[0], J[0]))
        return out + (line_jacobian_derivative(x[0], J[0], xd[0], Jd[0]),) if with_dot else out

    s = line.state(0.0)
    l0, Jl0, Jld0 = robot_line(q0, True)
    J = D.line_to_line_squared_distance_jacobian(Jl0, l0, s.value)
    prim = RobotPrimitive("line", "wrist_1_link")
    for j in range(6):
        e = np.eye(6)[j] * 1e-6
        vals = []
        for qq in (q0 + e, q0 - e):
            pin.framesForwardKinematics(model, data, qq)
            vals.append(_ref_distance(_geom(model, data, prim), line.geometry(0.0)))
        assert abs(J[j] - (vals[0] - vals[1]) / 2e-6) < 1e-7 * max(1.0, abs(J[j]))

    def jac(t: float) -> np.ndarray:
        lt, Jlt = robot_line(q0 + v * t)
        return D.line_to_line_squared_distance_jacobian(Jlt, lt, line.state(t).value)

    Jdot_fd, _ = _fd(jac)
    Jdot = D.line_to_line_squared_distance_jacobian_derivative(Jl0, Jld0, l0, s.value, s.dot, v)
    assert np.max(np.abs(Jdot - Jdot_fd)) < 1e-6 * np.max(np.abs(Jdot_fd))

    def res(t: float) -> float:
        lt, Jlt = robot_line(q0 + v * t)
        st = line.state(t)
        return D.line_to_line_squared_distance_residual(lt, st.value, st.dot)

    zd_fd, _ = _fd(res)
    zd = D.line_to_line_squared_distance_residual_derivative(Jl0, l0, s.value, s.dot, s.ddot, v)
    assert abs(zd - zd_fd) < 1e-6 * abs(zd_fd)


def test_point_functions_batched_leading_axes() -> None:
    """Batched (5, 3) leading axes; second-order terms by FD in t of a 3-D double integrator point."""
    rng = np.random.default_rng(1)
    p0, v, a = (rng.normal(size=(5, 3, 3)) for _ in range(3))
    J_t = np.zeros((5, 3, 4, 3))
    J_t[..., 1:, :] = np.eye(3)
    obs = SinusoidalLinearObstacle(rng.normal(size=(5, 3, 3)), a=rng.uniform(0, 1, (5, 3)),
                                   b=rng.uniform(0, 1, (5, 3)), omega=rng.uniform(0, 2, (5, 3)),
                                   axis=rng.normal(size=(5, 3, 3)))

    def dist(t: float) -> np.ndarray:
        p = p0 + v * t + 0.5 * a * t * t
        return np.sum((p - obs.position(t)[0]) ** 2, axis=-1)

    s = obs.state(0.0)
    r = dqa.pure3(p0)
    d1, d2 = _fd(dist)
    J = D.point_to_point_squared_distance_jacobian(J_t, r, s.value)
    z = D.point_to_point_squared_distance_residual(r, s.value, s.dot)
    Jd = D.point_to_point_squared_distance_jacobian_derivative(J_t, np.zeros_like(J_t), r, s.value, s.dot, v)
    zd = D.point_to_point_squared_distance_residual_derivative(J_t, r, s.value, s.dot, s.ddot, v)
    assert J.shape == (5, 3, 3) and z.shape == (5, 3)
    assert np.max(_rel(np.sum(J * v, -1) + z, d1)) < TOL
    assert np.max(_rel(np.sum(J * a, -1) + np.sum(Jd * v, -1) + zd, d2)) < TOL


def test_obstacle_states_fd() -> None:
    """SinusoidalLinearObstacle, line_state and plane_state derivatives vs FD of their values."""
    obs = SinusoidalLinearObstacle(a=0.1, b=0.2, omega=0.6)
    line = Moving("line", [0.3, -0.2, 0.4], [0.1, 0.05, -0.2], [0.3, -0.1, 0.2], [1, 0.3, 0.2], spin=[0.2, 1, 0.4], w=0.7)
    plane = Moving("plane", [0.1, 0.2, -0.1], [0.0, 0.1, 0.2], [0.1, 0.0, -0.3], [0.2, 0.1, 1], spin=[1, 0, 0.3], w=0.5)
    for src in (obs, line, plane):
        for t0 in (0.0, 0.9, 2.5):
            d1, d2 = _fd(lambda t: src.state(t + t0).value)
            s = src.state(t0)
            assert np.max(np.abs(s.dot - d1)) < 1e-9 and np.max(np.abs(s.ddot - d2)) < 1e-7
    p, _, _ = obs.position(1.0)
    assert np.allclose(p, [0.23, 0.24, 0.8 - (0.2 * np.sin(0.6) ** 2 + 0.1)])


def test_static_and_snapshot_obstacles() -> None:
    kin = Kinematics(MODELS["ur5"]).update(np.zeros(6), np.ones(6))
    snap = point_state([0.5, 0.1, 0.3], [0.1, 0, 0], [0, 0, 1])
    pairs = [DistancePair("static", RobotPrimitive("point", "tool0"), StaticObstacle("point", dqa.pure3(np.array([0.5, 0.1, 0.3])))),
             DistancePair("frozen", RobotPrimitive("point", "tool0"), snap.frozen()),
             DistancePair("snap", RobotPrimitive("point", "tool0"), snap)]
    T = distance_terms(kin, pairs, second_order=True)
    assert T.zeta[0] == 0 and T.zeta[1] == 0 and T.zeta_dot[0] == 0 and T.zeta[2] != 0
    assert np.allclose(T.d, T.d[0]) and np.allclose(T.J, T.J[0])


def test_bad_inputs_distances() -> None:
    kin = Kinematics(MODELS["ur5"]).update(np.zeros(6))
    with pytest.raises(ShapeError):
        D.point_to_point_squared_distance(np.zeros(3), np.zeros(4))
    with pytest.raises(ShapeError):
        D.point_to_line_squared_distance_jacobian(np.zeros((4, 6)), np.zeros(4), np.zeros(4))
    with pytest.raises(ShapeError, match="q_dot"):
        D.point_to_plane_distance_jacobian_derivative(np.zeros((4, 6)), np.zeros((4, 6)), np.zeros(4), np.zeros(8), np.zeros(8), np.zeros(5))
    with pytest.raises(UnknownNameError, match="plane-plane"):
        distance_terms(kin, [DistancePair("pp", RobotPrimitive("plane", "tool0"), StaticObstacle("plane", np.eye(8)[1]))])
    with pytest.raises(UnknownNameError):
        RobotPrimitive("sphere", "tool0")
    with pytest.raises(UnknownNameError):
        distance_terms(kin, [DistancePair("x", RobotPrimitive("point", "no_such_frame"), StaticObstacle("point", np.zeros(4)))])
    with pytest.raises(ShapeError, match="joint velocities"):
        distance_terms(kin, [DistancePair("x", RobotPrimitive("point", "tool0"), StaticObstacle("point", np.zeros(4)))], second_order=True)
    with pytest.raises(ShapeError, match="expected a line"):
        bad = TrajectoryObstacle("line", lambda t: point_state([0, 0, 0]))
        distance_terms(kin, [DistancePair("x", RobotPrimitive("point", "tool0"), bad)])
    with pytest.raises(ShapeError, match="NaN"):
        point_state([np.nan, 0, 0])
    with pytest.raises(ShapeError, match="unit"):
        line_state([0, 0, 0], [0, 0, 2])

"""coal's geometry placements from the compiled DQ forward pass (:mod:`wbcvfi.vfi.geometry_place`) and the control
step that runs no Pinocchio forward pass (``Kinematics.data`` computed when read), against independent references:

- the compiled DQ → (R, p) conversion (:func:`~wbcvfi.kinematics.compiled.pose_matrix`) against the numpy oracle
  :func:`wbcvfi.dq.algebra.to_matrix` at random unit DQs;
- the placements written into ``GeometryData.oMg`` (read back through Pinocchio's bindings) against
  ``pinocchio.forwardKinematics`` + ``pinocchio.updateGeometryPlacements`` on a copy of the scene's GeometryModel,
  at random q on UR5, talos_upper_body and the free-flyer Talos, with a translating and a spinning shape;
- the readers of the kinematics after a step that ran no Pinocchio pass (the runner loop's check, the collision
  checker's ``kin.data``, the numpy coal path's ``kin.data``) get the placements of the step's q.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.dq import algebra as dqa
from wbcvfi.engine import CoalConstraint, Controller, PositionTask
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.compiled import pose_matrix
from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.compiled import PointKinematics
from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle

# rounding of a chain of ~10 rigid-body products of O(1 m) transforms: a few 1e-16; the bound leaves a margin
_ROUNDING = 1e-14


def _spinning(t: float) -> pin.SE3:
    return pin.SE3(pin.rpy.rpyToMatrix(0.2 * t, 0.1, 1.3 * t), np.array([0.45, -0.2, 0.35 + 0.05 * np.sin(2 * t)]))


def _environment(spinning: bool = True) -> list:
    """A translating ball, a static block and (``spinning``) a box moving by a pose function (the latter takes the
    general compiled path of a step, the others the fused one)."""
    ball = SinusoidalLinearObstacle([0.3, 0.2, 0.7], a=0.1, b=0.2, omega=0.6, axis=[0.0, 0.3, 1.0])
    return [geo.sphere("ball", 0.1, ball), geo.box("block", [0.3, 0.3, 0.1], [0.5, 0.0, 0.05])] + (
        [geo.box("spinner", [0.2, 0.1, 0.05], _spinning)] if spinning else [])


def _pairs(robot, spinning: bool = True, **kw) -> geo.CollisionPairs:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        return geo.CollisionPairs(robot, self_pairs="all", environment=_environment(spinning), **kw)


def _random_q(model, rng) -> np.ndarray:
    lo = np.maximum(model.lowerPositionLimit, -1.0)  # (a free flyer's translation within 1 m)
    hi = np.minimum(model.upperPositionLimit, 1.0)
    return pin.randomConfiguration(model, lo, hi)


def test_pose_matrix_matches_the_numpy_oracle() -> None:
    rng = np.random.default_rng(5)
    R, p = np.empty((3, 3)), np.empty(3)
    for _ in range(50):
        r = rng.normal(size=4)
        x = dqa.from_rt(r / np.linalg.norm(r), rng.uniform(-2.0, 2.0, 3))
        pose_matrix(x, R, p)
        H = dqa.to_matrix(x)
        np.testing.assert_allclose(R, H[:3, :3], rtol=0, atol=1e-15)
        np.testing.assert_allclose(p, H[:3, 3], rtol=0, atol=4e-16 * 8)


@pytest.mark.parametrize("name", ["ur5", "talos_upper_body", "talos"])
def test_placements_match_pinocchio(name: str) -> None:
    """oMg of every geometry (robot hulls on their joints, shapes on the world) from the compiled pass vs
    Pinocchio's forward pass and ``updateGeometryPlacements`` (each moving shape at its pose at t)."""
    robot = load_robot(name)
    model = robot.model
    pairs = _pairs(robot)
    m = pairs._model
    assert m._raw_oMg is not None  # (the placements view exists with this Pinocchio: the compiled path's premise)
    kin = Kinematics(model)
    ref_gm = m.gm.copy()
    ref_gd = pin.GeometryData(ref_gm)
    data = model.createData()
    rng = np.random.default_rng(17)
    moved = 0
    for s in range(8):
        q, t = _random_q(model, rng), 0.41 * s
        kin.update(q, rng.normal(size=model.nv) if s % 2 else None, poses=False)
        R, pos = pairs._placed(kin, t)
        pin.forwardKinematics(model, data, q)
        for gid, shape in m._moving:
            ref_gm.geometryObjects[gid].placement = shape.placement(t)
        pin.updateGeometryPlacements(model, data, ref_gm, ref_gd)
        for g, (M, ref) in enumerate(zip(m.gd.oMg, ref_gd.oMg)):
            H = ref.homogeneous
            np.testing.assert_allclose(M.rotation, H[:3, :3], rtol=0, atol=_ROUNDING)
            np.testing.assert_allclose(M.translation, H[:3, 3], rtol=0, atol=_ROUNDING)
            np.testing.assert_array_equal(R[g], M.rotation)  # (the rows' arrays: the same doubles as coal's)
            np.testing.assert_array_equal(pos[g], M.translation)
            if m.geom_joint[g] == 0:  # (on the world: the object placement itself, exactly as Pinocchio)
                np.testing.assert_array_equal(M.homogeneous, H)
        moved += len(m._moving)
    assert moved == 16 and int((m.geom_joint > 0).sum()) >= 6


def _controller(robot, pairs) -> tuple[Controller, CoalConstraint]:
    c = CoalConstraint("coal", pairs, d_safe=0.02, influence=0.2)
    return Controller(robot, task=PositionTask("tool0", [0.4, 0.2, 0.4]), constraints=[c]), c


def _far_states(robot, rng) -> tuple[np.ndarray, np.ndarray]:
    q1 = robot.q0 + rng.uniform(-0.3, 0.3, robot.nq)
    return q1, q1 + rng.uniform(0.2, 0.4, robot.nq)


def test_readers_after_a_step_without_pinocchio_pass_get_current_placements() -> None:
    """A step on the compiled coal path runs no Pinocchio pass (``placements_current`` stays False); the
    runner loop's reader after ``ctrl.step`` (its check, then ``kin.data``) and the collision checker see the
    joint placements of the step's q, not those of the step before."""
    robot = load_robot("ur5")
    for spinning in (False, True):
        _reader_after_steps(robot, spinning)


def _reader_after_steps(robot, spinning: bool) -> None:
    ctrl, c = _controller(robot, _pairs(robot, spinning))
    kin = ctrl.kin
    rng = np.random.default_rng(4)
    q1, q2 = _far_states(robot, rng)
    ctrl.step(q1, None, 0.0)
    _ = kin.data  # (a reader at q1: Pinocchio's placements now at q1)
    assert kin.placements_current
    ctrl.step(q2, None, 0.01)
    assert kin.q is q2 and not kin.placements_current  # (the step gave the items q; no Pinocchio pass ran)
    if kin.q is not q2 or kin.v is not None:  # (wbcvfi/runner/loop.py after ctrl.step)
        kin.update(q2, None, poses=False)
    ref = robot.model.createData()
    pin.forwardKinematics(robot.model, ref, q2)
    for j in range(1, robot.model.njoints):
        np.testing.assert_array_equal(kin.data.oMi[j].homogeneous, ref.oMi[j].homogeneous)
    # the collision checker reads kin.data: the hits at q2 itself (not those at q1: the premise)
    checker = geo.CollisionChecker(robot, [geo.sphere("probe", 0.12, ref.oMi[4].translation.copy())],
                                   self_collision=False)
    want = {(h.geom1, h.geom2) for h in checker.check(q2, 0.03)}
    assert want and want != {(h.geom1, h.geom2) for h in checker.check(q1, 0.03)}
    ctrl.step(q1, None, 0.02)
    _ = kin.data
    ctrl.step(q2, None, 0.03)
    assert {(h.geom1, h.geom2) for h in checker.check(kin, 0.03)} == want
    assert (c.pairs._step is not None and c.pairs._step.off is not None) != spinning  # (the fused path, or not)


def test_numpy_coal_path_after_a_step_reads_current_placements() -> None:
    """The numpy oracle's coal rows (``compiled=False``: Pinocchio's placements from ``kin.data``) in a step at q2
    after one at q1 equal the rows of a fresh evaluation at q2."""
    robot = load_robot("ur5")
    ctrl, _ = _controller(robot, _pairs(robot, compiled=False))
    rng = np.random.default_rng(8)
    q1, q2 = _far_states(robot, rng)
    ctrl.step(q1, None, 0.5)
    ctrl.step(q2, None, 0.5)
    got = ctrl.last_row_jets["coal"]
    _, c2 = _controller(robot, _pairs(robot, compiled=False))
    c2.jets(Kinematics(robot.model).update(q1, poses=False), 0.5, None)  # (the same query history)
    want = c2.jets(Kinematics(robot.model).update(q2, poses=False), 0.5, None)
    np.testing.assert_array_equal(got, want)


def test_the_step_shares_one_compiled_pass(monkeypatch: pytest.MonkeyPatch) -> None:
    """The controller's RowProgram runs the pass in the model's shared PointKinematics: after a step the shared
    pass holds the step's state and the coal step ran none; its jets equal those of an identical scene with a
    pass of its own (run in its coal step), driven by the same calls (coal's results depend slightly on the
    query before)."""
    import wbcvfi.vfi.geometry_step as gs

    passes: list[bool] = []
    kernel = gs._place_broad

    def spy(forward, *args):  # noqa: ANN001, ANN202
        passes.append(bool(forward))
        return kernel(forward, *args)

    monkeypatch.setattr(gs, "_place_broad", spy)
    robot = load_robot("talos_upper_body")
    c = CoalConstraint("coal", _pairs(robot, False), d_safe=0.02, influence=0.2)
    ctrl = Controller(robot, mode="acceleration", task=PositionTask("gripper_left_base_link", [0.4, 0.3, 0.9]),
                      constraints=[c])
    fresh = _pairs(robot, False)
    c2 = CoalConstraint("coal", fresh, d_safe=0.02, influence=0.2)
    fresh.point_kinematics = PointKinematics(robot.model)  # (not the shared one)
    pk = PointKinematics.shared(robot.model)
    rng = np.random.default_rng(2)
    for s in range(4):
        q, v = robot.q0 + rng.uniform(-0.4, 0.4, robot.nq), rng.normal(size=robot.nv)
        passes.clear()
        ctrl.step(q, v, 0.1 * s)
        assert pk._cs.key == (q.tobytes(), v.tobytes())
        assert passes == [False]
        got = ctrl.last_row_jets["coal"]
        want = c2.jets(Kinematics(robot.model).update(q, v, poses=False), 0.1 * s, v)
        assert passes == [False, True]
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("how", ["update", "update_no_poses", "set_state"])
def test_lazy_placements_are_those_of_the_updated_q_when_the_caller_changes_it_in_place(how: str) -> None:
    """``Kinematics.data`` is computed when first read, but at the q of the update: a caller that integrates its q
    array in place before anything reads ``data`` (as a simulator may) does not move the placements. Reference:
    Pinocchio's own forward pass on a fresh Data at a copy of that q."""
    robot = load_robot("ur5")
    model = robot.model
    rng = np.random.default_rng(11)
    kin = Kinematics(model)
    for _ in range(3):
        q = _random_q(model, rng)
        q0 = q.copy()
        if how == "update":
            kin.update(q)
        elif how == "update_no_poses":
            kin.update(q, poses=False)
        else:
            kin.set_state(q, None)
        q += 0.3  # (the caller's array moves on before data is read)
        ref = model.createData()
        pin.forwardKinematics(model, ref, q0)
        for j in range(1, model.njoints):
            np.testing.assert_array_equal(kin.data.oMi[j].homogeneous, ref.oMi[j].homogeneous)

"""The engine step's per-layout caches (engine/plan.py ``Layout``) and deferred monitors (engine/deferred.py)
against the numpy oracle: a step that reuses the last layout must give the rows, names, command and monitors of
the state it is called at, when

- the enforced set is the same object changed in place between steps;
- an external constraint's row count or row names change between steps (same enforced set);
- the caller passes the same q (and v) arrays, changed in place after each step, and reads the monitors after
  that (and after the kinematics moved).

References: distance_terms (numpy Kinematics), first_order_rows + VelocityController (ProxQP), Pinocchio.
"""

from __future__ import annotations

import numpy as np

from wbcvfi.control.controllers import VelocityController
from wbcvfi.control.tasks import position_task
from wbcvfi.engine import Controller, DistanceConstraint, ExternalConstraint, PositionTask
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import DistancePair, RobotPrimitive, StaticObstacle, distance_terms, plane_state
from wbcvfi.vfi.rows import first_order_rows
from wbcvfi.vfi.types import DistanceTerms

TARGET = np.array([0.35, 0.25, 0.45])


def _plane(name: str, frame: str, point: list[float], normal: list[float]) -> DistancePair:
    return DistancePair(name, RobotPrimitive("point", frame), StaticObstacle("plane", plane_state(point, normal).value))


def _pairs() -> dict[str, list[DistancePair]]:
    """Point-plane pairs of UR5 links [m]: two compiled constraints and two external ones (two rows each)."""
    return {
        "floor": [_plane("floor", "tool0", [0, 0, 0.05], [0, 0, 1])],
        "wall": [_plane("wall", "tool0", [0.7, 0, 0], [-1, 0, 0])],
        "ext_a": [_plane("ext_a0", "wrist_1_link", [0, -0.6, 0], [0, 1, 0]),
                  _plane("ext_a1", "forearm_link", [0, -0.6, 0], [0, 1, 0])],
        "ext_b": [_plane("ext_b0", "wrist_2_link", [0, 0.7, 0], [0, -1, 0]),
                  _plane("ext_b1", "tool0", [0, 0.7, 0], [0, -1, 0])],
    }


def _controller(robot, kin: Kinematics, pairs: dict[str, list[DistancePair]], sizes: dict[str, int] | None = None):  # noqa: ANN001, ANN202
    """A velocity controller on UR5 with the four constraints (the external ones give their first
    ``sizes[name]`` rows, default all) and gains the oracle uses."""
    sizes = {} if sizes is None else sizes

    def ext(name: str) -> ExternalConstraint:
        def evaluate(k: Kinematics, t: float, second_order: bool) -> DistanceTerms:
            chosen = pairs[name][: sizes.get(name, len(pairs[name]))]
            if not chosen:  # (no rows this step)
                return DistanceTerms(np.zeros(0), np.zeros((0, robot.model.nv)), np.zeros(0), names=[])
            return distance_terms(k, chosen, t=t, second_order=second_order)

        c = ExternalConstraint(name, evaluate, d_safe=0.02, eta=1.0)
        c.names = [p.name for p in pairs[name]]
        return c

    cons = [DistanceConstraint("floor", pairs["floor"], d_safe=0.02, eta=1.0), ext("ext_a"),
            DistanceConstraint("wall", pairs["wall"], d_safe=0.02, eta=1.0), ext("ext_b")]
    return Controller(robot, mode="velocity", task=PositionTask("tool0", TARGET), constraints=cons, eta=0.5,
                      damping=0.01, limits="none", kinematics=kin)


def _oracle_step(robot, q: np.ndarray, pairs: dict[str, list[DistancePair]], order: list[str],  # noqa: ANN001
                 sizes: dict[str, int]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The numpy oracle's command and row values d per enforced constraint (in ``order``) at q."""
    kin = Kinematics(robot.model).update(q)
    terms = {nm: distance_terms(kin, pairs[nm][: sizes.get(nm, len(pairs[nm]))]) for nm in order}
    rows = [first_order_rows(terms[nm], eta=1.0, d_safe=0.02) for nm in order]
    u = VelocityController(robot.model.nv, eta=0.5, damping=0.01).step(position_task(kin, "tool0", TARGET), rows=rows)
    return u, {nm: terms[nm].d for nm in order}


def _check_step(ctrl: Controller, robot, q: np.ndarray, pairs, enforced, sizes) -> None:  # noqa: ANN001
    """The step at q against the oracle: rows in constraint order, their names and values, the QP's row names,
    the command."""
    order = [nm for nm in ("floor", "ext_a", "wall", "ext_b") if nm in enforced and sizes.get(nm, len(pairs[nm])) > 0]
    u0, d0 = _oracle_step(robot, q, pairs, order, sizes)
    u = ctrl.step(q)
    assert np.allclose(u, u0, atol=1e-6 * (1 + np.abs(u0).max()))
    jets, names = ctrl.last_row_jets, ctrl.last_row_names
    assert list(jets) == order and list(names) == order
    for nm in order:
        assert np.allclose(jets[nm][:, 0], d0[nm], atol=1e-12)
        k = sizes.get(nm, len(pairs[nm]))  # (an external constraint's rows carry its ``names`` when they are one per row, else
        # its own name: ExternalConstraint.row_names)
        assert names[nm] == ([p.name for p in pairs[nm]] if k == len(pairs[nm]) else [nm] * k)
    assert (ctrl.build(q).names or []) == [x for nm in order for x in names[nm]]


def test_the_same_enforced_set_changed_in_place_gives_the_rows_of_its_members() -> None:
    """ctrl.enforced is one set object, changed in place between steps (and left alone for a few steps): each
    step's QP rows are those of the constraints in it, in the constraints' order, with the oracle's values,
    names and command (the plan of a set is remembered with a copy of it, not by the object alone)."""
    robot = load_robot("ur5")
    pairs = _pairs()
    kin = Kinematics(robot.model)
    ctrl = _controller(robot, kin, pairs)
    enforced = {"floor", "wall"}
    ctrl.enforced = enforced
    rng = np.random.default_rng(5)
    changes = [None, ("add", "ext_b"), None, ("discard", "floor"), ("add", "ext_a"), None, ("discard", "ext_b"),
               ("add", "floor"), ("discard", "wall"), None, ("add", "wall")]
    for change in changes:
        if change is not None:
            getattr(enforced, change[0])(change[1])
        assert ctrl.enforced is enforced
        q = robot.q0 + rng.normal(0, 0.3, robot.model.nq)
        _check_step(ctrl, robot, q, pairs, enforced, {})


def test_external_row_counts_and_names_that_change_between_steps() -> None:
    """With one enforced set, the external constraints give 2, 1 or 0 rows and other names from step to step:
    the rows' parameters and names follow (the layout of the last step is reused only when every part's row
    count and names are the same)."""
    robot = load_robot("ur5")
    pairs = _pairs()
    sizes: dict[str, int] = {}
    ctrl = _controller(robot, Kinematics(robot.model), pairs, sizes)
    ctrl.enforced = {"floor", "ext_a", "wall", "ext_b"}
    rng = np.random.default_rng(9)
    plan = [(2, 2), (2, 2), (1, 2), (1, 2), (2, 0), (0, 1), (2, 2), (2, 2)]
    for i, (ka, kb) in enumerate(plan):
        sizes["ext_a"], sizes["ext_b"] = ka, kb
        if i == 3:  # the same row counts, other names
            pairs["ext_a"] = list(reversed(pairs["ext_a"]))
            ctrl.constraints[1].names = [p.name for p in pairs["ext_a"]]
        q = robot.q0 + rng.normal(0, 0.3, robot.model.nq)
        _check_step(ctrl, robot, q, pairs, ctrl.enforced, sizes)


def test_monitors_read_after_the_callers_arrays_and_the_kinematics_moved_are_the_steps() -> None:
    """The caller passes the same q array at every step and changes it in place after each (a plant's state
    buffer), then moves the kinematics elsewhere, then reads ``last_monitors``: every monitor (compiled and
    external, enforced or not) holds the oracle's distances at the q of that step; steps with the moved buffer
    give the oracle's command there."""
    robot = load_robot("ur5")
    pairs = _pairs()
    kin = Kinematics(robot.model)
    ctrl = _controller(robot, kin, pairs)
    ctrl.enforced = {"floor", "ext_a"}  # wall (compiled) and ext_b (external) only monitored
    rng = np.random.default_rng(2)
    qbuf = robot.q0.copy()
    for _ in range(6):
        q = robot.q0 + rng.normal(0, 0.3, robot.model.nq)
        qbuf[:] = q
        u0, _ = _oracle_step(robot, q, pairs, ["floor", "ext_a"], {})
        u = ctrl.step(qbuf)
        assert np.allclose(u, u0, atol=1e-6 * (1 + np.abs(u0).max()))
        qbuf[:] = robot.q0 + 0.5  # the buffer and the kinematics move on before the monitors are read
        kin.update(qbuf)
        ref = Kinematics(robot.model).update(q)
        mons = ctrl.last_monitors
        for c, mon in zip(ctrl.constraints, mons):
            d = distance_terms(ref, pairs[c.name]).d
            assert np.allclose(mon.value, d, atol=1e-12), c.name
            assert np.allclose(mon.violation, np.maximum(0.0, 0.02 - d), atol=1e-12), c.name


class _OwnUnused(DistanceConstraint):
    """A compiled constraint whose class says its (one, closest-point) row carries no constraint this step."""

    def unused(self) -> np.ndarray:
        return np.array([True])


def test_a_closest_point_row_is_switched_off_by_its_own_unused_only() -> None:
    """A compiled closest-point constraint (§4.3) without ``influence`` switches its row off only when its class
    has its own ``unused``/``off_rows`` (the step calls off_rows only then): the QP row's bound is +inf (off) for
    the subclass, finite for the plain constraint, and each command is the oracle's (the row held, or left out)."""
    robot = load_robot("ur5")
    pts = [_plane("f0", "tool0", [0, 0, 0.05], [0, 0, 1]), _plane("f1", "wrist_2_link", [0, 0, 0.05], [0, 0, 1])]
    rng = np.random.default_rng(3)
    q = robot.q0 + rng.normal(0, 0.2, robot.model.nq)
    kin = Kinematics(robot.model).update(q)
    d = distance_terms(kin, pts).d
    closest = [pts[int(np.argmin(d))]]
    for cls, off in ((DistanceConstraint, False), (_OwnUnused, True)):
        ctrl = Controller(robot, mode="velocity", task=PositionTask("tool0", TARGET),
                          constraints=[cls("floor", pts, d_safe=0.02, eta=1.0)], eta=0.5, damping=0.01, limits="none")
        for _ in range(2):  # (the second step on the layout of the first)
            u = ctrl.step(q)
        p = ctrl.build(q)
        assert p.u.shape == (1,) and bool(p.u[0] == np.inf) is off
        rows = [] if off else [first_order_rows(distance_terms(kin, closest), eta=1.0, d_safe=0.02)]
        u0 = VelocityController(robot.model.nv, eta=0.5, damping=0.01).step(position_task(kin, "tool0", TARGET),
                                                                             rows=rows)
        assert np.allclose(u, u0, atol=1e-6 * (1 + np.abs(u0).max()))


def test_q_of_other_dtypes_and_byte_orders_and_non_finite_q() -> None:
    """q given as big-endian float64, float32 or a list is converted (the fast test takes only native float64
    arrays of the model's shape): the command is the oracle's at that q; NaN, inf and a q whose qᵀq overflows
    raise ShapeError, a wrong shape names it."""
    import pytest

    from wbcvfi.errors import ShapeError

    robot = load_robot("ur5")
    pairs = _pairs()
    ctrl = _controller(robot, Kinematics(robot.model), pairs)
    ctrl.enforced = {"floor", "wall"}
    q = (robot.q0 + np.random.default_rng(2).normal(0, 0.3, robot.model.nq)).astype(np.float32).astype(float)
    u0, _ = _oracle_step(robot, q, pairs, ["floor", "wall"], {})
    for qq in (q.astype(">f8"), q.astype(np.float32), list(q)):
        assert np.allclose(ctrl.step(qq), u0, atol=1e-6 * (1 + np.abs(u0).max()))
    for bad in (np.nan, np.inf, 1e200):
        qb = q.copy()
        qb[1] = bad
        with pytest.raises(ShapeError, match="NaN or inf"), np.errstate(over="ignore"):  # (qᵀq overflows: inf)
            ctrl.step(qb)
    with pytest.raises(ShapeError, match=r"q must have shape \(6,\)"):
        ctrl.step(q[:5])

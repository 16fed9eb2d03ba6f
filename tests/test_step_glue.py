"""The step glue's caches (session 11): the CDTS block reusing the model's shared forward pass
(wbcvfi.engine.cdts_rows.CooperativeStep, only when that pass holds the block's state), and the controller's
per-step caches (a changed enforced set, target, gain or set of equalities between steps takes effect; values
handed out by a step never change after later steps). The oracles: the block computed with the step's own pass,
the numpy matrix formulas of wbcvfi.engine.cdts, a controller built afresh for the later state."""

from __future__ import annotations

import numpy as np
import pytest

from wbcvfi.dq import algebra as dqa
from wbcvfi.engine import cdts, cdts_rows
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.cdts import CooperativeFrames
from wbcvfi.robots import load_robot
from wbcvfi.vfi.compiled import PointKinematics, RowProgram

FLIP = dqa.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.pi, np.zeros(3))
OFFSET = np.array([-0.12, 0.03, 0.05])


@pytest.fixture(scope="module")
def bimanual():
    return load_robot("talos_bimanual")


def _coop(robot):  # noqa: ANN001, ANN202
    kin = Kinematics(robot.model)
    coop = CooperativeFrames(kin, ["gripper_left_base_link", kin.site("gripper_right_base_link", FLIP)])
    items = dict(position=cdts.AbsolutePositionTask(coop, OFFSET, [0.4, 0.1, 0.9]),
                 tilt=cdts.AbsoluteTiltCone("tilt", coop, axis="x", reference=[0.1, 0.0, 1.0], phi_safe=0.3),
                 hold=cdts.RelativePoseHold(coop, "hold", gain=2.0, second_order=True))
    program = RowProgram(kin).add_point_coordinates("gripper_left_base_link")  # (a user of the shared pass)
    return kin, coop, items, program


@pytest.mark.parametrize("second", [False, True])
def test_the_cdts_block_reuses_the_shared_pass_only_at_its_state(bimanual, second):
    """The block read from the shared forward pass when it holds the block's (q, v) equals the block of the step's
    own pass, bit for bit; when the shared pass holds another state (another user ran it since), the block is
    still that of the kinematics' state (the own pass runs), and the shared pass is left as it was."""
    kin, coop, items, program = _coop(bimanual)
    step = items["position"].row.step
    assert step._shared is PointKinematics.shared(bimanual.model)._cs  # (the tables match: the pass is shared)
    rng = np.random.default_rng(3)
    q1, q2 = bimanual.random_configuration(rng), bimanual.random_configuration(rng)
    v1 = rng.normal(size=bimanual.model.nv) if second else None
    kin.update(q1, v1)
    program.jets(q1, v1)  # the shared pass at the block's state
    shared = step.block(0.3).copy()
    step._key = None
    saved, step._shared = step._shared, None  # (forced: the own pass)
    own = step.block(0.3).copy()
    step._shared = saved
    np.testing.assert_array_equal(shared, own)
    program.jets(q2, v1)  # the shared pass moves to another state; the kinematics stays at q1
    key = saved.key
    X = saved.X.copy()
    step._key = None
    np.testing.assert_array_equal(step.block(0.3), own)
    assert saved.key == key and np.array_equal(saved.X, X)  # (the shared pass untouched)
    kin.update(q2, v1)  # at q2 (the shared pass's state) the block is q2's, not q1's
    at2 = step.block(0.3)
    assert not np.array_equal(at2, own)
    P = cdts.absolute_point(coop, OFFSET, second)  # the numpy matrix oracle of the position rows
    np.testing.assert_allclose(items["position"].jets(kin, 0.3, v1)[:, 0], P[0][1:] - [0.4, 0.1, 0.9], atol=1e-12)
    np.testing.assert_allclose(items["position"].jets(kin, 0.3, v1)[:, 3:], P[1][1:], atol=1e-10)


@pytest.mark.parametrize("second", [False, True])
def test_the_held_pose_error_follows_a_changed_reference_and_gain(bimanual, second):
    """The held relative pose's right-hand side, computed with the CDTS block: b = −g e_rel at first order, (CD.5)
    at second, against the numpy oracle (contacts_numpy.pose_error, J_ξ,rel of the block); a reference changed in
    place or replaced, or another gain, between two calls at one state takes effect, and the equality an earlier
    call returned does not change."""
    from wbcvfi.engine.contacts_numpy import pose_error

    kin, coop, items, _ = _coop(bimanual)
    hold = cdts.RelativePoseHold(coop, "hold2", gain=2.0, second_order=second)
    rng = np.random.default_rng(5)
    q = bimanual.random_configuration(rng)
    v = rng.normal(size=bimanual.model.nv)
    kin.update(q, v)
    eq0 = hold(kin)  # (the reference taken now: e_rel = 0)
    b0 = eq0.b.copy()
    x_rel = cdts.absolute_jets(coop)[0][:, 0]
    np.testing.assert_array_equal(hold.reference, x_rel)

    def oracle(ref, g):
        e = pose_error(x_rel, ref)
        if not second:
            return -g * e
        J, acc = eq0.A, items["position"].row.step.block(None)[cdts_rows.FRAMES:cdts_rows.TWIST, 2]
        return -acc - 2.0 * g * (J @ v) - g ** 2 * e

    np.testing.assert_allclose(b0, oracle(hold.reference, 2.0), atol=1e-12)
    other = dqa.mul(x_rel, dqa.from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.2, np.array([0.01, -0.02, 0.03])))
    hold.reference[:] = other  # in place
    b1 = hold(kin).b
    np.testing.assert_allclose(b1, oracle(other, 2.0), atol=1e-12)
    assert np.abs(b1 - b0).max() > 1e-3
    hold.gain = 5.0
    np.testing.assert_allclose(hold(kin).b, oracle(other, 5.0), atol=1e-12)
    hold.reference = x_rel.copy()  # replaced
    np.testing.assert_allclose(hold(kin).b, oracle(x_rel, 5.0), atol=1e-12)
    hold.gain = 0.0
    np.testing.assert_allclose(hold(kin).b, oracle(x_rel, 0.0), atol=1e-12)
    np.testing.assert_array_equal(eq0.b, b0)  # the first call's equality kept its rows

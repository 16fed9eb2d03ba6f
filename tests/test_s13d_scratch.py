"""The contact kernels' caller-owned scratch (wbcvfi.engine.contacts_kernels.equality_scratch, support_scratch),
allocated once and reused from step to step: whatever it holds on entry (NaN, ±inf, huge values, left from another
state) the outcomes are bit-identical to those of a fresh run (new Kinematics, new scratch) and equal to the numpy
oracle (wbcvfi.engine.contacts_numpy on the numpy Kinematics, DQ pose Jacobians), on Talos's full body (34 DOF).

Each check poisons the scratch before the call and verifies the call wrote into it (the poison is gone where the
kernel keeps its parts), so a part read before it is written (a missing zeroing, a wrong offset) makes a result
non-finite or different."""

from __future__ import annotations

import numpy as np
import pytest

from wbcvfi.engine import contacts
from wbcvfi.engine.contact_equalities import stack_equalities
from wbcvfi.engine.contacts_compiled import ContactKinematics, numpy_path
from wbcvfi.engine.contacts_kernels import equality_scratch, row_space, support_scratch
from wbcvfi.engine.items import terms_to_jets
from wbcvfi.kinematics import Kinematics

from test_contacts_compiled import SEEDS, _state, robot  # noqa: F401 (robot: the module's Talos fixture)
from test_contacts_kernels import _talos_with_support
from test_contacts_stack import _affine, _items

POISONS = [np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0]
INT_POISONS = [-(2 ** 62), 2 ** 62, -1, 10 ** 6]  # (an index read before it is written would fault or differ)


def _stack(kin: Kinematics, items: list):
    """The compiled stack (contact_equalities._Stack) of ``items`` on ``kin``'s ContactKinematics."""
    return ContactKinematics.of(kin).plans[tuple(items)]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("second_order", [False, True])
def test_equality_scratch_poisoned_gives_the_fresh_rows_and_the_oracle(robot, seed, second_order):
    """contact_equality_rows with its scratch poisoned before each call (and the states visited in turn, so the
    scratch also holds another state's parts): E, f bit-identical to a fresh stack's at each state; the held
    frames' rows equal the oracle's fixed_frame_equality, the sliding plane's the oracle's row space (projector
    and least-norm solution)."""
    items = _items(robot, second_order)
    states = [_state(robot, s) for s in (seed, seed + 10)]
    fresh = []
    for q, v in states:
        kin = Kinematics(robot.model).update(q, v if second_order else None)
        E, f, _ = stack_equalities(kin, items)
        fresh.append((E.copy(), f.copy()))
    kin = Kinematics(robot.model)
    for rnd, poison in enumerate(POISONS):
        q, v = states[rnd % 2]
        kin.update(q, v if second_order else None)
        stack_equalities(kin, items)  # (the stack made at the first call)
        st = _stack(kin, items)
        st.work[:] = poison
        E, f, eqs = stack_equalities(kin, items)
        assert np.isfinite(E).all() and np.isfinite(f).all()
        assert np.array_equal(E, fresh[rnd % 2][0]) and np.array_equal(f, fresh[rnd % 2][1])
        if np.isnan(poison) or np.isinf(poison):  # the kernel wrote its parts into the caller's scratch
            assert np.isfinite(st.work[:20]).all()
    q, v = states[0]
    kin = Kinematics(robot.model).update(q, v if second_order else None)
    E, f, _ = stack_equalities(kin, items)
    with numpy_path():
        foot = contacts.fixed_frame_equality(kin, "left_sole_link", "foot", items[0].reference, 2.0, second_order)
        hand = contacts.sliding_plane_equality(kin, "gripper_left_base_link", "z", "hand", items[1].reference, 1.5,
                                               second_order)
    assert np.allclose(E[:6], foot.A, atol=1e-12) and np.allclose(f[:6], foot.b, atol=1e-10)
    for a, b in zip(_affine(E[6:9], f[6:9]), _affine(hand.A, hand.b)):
        assert np.allclose(a, b, atol=1e-10)


def test_equality_rows_are_fresh_arrays_each_step(robot):
    """E and f (what Controller.last_equalities and the equalities' views keep) are new arrays at every call:
    the rows of an earlier state stay as they were."""
    items = _items(robot, True)
    kin = Kinematics(robot.model)
    q, v = _state(robot, 0)
    E0, f0, eqs0 = stack_equalities(kin.update(q, v), items)
    keep = E0.copy(), f0.copy(), eqs0[0].A.copy()
    q1, v1 = _state(robot, 1)
    E1, _, _ = stack_equalities(kin.update(q1, v1), items)
    assert E1 is not E0 and not np.array_equal(E1, keep[0])
    assert np.array_equal(E0, keep[0]) and np.array_equal(f0, keep[1]) and np.array_equal(eqs0[0].A, keep[2])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_support_scratch_poisoned_gives_the_fresh_rows_and_the_oracle(seed):
    """com_support_rows and support_area_row with the plan's vertex buffer and float/int scratch poisoned before
    each call: the CoM rows (4.62)/(4.62') and the area's jet (4.41)/(4.54) bit-identical to a fresh support
    polygon's, and equal to the numpy oracle's (contacts_numpy.com_terms, support_polygon_area)."""
    robot, q, v, sp = _talos_with_support(seed)
    _, _, _, fresh_sp = _talos_with_support(seed)
    com = contacts.ComSupport("com", sp, 0.02)
    area = contacts.SupportAreaTask(sp)
    fresh_com = contacts.ComSupport("com", fresh_sp, 0.02)
    fresh_area = contacts.SupportAreaTask(fresh_sp)
    kin = Kinematics(robot.model)
    for rnd, poison in enumerate(POISONS):
        vv = v if rnd % 2 else None
        kin.update(q, vv)
        com.jets(kin, 0.0, vv)  # (the plan made at the first call)
        plan = sp._plan
        plan[3][...] = poison
        plan[4][:] = poison
        plan[5][:] = INT_POISONS[rnd % len(INT_POISONS)]
        got = com.jets(kin, 0.0, vv)
        plan[3][...] = poison
        plan[4][:] = poison
        plan[5][:] = INT_POISONS[(rnd + 1) % len(INT_POISONS)]
        got_area = area.jets(kin, 0.0, vv)
        assert np.isfinite(got).all() and np.isfinite(got_area).all()
        fkin = Kinematics(robot.model).update(q, vv)
        assert np.array_equal(got, fresh_com.jets(fkin, 0.0, vv))
        assert np.array_equal(got_area, fresh_area.jets(fkin, 0.0, vv))
        assert sp._plan is plan  # (the same scratch reused)
        with numpy_path():
            ref = terms_to_jets(com.evaluate(kin, 0.0, vv is not None), vv)
            terms = area.evaluate(kin, 0.0, vv is not None)
        assert got.shape == ref.shape and np.allclose(got, ref, atol=1e-10)
        assert np.allclose(got_area[0, 0], terms.e[0], atol=1e-12)
        assert np.allclose(got_area[0, 3:], terms.J[0], atol=1e-10)
    # a CoM row array the engine keeps (a deferred monitor reads it later) is not overwritten by the next call
    kin.update(q, v)
    d0 = com.jets(kin, 0.0, v)
    keep = d0.copy()
    q1 = q.copy()
    q1[7:] += 0.05
    com.jets(kin.update(q1, v), 0.0, v)
    assert np.array_equal(d0, keep)


@pytest.mark.parametrize("seed", [0, 1])
def test_row_space_scratch_sizes(seed):
    """equality_scratch holds a plane's 4 rows' row-space work at any nv, and support_scratch's int part the
    hull's three index buffers: row_space (the allocating entry, fresh scratch) against numpy's pseudo-inverse
    on a rank-3 (4, n) matrix like the plane rows, and the scratch sizes' formulas at their extremes."""
    rng = np.random.default_rng(seed)
    n = 34
    J = rng.normal(size=(4, 3)) @ rng.normal(size=(3, n))
    c = rng.normal(size=4)
    A, b = np.empty((4, n)), np.empty(4)
    r = row_space(J, c, A, b)
    assert r == 3
    assert np.allclose(A[:r].T @ b[:r], np.linalg.pinv(J, rcond=1e-9) @ c, atol=1e-10)
    assert equality_scratch(n).shape[0] >= 20 + 4 * (3 + n) + 4 + 4 * n + 2 * 4 + 2 * 16 + 4
    fw, iw = support_scratch(10, n)
    assert fw.shape[0] == 2 * 10 + 4 * (3 + n) and iw.shape[0] == 4 * 10 + 2 and iw.dtype == np.int64

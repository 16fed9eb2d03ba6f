"""The row program's compiled call without allocations: its scratch (the forward pass's, the rows' and
the rows with β_res = 0's) is one buffer of the program's (``RowProgram._flat[20]``, :func:`row_scratch_size`),
viewed in the call, and the kernels compile without reference counting. Whatever the buffer holds before a call
(NaN, ±inf, ±1e308, noise), the jets are bit for bit those of a fresh program and match the numpy path (as
``tests/test_s12c_without_residual.py``); the pass with poisoned scratch and the sites (which need none) equal Pinocchio's
placements on every joint type; the geometry placements' joint pose as scalars (no scratch) is ``pose_matrix``'s.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from test_compiled_kinematics_joints import _all_joints_model, _random_state, _sites, _values
from test_s12c_without_residual import _scene

from wbcvfi.kinematics import Kinematics
from wbcvfi.dq import algebra as dqa
from wbcvfi.kinematics.compiled import (CompiledSites, forward_pass, forward_pass_into, pose_entries, pose_matrix,
                                         site_jets)
from wbcvfi.vfi import DistancePair, RobotPrimitive, StaticObstacle, distance_terms, plane_state
from wbcvfi.vfi.compiled import RowProgram
from wbcvfi.vfi.compiled_table import program_table, row_scratch_size
from wbcvfi.vfi.jets import row_jets

POISONS = [np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0]


def _poison(buf: np.ndarray, k: int, rng: np.random.Generator) -> None:
    """Fill ``buf`` with POISONS[k] (or, past them, noise of all magnitudes)."""
    if k < len(POISONS):
        buf[:] = POISONS[k]
    else:
        buf[:] = rng.normal(size=buf.shape) * 10.0 ** rng.integers(-300, 300, buf.shape)


def _programs(kin: Kinematics, pairs: list) -> list[RowProgram]:
    """Programs holding every kernel of the call: point-point, point-line, point-plane rows, robot lines and planes
    (operands), rows with β_res = 0 and closest rows; and one on a static plane with the full residual."""
    prog = RowProgram(kin).add_pairs(pairs, without_residual=True)
    prog.add_closest(0, 3)
    table = StaticObstacle("plane", plane_state([0, 0, 0.1], [0, 0, 1]).value)
    floor = DistancePair("floor", RobotPrimitive("point", "tool0"), table)
    return [prog, RowProgram(kin).add_pairs([*pairs[1:], floor])]


def _scratch(prog: RowProgram) -> np.ndarray:
    if prog._compiled is None:
        prog._compile()
    return prog._flat[20]


@pytest.mark.parametrize("which", [0, 1])
def test_poisoned_scratch_gives_the_jets_of_a_fresh_program_and_the_numpy_path(which: int) -> None:
    robot, pairs = _scene()
    m = robot.model
    kin = Kinematics(m)
    prog = _programs(kin, pairs)[which]
    buf = _scratch(prog)
    assert buf.shape == (row_scratch_size(m.nv),) and buf.dtype == np.float64
    rng = np.random.default_rng(13)
    for trial in range(len(POISONS) + 3):
        q = robot.q0 + rng.uniform(-0.6, 0.6, m.nq)
        v = None if trial % 3 == 2 else rng.uniform(-1.5, 1.5, m.nv)
        t = 0.29 * trial + 0.1
        _poison(buf, trial, rng)
        before = buf.copy()
        got = prog.checked_jets(q, v, t).copy()
        closest = prog.closest_rows.copy()
        assert not np.array_equal(buf, before, equal_nan=True)  # (the call wrote its scratch: the poison was read
        # by nothing but the call)
        fresh = _programs(Kinematics(m), pairs)[which]
        ref = fresh.jets(q, v, t)
        assert np.array_equal(got, ref) and np.array_equal(closest, fresh.closest_rows)
        assert np.all(np.isfinite(got))
        used = pairs if which == 0 else pairs[1:]  # (the numpy path on the program's first rows)
        terms = distance_terms(kin.update(q, v), used, t=t, second_order=v is not None)
        if v is None:
            assert np.allclose(got[:len(used), 0], terms.d, atol=1e-12)
            assert np.allclose(got[:len(used), 3:], terms.J, atol=1e-11)
        else:
            numpy_rows = row_jets(terms.d, terms.J, terms.zeta, terms.Jdot_qdot, terms.zeta_dot, v,
                                  use_residual=which == 1)
            assert np.allclose(got[:len(used)], numpy_rows, atol=1e-11)


def test_a_scratch_buffer_of_the_wrong_size_is_refused() -> None:
    robot, pairs = _scene()
    prog = RowProgram(Kinematics(robot.model)).add_pairs(pairs)
    _scratch(prog)
    arrays = list(prog._flat)
    arrays[20] = np.zeros(row_scratch_size(robot.model.nv) - 1)
    with pytest.raises(ValueError, match="scratch"):
        program_table(arrays)


def test_the_pass_and_the_sites_with_poisoned_scratch_match_pinocchio_on_every_joint_type() -> None:
    m = _all_joints_model()
    d = m.createData()
    rng = np.random.default_rng(17)
    sites, kinds, axes, where = _sites(m, rng)
    cs = CompiledSites(m, sites, kinds, axes)
    tables = cs.kin_tables
    for k in range(len(POISONS) + 2):
        q, v = _random_state(m, rng)
        W = np.empty((5, 8))
        _poison(W.reshape(-1), k, rng)
        X, axs, T, Td = np.zeros_like(cs.X), np.zeros_like(cs.axes), np.zeros_like(cs.T), np.zeros_like(cs.Tdot)
        forward_pass_into(q, v, *tables, X, axs, T, Td, W)
        jets = np.zeros_like(cs.jets)
        site_jets(X, axs, T, Td, cs.support, cs.site_joint, cs.site_placement, cs.site_kind, cs.site_axis, jets)
        # the allocating kernels (fresh scratch) give the same bits
        X2, axs2, T2, Td2 = np.zeros_like(X), np.zeros_like(axs), np.zeros_like(T), np.zeros_like(Td)
        forward_pass(q, v, *tables, X2, axs2, T2, Td2)
        jets2 = np.zeros_like(jets)
        site_jets(X2, axs2, T2, Td2, cs.support, cs.site_joint, cs.site_placement, cs.site_kind, cs.site_axis, jets2)
        for a, b in ((X, X2), (axs, axs2), (T, T2), (Td, Td2), (jets, jets2)):
            assert np.array_equal(a, b)
        # Pinocchio: the site values and their rates J v
        assert np.allclose(jets[:, :, 0], _values(m, d, q, kinds, axes, where), atol=1e-12)
        pin.computeJointJacobians(m, d, q)
        pin.forwardKinematics(m, d, q, v, np.zeros(m.nv))
        for s, (kind, a, (f, off)) in enumerate(zip(kinds, axes, where)):
            if kind == "point":
                J = pin.getFrameJacobian(m, d, f, pin.LOCAL_WORLD_ALIGNED)
                Jp = J[:3] - pin.skew(d.oMf[f].rotation @ off) @ J[3:]
                assert np.allclose(jets[s, :, 3:], Jp, atol=1e-11)
                assert np.allclose(jets[s, :, 1], Jp @ v, atol=1e-11)


def test_pose_entries_are_pose_matrix_and_match_the_numpy_oracle() -> None:
    """The joint pose as 12 scalars (``place_geometries``'s, without scratch arrays) vs ``dqa.to_matrix``, and the
    same doubles as ``pose_matrix``'s into poisoned arrays."""
    rng = np.random.default_rng(23)
    for k in range(40):
        r = rng.normal(size=4)
        x = dqa.from_rt(r / np.linalg.norm(r), rng.uniform(-2.0, 2.0, 3))
        e = np.array(pose_entries(x))
        H = dqa.to_matrix(x)
        np.testing.assert_allclose(e[:9].reshape(3, 3), H[:3, :3], rtol=0, atol=1e-15)
        np.testing.assert_allclose(e[9:], H[:3, 3], rtol=0, atol=4e-16 * 8)
        R, p = np.empty((3, 3)), np.empty(3)
        _poison(R.reshape(-1), k % (len(POISONS) + 1), rng)
        _poison(p, k % (len(POISONS) + 1), rng)
        pose_matrix(x, R, p)
        assert np.array_equal(R.reshape(-1), e[:9]) and np.array_equal(p, e[9:])

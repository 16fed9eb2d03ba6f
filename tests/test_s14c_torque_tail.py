"""The torque step's tail (session 14, helper C): (M, n), the QP's repeated-step call, τ = n + M q̈ (3.7).

- :class:`~wbcvfi.control.controllers.PinocchioDynamics` (whose bindings' copy decisions are now made once, at
  construction) against Pinocchio's CRBA and RNEA on a fresh ``Data``, bit for bit: M is the CRBA's upper triangle
  mirrored, n = RNEA(q, q̇, 0); both fresh arrays the caller may keep (fixed-base UR5 and a free-flyer model);
- the torque controller's command against n + M q̈ formed in numpy from an independent (M, n) and the step's q̈,
  bit for bit, with and without the effort rows (M given to the QP's compiled call or not), and a non-finite
  torque (a dynamics model whose bias overflows τ) still raises :class:`~wbcvfi.errors.NonFiniteError`;
- :meth:`JetQP.solve_at`'s repeated-step path with 1-10 row blocks (up to 8 padded in place, more concatenated into
  the 8th): the command bit for bit that of the concatenated array, and quadprog's answer on H, g and the rows
  rebuilt in numpy from (3.3) and (4.6).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import quadprog

from wbcvfi.control.controllers import PinocchioDynamics
from wbcvfi.engine import Controller, JetQP, PositionTask, RowParameters
from wbcvfi.errors import NonFiniteError
from wbcvfi.robots import load_robot


def _models() -> list:
    return [load_robot("ur5").model, pin.buildSampleModelHumanoidRandom()]


@pytest.mark.parametrize("which", [0, 1])
def test_mass_and_bias_is_crba_mirrored_and_rnea_bit_for_bit_fresh_arrays(which: int) -> None:
    model = _models()[which]
    dyn = PinocchioDynamics(model)
    rng = np.random.default_rng(3 + which)
    kept = []
    for _ in range(12):
        lo = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -1.0)
        hi = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, 1.0)
        q = pin.randomConfiguration(model, lo, hi)
        v = rng.normal(size=model.nv)
        M, n = dyn.mass_and_bias(q, v)
        data = model.createData()  # (a fresh Data: the reference shares nothing with the model's own)
        U = np.triu(pin.crba(model, data, q))
        ref_n = pin.rnea(model, model.createData(), q, v, np.zeros(model.nv))
        assert np.array_equal(M, U + np.triu(U, 1).T) and np.array_equal(M, M.T)
        assert np.array_equal(n, ref_n)
        assert M.flags.c_contiguous and M.flags.owndata and M.flags.writeable and n.flags.owndata
        assert not np.shares_memory(M, dyn.data.M) and not np.shares_memory(n, dyn.data.tau)
        kept.append((M, n, M.copy(), n.copy()))
    for M, n, M0, n0 in kept:  # (later calls did not write into arrays handed out before)
        assert np.array_equal(M, M0) and np.array_equal(n, n0)
    assert len({id(M) for M, *_ in kept}) == len(kept)


@pytest.mark.parametrize("limits", ["all", "none"])
def test_torque_is_nle_plus_M_times_the_acceleration_bit_for_bit(limits: str) -> None:
    ur5 = load_robot("ur5")
    target = np.array([0.12, 0.33, 0.45])
    ctrl = Controller(ur5, mode="torque", task=PositionTask("tool0", target), kp=16.0, kd=8.0, limits=limits)
    oracle = PinocchioDynamics(ur5.model)
    rng = np.random.default_rng(11)
    taus = []
    for i in range(25):
        q, v, t = ur5.q0 + rng.normal(0, 0.4, 6), rng.normal(0, 0.8, 6), 0.01 * i
        tau = ctrl.step(q, v, t)
        a = ctrl.last_acceleration
        M, n = oracle.mass_and_bias(q, v)
        assert np.array_equal(tau, n + M.dot(a))  # (3.7), numpy's own product and sum
        assert np.allclose(tau, pin.rnea(ur5.model, ur5.model.createData(), q, v, a), rtol=0, atol=1e-9)
        taus.append((tau, tau.copy()))
    for tau, kept in taus:  # fresh commands: no later step wrote into them
        assert np.array_equal(tau, kept)


class _OverflowingBias:
    """(M, n) of Pinocchio with n scaled past float range: τ = n + M q̈ is ±inf although M, q̈ are finite."""

    def __init__(self, model: object) -> None:
        self.inner = PinocchioDynamics(model)

    def mass_and_bias(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        M, n = self.inner.mass_and_bias(q, v)
        return M, np.full_like(n, 1e308) * 10.0


def test_a_non_finite_torque_still_raises() -> None:
    ur5 = load_robot("ur5")
    ctrl = Controller(ur5, mode="torque", task=PositionTask("tool0", [0.12, 0.33, 0.45]), kp=16.0, kd=8.0,
                      limits="none", dynamics=_OverflowingBias(ur5.model))
    with np.errstate(over="ignore"):
        for _ in range(2):  # (the first step and the QP's repeated-step path)
            with pytest.raises(NonFiniteError, match="non-finite torque"):
                ctrl.step(ur5.q0, np.zeros(6), 0.0)


def _numpy_qp(jets: np.ndarray, m: int, target: np.ndarray, rp: RowParameters, gains: tuple, lam: float) -> tuple:
    """H = 2(JᵀJ + λ²I), g = 2Jᵀr with r of (3.3); rows σ J u ≥ −σ β of (4.6) (d_safe = 0)."""
    J, e = jets[:m, 3:], jets[:m, 0] - target
    r = jets[:m, 2] + gains[1] * jets[:m, 1] + gains[0] * e
    H = 2.0 * (J.T @ J + lam**2 * np.eye(J.shape[1]))
    beta = rp.gain1 * jets[m:, 1] + jets[m:, 2] + rp.gain2 * jets[m:, 0]
    return H, 2.0 * J.T @ r, rp.sign[:, None] * jets[m:, 3:], -rp.sign * beta


@pytest.mark.parametrize("parts", [1, 3, 8, 9, 10])
def test_repeated_steps_with_any_number_of_blocks_give_the_array_answer_and_quadprog_agrees(parts: int) -> None:
    rng = np.random.default_rng(20 + parts)
    n, m, k = 6, 3, 2 * parts + 4
    rp = RowParameters(rng.uniform(0.5, 2.0, k), rng.uniform(0.5, 2.0, k), np.zeros((3, k)),
                       np.ones(k), np.ones(k, bool), [f"r{i}" for i in range(k)])
    target = np.zeros(m)
    kw = dict(order=2, task_gains=(4.0, 2.5), damping=0.05, fallback=False)
    A, B = JetQP(n, **kw), JetQP(n, **kw)
    base = rng.normal(size=(m + k, 3 + n))
    base[m:, 0:3] = np.abs(base[m:, 0:3]) + 1.0  # (d, ḋ, d̈ > 0, gains > 0, σ = 1: β > 0, u = 0 holds every row)
    for step in range(4):  # (step 0 makes the plan; the later ones take solve_at's repeated-step path)
        jets = base + 0.05 * step * rng.normal(size=base.shape)
        cuts = np.sort(np.r_[m, rng.integers(m, m + k + 1, parts - 2)]) if parts > 1 else []
        blocks = tuple(np.ascontiguousarray(b) for b in np.split(jets, cuts))
        assert len(blocks) == parts
        off = rng.random(k) < 0.2
        ua = A.solve(blocks, m, target, rp, off=off)
        ub = B.solve(jets, m, target, rp, off=off)
        assert A.last_backend == "active_set" and (step == 0 or A._plan is not None)
        assert np.array_equal(ua, ub) and np.array_equal(A.last_multipliers, B.last_multipliers)
        H, g, G, h = _numpy_qp(jets, m, target, rp, (4.0, 2.5), 0.05)
        live = ~off
        x = quadprog.solve_qp(H, -g, G[live].T, h[live], 0)[0]
        assert np.allclose(ua, x, rtol=0, atol=1e-7 * (1 + np.abs(x).max()))

"""JetQP with the row jets given as a tuple of blocks (the controller's task and constraint jets, not concatenated).

The compiled step reads the blocks where they lie (:func:`wbcvfi.control.compiled.assemble_blocks`); the old path,
one concatenated array, is the oracle: the command, the multipliers and the outcome must be the same bit for bit
(first and repeated steps, off rows, box, equalities, effort rows, infeasible steps, failures). The answers are
also checked against quadprog on H, g and the rows rebuilt in numpy from (3.1)/(3.3) and (4.1)/(4.6).
"""

from __future__ import annotations

import numpy as np
import pytest
import quadprog

from wbcvfi.control.compiled import assemble, assemble_blocks
from wbcvfi.engine import JetQP, RowParameters
from wbcvfi.errors import NonFiniteError, ShapeError


def _rows(rng: np.random.Generator, k: int) -> RowParameters:
    return RowParameters(rng.uniform(0.5, 2.0, k), rng.uniform(0.5, 2.0, k), np.zeros((3, k)),
                         rng.choice([-1.0, 1.0], k), np.ones(k, bool), [f"r{i}" for i in range(k)])


def _split(jets: np.ndarray, rng: np.random.Generator, parts: int) -> tuple:
    """``jets`` as ``parts`` consecutive blocks (some may be empty), each its own C-contiguous array."""
    cuts = np.sort(rng.integers(0, jets.shape[0] + 1, parts - 1))
    return tuple(np.ascontiguousarray(b) for b in np.split(jets, cuts))


def _numpy_qp(jets: np.ndarray, m: int, target: np.ndarray, rp: RowParameters, order: int, gains: tuple,
              lam: float) -> tuple:
    """H = 2(JᵀJ + λ²I), g = 2Jᵀr with r of (3.1)/(3.3); rows σ J u ≥ −σ β of (4.1)/(4.6) (d_safe = 0)."""
    J, e = jets[:m, 3:], jets[:m, 0] - target
    r = jets[:m, 1] + gains[0] * e if order == 1 else jets[:m, 2] + gains[1] * jets[:m, 1] + gains[0] * e
    n = J.shape[1]
    H = 2.0 * (J.T @ J + lam**2 * np.eye(n))
    g = 2.0 * J.T @ r
    d, dd, d0 = jets[m:, 0], jets[m:, 1], jets[m:, 2]
    beta = rp.gain1 * d + dd if order == 1 else rp.gain1 * dd + d0 + rp.gain2 * d
    return H, g, rp.sign[:, None] * jets[m:, 3:], -rp.sign * beta


def _pair(n: int, order: int, **kw: object) -> tuple[JetQP, JetQP]:
    gains = (0.8, 0.0) if order == 1 else (4.0, 2.5)
    return (JetQP(n, order=order, task_gains=gains, damping=0.05, **kw),
            JetQP(n, order=order, task_gains=gains, damping=0.05, **kw))


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.array_equal(a, b))


def test_assemble_blocks_is_assemble_of_the_concatenation_bit_for_bit() -> None:
    rng = np.random.default_rng(1)
    for trial in range(60):
        n, m, k, order = int(rng.integers(1, 9)), int(rng.integers(0, 4)), int(rng.integers(0, 12)), 1 + trial % 2
        jets = rng.normal(size=(m + k, 3 + n))
        off = rng.random(k) < 0.3 if trial % 3 else np.zeros(0, bool)
        args = (m, rng.normal(size=m), order, np.array([0.7, 1.3]), 0.01, rng.uniform(0.5, 2, k),
                rng.uniform(0.5, 2, k), rng.normal(size=(3, k)), rng.choice([-1.0, 1.0], k))
        outs = []
        for blocks in (None, _split(jets, rng, 1 + trial % 5)):
            H, g, Cq, bq = np.zeros((n, n)), np.zeros(n), np.zeros((n, k)), np.zeros(k)
            ok = (assemble(jets, *args, H, g, Cq, bq, off) if blocks is None
                  else assemble_blocks(blocks, *args, H, g, Cq, bq, off))
            outs.append((ok, H, g, Cq, bq))
        (ok0, *a0), (ok1, *a1) = outs
        assert ok0 and ok1 and all(_same(x, y) for x, y in zip(a0, a1))
        J = jets[:m, 3:]  # and H against (3.1)/(3.3) in numpy (independent of either)
        assert np.allclose(a1[0], 2.0 * (J.T @ J + 0.01 * np.eye(n)), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("order", [1, 2])
def test_blocks_give_the_array_path_answer_over_repeated_steps_and_quadprog_agrees(order: int) -> None:
    rng = np.random.default_rng(5 + order)
    n, m, k = 7, 3, 14
    rp, target = _rows(rng, k), np.zeros(m)
    A, B = _pair(n, order, fallback=False)
    base = rng.normal(size=(m + k, 3 + n))
    checked = 0
    for step in range(40):  # the same rows and target objects: from the second step on, the repeated-step kernels
        jets = base + 0.05 * rng.normal(size=base.shape)
        target[:] = rng.normal(size=m)
        off = rng.random(k) < 0.25
        ua = A.solve(jets, m, target, rp, off=off)
        ub = B.solve(_split(jets, rng, 1 + step % 6), m, target, rp, off=off)
        assert _same(ua, ub) and _same(A.last_multipliers, B.last_multipliers)
        assert (A.last_backend, A.last_iterations, A.last_kkt) == (B.last_backend, B.last_iterations, B.last_kkt)
        if B.last_backend != "active_set":
            continue
        H, g, N, b = _numpy_qp(jets, m, target, rp, order, tuple(B.task_gains), 0.05)
        live = ~off
        ref = quadprog.solve_qp(H, -g, N[live].T, b[live], 0)[0]
        assert np.allclose(ub, ref, atol=1e-7 * (1 + np.abs(ref).max()))
        checked += 1
    assert checked > 30 and B._plan is not None  # (the repeated path was taken)


def test_blocks_with_a_box_equalities_and_many_or_empty_blocks() -> None:
    rng = np.random.default_rng(21)
    n, m, k = 9, 2, 20
    rp, target = _rows(rng, k), np.zeros(m)
    A, B = _pair(n, 1, fallback=False)
    lower, upper = -np.ones(n), np.ones(n)
    for step in range(30):
        jets = rng.normal(size=(m + k, 3 + n))
        E = rng.normal(size=(1 + step % 3, n))
        f = rng.normal(size=E.shape[0])
        parts = 11 if step % 3 == 0 else 1 + step % 5  # (more than eight blocks: the tail concatenated)
        blocks = _split(jets, rng, parts)
        if step % 4 == 0:
            blocks = (np.zeros((0, 3 + n)),) + blocks + (np.zeros((0, 3 + n)),)  # empty blocks
        ua = A.solve(jets, m, target, rp, lower=lower, upper=upper, E=E, f=f)
        ub = B.solve(blocks, m, target, rp, lower=lower, upper=upper, E=E, f=f)
        assert _same(ua, ub) and _same(A.last_multipliers, B.last_multipliers)
        if B.last_backend == "active_set":  # the KKT conditions of the reduced QP, independently in numpy
            assert np.allclose(E @ ub, f, atol=1e-9 * (1 + np.abs(f).max()))
            assert np.all(ub >= lower - 1e-9) and np.all(ub <= upper + 1e-9)
            H, g, N, b = _numpy_qp(jets, m, target, rp, 1, tuple(B.task_gains), 0.05)
            C = np.vstack([E, N, np.eye(n), -np.eye(n)])
            ref = quadprog.solve_qp(H, -g, C.T, np.concatenate([f, b, lower, -upper]), E.shape[0])[0]
            assert np.allclose(ub, ref, atol=1e-6 * (1 + np.abs(ref).max()))


def test_degenerate_blocks_and_fully_constrained_equalities() -> None:
    rng = np.random.default_rng(8)
    n, m = 4, 2
    target = np.zeros(m)
    # no VFI rows at all (k = 0), task rows split; then E of full rank n: u = E⁻¹f
    rp0 = _rows(rng, 0)
    A, B = _pair(n, 1)
    jets = rng.normal(size=(m, 3 + n))
    assert _same(A.solve(jets, m, target, rp0), B.solve(_split(jets, rng, 3), m, target, rp0))
    E, f = rng.normal(size=(n, n)), rng.normal(size=n)
    rp = _rows(rng, 3)
    jets = rng.normal(size=(m + 3, 3 + n))
    jets[m:, 3:] *= 1e-3  # (rows that u = E⁻¹f meets: d̃ large)
    jets[m:, 0] = 50.0 * rp.sign
    ua, ub = A.solve(jets, m, target, rp, E=E, f=f), B.solve(_split(jets, rng, 4), m, target, rp, E=E, f=f)
    assert _same(ua, ub) and np.allclose(ub, np.linalg.solve(E, f), atol=1e-9)
    # every row switched off; a tuple of one block
    off = np.ones(3, bool)
    assert _same(A.solve(jets, m, target, rp, off=off), B.solve((jets.copy(),), m, target, rp, off=off))


def test_infeasible_step_brakes_the_same_way_with_blocks() -> None:
    rng = np.random.default_rng(3)
    n, m = 3, 1
    sign = np.array([1.0, -1.0])
    rp = RowParameters(np.ones(2), np.zeros(2), np.zeros((3, 2)), sign, np.ones(2, bool), ["a", "b"])
    jets = np.zeros((m + 2, 3 + n))
    jets[0, 3:] = rng.normal(size=n)
    jets[1:, 3] = 1.0  # u0 ≥ 1 and u0 ≤ −1 (d̃ = −1 on the outside, +1 on the inside side): infeasible
    jets[1, 0], jets[2, 0] = -1.0, 1.0
    A, B = _pair(n, 1)
    results = []
    for qp, arg in ((A, jets), (B, _split(jets, rng, 3))):
        try:
            results.append(("ok", qp.solve(arg, m, np.zeros(m), rp), qp.last_braking, dict(qp.last_relaxed)))
        except Exception as exc:  # noqa: BLE001 - the same error is the point
            results.append(("raised", type(exc), str(exc)))
    assert results[0][0] == results[1][0]
    if results[0][0] == "ok":
        assert _same(results[0][1], results[1][1]) and results[0][2:] == results[1][2:]
        assert A.braking_count == B.braking_count == 1
    else:
        assert results[0][1:] == results[1][1:]


def test_failures_are_named_from_the_blocks() -> None:
    rng = np.random.default_rng(4)
    n, m, k = 5, 2, 6
    rp = _rows(rng, k)
    jets = rng.normal(size=(m + k, 3 + n))
    bad = jets.copy()
    bad[m + 4, 1] = np.nan
    qp = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1)
    with pytest.raises(NonFiniteError, match="r4"):
        qp.solve(_split(bad, rng, 3), m, np.zeros(m), rp)
    off = np.zeros(k, bool)
    off[4] = True  # (a switched-off row is not read: its NaN is no failure, as on the array path)
    assert _same(qp.solve(_split(bad, rng, 3), m, np.zeros(m), rp, off=off),
                 JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1).solve(bad, m, np.zeros(m), rp, off=off))
    with pytest.raises(ShapeError):  # a block of the wrong width
        qp.solve((jets[:m], jets[m:, :-1].copy()), m, np.zeros(m), rp)
    with pytest.raises(ShapeError):  # fewer rows than the parameters
        qp.solve((jets[:m], jets[m:-1]), m, np.zeros(m), rp)


def test_blocks_of_other_layouts_and_dtypes_are_stacked_first() -> None:
    rng = np.random.default_rng(6)
    n, m, k = 4, 2, 5
    rp, target = _rows(rng, k), np.zeros(m)
    jets = rng.normal(size=(m + k, 3 + n))
    ro = jets[5:].copy()
    ro.flags.writeable = False
    odd = (np.asfortranarray(jets[:3]), jets[3:5].astype(np.float32), jets[5:].copy())
    A, B = _pair(n, 1)
    for blocks in (odd, (jets[:5].copy(), ro), (jets[:2].copy(), jets[2:].copy())):
        # (B's plan, made by the uniform blocks of the step before, is left when the blocks' types change)
        assert _same(B.solve(blocks, m, target, rp), A.solve(np.concatenate(blocks).astype(float), m, target, rp))

"""The QP step's solver scratch lives in JetQP's layout (engine/qp_kernel.py ``_scratch_size``: the stacked rows CqA,
bqA, the active set's sweeps, its active rows and the KKT check's rows), no longer allocated per call.

Every step must overwrite what it reads of it: with the whole scratch poisoned (NaN, ±inf, ±1e300, integer garbage)
before each call, the outcome (command, multipliers, iterations, KKT residual, backend) is bit for bit that of
a JetQP whose scratch was never touched, over repeated steps (the plan's table kernels) and first steps (the
general kernels), on random, degenerate (duplicated, parallel, zero rows), infeasible and equality-constrained
QPs; and with cold starts bit for bit that of a fresh JetQP at each step. The answers are checked against quadprog
on the QP rebuilt in numpy from (3.1)/(3.3) and (4.1)/(4.6).
"""

from __future__ import annotations

import numpy as np
import pytest
import quadprog

from wbcvfi.engine import JetQP, RowParameters
from wbcvfi.engine.qp_kernel import scratch_span

_POISON = (np.nan, np.inf, -np.inf, 1e300, -1e300, np.frombuffer(np.int64(-7).tobytes(), np.float64)[0],
           np.frombuffer(np.int64(1 << 40).tobytes(), np.float64)[0])


def _poison(qp: JetQP, value: float) -> None:
    a, b = scratch_span(qp._ints)
    assert 0 < a < b <= qp._wsl.shape[0]
    qp._wsl[a:b] = value


def _outcome(qp: JetQP, x: np.ndarray | None) -> tuple:
    return (None if x is None else x.tobytes(), qp.last_multipliers.tobytes(), qp.last_iterations,
            float(qp.last_kkt), qp.last_backend, qp.last_braking, qp.fallback_count)


def _qp(n: int, order: int, warm: bool = True) -> JetQP:
    return JetQP(n, order=order, task_gains=(0.8, 0.0) if order == 1 else (4.0, 2.5), damping=0.05,
                 fallback=False, warm_start=warm)


def _rows(rng: np.random.Generator, k: int) -> RowParameters:
    return RowParameters(rng.uniform(0.5, 2.0, k), rng.uniform(0.5, 2.0, k), np.zeros((3, k)),
                         rng.choice([-1.0, 1.0], k), np.ones(k, bool), [f"r{i}" for i in range(k)])


def _numpy_qp(jets: np.ndarray, m: int, rp: RowParameters, order: int) -> tuple:
    """H = 2(JᵀJ + λ²I), g = 2Jᵀr of (3.1)/(3.3); rows σ J u ≥ −σ β of (4.1)/(4.6) (d_safe = 0, target 0)."""
    gains = (0.8, 0.0) if order == 1 else (4.0, 2.5)
    J, e = jets[:m, 3:], jets[:m, 0]
    r = jets[:m, 1] + gains[0] * e if order == 1 else jets[:m, 2] + gains[1] * jets[:m, 1] + gains[0] * e
    n = J.shape[1]
    H = 2.0 * (J.T @ J + 0.05**2 * np.eye(n))
    d, dd, d0 = jets[m:, 0], jets[m:, 1], jets[m:, 2]
    beta = rp.gain1 * d + dd if order == 1 else rp.gain1 * dd + d0 + rp.gain2 * d
    return H, 2.0 * J.T @ r, rp.sign[:, None] * jets[m:, 3:], -rp.sign * beta


def _degenerate(rng: np.random.Generator, jets: np.ndarray, m: int, sign: np.ndarray) -> np.ndarray:
    """Some VFI rows duplicated, some parallel (scaled), some with a zero Jacobian (and a slack bound; the copies'
    distances on their own row's side ``sign``)."""
    k = jets.shape[0] - m
    out = jets.copy()
    for v in rng.choice(k, size=min(k, 4), replace=False):
        kind, src = rng.integers(3), m + rng.integers(k)
        if kind == 0:
            out[m + v] = jets[src]
        elif kind == 1:
            out[m + v, 3:] = 2.5 * jets[src, 3:]
        else:
            out[m + v, 3:] = 0.0
        out[m + v, 0] = sign[v] * (abs(out[m + v, 0]) + (1.0 if kind == 2 else 0.0))
    return out


def _run(case: str, order: int, seed: int, active: list[int]) -> int:
    """Steps of one QP family on a poisoned JetQP, its untouched twin and (cold starts) a fresh JetQP per step;
    returns how many answers were checked against quadprog (active[0] += those with an active row)."""
    rng = np.random.default_rng(seed)
    n, m, k = int(rng.integers(3, 9)), int(rng.integers(1, 4)), int(rng.integers(4, 16))
    rp, target = _rows(rng, k), np.zeros(m)
    lo, hi = -rng.uniform(0.5, 2.0, n), rng.uniform(0.5, 2.0, n)
    E = f = None
    if case == "equality":
        me = int(rng.integers(1, n))
        E = rng.normal(size=(me, n))
        if me > 1 and rng.random() < 0.5:
            E[-1] = E[0]  # rank deficient (consistent)
        f = 0.1 * rng.normal(size=me)
        f[-1] = f[0] if me > 1 and np.array_equal(E[-1], E[0]) else f[-1]
    base = rng.normal(size=(m + k, 3 + n))
    base[m:, 0] = rp.sign * rng.uniform(0.05, 1.0, k)  # (u = 0 meets every row: most steps are feasible)
    base[m:, 1:3] *= 0.1
    checked = 0
    for warm in (True, False):
        A, B = _qp(n, order, warm), _qp(n, order, warm)
        for step in range(12):
            jets = base + 0.05 * step * rng.normal(size=base.shape)
            if case == "degenerate":
                jets = _degenerate(rng, jets, m, rp.sign)
            if case == "infeasible":  # u_0 ≥ 1 and −u_0 ≥ 1 as two of the rows (σ = +1: σ J u ≥ −σ β)
                jets[m, 3:], jets[m + 1, 3:] = 0.0, 0.0
                jets[m, 3], jets[m + 1, 3] = 1.0, -1.0
                rp.sign[:2] = 1.0
                jets[m:m + 2, :3] = 0.0
                jets[m:m + 2, 1] = -1.0  # β = η d + ḋ (order 1) / η_d ḋ + … (order 2): bound −β > 0
                jets[m:m + 2, 2] = -1.0
            box = case != "plain" or step % 2 == 0
            kw = dict(lower=lo, upper=hi) if box else {}
            if E is not None:
                kw.update(E=E, f=f)
            _poison(A, _POISON[step % len(_POISON)])
            xa = A.solve(tuple(np.split(jets, [m])), m, target, rp, **kw)
            xb = B.solve(tuple(np.split(jets, [m])), m, target, rp, **kw)
            assert _outcome(A, xa) == _outcome(B, xb), (case, order, warm, step)
            if not warm:  # a cold step is a fresh JetQP's step, bit for bit
                C = _qp(n, order, False)
                xc = C.solve(tuple(np.split(jets, [m])), m, target, rp, **kw)
                oa, oc = _outcome(A, xa), _outcome(C, xc)  # (a braking step keeps the last multipliers: compare x)
                assert (oa[:5] if A.last_backend == "active_set" else (oa[0], oa[4])) == (
                    oc[:5] if A.last_backend == "active_set" else (oc[0], oc[4])), (case, order, step)
            if A.last_backend != "active_set":  # (random rows and a box may have no common point: braking)
                continue
            H, g, N, b = _numpy_qp(jets, m, rp, order)
            Cm, bm = N.T, b
            if box:
                Cm, bm = np.hstack([Cm, np.eye(n), -np.eye(n)]), np.concatenate([bm, lo, -hi])
            meq = 0
            if E is not None:
                Cm, bm, meq = np.hstack([E.T, Cm]), np.concatenate([f, bm]), E.shape[0]
            try:
                ref = quadprog.solve_qp(H, -g, Cm, bm, meq)[0]
            except ValueError:  # (quadprog refuses the rank-deficient equalities)
                ref = None
            if ref is not None:
                assert np.allclose(xa, ref, atol=1e-6 * (1 + np.abs(ref).max())), (case, order, step)
            assert np.all(N @ xa - b >= -1e-8 * (1 + np.abs(b))) and np.all(A.last_multipliers >= 0.0)
            if box:
                assert np.all(xa >= lo - 1e-9) and np.all(xa <= hi + 1e-9)
            if E is not None:
                assert np.allclose(E @ xa, f, atol=1e-8)
            checked += 1
            active[0] += bool(np.any(A.last_multipliers > 0.0))
    return checked


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("case", ["plain", "degenerate", "equality"])
def test_poisoned_scratch_changes_nothing_and_quadprog_agrees(case: str, order: int) -> None:
    active = [0]
    checked = sum(_run(case, order, seed, active) for seed in range(6))
    assert checked > 100 and active[0] > 50, (case, order, checked, active)


@pytest.mark.parametrize("order", [1, 2])
def test_poisoned_scratch_infeasible_steps_end_as_the_untouched_twins(order: int) -> None:
    rng = np.random.default_rng(3)
    for seed in range(4):
        _run("infeasible", order, int(rng.integers(1 << 30)), [0])


def test_the_scratch_is_read_by_the_step() -> None:
    """The poisoned span is the one the step uses: the stacked rows written by a solved step are there (a
    span beside the scratch would leave the comparisons above nothing to catch)."""
    rng = np.random.default_rng(9)
    n, m, k = 5, 2, 6
    qp = _qp(n, 1)
    rp = _rows(rng, k)
    a, b = scratch_span(qp._ints)
    qp._wsl[a:b] = np.nan
    qp.solve(rng.normal(size=(m + k, 3 + n)), m, np.zeros(m), rp, lower=-np.ones(n), upper=np.ones(n))
    a, b = scratch_span(qp._ints)  # (the layout may have been rebuilt for k rows)
    scr = qp._wsl[a:b]
    K = k + 2 * n  # live rows + both box sides: CqA (n, K) at the scratch's start, all written
    assert np.all(np.isfinite(scr[:n * K]))
    CqA = scr[:n * K].reshape(n, K)
    assert np.array_equal(CqA[:, k:k + n], np.eye(n)) and np.array_equal(CqA[:, k + n:], -np.eye(n))


@pytest.mark.parametrize("rank_deficient", [False, True])
def test_null_space_with_poisoned_scratch_is_the_svd_null_space(rank_deficient: bool) -> None:
    """The null space of the equalities from scratch the caller poisons (step_kernel passes new, unset arrays):
    bit for bit the same for every poison, and numpy's: E Z = 0, Zᵀ Z = I, the rank, u_p = E⁺ f (pinv)."""
    from wbcvfi.control.null_space import _null_space_into, null_space_scratch

    rng = np.random.default_rng(21 + rank_deficient)
    for _ in range(40):
        n, m = int(rng.integers(2, 12)), int(rng.integers(1, 14))
        E = rng.normal(size=(m, n))
        if rank_deficient and m > 1:
            E[-1] = E[0] - 0.5 * E[min(1, m - 1)] if m > 2 else E[0]
        E[:, rng.random(n) < 0.2] = 0.0  # (some variables no equality touches)
        f = rng.normal(size=m)
        nf, ni = null_space_scratch(m, n)
        outs = []
        for value in _POISON:
            up, Zt, Z = np.full(n, value), np.full((n, n), value), np.full((n, n), value)
            ks = np.full(ni, -3 if np.isnan(value) else 1 << 50, np.int64)
            r = _null_space_into(E, f, 1e-10, up, Zt, Z, np.full(nf, value), ks)
            outs.append((r, up.tobytes(), Z[:, :n - r].tobytes(), Zt[:n - r].tobytes()))
        assert all(o == outs[0] for o in outs)
        r = outs[0][0]
        assert r == np.linalg.matrix_rank(E, tol=1e-10 * max(1.0, np.linalg.norm(E, 2)))
        Zn = np.frombuffer(outs[0][2]).reshape(n, n - r)
        assert np.allclose(E @ Zn, 0.0, atol=1e-10) and np.allclose(Zn.T @ Zn, np.eye(n - r), atol=1e-10)
        assert np.allclose(np.frombuffer(outs[0][1]), np.linalg.pinv(E, rcond=1e-10) @ f, atol=1e-8)

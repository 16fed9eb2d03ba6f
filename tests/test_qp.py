"""Tests of the QP layer (wbcvfi.control.qp / slack): ProxQP answers checked against quadprog and
against the KKT conditions computed here, independently of the solver wrappers.

KKT of  min ½xᵀHx + gᵀx  s.t.  Ax = b, l ≤ Cx ≤ u, lb ≤ x ≤ ub  with the ProxQP sign convention
(z > 0: upper bound active, z < 0: lower bound active):
  stationarity  Hx + g + Aᵀy + Cᵀz + z_box = 0
  primal        Ax = b, l ≤ Cx ≤ u, lb ≤ x ≤ ub
  dual sign     z_i ≤ 0 where u_i = +inf, z_i ≥ 0 where l_i = -inf (same for z_box)
  complementarity  max(z_i, 0) (u_i - C_i x) = 0, max(-z_i, 0) (C_i x - l_i) = 0 (finite sides)
"""

from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from wbcvfi.control import QPProblem, QPResult, QPSolver, SafetyRelaxationWarning, SlackOptions
from wbcvfi.errors import InfeasibleQPError, NonFiniteError, QPError, ShapeError, UnknownNameError

pytest.importorskip("quadprog")

from wbcvfi.benchmarks import qp as bench_qp  # noqa: E402

control_qp_sequence = bench_qp.control_qp_sequence

DX_TOL = 1e-6  # |x_proxqp - x_quadprog|_inf / max(1, |x|_inf)
KKT_TOL = {"stationarity": 1e-7, "primal": 1e-7, "sign": 1e-8, "complementarity": 1e-6}


def kkt(p: QPProblem, r: QPResult) -> dict[str, float]:
    """KKT residuals of the answer ``r`` to ``p`` (stationarity relative to the problem's scale)."""
    x = r.x
    z_box = np.zeros(p.n) if r.z_box is None else r.z_box
    scale = 1.0 + np.abs(p.g).max(initial=0.0) + np.abs(p.H).max() * np.abs(x).max(initial=0.0)
    stat = p.H @ x + p.g + p.A.T @ r.y + p.C.T @ r.z + z_box
    cx = p.C @ x
    primal = max(
        np.abs(p.A @ x - p.b).max(initial=0.0),
        np.max(np.maximum(p.l - cx, cx - p.u), initial=0.0),
        np.max(np.maximum(p.lb - x, x - p.ub), initial=0.0),
    )
    sign = comp = 0.0
    for mult, value, lo, hi in ((r.z, cx, p.l, p.u), (z_box, x, p.lb, p.ub)):
        zp, zm = np.maximum(mult, 0.0), np.maximum(-mult, 0.0)
        sign = max(sign, zp[np.isinf(hi)].max(initial=0.0), zm[np.isinf(lo)].max(initial=0.0))
        fh, fl = np.isfinite(hi), np.isfinite(lo)
        comp = max(comp, (zp[fh] * (hi[fh] - value[fh])).max(initial=0.0), (zm[fl] * (value[fl] - lo[fl])).max(initial=0.0))
    return {"stationarity": float(np.abs(stat).max() / scale), "primal": float(primal), "sign": float(sign),
            "complementarity": float(comp)}


class Worst:
    """Track the worst |Δx| and KKT residuals over many QPs; report them in one assertion."""

    def __init__(self) -> None:
        self.count = 0
        self.worst: dict[str, tuple[float, str]] = {}

    def add(self, key: str, value: float, where: str) -> None:
        if value > self.worst.get(key, (-1.0, ""))[0]:
            self.worst[key] = (value, where)

    def check(self, limits: dict[str, float]) -> None:
        bad = {k: v for k, v in self.worst.items() if v[0] > limits[k.split(":")[-1]]}
        report = ", ".join(f"{k} {v[0]:.1e} at {v[1]}" for k, v in sorted(self.worst.items()))
        print(f"{self.count} QPs; worst: {report}")
        assert not bad, f"{self.count} QPs; worst: {report}"


def check_sequences(worst: Worst, seqs: list[tuple[str, list[QPProblem]]]) -> None:
    """Solve each sequence with one proxqp and one quadprog QPSolver; compare step by step."""
    for label, seq in seqs:
        p0 = seq[0]
        proxqp = QPSolver(p0.n, p0.n_eq, p0.n_in)
        quadprog = QPSolver(p0.n, p0.n_eq, p0.n_in, backend="quadprog")
        for k, p in enumerate(seq):
            a, b = proxqp.solve(p), quadprog.solve(p)
            where = f"{label} step {k}"
            worst.count += 1
            worst.add("dx", float(np.abs(a.x - b.x).max() / max(1.0, np.abs(b.x).max())), where)
            for backend, r in (("proxqp", a), ("quadprog", b)):
                for key, value in kkt(p, r).items():
                    worst.add(f"{backend}:{key}", value, where)
            worst.add("objective", abs(a.objective - b.objective) / (1 + abs(b.objective)), where)


LIMITS = {"dx": DX_TOL, "objective": 1e-8, **KKT_TOL}


@pytest.mark.parametrize("n,m", [(9, 15), (18, 30)])
def test_random_control_sequences_match_quadprog_and_kkt(n: int, m: int) -> None:
    """Smooth and jumping warm-start sequences (one QPSolver each), some degenerate: 4,000 QPs per size."""
    rng = np.random.default_rng(20240 + n)
    seqs = []
    for i in range(40):
        kind = ["smooth", "jumps", "smooth-degenerate", "jumps-degenerate"][i % 4]
        seq = control_qp_sequence(rng, n, m, 100, jumps=10 if "jumps" in kind else 0, degenerate="degenerate" in kind)
        seqs.append((f"{n}x{m} seq {i} ({kind})", seq))
    worst = Worst()
    check_sequences(worst, seqs)
    assert worst.count == 4000
    worst.check(LIMITS)


def test_random_sequences_with_equalities() -> None:
    """Hierarchical-level (3.6)-like problems: equality rows A x = b besides rows and box: 1,200 QPs."""
    rng = np.random.default_rng(7)
    seqs = [(f"{n}x{m}+{e}eq seq {i}", control_qp_sequence(rng, n, m, 100, jumps=5 * (i % 2), n_eq=e, degenerate=i % 3 == 0))
            for i in range(6) for n, m, e in ((9, 15, 2), (18, 30, 4))]
    worst = Worst()
    check_sequences(worst, seqs)
    worst.check(LIMITS)


def test_duplicated_rows_and_abrupt_dimension_change() -> None:
    """One QPSolver receives 9x15, then 18x30, then 9x15 problems (re-initialised), all right."""
    rng = np.random.default_rng(3)
    solver = QPSolver(9, 0, 15)
    for n, m in ((9, 15), (18, 30), (9, 15)):
        for p in control_qp_sequence(rng, n, m, 20, degenerate=True):
            r = solver.solve(p)
            ref = QPSolver(n, 0, m, backend="quadprog").solve(p)
            assert np.abs(r.x - ref.x).max() <= DX_TOL * max(1, np.abs(ref.x).max())
            assert max(kkt(p, r).values()) <= 1e-6


# ProxQP 0.8 answers PRIMAL_INFEASIBLE for some feasible one-variable problems with a row and a box (about 1 in
# 4,000 seeds at n = m = 1 with a box; also with the box as rows, any rho, eps_primal_inf up to 1e-8, warm-started
# from a feasible point: MAX_ITER_REACHED). QPSolver then decides feasibility by phase 1 and, the problem feasible,
# raises QPError ("phase 1: feasible") rather than return a wrong answer; with ``fallback="quadprog"`` the step is
# answered. Found by hypothesis (seed 20062992); kept as an explicit example so that every run checks it.
@settings(max_examples=60, deadline=None)
@example(seed=20062992, n=1, m=1, box=True)
@example(seed=2567978959, n=1, m=1, box=True)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 7), m=st.integers(0, 10), box=st.booleans())
def test_property_small_qps(seed: int, n: int, m: int, box: bool) -> None:
    """Hypothesis: small random strictly convex QPs with a feasible point; proxqp = quadprog, KKT holds. Where
    ProxQP fails on such a (feasible) problem, QPSolver raises QPError naming phase 1's verdict, and the quadprog
    fallback answers it."""
    rng = np.random.default_rng(seed)
    J = rng.standard_normal((n, n))
    H = J.T @ J + 10 ** rng.uniform(-4, 0) * np.eye(n)
    x_f = rng.uniform(-1, 1, n)
    C = rng.standard_normal((m, n))
    cx = C @ x_f
    kind = rng.integers(0, 3, m)  # 0 upper only, 1 lower only, 2 both
    l = np.where(kind >= 1, cx - rng.exponential(0.5, m), -np.inf)
    u = np.where(kind != 1, cx + rng.exponential(0.5, m), np.inf)
    lb, ub = (x_f - rng.exponential(1, n), x_f + rng.exponential(1, n)) if box else (None, None)
    p = QPProblem(H, 3 * rng.standard_normal(n), C=C, l=l, u=u, lb=lb, ub=ub)
    b = QPSolver(n, 0, m, backend="quadprog").solve(p)
    try:
        a = QPSolver(n, 0, m).solve(p)
    except QPError as exc:  # (never InfeasibleQPError: the problem has the feasible point x_f)
        assert not isinstance(exc, InfeasibleQPError) and "phase 1: feasible" in str(exc), exc
        a = QPSolver(n, 0, m, fallback="quadprog").solve(p)
        assert a.backend.startswith("quadprog (fallback after proxqp")
    assert np.abs(a.x - b.x).max() <= DX_TOL * max(1.0, np.abs(b.x).max()), (a.x, b.x)
    for r in (a, b):
        res = kkt(p, r)
        assert all(res[k] <= KKT_TOL[k] for k in res), res


@pytest.mark.parametrize("backend", ["proxqp", "quadprog"])
def test_multiplier_sign_convention(backend: str) -> None:
    """z > 0 when the upper bound is active, z < 0 when the lower bound is active (rows and box)."""
    H = np.eye(2)
    C = np.array([[1.0, 0.0]])
    up = QPSolver(2, 0, 1, backend=backend).solve(QPProblem(H, np.array([-2.0, 0.0]), C=C, u=np.array([1.0])))
    lo = QPSolver(2, 0, 1, backend=backend).solve(QPProblem(H, np.array([2.0, 0.0]), C=C, l=np.array([-1.0])))
    assert up.x[0] == pytest.approx(1.0, abs=1e-8) and up.z[0] == pytest.approx(1.0, abs=1e-7)
    assert lo.x[0] == pytest.approx(-1.0, abs=1e-8) and lo.z[0] == pytest.approx(-1.0, abs=1e-7)
    box = QPSolver(2, backend=backend).solve(QPProblem(H, np.array([-2.0, 2.0]), lb=-np.ones(2), ub=np.ones(2)))
    assert box.z_box == pytest.approx([1.0, -1.0], abs=1e-7)
    assert box.objective == pytest.approx(0.5 * 2 - 2 * 2, abs=1e-8)
    assert box.status == "SOLVED" and box.solve_time_us > 0 and box.backend == backend


# --- infeasibility and slack relaxation ------------------------------------------------------

def _conflicting_rows() -> QPProblem:
    """x0 ≥ 1 (row 'vfi', safety) and x0 ≤ -1 (row 'limit') in a box |x| ≤ 10."""
    return QPProblem(
        np.eye(2), np.array([0.3, -0.2]), C=np.array([[1.0, 0.0], [1.0, 0.0]]), l=np.array([1.0, -np.inf]),
        u=np.array([np.inf, -1.0]), lb=-10 * np.ones(2), ub=10 * np.ones(2), names=["vfi", "limit"], safety=[True, False],
    )


INFEASIBLE = {
    "rows": _conflicting_rows,
    "row-box": lambda: QPProblem(np.eye(2), np.zeros(2), C=np.array([[1.0, 1.0]]), l=np.array([3.0]),
                                 lb=-np.ones(2), ub=np.ones(2)),
    "l>u": lambda: QPProblem(np.eye(2), np.zeros(2), C=np.array([[1.0, 0.0]]), l=np.array([1.0]), u=np.array([0.0])),
    "lb>ub": lambda: QPProblem(np.eye(2), np.zeros(2), lb=np.array([0.0, 1.0]), ub=np.array([1.0, 0.0])),
    "eq-box": lambda: QPProblem(np.eye(2), np.zeros(2), A=np.array([[1.0, 1.0]]), b=np.array([5.0]),
                                lb=-np.ones(2), ub=np.ones(2)),
}


@pytest.mark.parametrize("backend", ["proxqp", "quadprog"])
@pytest.mark.parametrize("case", sorted(INFEASIBLE))
def test_infeasible_problems_raise_with_problem(backend: str, case: str) -> None:
    p = INFEASIBLE[case]()
    with pytest.raises(QPError) as info:
        QPSolver(p.n, p.n_eq, p.n_in, backend=backend).solve(p)
    assert info.value.problem is p
    if case != "eq-box":  # equality/box conflicts are not told apart from solver failures
        assert isinstance(info.value, InfeasibleQPError), info.value


@pytest.mark.parametrize("backend", ["proxqp", "quadprog"])
def test_relaxation_reports_exactly_the_relaxed_row(backend: str) -> None:
    p = _conflicting_rows()
    r = QPSolver(2, 0, 2, backend=backend, relax=SlackOptions()).solve(p)
    assert set(r.relaxed) == {"limit"} and r.relaxed["limit"] == pytest.approx(2.0, abs=1e-6)
    assert r.x[0] == pytest.approx(1.0, abs=1e-6)  # the safety row holds
    other = QPProblem(p.H, p.g, C=np.vstack([p.C, [0.0, 1.0]]), l=np.append(p.l, -5.0), u=np.append(p.u, 5.0),
                      lb=p.lb, ub=p.ub, names=["vfi", "limit", "other"], safety=[True, False, False])
    with pytest.raises(InfeasibleQPError, match="after relaxing") as info:  # relaxing 'other' does not help
        QPSolver(2, 0, 3, backend=backend, relax=SlackOptions(rows=["other"])).solve(other)
    assert info.value.problem is other
    assert set(info.value.violations) <= {"vfi", "limit"} and sum(info.value.violations.values()) == pytest.approx(2.0, abs=1e-6)


@pytest.mark.parametrize("backend", ["proxqp", "quadprog"])
def test_relaxation_of_two_sided_rows(backend: str) -> None:
    """A two-sided row -1 ≤ x0 ≤ 1 against the safety row x0 ≥ 2 (relaxed by 1), and a row with l > u."""
    C = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    p = QPProblem(np.eye(2), np.array([0.0, -3.0]), C=C, l=np.array([-1.0, 2.0, 1.0]), u=np.array([1.0, np.inf, 0.0]),
                  names=["joint", "vfi", "crossed"], safety=[False, True, False])
    r = QPSolver(2, 0, 3, backend=backend, relax=SlackOptions()).solve(p)
    assert set(r.relaxed) == {"joint", "crossed"}
    assert r.relaxed["joint"] == pytest.approx(1.0, abs=1e-6) and r.relaxed["crossed"] == pytest.approx(0.5, abs=1e-6)
    assert r.x == pytest.approx([2.0, 0.5], abs=1e-6)
    with pytest.raises(InfeasibleQPError) as info:
        QPSolver(2, 0, 3, backend=backend).solve(p)
    need = info.value.violations  # phase 1 relaxes every row: 'vfi' (x0 = 1, cheaper objective) or 'joint'
    assert info.value.problem is p and need["crossed"] == pytest.approx(0.5, abs=1e-6)
    assert need.get("vfi", 0) + need.get("joint", 0) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("backend", ["proxqp", "quadprog"])
def test_safety_rows_relaxed_only_when_allowed_and_then_warned(backend: str) -> None:
    p = _conflicting_rows()
    only_safety = QPProblem(p.H, p.g, C=p.C, l=p.l, u=p.u, lb=p.lb, ub=p.ub, names=p.names, safety=[True, True])
    with pytest.raises(InfeasibleQPError) as info:
        QPSolver(2, 0, 2, backend=backend, relax=SlackOptions()).solve(only_safety)  # rows="all" skips safety rows
    assert info.value.problem is only_safety and "vfi" in str(info.value)
    with pytest.raises(QPError, match="relax_safety=True"):
        QPSolver(2, 0, 2, backend=backend, relax=SlackOptions(rows=["vfi"])).solve(only_safety)
    with pytest.raises(UnknownNameError):
        QPSolver(2, 0, 2, backend=backend, relax=SlackOptions(rows=["nope"])).solve(only_safety)
    with pytest.warns(SafetyRelaxationWarning, match="vfi|limit"):
        r = QPSolver(2, 0, 2, backend=backend, relax=SlackOptions(relax_safety=True)).solve(only_safety)
    assert set(r.relaxed) <= {"vfi", "limit"} and sum(r.relaxed.values()) == pytest.approx(2.0, abs=1e-6)


@pytest.mark.parametrize("backend", ["proxqp", "quadprog"])
def test_relaxation_on_random_control_qps(backend: str) -> None:
    """Random control QP + a relaxable row T conflicting (by δ) with an active safety row S.

    The minimal relaxation is T by δ; the answer is the QP with S's row held as an equality.
    Feasible problems with relaxation on are solved unchanged (relaxed == {}).
    """
    rng = np.random.default_rng(11 if backend == "proxqp" else 12)
    worst, done = Worst(), 0
    while done < 30:
        n, m = (9, 15) if done % 2 else (18, 30)
        p = control_qp_sequence(rng, n, m, 1, degenerate=done % 3 == 0)[0]
        ref = QPSolver(n, 0, m, backend="quadprog").solve(p)
        active = np.flatnonzero((np.abs(p.C @ ref.x - p.u) < 1e-9) & np.isinf(p.l))
        if not active.size:
            continue
        i, delta = active[0], 10 ** rng.uniform(-3, 0)
        names = [f"r{j}" for j in range(m)] + ["T"]
        q = QPProblem(p.H, p.g, C=np.vstack([p.C, p.C[i]]), l=np.append(p.l, p.u[i] + delta), u=np.append(p.u, np.inf),
                      lb=p.lb, ub=p.ub, names=names, safety=np.arange(m + 1) < m)
        held = p.l.copy()
        held[i] = p.u[i]
        x_ref = QPSolver(n, 0, m, backend="quadprog").solve(QPProblem(p.H, p.g, C=p.C, l=held, u=p.u, lb=p.lb, ub=p.ub)).x
        solver = QPSolver(n, 0, m + 1, backend=backend, relax=SlackOptions())
        r = solver.solve(q)
        where = f"case {done} (n={n}, delta={delta:.2e})"
        assert set(r.relaxed) == {"T"}, (where, r.relaxed)
        worst.add("amount", abs(r.relaxed["T"] - delta), where)
        worst.add("dx", float(np.abs(r.x - x_ref).max()), where)
        worst.add("primal", float(np.delete(q.row_violation(r.x), m).max()), where)
        free = solver.solve(QPProblem(p.H, p.g, C=q.C, l=np.append(p.l, -np.inf), u=q.u, lb=p.lb, ub=p.ub))
        assert free.relaxed == {} and not free.resolved  # the same solver, feasible again: nominal path
        worst.add("dx", float(np.abs(free.x - ref.x).max()), where + " (feasible again)")
        worst.count += 1
        done += 1
    worst.check({"amount": 1e-6, "dx": 1e-6, "primal": 1e-7})


# --- validation, errors, optional dependency -------------------------------------------------

@pytest.mark.parametrize("arg,value,error,match", [
    ("H", np.full((2, 2), np.nan), NonFiniteError, "QPProblem.H"),
    ("g", np.array([0.0, np.nan]), NonFiniteError, "QPProblem.g"),
    ("C", np.array([[np.inf, 0.0]]), NonFiniteError, "QPProblem.C"),
    ("u", np.array([np.nan]), NonFiniteError, "QPProblem.u"),
    ("l", np.array([np.inf]), NonFiniteError, "QPProblem.l"),
    ("lb", np.array([np.nan, 0.0]), NonFiniteError, "QPProblem.lb"),
    ("g", np.zeros(3), ShapeError, "QPProblem.g"),
    ("C", np.zeros((1, 3)), ShapeError, "QPProblem.C"),
    ("u", np.zeros(2), ShapeError, "QPProblem.u"),
    ("H", np.array([[1.0, 1.0], [0.0, 1.0]]), ShapeError, "symmetric"),
    ("names", ["a", "a"], ShapeError, "names"),
])
def test_bad_inputs_name_the_argument(arg: str, value: object, error: type, match: str) -> None:
    kwargs: dict[str, object] = dict(H=np.eye(2), g=np.zeros(2), C=np.array([[1.0, 0.0]]), u=np.array([1.0]))
    kwargs[arg] = value
    with pytest.raises(error, match=match):
        QPProblem(**kwargs)  # type: ignore[arg-type]


def test_solver_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    p = QPProblem(np.eye(2), np.ones(2), lb=-np.ones(2), ub=np.ones(2))
    with pytest.raises(ShapeError, match="box=False"):
        QPSolver(2, box=False).solve(p)
    with pytest.raises(ValueError, match="proxqp, quadprog"):
        QPSolver(2, backend="osqp")  # type: ignore[arg-type]
    with pytest.raises(QPError, match="positive definite") as info:
        QPSolver(2, backend="quadprog").solve(QPProblem(np.zeros((2, 2)), np.ones(2)))
    assert info.value.status == "ERROR"
    with pytest.raises(QPError, match="MAX_ITER_REACHED"):  # unbounded: H = 0, g ≠ 0
        QPSolver(2, max_iter=20).solve(QPProblem(np.zeros((2, 2)), np.ones(2)))
    monkeypatch.setitem(sys.modules, "quadprog", None)
    with pytest.raises(ImportError, match="pip install"):
        QPSolver(2, backend="quadprog")


def test_non_finite_answer_is_never_returned(monkeypatch: pytest.MonkeyPatch) -> None:
    solver = QPSolver(2)
    p = QPProblem(np.eye(2), np.ones(2))
    real = solver._backend.solve

    def broken(q: QPProblem):  # type: ignore[no-untyped-def]
        raw = real(q)
        raw.x[0] = np.nan
        return raw

    monkeypatch.setattr(solver._backend, "solve", broken)
    with pytest.raises(NonFiniteError):
        solver.solve(p)


def test_no_warning_and_no_relaxation_on_feasible_problems() -> None:
    rng = np.random.default_rng(5)
    solver = QPSolver(9, 0, 15, relax=SlackOptions(relax_safety=True))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for p in control_qp_sequence(rng, 9, 15, 50, jumps=5):
            assert solver.solve(p).relaxed == {}


def test_fallback_backend_answers_when_the_first_fails(monkeypatch):
    """A ProxQP failure (forced) is answered by quadprog, marked and counted; the answer is the optimum."""
    import wbcvfi.control.qp as qpmod
    from wbcvfi.errors import QPError

    rng = np.random.default_rng(7)
    J = rng.standard_normal((3, 6))
    p = qpmod.QPProblem(H=2 * (J.T @ J + 1e-2 * np.eye(6)), g=rng.standard_normal(6), C=rng.standard_normal((4, 6)),
                        u=np.ones(4), names=[f"r{i}" for i in range(4)])
    ref = qpmod.QPSolver(6, n_in=4, backend="quadprog").solve(p).x
    solver = qpmod.QPSolver(6, n_in=4, fallback="quadprog")
    failed = solver._backend.solve(p)
    failed.status = "MAX_ITER_REACHED"
    monkeypatch.setattr(solver._backend, "solve", lambda prob: failed)

    def fail(*args):
        raise QPError("forced failure", args[1], "MAX_ITER_REACHED")

    monkeypatch.setattr(qpmod, "recover", fail)
    res = solver.solve(p)
    assert res.backend.startswith("quadprog (fallback")
    assert solver.fallback_count == 1
    assert np.allclose(res.x, ref, atol=1e-9)
    plain = qpmod.QPSolver(6, n_in=4)
    monkeypatch.setattr(plain._backend, "solve", lambda prob: failed)
    with pytest.raises(QPError, match="forced"):
        plain.solve(p)

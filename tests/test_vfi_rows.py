"""VFI rows (4.1)-(4.8), Lemma 4.1 and closed-loop safety, against independent references.

- row semantics: for random commands, A u ≤ b holds exactly when the thesis inequality holds;
- closed form: a 1-DOF point above a (moving) plane under the second-order row with equality follows
  (4.16)-(4.17) (integrated with scipy's solve_ivp) and never crosses d_safe;
- 500 random scenes of the §4.1 moving obstacle vs a 3-D double integrator with the SOVFI enforced by a
  closed-form projection: min d̃ stays above a discretization tolerance.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from wbcvfi.errors import NonFiniteError, ShapeError
from wbcvfi.kinematics import Kinematics
from wbcvfi.vfi.distances import DistancePair, RobotPrimitive, distance_terms, point_to_point_squared_distance_terms
from wbcvfi.vfi.lemma import LemmaWarning, check_lemma_4_1, check_terms, comparison_solution
from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle, TrajectoryObstacle, plane_state
from wbcvfi.vfi.rows import SafeDistance, VFIRows, first_order_rows, second_order_constraint, second_order_rows
from wbcvfi.vfi.rows import stack_vfi_rows
from wbcvfi.vfi.types import DistanceTerms, concatenate


def _random_terms(rng: np.random.Generator, k: int = 6, n: int = 4) -> DistanceTerms:
    return DistanceTerms(rng.uniform(0.1, 1, k), rng.normal(size=(k, n)), rng.normal(size=k),
                         rng.normal(size=k), rng.normal(size=k), [f"r{i}" for i in range(k)])


# ------------------------------------------------------------------------------------ row semantics
@pytest.mark.parametrize("side", ["outside", "inside"])
def test_first_order_row_semantics(side: str) -> None:
    """A q̇ ≤ b ⇔ d̃̇ ≥ −η d̃ (outside, (4.1)) / d̃̇ ≤ −η d̃ (inside, (4.7)), time-varying d_safe."""
    rng = np.random.default_rng(0)
    T = _random_terms(rng)
    eta = rng.uniform(0.1, 3, T.k)
    sd = SafeDistance(rng.uniform(0, 0.2, T.k), rng.normal(size=T.k))
    rows = first_order_rows(T, eta=eta, d_safe=sd, side=side)
    assert rows.order == 1 and rows.safety.all() and rows.names == T.names
    for qd in rng.normal(size=(2000, T.n)):
        dt_dot = T.J @ qd + T.zeta - sd.dot
        lhs = dt_dot + eta * (T.d - sd.value)
        ok = lhs >= 0 if side == "outside" else lhs <= 0
        keep = np.abs(lhs) > 1e-9
        assert np.array_equal((rows.A @ qd <= rows.b)[keep], ok[keep])


@pytest.mark.parametrize("side", ["outside", "inside"])
@pytest.mark.parametrize("use_residual", [True, False])
def test_second_order_row_semantics(side: str, use_residual: bool) -> None:
    """A q̈ ≤ b ⇔ d̃̈ + η_d d̃̇ + η_p d̃ ≥ 0 (outside (4.6)) / ≤ 0 (inside (4.8)).

    Without the residual (§4.1 "obstacle assumed static", β_res = 0), the inequality is the one with
    ζ, ζ̇ and the safe-distance derivatives set to zero.
    """
    rng = np.random.default_rng(1)
    T = _random_terms(rng)
    qd = rng.normal(size=T.n)
    ed, ep = rng.uniform(1, 4, T.k), rng.uniform(0.1, 2, T.k)
    sd = SafeDistance(0.3, 0.2, -0.5).squared()
    rows = second_order_rows(T, qd, eta_d=ed, eta_p=ep, d_safe=sd, side=side, use_residual=use_residual)
    r = 1.0 if use_residual else 0.0
    for qdd in rng.normal(size=(2000, T.n)):
        dt = T.d - sd.value
        dt_dot = T.J @ qd + r * (T.zeta - sd.dot)
        dt_ddot = T.J @ qdd + T.Jdot_qdot + r * (T.zeta_dot - sd.ddot)
        lhs = dt_ddot + ed * dt_dot + ep * dt
        ok = lhs >= 0 if side == "outside" else lhs <= 0
        keep = np.abs(lhs) > 1e-9
        assert np.array_equal((rows.A @ qdd <= rows.b)[keep], ok[keep])


def test_squared_safe_distance_fd() -> None:
    """(4.22)-(4.23): D_safe = r², its derivatives vs FD of r(t)² for r(t) = 0.2 + 0.05 sin 3t."""
    r = lambda t: 0.2 + 0.05 * np.sin(3 * t)  # noqa: E731
    t0, h = 0.4, 1e-4
    sd = SafeDistance.from_function(lambda t: (r(t), 0.15 * np.cos(3 * t), -0.45 * np.sin(3 * t)), t0).squared()
    f = lambda t: r(t) ** 2  # noqa: E731
    assert abs(sd.value - f(t0)) < 1e-15
    assert abs(sd.dot - (f(t0 + h) - f(t0 - h)) / (2 * h)) < 1e-8
    assert abs(sd.ddot - (f(t0 + h) - 2 * f(t0) + f(t0 - h)) / h**2) < 1e-5


# -------------------------------------------------------------------- 1-DOF closed form (4.16)
def _slider() -> Kinematics:
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelPZ(), pin.SE3.Identity(), "z")
    model.addFrame(pin.Frame("tip", j, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    return Kinematics(model)


def _plane(h, hd, hdd):  # noqa: ANN001, ANN202 - horizontal plane at height h(t)
    return TrajectoryObstacle("plane", lambda t: plane_state([0, 0, h(t)], [0, 0, 1], [0, 0, hd(t)], [0, 0, hdd(t)]))


def _run_slider(plane, *, order: int, use_residual: bool, d_safe: float, q0: float, v0: float, t_end: float,
                eta: float = 0.0, eta_d: float = 0.0, eta_p: float = 0.0):  # noqa: ANN001, ANN202
    """Integrate the slider with the VFI row enforced against a strong push u_nom = −50 toward the plane."""
    kin = _slider()
    pair = [DistancePair("tip-plane", RobotPrimitive("point", "tip"), plane)]
    active = []

    def command(t: float, q: float, v: float) -> float:
        kin.update(np.array([q]), np.array([v]))
        T = distance_terms(kin, pair, t=t, second_order=order == 2)
        rows = (second_order_rows(T, np.array([v]), eta_d=eta_d, eta_p=eta_p, d_safe=d_safe, use_residual=use_residual)
                if order == 2 else first_order_rows(T, eta=eta, d_safe=d_safe, use_residual=use_residual))
        A, b = rows.A[0, 0], rows.b[0]
        u = -50.0 if A * -50.0 <= b else b / A  # one row: closed-form projection
        active.append(A * -50.0 > b)
        return u

    rhs = (lambda t, y: [y[1], command(t, y[0], y[1])]) if order == 2 else (lambda t, y: [command(t, y[0], 0.0)])
    y0 = [q0, v0] if order == 2 else [q0]
    sol = solve_ivp(rhs, (0, t_end), y0, method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
    return sol, np.all(active)


@pytest.mark.parametrize("moving", [False, True], ids=["static plane", "moving plane"])
def test_second_order_closed_form_4_16(moving: bool) -> None:
    """Equality in (4.6) gives d̃̈ = −η_d d̃̇ − η_p d̃; d̃(t) must be c1 e^{r1 t} + c2 e^{r2 t} (4.16)-(4.17)."""
    amp = 0.2 if moving else 0.0
    h, hd, hdd = (lambda t: amp * np.sin(2 * t)), (lambda t: 2 * amp * np.cos(2 * t)), (lambda t: -4 * amp * np.sin(2 * t))
    d_safe, q0, v0, eta_d, eta_p = 0.1, 1.0, -2.0, 6.0, 5.0
    sol, all_active = _run_slider(_plane(h, hd, hdd), order=2, use_residual=True, d_safe=d_safe, q0=q0, v0=v0,
                                  t_end=6.0, eta_d=eta_d, eta_p=eta_p)
    assert all_active, "the row must hold with equality throughout for the closed form to apply"
    # independent closed form (4.16)-(4.17) for d̃0 = q0 − h(0) − d_safe, d̃̇0 = v0 − ḣ(0)
    d0, dd0 = q0 - h(0) - d_safe, v0 - hd(0)
    r1, r2 = (-eta_d + np.sqrt(eta_d**2 - 4 * eta_p)) / 2, (-eta_d - np.sqrt(eta_d**2 - 4 * eta_p)) / 2
    c1, c2 = (dd0 - d0 * r2) / (r1 - r2), (d0 * r1 - dd0) / (r1 - r2)
    t = np.linspace(0, 6, 3001)
    d_tilde = sol.sol(t)[0] - h(t) - d_safe
    closed = c1 * np.exp(r1 * t) + c2 * np.exp(r2 * t)
    assert np.max(np.abs(d_tilde - closed)) < 1e-7, np.max(np.abs(d_tilde - closed))
    assert d_tilde.min() >= -1e-9, f"crossed d_safe: min d̃ = {d_tilde.min():.3e}"
    z, _ = comparison_solution(t, d0, dd0, eta_d=eta_d, eta_p=eta_p)
    assert np.max(np.abs(z - closed)) < 1e-12


def test_first_order_closed_form_and_static_assumption() -> None:
    """(4.1) with equality: d̃ = d̃0 e^{−η t} even for a moving plane. Ignoring the residual (β_res = 0)
    with the plane rising at 0.5 m/s lets the second-order row settle at d̃ = −η_d c / η_p < 0."""
    h, hd, hdd = (lambda t: 0.3 * np.sin(t)), (lambda t: 0.3 * np.cos(t)), (lambda t: -0.3 * np.sin(t))
    sol, active = _run_slider(_plane(h, hd, hdd), order=1, use_residual=True, d_safe=0.1, q0=1.0, v0=0.0,
                              t_end=4.0, eta=1.5)
    t = np.linspace(0, 4, 801)
    assert active and np.max(np.abs(sol.sol(t)[0] - h(t) - 0.1 - 0.9 * np.exp(-1.5 * t))) < 1e-7
    rise = _plane(lambda t: 0.5 * t, lambda t: 0.5, lambda t: 0.0)
    full, _ = _run_slider(rise, order=2, use_residual=True, d_safe=0.1, q0=1.0, v0=0.0, t_end=8.0, eta_d=3.0, eta_p=2.0)
    static, _ = _run_slider(rise, order=2, use_residual=False, d_safe=0.1, q0=1.0, v0=0.0, t_end=8.0, eta_d=3.0, eta_p=2.0)
    t = np.linspace(0, 8, 1601)
    assert (full.sol(t)[0] - 0.5 * t - 0.1).min() >= -1e-9
    assert abs((static.sol(8.0)[0] - 0.5 * 8 - 0.1) - (-3.0 * 0.5 / 2.0)) < 1e-2


# ------------------------------------------------------------------- 500 random moving-obstacle scenes
def _simulate(obs, p0, goal, r, eta_d, eta_p, *, mode: str, dt: float, steps: int) -> np.ndarray:  # noqa: ANN001
    """Vectorised 3-D double integrators (one per scene), PD toward ``goal``, SOVFI by closed-form projection.

    ``mode``: "sovfi" (full), "static" (β_res = 0) or "none". Returns min over time of d̃ = ||p − p_s||² − r².
    """
    N = p0.shape[0]
    p, v = p0.copy(), np.zeros_like(p0)
    J_t = np.zeros((N, 4, 3))
    J_t[:, 1:, :] = np.eye(3)
    min_dt = np.full(N, np.inf)
    for i in range(steps):
        t = i * dt
        s = obs.state(t)
        u = 25.0 * (goal - p) - 10.0 * v
        if mode != "none":
            T = point_to_point_squared_distance_terms(np.concatenate([np.zeros((N, 1)), p], 1), J_t, s.value, s.dot,
                                                      s.ddot, q_dot=v)
            A, b = second_order_constraint(T.d, T.J, T.zeta, T.Jdot_qdot, T.zeta_dot, v, eta_d=eta_d, eta_p=eta_p,
                                           d_safe=r * r, use_residual=mode == "sovfi")
            viol = np.maximum(np.sum(A * u, -1) - b, 0.0)
            u = u - (viol / np.sum(A * A, -1))[:, None] * A
        p, v = p + v * dt + 0.5 * u * dt * dt, v + u * dt
        min_dt = np.minimum(min_dt, np.sum((p - obs.position(t + dt)[0]) ** 2, -1) - r * r)
    return min_dt


def test_randomized_moving_obstacles_500_scenes() -> None:
    rng = np.random.default_rng(2024)
    N, dt, steps = 500, 2e-3, 1500
    axis = rng.normal(size=(N, 3))
    obs = SinusoidalLinearObstacle(rng.normal(0, 0.3, (N, 3)), a=rng.uniform(0.05, 0.3, N), b=rng.uniform(0.1, 0.4, N),
                                   omega=rng.uniform(0.3, 2.0, N), axis=axis)
    r = rng.uniform(0.1, 0.3, N)
    goal = obs.position(rng.uniform(0.5, 2.5, (N, 1)))[0]  # where the obstacle will pass: collisions without VFI
    ps0, vs0, _ = obs.position(0.0)
    p0 = goal.copy()
    bad = np.ones(N, bool)
    while bad.any():  # start 0.6-1.2 m from the goal and at least 0.1 m outside the safe sphere
        dirs = rng.normal(size=(N, 3))
        cand = goal + dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * rng.uniform(0.6, 1.2, (N, 1))
        p0[bad] = cand[bad]
        bad = np.linalg.norm(p0 - ps0, axis=1) < r + 0.1
    d0 = np.sum((p0 - ps0) ** 2, 1) - r * r
    dd0 = -2 * np.sum((p0 - ps0) * vs0, 1)  # robot at rest: d̃̇(0) = ζ
    eta_d = np.maximum(rng.uniform(3, 10, N), 1.05 * 2 * np.abs(dd0) / d0)  # Lemma 4.1 with 5 % margin
    eta_p = rng.uniform(0.15, 0.245, N) * eta_d**2  # η_d² − 4η_p > 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", LemmaWarning)
        assert check_lemma_4_1(d0, dd0, eta_d=eta_d, eta_p=eta_p)
    worst = {}
    for mode in ("sovfi", "static", "none"):
        worst[mode] = _simulate(obs, p0, goal, r, eta_d, eta_p, mode=mode, dt=dt, steps=steps)
    m = worst["sovfi"]
    i = int(np.argmin(m / r**2))
    msg = (f"SOVFI worst scene {i}: min d̃ = {m[i]:.3e} m² (min d̃/r² = {m[i] / r[i] ** 2:.3e}, r = {r[i]:.3f} m); "
           f"collisions: none {np.sum(worst['none'] < 0)}/{N}, static {np.sum(worst['static'] < 0)}/{N}, "
           f"SOVFI {np.sum(m < 0)}/{N}")
    print(msg)
    tol = 1e-6  # discretization tolerance [m²] for dt = 2 ms (zero-order-hold command between samples)
    assert m.min() >= -tol, msg
    assert np.mean(m < 0.05 * r**2) > 0.1, msg  # the bound is approached closely in many scenes
    assert np.sum(worst["none"] < 0) > N // 4, msg  # the scenes are hard: without VFI many collide


# ------------------------------------------------------------------------------------------- lemma
def test_lemma_warns_on_bad_gains_and_states_only() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = check_lemma_4_1([0.5, 1.0], [-0.4, 0.3], eta_d=[2.0, 3.0], eta_p=[0.5, 1.0], names=["a", "b"])
    assert bool(res) and res.ok.all() and res.exact_ok.all()
    with pytest.warns(LemmaWarning, match=r"'osc'.*eta_d\^2 - 4 eta_p"):
        res = check_lemma_4_1(0.5, 0.0, eta_d=1.0, eta_p=1.0, names=["osc"])
    assert not res.gains_ok[0]
    with pytest.warns(LemmaWarning, match=r"'fast'.*2\|d_tilde_dot\(0\)\|/d_tilde\(0\) = 4"):
        res = check_lemma_4_1(0.5, -1.0, eta_d=3.0, eta_p=1.0, names=["fast"])
    assert res.gains_ok[0] and not res.initial_ok[0]
    with pytest.warns(LemmaWarning, match="already at or past"):
        check_lemma_4_1(0.0, 0.0, eta_d=3.0, eta_p=1.0)
    with pytest.warns(LemmaWarning, match="positive"):
        check_lemma_4_1(1.0, 0.0, eta_d=-3.0, eta_p=1.0)


def test_lemma_exact_condition_is_tight() -> None:
    """c1 ≥ 0 ⇔ the comparison solution stays ≥ 0 (checked by integrating z̈ = −η_d ż − η_p z)."""
    eta_d, eta_p, d0 = 3.0, 2.0, 1.0  # r1 = −1, r2 = −2: exact bound d̃̇0 ≥ −2 d̃0, thesis bound |d̃̇0| < 1.5 d̃0
    for dd0, expect in ((-1.9, True), (-2.1, False)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", LemmaWarning)
            res = check_lemma_4_1(d0, dd0, eta_d=eta_d, eta_p=eta_p)
        sol = solve_ivp(lambda t, y: [y[1], -eta_d * y[1] - eta_p * y[0]], (0, 30), [d0, dd0], rtol=1e-10, atol=1e-13,
                        dense_output=True)
        zmin = sol.sol(np.linspace(0, 30, 30001))[0].min()
        assert bool(res.exact_ok[0]) == expect == (zmin >= 0), (dd0, zmin)
        assert not res.ok[0]  # both break the (sufficient) thesis condition η_d > 2|d̃̇0|/d̃0


def test_check_terms_inside_rows() -> None:
    T = DistanceTerms([0.05, 0.5], [[1.0], [1.0]], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], ["in", "out"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = check_terms(T, [0.01], eta_d=3.0, eta_p=1.0, d_safe=[0.1, 0.1], side=["inside", "outside"])
    assert np.allclose(res.d0, [0.05, 0.4]) and np.allclose(res.d0_dot, [-0.01, 0.01])


# ------------------------------------------------------------------------------------- bad inputs
def test_bad_inputs_rows() -> None:
    rng = np.random.default_rng(3)
    T = _random_terms(rng)
    with pytest.raises(ShapeError):
        first_order_rows(T, eta=np.ones(3))
    with pytest.raises(ShapeError):
        first_order_rows(T, eta=1.0, side="sideways")
    with pytest.raises(ShapeError):
        first_order_rows(T, eta=1.0, d_safe=np.zeros(2))
    with pytest.raises(ShapeError, match="q_dot"):
        second_order_rows(T, np.zeros(3), eta_d=2.0, eta_p=1.0)
    with pytest.raises(ShapeError, match="second_order=True"):
        second_order_rows(DistanceTerms(T.d, T.J, T.zeta, names=T.names), np.zeros(T.n), eta_d=2.0, eta_p=1.0)
    with pytest.raises(NonFiniteError, match="eta"):
        first_order_rows(T, eta=np.array([1, 1, np.nan, 1, 1, 1.0]))
    bad = DistanceTerms(T.d.copy(), T.J.copy(), T.zeta, T.Jdot_qdot, T.zeta_dot, T.names)
    bad.d[2], bad.J[4, 1] = np.nan, np.inf
    with pytest.raises(NonFiniteError, match=r"\['r2'\].*d"):
        first_order_rows(bad, eta=1.0)
    bad.d[2] = 0.3
    with pytest.raises(NonFiniteError, match=r"\['r4'\].*J"):
        second_order_rows(bad, np.zeros(T.n), eta_d=2.0, eta_p=1.0)
    T2 = DistanceTerms(T.d, T.J, T.zeta, np.array([0, 0, 0, np.nan, 0, 0]), T.zeta_dot, T.names)
    with pytest.raises(NonFiniteError, match=r"\['r3'\].*Jdot_qdot"):
        second_order_rows(T2, np.zeros(T.n), eta_d=2.0, eta_p=1.0)
    with pytest.raises(NonFiniteError, match="r0"):  # finite inputs whose product overflows
        first_order_rows(DistanceTerms(np.full(6, 1e308), T.J, T.zeta, names=T.names), eta=1e10)
    with pytest.raises(ShapeError):
        DistanceTerms(np.zeros(3), np.zeros((2, 4)))
    with pytest.raises(ShapeError):
        DistanceTerms(np.zeros(2), np.zeros((2, 4)), names=["only one"])
    with pytest.raises(ShapeError, match="second-order"):
        concatenate([T, DistanceTerms(T.d, T.J, T.zeta)])
    with pytest.raises(ShapeError):
        VFIRows(np.zeros((2, 3)), np.zeros(3))


def test_rows_never_dropped_and_stacking() -> None:
    rng = np.random.default_rng(4)
    T = _random_terms(rng)
    T.J[1] = 0.0  # a row no joint can influence stays (b may be negative: the QP decides)
    r1 = first_order_rows(T, eta=1.0, safety=[True, False, True, True, False, True])
    r2 = first_order_rows(T.select([0, 1]), eta=2.0, side="inside")
    s = stack_vfi_rows([r1, r2])
    assert s.A.shape == (8, T.n) and len(s.names) == 8 and s.side[-1] == "inside"
    assert s.safety.tolist() == [True, False, True, True, False, True, True, True]
    assert np.all(s.A[1] == 0) and s.k == 8

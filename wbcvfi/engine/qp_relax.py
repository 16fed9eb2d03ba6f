"""The infeasible steps of :class:`~wbcvfi.engine.qp.JetQP`: slack relaxation of the relaxable rows, then safety
braking, each slack QP solved by the compiled active set with its KKT check; the relaxed rows are named.

When the rows of a step cannot all hold (the active set reports the QP infeasible), the non-safety rows get slacks
s ≥ 0 with the exact L1 penalty of ``relax`` (the task kept); if that is still infeasible, or without ``relax``,
the task is given up: the command minimises ||u − u_brake||² plus the weighted violations of the VFI rows (safety
rows weigh 1e4, the others 1e2) within the box, the general rows and the equalities. Every relaxed row is reported
in ``last_relaxed`` (never a silent drop); with no QP answer at all the braking command is returned, projected on
the equalities and clipped to the box, with every VFI row reported relaxed and every general row (e.g. the effort
rows) it breaks, by how much.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wbcvfi.control.active_set import MAX_ITER, SOLVED, QPWorkspace
from wbcvfi.control.null_space import equality_null_space, solve_qp

__all__ = ["InfeasibleSteps"]


class InfeasibleSteps:
    """The slack and braking paths of :class:`~wbcvfi.engine.qp.JetQP` (a mixin: it reads the QP's n, H, g,
    ``relax``, ``brake``, ``max_iter``, ``kkt_tol``, ``warm_start``, the last step ``_last`` and its slack
    workspaces ``_ws``)."""

    n: int
    H: np.ndarray
    g: np.ndarray
    relax: Any
    brake: np.ndarray | None
    max_iter: int
    kkt_tol: float
    warm_start: bool
    _last: tuple | None
    _ws: dict[tuple[int, int], QPWorkspace]

    def _dense(self, H: np.ndarray, g: np.ndarray, CqA: np.ndarray, bqA: np.ndarray, E: np.ndarray | None,
               f: np.ndarray | None) -> tuple[int, np.ndarray, Any]:
        """min ½uᵀHu + gᵀu s.t. CqAᵀu ≥ bqA, E u = f (null-space elimination) by the compiled active set, every
        answer KKT-checked: (status, u, workspace); a failed check is reported as MAX_ITER."""
        n, kk = H.shape[0], CqA.shape[1]
        ws = self._ws.get((n, kk))
        if ws is None:
            ws = self._ws[(n, kk)] = QPWorkspace(n, kk)
        if not self.warm_start:  # (else the active set tries the last slack QP's active rows first)
            ws.forget()
        # one compiled call: the equalities eliminated (u = u_p + Z w), the reduced QP solved, its KKT checked
        status, self.last_iterations, kkt = solve_qp(np.ascontiguousarray(H), np.ascontiguousarray(g),
                                                     np.ascontiguousarray(CqA), bqA, E, f, ws, self.max_iter)
        if status != SOLVED:
            return status, np.zeros(n), ws
        self.last_kkt = kkt
        if not self.last_kkt <= self.kkt_tol:
            return MAX_ITER, np.zeros(n), ws
        return SOLVED, ws.x.copy(), ws

    def _relaxed(self, CqA: np.ndarray, bqA: np.ndarray, E: np.ndarray | None, f: np.ndarray | None,
                 rows: RowParameters) -> np.ndarray:
        """Infeasible rows, in compiled code: first the relaxable (non-safety) rows get slacks s ≥ 0 with the
        exact L1 penalty ``relax.weight`` Σ s (+ ½ Σ s²), the task kept (only if ``relax`` is configured);
        if that is still infeasible, safety first: the task is given up (cost ||u − u_brake||²) and every VFI
        row is relaxed (safety rows weigh 1e4, the others 1e2) — the command minimises their violations within the box,
        the general rows and the equalities. The relaxed rows are named in :attr:`last_relaxed`."""
        if self.relax is not None:
            k, safety = rows.k, np.asarray(rows.safety, bool)
            idx = np.flatnonzero(~safety) if not self.relax.relax_safety else np.arange(k)
            if idx.size:
                w = np.full(idx.size, float(self.relax.weight))
                out = self._slack_solve(self.H, self.g, CqA, bqA, idx, w, E, f, rows)
                if out is not None:
                    return out
        return self._brake(CqA, bqA, E, f, rows)

    def _brake(self, CqA: np.ndarray, bqA: np.ndarray, E: np.ndarray | None, f: np.ndarray | None,
               rows: RowParameters) -> np.ndarray:
        """Safety first: the task given up, the VFI rows relaxed (see :meth:`_relaxed`).

        First only the rows that need a slack near the braking command u_b (:meth:`_braking_rows`) get one, the
        others stay hard: a slack QP of n + (a few) variables instead of n + k (with k ~ 80 rows on the humanoid,
        ~20 ms per solve). If that QP is infeasible (a hard row binds), every row gets a slack, as before."""
        n, k = self.n, rows.k
        safety = np.asarray(rows.safety, bool)
        target = np.zeros(n) if self.brake is None else np.asarray(self.brake, float)
        self.last_braking = True
        self.braking_count += 1
        every = np.arange(k)
        near = self._braking_rows(CqA, bqA, k, target, E, f)
        for idx in ([near] if near.size < k else []) + [every]:
            for scale in (1.0, 1e-2):  # a degenerate slack QP can fail the KKT check: once more, better scaled
                w = np.where(safety[idx], 1e4, 1e2) * scale
                out = self._slack_solve(2.0 * np.eye(n), -2.0 * target, CqA, bqA, idx, w, E, f, rows)
                if out is not None:
                    self.last_backend = "active_set (safety braking)"
                    return out
        return self._last_resort(target, rows, E, f)

    def _braking_rows(self, CqA: np.ndarray, bqA: np.ndarray, k: int, target: np.ndarray, E: np.ndarray | None,
                      f: np.ndarray | None) -> np.ndarray:
        """The VFI rows (of the first k columns of CqA) that are violated, or within 1 % of their bound's scale,
        at the braking command projected on the equalities and clipped to the box: those get slacks first."""
        u0 = target
        if E is not None and E.shape[0]:
            up, Z = _null_space(E, f)
            u0 = up + Z @ (Z.T @ (u0 - up))
        lower, upper = self._last[5], self._last[6]
        if lower is not None:
            u0 = np.maximum(u0, lower)
        if upper is not None:
            u0 = np.minimum(u0, upper)
        b = bqA[:k]
        gap = b - CqA[:, :k].T @ u0  # > 0: row violated at u0
        return np.flatnonzero(~(gap < -0.01 * (1.0 + np.abs(b))))

    def _last_resort(self, target: np.ndarray, rows: RowParameters, E: np.ndarray | None,
                     f: np.ndarray | None) -> np.ndarray:
        """No QP answer at all (solver failures on a degenerate problem): the braking command, projected on
        the equalities and clipped to the box, with every VFI row reported relaxed (never a silent drop) and every
        general row it breaks (``c_names``: by how much, C u − c)."""
        lower, upper = self._last[5], self._last[6]
        u = target.copy()
        if E is not None and E.shape[0]:
            up, Z = _null_space(E, f)
            u = up + Z @ (Z.T @ (u - up))
        if lower is not None:
            u = np.maximum(u, np.where(np.isfinite(lower), lower, -np.inf))
        if upper is not None:
            u = np.minimum(u, np.where(np.isfinite(upper), upper, np.inf))
        self.last_relaxed = {nm: float("nan") for nm in rows.names}
        C, c, c_names = self._last[7], self._last[8], self._last[9]
        if C is not None and C.shape[0]:  # the general rows (e.g. the effort rows) this command breaks: named too
            gap = C @ u - c  # > 0: by how much the row is broken
            for i in np.flatnonzero(~(gap <= 1e-9 * (1.0 + np.abs(c)))):
                self.last_relaxed[c_names[i] if i < len(c_names) else f"general_row:{i}"] = float(gap[i])
        self.last_backend = "braking command (no QP answer)"
        return u

    def _slack_solve(self, H: np.ndarray, g: np.ndarray, CqA: np.ndarray, bqA: np.ndarray, idx: np.ndarray,
                     w: np.ndarray, E: np.ndarray | None, f: np.ndarray | None, rows: RowParameters) -> np.ndarray | None:
        """The L1-penalty slack QP in [u; s] (slacks on the columns ``idx`` of CqA); None if still infeasible."""
        n, r = self.n, idx.size
        Hs = np.zeros((n + r, n + r))
        Hs[:n, :n], Hs[n:, n:] = H, np.eye(r)
        gs = np.concatenate([g, w])
        Cs = np.zeros((n + r, CqA.shape[1] + r))
        Cs[:n, : CqA.shape[1]] = CqA
        Cs[n + np.arange(r), idx] = 1.0  # relaxed row i: Cq_iᵀu + s_i ≥ bq_i
        Cs[n + np.arange(r), CqA.shape[1] + np.arange(r)] = 1.0  # s ≥ 0
        bs = np.concatenate([bqA, np.zeros(r)])
        Es = None if E is None else np.hstack([E, np.zeros((E.shape[0], r))])
        status, x, _ = self._dense(Hs, gs, Cs, bs, Es, f)
        if status != SOLVED:
            return None
        slack = x[n:]
        names = rows.names
        self.last_relaxed = {names[i]: float(slack[j]) for j, i in enumerate(idx)
                             if slack[j] > 1e-7 * (1.0 + abs(bqA[i]))}
        return x[:n].copy()


def _null_space(E: np.ndarray, f: np.ndarray, tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """u_p (least-squares solution of E u = f) and an orthonormal basis Z (n, n − rank) of ker E (one compiled
    pivoted Householder QR, :func:`~wbcvfi.control.null_space.equality_null_space`; a full SVD cost 50–100 µs)."""
    return equality_null_space(E, f, tol)

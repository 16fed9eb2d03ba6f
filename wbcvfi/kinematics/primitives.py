"""World primitives of sites (points, Plücker lines, directions) and their Jacobians straight from the world
motion axes, batched over sites and over the queries of a control step: the mixin behind
:meth:`Kinematics.primitive_rows <wbcvfi.kinematics.model.Kinematics.primitive_rows>`.

For the world axis xi_j = omega_j + eps v_j of DOF j (A.11), the row of DOF j is xi_j x L (DQ cross product)
for a line L = x k x* (Plücker, (2.29)), omega_j x l for a direction l and omega_j x p + v_j for a point p
(from x_dot = 1/2 xi x, A.19); the derivative rows use xi_j_dot = T_joint(j) x xi_j. A primitive's value is a
quadratic form of the site's joint pose x_j (Q(x) = vec(x x^T) @ tensor, the polarised form of the map
y -> primitive of y P_s), so a batch of k sites is one product with a (32, 9) tensor per site; the rows are one
product with the cross-product table of the axes (:meth:`_cross_table`).

The mixin reads the host's ``model``, ``nv``, ``_mask``, ``site``, ``_tables``, ``_used``, ``_expected``,
``_fused``, ``_batches``, ``_cross``, ``_cross_idx``, ``_X_any``, ``_Xi``, ``_XiS``, ``_Xi_dot``, ``v`` and
``_need_v`` (all set by :class:`~wbcvfi.kinematics.model.Kinematics`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from wbcvfi.dq import algebra as dqa
from wbcvfi.errors import UnknownNameError
from wbcvfi.kinematics._tables import (
    _Batch,
    _C8_IDX,
    _C8_SGN,
    _FUSE_MAX_SITES,
    _PrimTable,
    _TABLE_CACHE,
    _concat_batches,
    _first_rows,
    _polarised,
    _primary_outer,
)

if TYPE_CHECKING:
    from wbcvfi.kinematics.model import SiteSpec

__all__ = ["PrimitiveRows"]


class PrimitiveRows:
    """Batched primitive queries of :class:`~wbcvfi.kinematics.model.Kinematics` (a mixin; see the module)."""

    def _prim_table(self, sites: Sequence[SiteSpec], kind: str, axis: str) -> _PrimTable:
        items = tuple(sites)
        key = (kind, axis) + tuple(map(id, items))
        tab = self._tables.get(key)  # type: ignore[assignment]
        if tab is None:
            from wbcvfi.dq.primitives import AXES

            if kind not in ("point", "line", "direction"):
                raise UnknownNameError("primitive kind", kind, ("point", "line", "direction"))
            if kind != "point" and axis not in AXES:
                raise UnknownNameError("axis", axis, ("x", "y", "z"))
            ss = [self.site(x) for x in items]
            joints = np.array([x.joint for x in ss], dtype=np.intp)
            kdq = dqa.dq(AXES.get(axis, AXES["z"]), np.zeros(4))
            forms = []
            for x in ss:
                Hm = dqa.haminus8(x.placement)  # x_j P_s = H-8(P_s) x_j

                def Q(y: np.ndarray, Hm: np.ndarray = Hm) -> np.ndarray:
                    xs = (Hm @ y[..., None])[..., 0]
                    out = np.zeros(xs.shape[:-1] + (9,))  # component 8: the constant of a point (set later)
                    if kind == "point":
                        out[..., :4] = dqa.translation(xs)
                    else:
                        L = dqa.mul(dqa.mul(xs, kdq), dqa.conj(xs))
                        out[..., : 8 if kind == "line" else 4] = L[..., : 8 if kind == "line" else 4]
                    return out

                forms.append(_primary_outer(_polarised(Q, 8)))
            tensor = np.ascontiguousarray(np.stack(forms)) if forms else np.zeros((0, 32, 9))
            # masks broadcast to all 8 components (in-place products on slab views are much faster so)
            mask = np.ascontiguousarray(np.broadcast_to(self._mask[joints][:, :, None], (len(ss), self.nv, 8)))
            point = np.ones(len(ss)) if kind == "point" else None
            batch = _Batch(joints, tensor, mask, np.concatenate([mask, mask], axis=1), point, {key: (0, len(ss), 8 if kind == "line" else 4)})
            tab = _PrimTable(key, items, kind, batch)
            if len(self._tables) >= _TABLE_CACHE:
                self._tables.clear()
            self._tables[key] = tab  # type: ignore[assignment]
        return tab

    def _cross_table(self) -> np.ndarray:
        """C (9, r*8) over the rows xi_k of [Xi; Xi_dot] (r = 2n; r = n without v): (h @ C[:8])[(k, a)] =
        (xi_k x h)_a, and row 8 holds [v_k, 0] (the term of a point, whose value carries a 1 there). One
        gather from the axes, once per update, on first use."""
        C = self._cross.get(9)
        if C is None:
            so = self._Xi_dot is not None
            rows = self._XiS if so else self._Xi
            idx, sgn = self._cross_index(len(rows))
            C = self._cross[9] = rows.ravel().take(idx) * sgn
        return C

    def _cross_index(self, r: int) -> tuple[np.ndarray, np.ndarray]:
        """Flat gather indices and signs (9, r*8) of :meth:`_cross_table` for r axis rows."""
        tab = self._cross_idx.get(r)
        if tab is None:
            k = np.arange(r)[None, :, None] * 8
            idx = np.zeros((9, r, 8), dtype=np.intp)
            sgn = np.zeros((9, r, 8))
            idx[:8] = k + _C8_IDX[:, None, :]  # C[b, k, a] = S8(xi_k)[a, b] = sign[a, b] xi_k[idx[a, b]]
            sgn[:8] = _C8_SGN[:, None, :]
            idx[8, :, :4] = (k + 4 + np.arange(4)[None, None, :])[0]
            sgn[8, :, :4] = 1.0
            tab = self._cross_idx[r] = (idx.reshape(9, -1), sgn.reshape(9, -1))
        return tab

    def _evaluate_batch(self, b: _Batch, second_order: bool) -> np.ndarray:
        """The batch's primitives as one slab (K, R, 8) in the layout of :class:`~wbcvfi.vfi.types.Jet`:
        rows [value, 0, rows...] (R = 2 + n) or [value, 0, dot, 0, rows..., rows_dot...] (R = 4 + 2n)."""
        n, K = self.nv, len(b.joints)
        Xj = self._X_any.take(b.joints, axis=0)
        val = ((Xj[:, :4, None] * Xj[:, None, :]).reshape(K, 1, 32) @ b.tensor)[:, 0, :]  # (K, 9)
        if b.point is not None:
            val[:, 8] = b.point  # 1 for points: + v_k
        C = self._cross_table()
        j0 = 4 if second_order else 2
        S = np.empty((K, j0 + (2 * n if second_order else n), 8))
        S[:, 0] = val[:, :8]
        S[:, 1] = 0.0
        R = S[:, j0:]
        np.matmul(val, C if second_order else C[:, : n * 8], out=R.reshape(K, -1))
        if not second_order:
            R *= b.mask
            return S
        R *= b.mask2
        J = S[:, 4:4 + n]
        np.matmul(self.v, J, out=S[:, 2])  # dot = J q_dot
        S[:, 3] = 0.0
        Rd = (S[:, 2] @ C[:8, : n * 8]).reshape(K, n, 8)
        Rd *= b.mask
        S[:, 4 + n:] += Rd
        return S

    def _primitive_slab(self, sites: Sequence[SiteSpec], kind: str, axis: str, second_order: bool) -> np.ndarray:
        """The slab (k, R, m) of a primitive query (a view of the step's batch when it is one): see
        :meth:`primitive_rows` and :class:`~wbcvfi.vfi.types.Jet`. Do not modify it."""
        if second_order:
            self._need_v()
        tab = self._prim_table(sites, kind, axis)
        key = tab.key
        prev = self._used.get(key)
        self._used[key] = (tab, second_order or (prev is not None and prev[1]))
        a, b, m = tab.batch.index[key]
        if b == 0:
            return np.zeros((0, (4 + 2 * self.nv) if second_order else (2 + self.nv), m))
        fused = self._fused
        if fused is None:  # first query after the update: evaluate the queries of the last step together
            fused = self._fused = self._fuse() if key in self._expected else False
        if fused and key in fused[0].index and (fused[1] or not second_order):
            a, b, _ = fused[0].index[key]
            S = fused[2]
            if fused[1] and not second_order:  # first-order rows of a second-order slab
                S = S[:, _first_rows(self.nv)]
        else:
            S = self._evaluate_batch(tab.batch, second_order)
        return S[a:b, :, :m]

    def primitive_rows(
        self, sites: Sequence[SiteSpec], kind: str = "point", axis: str = "z", *, second_order: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
        """World primitives of the sites and their Jacobians in the row layout, straight from the world axes.

        ``kind``: "point" (the site origin p, pure quaternion (k, 4)), "line" (the Plücker line
        L = x k x* = l + eps p x l along ``axis``, (k, 8)) or "direction" (its direction l = r k r*, (k, 4)).
        Returns ``(value (k, m), rows (k, n, m), dot (k, m), rows_dot (k, n, m))`` with
        ``rows[s, j] = d value_s / d q_j`` (the transpose of the DQ Robotics layout, the layout of
        :class:`~wbcvfi.vfi.types.Jet`), ``dot`` = J q_dot and ``rows_dot`` the total time derivative of
        ``rows`` (second order only, else None). Row j is xi_j x L (DQ cross product) for a line,
        omega_j x l for a direction and omega_j x p + v_j for a point, xi_j = omega_j + eps v_j the world
        axis of DOF j (zero for DOFs that do not move the site); the derivative uses
        xi_j_dot = T_joint(j) x xi_j. Equal, up to rounding, to ``translation_jacobian`` /
        ``line_jacobian`` (and their derivatives) of :meth:`pose_jacobians`.

        Batching across calls: the queries made after one :meth:`update` are remembered, and at the next
        update the first of them evaluates all of them in one batch; the others are then slices of it. The
        returned arrays may be views of that batch: do not modify them in place.
        """
        n = self.nv
        S = self._primitive_slab(sites, kind, axis, second_order)
        if not second_order:
            return S[:, 0], S[:, 2:2 + n], None, None
        return S[:, 0], S[:, 4:4 + n], S[:, 2], S[:, 4 + n:]

    def _fuse(self) -> Any:
        """Evaluate every query of the last step in one batch: (batch, second order, results), or False."""
        exp = self._expected
        if len(exp) < 2:
            return False
        keys = tuple(exp)
        batch = self._batches.get(keys)
        if batch is None:
            tabs = [t for t, _ in exp.values()]
            if sum(len(t.batch.joints) for t in tabs) > _FUSE_MAX_SITES:
                return False
            batch = _concat_batches(tabs)
            if len(self._batches) >= 16:
                self._batches.clear()
            self._batches[keys] = batch
        so = self.v is not None and any(s for _, s in exp.values())
        return batch, so, self._evaluate_batch(batch, so)

"""DQ kinematics of a Pinocchio model: poses and pose Jacobians of any frame, in DQ algebra.

Pinocchio supplies the model (joint placements, joint types, inertias) and, for the readers of
:attr:`Kinematics.data`, one forward pass of joint placements per :meth:`Kinematics.update`, run when ``data``
is first read after the update (``placements_current``: a step whose items read only q and v, e.g. the compiled
coal rows, runs none); every Jacobian and derivative is then computed
in DQ algebra from the joints' world-frame motion axes (no ``pinocchio.getFrameJacobian``):

- each joint DOF k has a constant motion axis xi_k^loc = omega + eps v in its joint frame
  (Pinocchio's motion subspace S, reordered as [omega; v]);
- its world-frame axis is xi_k = Ad(x_joint) xi_k^loc, a pure DQ (A.11);
- a site s (a frame with an optional offset) moved by DOF k has vec8(x_s_dot) = 1/2 H-8(x_s) vec8(xi_k) q_dot_k
  (from x_dot = 1/2 xi x, A.19), so J_x = 1/2 H-8(x_s) [xi_1 ... xi_n] with the columns of the joints
  that do not support s set to zero;
- the axes move with their joint frame, xi_k_dot = T_joint(k) x xi_k (DQ cross product; T is the world
  twist of the joint frame), which gives J_x_dot = 1/2 H-8(x_s_dot) Xi + 1/2 H-8(x_s) Xi_dot.

Everything is batched over sites: one call computes the poses and Jacobians of many frames.

Speed (a control step calls this a few times with ~10-20 sites): when every joint is a 1-DOF revolute or
prismatic joint with a constant axis, the joint poses come from the DQ product of the local factors
x_placement_i exp(q_i xi_i / 2) = c_i A_i + s_i B_i (c, s = cos, sin of q_i/2, or 1, q_i), taken over the
tree by pointer doubling on the Hamilton matrices H+8 (ceil(log2(depth)) batched products); other models
read Pinocchio's joint placements (Shepperd's quaternion). Both give the pose with a non-negative real part.
The world axes xi_k = Ad(x_joint) xi_k^loc are one contraction of the outer product x (x) x with a constant
tensor, and the per-site constants (joint index, H-8 of the site placement, support mask) are cached per
site list, so a query is a handful of batched numpy calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence, Union

import numpy as np
import pinocchio as pin

from wbcvfi.dq import algebra as dqa
from wbcvfi.errors import ShapeError, UnknownNameError, WbcvfiError
from wbcvfi.kinematics.forward import DQJointPoses
from wbcvfi.kinematics._tables import (  # noqa: F401 (tables and helpers of the fast path)
    _Batch,
    _C8_IDX,
    _C8_SGN,
    _FUSE_MAX_SITES,
    _HSP8,
    _IM8,
    _IP8,
    _PrimTable,
    _SM8,
    _SiteTable,
    _TABLE_CACHE,
    _adjoint_tensor,
    _concat_batches,
    _cross6_tensor,
    _first_rows,
    _polarised,
    _primary_outer,
)

__all__ = ["Site", "Kinematics", "SiteSpec"]


@dataclass(frozen=True)
class Site:
    """A frame rigidly attached to a joint: ``placement`` (8,) is its unit DQ pose in the joint frame."""

    name: str
    joint: int
    placement: np.ndarray


SiteSpec = Union[str, int, Site]


class Kinematics:
    """DQ forward kinematics and Jacobians of a ``pinocchio.Model``.

    Call :meth:`update` once per control step with q (and v for the Jacobian derivatives);
    all queries afterwards reuse that single forward pass.
    """

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self._data = model.createData()
        self.nv = model.nv
        nj = model.njoints
        self._dof_joint = np.zeros(model.nv, dtype=int)
        self._xi_local = np.zeros((model.nv, 8))
        self._mask = np.zeros((nj, model.nv))  # mask[i, k] = 1 if DOF k moves joint frame i
        self._local_axes()
        for i in range(1, nj):
            for j in model.supports[i]:
                if j == 0:
                    continue
                jm = model.joints[j]
                self._mask[i, jm.idx_v : jm.idx_v + jm.nv] = 1.0
        self._site_cache: dict[Any, Site] = {}
        self._tables: dict[tuple, _SiteTable] = {}
        self._com_sites: list[Site] | None = None
        self.q: np.ndarray | None = None
        self.placements_current = False  # whether data (oMi) is at q (update() leaves it to the first read of data)
        self.poses_current = False  # whether the DQ poses are those of q (update(..., poses=False) leaves them unset)
        self.v: np.ndarray | None = None
        self._X: np.ndarray | None = dqa.identity((nj,))
        self._X_any = self._X
        self._Xi = np.zeros((model.nv, 8))
        self._XiT = np.zeros((8, model.nv))
        self._XiS = np.zeros((2 * model.nv, 8))  # [Xi; Xi_dot]
        self._XX = self._XiS.T  # [Xi^T | Xi_dot^T]
        self._Xi_dot: np.ndarray | None = None
        self._T: np.ndarray | None = None
        self._cross: dict[int, np.ndarray] = {}  # cross-product tables of the axes, per update, on first use
        self._used: dict[tuple, Any] = {}  # primitive queries since the last update (key -> (table, 2nd order))
        self._expected: dict[tuple, Any] = {}  # those of the step before: evaluated in one batch
        self._fused: Any = None
        self._batches: dict[tuple, _Batch] = {}
        self._cross_idx: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._adj = np.ascontiguousarray(np.stack([_adjoint_tensor(h) for h in self._xi_local])) if model.nv else None
        self._cross_E = _cross6_tensor()
        self._fk = DQJointPoses.build(model, self._xi_local)

    # ------------------------------------------------------------------ setup
    def _local_axes(self) -> None:
        """Motion axes of every DOF in its joint frame, checked constant in q."""
        m, d = self.model, self._data
        qa = pin.randomConfiguration(m, -np.ones(m.nq), np.ones(m.nq)) if m.nq else np.zeros(0)
        pin.forwardKinematics(m, d, qa)
        Sa = [np.array(d.joints[i].S).reshape(6, -1) for i in range(1, m.njoints)]
        qb = pin.randomConfiguration(m, -np.ones(m.nq), np.ones(m.nq)) if m.nq else np.zeros(0)
        pin.forwardKinematics(m, d, qb)
        for i in range(1, m.njoints):
            S = np.array(d.joints[i].S).reshape(6, -1)
            if not np.allclose(S, Sa[i - 1], atol=1e-12):
                raise WbcvfiError(
                    f"joint {m.names[i]!r} ({m.joints[i].shortname()}) has a configuration-dependent motion "
                    "subspace, which the DQ kinematics does not support"
                )
            jm = m.joints[i]
            for c in range(jm.nv):
                k = jm.idx_v + c
                self._dof_joint[k] = i
                self._xi_local[k, 1:4] = S[3:6, c]
                self._xi_local[k, 5:8] = S[0:3, c]

    def site(self, frame: SiteSpec, offset: Any = None) -> Site:
        """Resolve a frame name / id (or a :class:`Site`) with an optional offset into a :class:`Site`.

        ``offset`` is a translation (3,) [m] in the frame, a unit DQ (8,), or a ``pinocchio.SE3``.
        """
        if isinstance(frame, Site) and offset is None:
            return frame
        key = (frame, None if offset is None else np.asarray(getattr(offset, "homogeneous", offset)).tobytes())
        if key in self._site_cache:
            return self._site_cache[key]
        if isinstance(frame, Site):
            base = frame
        else:
            if isinstance(frame, (int, np.integer)):
                if not 0 <= frame < self.model.nframes:
                    raise UnknownNameError("frame id", frame, [str(i) for i in range(self.model.nframes)])
                fid = int(frame)
            else:
                if not isinstance(frame, str) or not self.model.existFrame(frame):
                    raise UnknownNameError("frame", frame, [f.name for f in self.model.frames])
                fid = self.model.getFrameId(frame)
            f = self.model.frames[fid]
            base = Site(f.name, int(f.parentJoint), dqa.from_se3(f.placement))
        placement = base.placement
        name = base.name
        if offset is not None:
            placement = dqa.mul(placement, _offset_dq(offset))
            name = f"{base.name}+offset"
        s = Site(name, base.joint, placement)
        self._site_cache[key] = s
        return s

    def joint_site(self, joint: int, placement: np.ndarray | None = None, name: str = "") -> Site:
        """A site on joint ``joint`` (id) with an optional local placement (unit DQ)."""
        return Site(name or self.model.names[joint], int(joint), dqa.identity() if placement is None else placement)

    # ----------------------------------------------------------------- update
    @property
    def data(self) -> pin.Data:
        """Pinocchio's Data with the joint placements ``oMi`` at the last :meth:`update`'s q: the forward pass
        (``pinocchio.forwardKinematics``) runs here, on the first read after an update (``placements_current``), at a
        copy of that q taken by the update (a caller that changes its q array in place after the update, e.g. a
        simulator integrating in place, does not move the placements)."""
        if not self.placements_current and self.q is not None:
            pin.forwardKinematics(self.model, self._data, self._q_placed)
            self.placements_current = True
        return self._data

    def update(self, q: np.ndarray, v: np.ndarray | None = None, *, poses: bool = True) -> "Kinematics":
        """One forward pass at configuration q (nq,), with joint velocities v (nv,) if derivatives are needed.

        Pinocchio's joint placements (``data.oMi``) follow when :attr:`data` is next read. ``poses=False``: only
        ``q``, ``v`` (what the compiled items read); the DQ poses, axes and twists are left unset
        (``poses_current`` False), so that reading them fails instead of returning those of an older state."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise ShapeError(f"q must have shape ({self.model.nq},), got {q.shape}")
        if not math.isfinite(np.vdot(q, q)) and not np.all(np.isfinite(q)):  # (vdot: one call, no warnings; exact if it overflows)
            raise ShapeError("q contains NaN or inf")
        if not poses:
            if v is not None:
                v = np.asarray(v, dtype=float)
                if v.shape != (self.nv,):
                    raise ShapeError(f"v must have shape ({self.nv},), got {v.shape}")
            return self.set_state(q, v)
        self.q, self.placements_current = q, False  # (data's oMi: computed at q when data is next read)
        self._q_placed = q.copy()
        self.poses_current = True
        if self._fk is not None:
            # the products give x or -x; the sign is fixed (non-negative real part) only where poses are read:
            # the world axes and the primitives are quadratic in x
            X = self._X_any = self._fk(q)
            self._X = None
        else:
            H = np.array([M.homogeneous for M in self.data.oMi])
            X = self._X = self._X_any = dqa.from_matrix(H[:, :3, :3], H[:, :3, 3])
        nv = self.nv
        if nv:
            Xd = X.take(self._dof_joint, axis=0)
            # Ad(x) xi_loc = x xi_loc x*: quadratic in x, one contraction per DOF
            self._Xi = (((Xd[:, :, None] * Xd[:, None, :]).reshape(nv, 1, 64)) @ self._adj)[:, 0, :]
        else:
            self._Xi = np.zeros((0, 8))
        XiS = self._XiS = np.empty((2 * nv, 8))  # [Xi; Xi_dot] (Xi_dot filled with v)
        XiS[:nv] = self._Xi
        self._XX = XiS.T
        self._XiT = self._Xi.T
        self._cross = {}
        self._expected, self._used, self._fused = self._used, {}, None
        if v is not None:
            v = np.asarray(v, dtype=float)
            if v.shape != (self.nv,):
                raise ShapeError(f"v must have shape ({self.nv},), got {v.shape}")
            self.v = v
            T = self._T = self._mask @ (self._Xi * v[:, None])  # world twist of each joint frame
            Td = T.take(self._dof_joint, axis=0)
            self._Xi_dot = ((Td[:, :, None] * self._Xi[:, None, :]).reshape(nv, 64)) @ self._cross_E
            XiS[nv:] = self._Xi_dot
        else:
            self.v = None
            self._T = None
            self._Xi_dot = None
        return self

    def set_state(self, q: np.ndarray, v: np.ndarray | None = None) -> "Kinematics":
        """``update(q, v, poses=False)`` without its checks: q (nq,) and v (nv,) or None, float64 and finite (the
        caller's checked arrays, e.g. the controller's), for items that read only q and v. No pass runs: the DQ
        poses are left unset (``poses_current`` False) and Pinocchio's placements follow when :attr:`data` is read."""
        self.q, self.v = q, v
        self._q_placed = q.copy()  # (the placements' q: a caller may change its array in place before data is read)
        self.placements_current = self.poses_current = False
        self._X = self._X_any = self._Xi = self._XiS = self._XX = self._XiT = None
        self._T = self._Xi_dot = None
        self._cross, self._fused = {}, None
        return self

    def _need_v(self) -> None:
        if self._Xi_dot is None:
            raise WbcvfiError("Jacobian derivatives need joint velocities: call update(q, v)")

    def _sites(self, sites: SiteSpec | Sequence[SiteSpec]) -> tuple[list[Site], bool]:
        if isinstance(sites, (str, int, np.integer, Site)):
            return [self.site(sites)], True
        return [self.site(s) for s in sites], False

    def _table(self, sites: SiteSpec | Sequence[SiteSpec]) -> tuple[_SiteTable, bool]:
        """Cached constants of a site list (keyed by the ids of its entries, which the table keeps alive)."""
        single = isinstance(sites, (str, int, np.integer, Site))
        items = (sites,) if single else tuple(sites)
        key = tuple(map(id, items))
        tab = self._tables.get(key)
        if tab is None:
            ss = [self.site(s) for s in items]
            joints = np.array([s.joint for s in ss], dtype=np.intp)
            right = dqa.haminus8(np.stack([s.placement for s in ss])) if ss else np.zeros((0, 8, 8))
            tab = _SiteTable(items, ss, joints, np.ascontiguousarray(right), 0.5 * self._mask[joints][:, None, :])
            if len(self._tables) >= _TABLE_CACHE:
                self._tables.clear()
            self._tables[key] = tab
        return tab, single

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

    def _poses(self) -> np.ndarray:
        """Joint poses with a non-negative real part (as quat_from_matrix gives them), made on first use."""
        X = self._X
        if X is None:
            Xa = self._X_any
            X = self._X = Xa * np.copysign(1.0, Xa[:, :1])
        return X

    def _site_poses(self, tab: _SiteTable) -> np.ndarray:
        return (tab.right @ self._poses().take(tab.joints, axis=0)[:, :, None])[:, :, 0]

    # ------------------------------------------------------------------ poses
    def poses(self, sites: SiteSpec | Sequence[SiteSpec]) -> np.ndarray:
        """Unit DQ poses (k, 8) of the sites (or (8,) for a single site)."""
        tab, single = self._table(sites)
        x = self._site_poses(tab)
        return x[0] if single else x

    def joint_poses(self) -> np.ndarray:
        """World poses (njoints, 8) of all joint frames at the last update (index 0: the world)."""
        return self._poses().copy()

    def motion_axes(self) -> np.ndarray:
        """World-frame motion axes xi_k (nv, 8) of all DOFs (pure DQs, [omega; v at the origin])."""
        return self._Xi.copy()

    def pose_jacobians(self, sites: SiteSpec | Sequence[SiteSpec]) -> tuple[np.ndarray, np.ndarray]:
        """Poses x (k, 8) and pose Jacobians J_x (k, 8, nv): vec8(x_dot) = J_x v."""
        tab, single = self._table(sites)
        x = self._site_poses(tab)
        J = ((x[:, _IM8] * _SM8) @ self._XiT) * tab.hmask
        return (x[0], J[0]) if single else (x, J)

    def pose_jacobian_derivatives(
        self, sites: SiteSpec | Sequence[SiteSpec]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x (k, 8), J_x (k, 8, nv), x_dot (k, 8) and J_x_dot (k, 8, nv) at the last update(q, v)."""
        self._need_v()
        tab, single = self._table(sites)
        x = self._site_poses(tab)
        x_dot = ((self._T[tab.joints][:, _IP8] * _HSP8) @ x[:, :, None])[:, :, 0]  # 1/2 T x
        nv = self.nv
        R = (x[:, _IM8] * _SM8) @ self._XX  # H-8(x) [Xi | Xi_dot]
        J = R[:, :, :nv] * tab.hmask
        J_dot = ((x_dot[:, _IM8] * _SM8) @ self._XiT + R[:, :, nv:]) * tab.hmask
        if single:
            return x[0], J[0], x_dot[0], J_dot[0]
        return x, J, x_dot, J_dot

    def site_twists(self, sites: SiteSpec | Sequence[SiteSpec]) -> np.ndarray:
        """World-frame twists (k, 8) of the sites' joint frames (xi = omega + eps (p_dot + p x omega))."""
        self._need_v()
        tab, single = self._table(sites)
        T = self._T[tab.joints]
        return T[0] if single else T

    # --------------------------------------------------------- centre of mass
    def body_com_sites(self) -> list[Site]:
        """One site per body at its centre of mass (axes parallel to the joint frame)."""
        if self._com_sites is None:
            out = []
            for i in range(1, self.model.njoints):
                lever = np.asarray(self.model.inertias[i].lever)
                out.append(Site(f"com:{self.model.names[i]}", i, dqa.from_translation(lever)))
            self._com_sites = out
        return list(self._com_sites)  # the same Site objects each time (their site table is cached)

    def com(self) -> np.ndarray:
        """Centre of mass of the whole model (3,) [m] at the last update."""
        ss = self.body_com_sites()
        m = np.array([self.model.inertias[s.joint].mass for s in ss])
        p = dqa.translation(self.poses(ss))[:, 1:]
        return m @ p / m.sum()

    def com_jacobian(self) -> tuple[np.ndarray, np.ndarray]:
        """CoM position (3,) [m] and its Jacobian (3, nv): p_com_dot = J_com v."""
        from wbcvfi.kinematics.jacobians import translation_jacobian

        ss = self.body_com_sites()
        m = np.array([self.model.inertias[s.joint].mass for s in ss])
        x, J = self.pose_jacobians(ss)
        Jt = translation_jacobian(x, J)[:, 1:, :]
        p = dqa.translation(x)[:, 1:]
        return m @ p / m.sum(), np.tensordot(m, Jt, axes=1) / m.sum()

    def com_jacobian_derivative(self) -> np.ndarray:
        """Time derivative of the CoM Jacobian (3, nv) at the last update(q, v)."""
        from wbcvfi.kinematics.jacobians import translation_jacobian_derivative

        ss = self.body_com_sites()
        m = np.array([self.model.inertias[s.joint].mass for s in ss])
        x, J, xd, Jd = self.pose_jacobian_derivatives(ss)
        return np.tensordot(m, translation_jacobian_derivative(x, J, xd, Jd)[:, 1:, :], axes=1) / m.sum()


def _offset_dq(offset: Any) -> np.ndarray:
    if hasattr(offset, "rotation") and hasattr(offset, "translation"):
        return dqa.from_se3(offset)
    o = np.asarray(offset, dtype=float)
    if o.shape == (3,):
        return dqa.from_translation(o)
    if o.shape == (8,):
        return dqa.check_unit(o, "offset")
    raise ShapeError(f"offset must be a translation (3,), a unit DQ (8,) or a pinocchio.SE3; got shape {o.shape}")

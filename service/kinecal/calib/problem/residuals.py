"""Fast evaluation of the parametrised chain: predictions, the identification Jacobian, and a
whole swarm at once.

The chain (see :mod:`kinecal.calib.problem.error_model`) is ``P_0(x) J_1(q_1) P_1(x) ... J_n(q_n)
P_n(x) p(x)`` with every slot ``P_i`` a product of blocks (constants, DH rows, ``exp6`` twists).

Swarm evaluation (S particles, m poses, k markers): all DH rows of all particles are built at
once in closed form, all ``exp6`` twists in one batched exponential, and the marker points are
propagated from the tool to the measurement frame as homogeneous points in an (S, m·k, 4) array:
per slot one batched 4×4 product, per revolute joint one complex product of (x + iy) with the
precomputed ``exp(i q)`` (prismatic: a shift along z). The only Python loops run over the n + 1
slots.

Jacobian (one x, m poses): every parameter is a twist ξ = (v, ω) in the entry frame of its slot
(unit twists of the DH row factors, pinocchio's right Jacobian ``Jexp6(δ)`` for twists, moved to
the slot entry frame by the adjoint of the partial slot product; DH rows that open their slot
need no adjoint). With the slot entry frames ``A_i`` of every pose (one forward pass), the world
twist is ``(v_w, ω_w) = Ad(A_i) ξ`` and the point velocity in the measurement frame is
``v_w + ω_w × p``; marker offsets contribute ``R_tool``.

6-DoF markers (``chain.oriented``) add, per pose, the three axes of their frame as directions
(homogeneous w = 0) propagated with the points: rotated by every slot and joint, never shifted.
An axis ``d`` moves by ``ω_w × d``; the marker's own rotation vector r contributes
``ω_w = R_tool · J_l(r)`` (left Jacobian of SO(3)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from .chain import Chain, exp6_batch
from .compiled_chain import CompiledChain, compile_chain, cross3, dh_rows, dh_single

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
_EYE4 = np.eye(4)
_EYE4.flags.writeable = False


# --------------------------------------------------------------------------- evaluator
@dataclass(frozen=True, eq=False)
class ChainEvaluator:
    """The chain bound to m joint configurations (cos/sin of q and joint motions precomputed).

    Attributes:
        chain: the parametrised chain. n_parameters: P.
        q: (m, n) joint values, rad / m.
    """

    chain: Chain
    n_parameters: int
    q: Array
    _c: CompiledChain
    _qk: Array  # (n, m·k)
    _ek: NDArray[np.complex128]  # (n, m·k) exp(i q) repeated per marker
    _emq: NDArray[np.complex128]  # (n, m, 1) exp(-i q)
    _col_slot: IntArray  # (C,) slot of each geometric Jacobian column
    _col_param: IntArray  # (C,) parameter index of each column
    _col_pos: IntArray  # (C,) position of the column within its slot
    _cmax: int  # most columns in one slot
    _st_blk: IntArray  # (C1,) DH block of each slot-opening column
    _st_par: IntArray  # (C1,) its (θ, d, a, α, β) position
    _dynamic: tuple[tuple[int, int, tuple[int, ...]], ...]  # other parametrised blocks
    _want: dict[tuple[int, int], tuple[int, ...]]  # (slot, position) -> param positions
    _marker_cols: tuple[tuple[int, int, int], ...]  # (marker, axis, parameter index)
    _n_entries: int = 0  # K: k points then 3 axes per oriented marker, per pose
    _wk: Array | None = None  # (m·K,) 1 on points, 0 on axes (None without axes)

    @classmethod
    def create(cls, chain: Chain, q: Array, n_parameters: int) -> ChainEvaluator:
        qa = np.ascontiguousarray(q, dtype=float)
        k = chain.marker_p0.shape[0]
        K = k + 3 * len(chain.oriented)
        comp = compile_chain(chain, n_parameters)
        qk = np.repeat(qa.T, K, axis=1)
        ek = np.exp(1j * qk)
        emq = np.exp(-1j * qa.T)[:, :, None]  # (n, m, 1)
        # Jacobian columns: first the DH rows that open their slot (their twists are already in
        # the slot entry frame: one gather), then every other parametrised block (its twists are
        # moved to the slot entry frame by the adjoint of the partial slot product at run time)
        col_slot: list[int] = []
        col_param: list[int] = []
        st_blk: list[int] = []
        st_par: list[int] = []
        dynamic: list[tuple[int, int, tuple[int, ...]]] = []  # (slot, position, param positions)
        for si, seq in enumerate(comp.slot_blocks):
            for pos_in_seq, (kind, bid) in enumerate(seq):
                if kind == "dh":
                    keep = tuple(j for j in range(5) if comp.dh_index[bid, j] < n_parameters)
                    if pos_in_seq == 0:
                        st_blk += [bid] * len(keep)
                        st_par += list(keep)
                        col_slot += [si] * len(keep)
                        col_param += [int(comp.dh_index[bid, j]) for j in keep]
                    elif keep:
                        dynamic.append((si, pos_in_seq, keep))
                elif kind == "exp6":
                    dynamic.append((si, pos_in_seq, tuple(range(6))))
        for si, pos_in_seq, keep in dynamic:
            kind, bid = comp.slot_blocks[si][pos_in_seq]
            col_slot += [si] * len(keep)
            idx = comp.dh_index[bid] if kind == "dh" else comp.ex_index[bid]
            col_param += [int(idx[j]) for j in keep]
        arrays = (qa, qk, ek, emq)
        for arr in arrays:
            arr.flags.writeable = False
        cs = np.array(col_slot, dtype=np.int64)
        pos = np.zeros(cs.size, dtype=np.int64)
        for i in range(cs.size):
            pos[i] = int(np.sum(cs[:i] == cs[i]))
        cmax = int(pos.max()) + 1 if cs.size else 0
        return cls(
            chain,
            n_parameters,
            qa,
            comp,
            qk,
            ek,
            emq,
            cs,
            np.array(col_param, dtype=np.int64),
            pos,
            cmax,
            np.array(st_blk, dtype=np.int64),
            np.array(st_par, dtype=np.int64),
            tuple(dynamic),
            {(si, pos): keep for si, pos, keep in dynamic},
            tuple(
                (jm, a, int(chain.marker_index[jm, a]))
                for jm in range(k)
                for a in range(3)
                if chain.marker_index[jm, a] >= 0
            ),
            K,
            _point_mask(qa.shape[0], k, K),
        )

    def at(self, q: Array) -> ChainEvaluator:
        """The same chain at other joint values ``q (m', n)``: only the joint motions are
        recomputed (the compiled blocks and Jacobian column layout are shared)."""
        from dataclasses import replace

        qa = np.ascontiguousarray(q, dtype=float)
        K = self._n_entries
        qk = np.repeat(qa.T, K, axis=1)
        ek = np.exp(1j * qk)
        emq = np.exp(-1j * qa.T)[:, :, None]
        for arr in (qa, qk, ek, emq):
            arr.flags.writeable = False
        k = self.chain.marker_p0.shape[0]
        wk = _point_mask(qa.shape[0], k, K)
        return replace(self, q=qa, _qk=qk, _ek=ek, _emq=emq, _wk=wk)

    @property
    def n_poses(self) -> int:
        return int(self.q.shape[0])

    # ------------------------------------------------------------------ blocks and slots
    def _blocks(self, Xe: Array) -> tuple[Array, Array]:
        """DH rows (S, E, 4, 4) and twists exp6 (S, G, 4, 4) for extended X (S, P+1)."""
        c = self._c
        S = Xe.shape[0]
        if c.dh_index.size:
            V = c.dh_value[None] + Xe[:, c.dh_index]
            rows = dh_rows(V, c.dh_modified)
        else:
            rows = np.zeros((S, 0, 4, 4))
        if c.ex_index.size:
            G = c.ex_index.shape[0]
            ex = exp6_batch(Xe[:, c.ex_index].reshape(S * G, 6)).reshape(S, G, 4, 4)
        else:
            ex = np.zeros((S, 0, 4, 4))
        return rows, ex

    def slot_matrices(self, X: Array) -> list[Array]:
        """Slot transforms ``P_i`` for a swarm X (S, P) → n+1 arrays (S, 4, 4), or (1, 4, 4)
        for a slot without parameters (broadcasts)."""
        S = X.shape[0]
        Xe = np.concatenate([X, np.zeros((S, 1))], axis=1)
        rows, ex = self._blocks(Xe)
        out: list[Array] = []
        for seq in self._c.slot_blocks:
            acc: Array | None = None
            for kind, bid in seq:
                M = (
                    self._c.consts[bid]
                    if kind == "const"
                    else rows[:, bid]
                    if kind == "dh"
                    else ex[:, bid]
                )
                if acc is None:
                    acc = M
                elif M.ndim == 2 and acc.ndim == 3:
                    # stack · constant: one GEMM on the stacked rows
                    acc = (acc.reshape(-1, 4) @ M).reshape(S, 4, 4)
                else:
                    acc = acc @ M
            assert acc is not None
            out.append(acc[None] if acc.ndim == 2 else acc)  # (1, 4, 4) broadcasts
        return out

    def marker_points(self, X: Array) -> Array:
        """(S, k, 3) marker offsets in the tool frame for a swarm X (S, P), m."""
        S = X.shape[0]
        p = np.repeat(self.chain.marker_p0[None], S, axis=0)
        mi = self.chain.marker_index
        sel = mi >= 0
        if sel.any():
            p[:, sel] += X[:, mi[sel]]
        return p

    def marker_rotations(self, X: Array) -> Array:
        """(S, o, 3, 3) rotations ``R_tool_marker = exp([r]×) · R0`` of the oriented markers."""
        S = X.shape[0]
        ri = self.chain.marker_rot_index
        r = np.zeros((S, *ri.shape))
        sel = ri >= 0
        if sel.any():
            r[:, sel] = X[:, ri[sel]]
        o = ri.shape[0]
        E = exp6_batch(np.concatenate([np.zeros((S * o, 3)), r.reshape(S * o, 3)], axis=1))
        out: Array = E.reshape(S, o, 4, 4)[:, :, :3, :3] @ self.chain.marker_R0[None]
        return out

    # ------------------------------------------------------------------ swarm evaluation
    def predict_h(
        self,
        X: Array,
        shift: Array | None = None,
        joints: tuple[int, ...] = (),
    ) -> Array:
        """Marker positions in the measurement frame, homogeneous (S, m·k, 4) (pose-major, then
        marker; last column 1). Joint rotations act on (x + iy) as one complex product.

        ``shift (S, c, m)``: per particle, values added to the joints ``joints`` (c indices) at
        every pose (rad / m), e.g. a compliance deflection that differs between particles.
        """
        Xa = np.asarray(X, dtype=float)
        S = Xa.shape[0]
        m = self.n_poses
        Ps = self.slot_matrices(Xa)
        p = self.marker_points(Xa)  # (S, k, 3)
        k = p.shape[1]
        n = len(Ps) - 1
        Pn = Ps[n]
        K = self._n_entries
        h4 = np.empty((S, m, K, 4))
        h4[:, :, :k, :3] = (p @ Pn[:, :3, :3].transpose(0, 2, 1) + Pn[:, None, :3, 3])[:, None]
        h4[:, :, :k, 3] = 1.0
        if k < K:  # the axes of the oriented markers, directions (w = 0)
            ax = Pn[:, None, :3, :3] @ self.marker_rotations(Xa)  # (S, o, 3 vec, 3 axis)
            h4[:, :, k:, :3] = ax.transpose(0, 1, 3, 2).reshape(S, 1, K - k, 3)
            h4[:, :, k:, 3] = 0.0
        h: Array = h4.reshape(S, m * K, 4)
        kinds = self.chain.joint_kinds
        wk = 1.0 if self._wk is None else self._wk  # prismatic joints shift points only
        col = {j: c for c, j in enumerate(joints)} if shift is not None else {}
        for i in range(n - 1, -1, -1):
            c = col.get(i)
            if c is None:
                if kinds[i] == "prismatic":
                    h[:, :, 2] += self._qk[i] * wk
                else:
                    h.view(np.complex128)[:, :, 0] *= self._ek[i]
            else:
                assert shift is not None
                dq = np.repeat(shift[:, c], K, axis=1)  # (S, m·K)
                if kinds[i] == "prismatic":
                    h[:, :, 2] += (self._qk[i] + dq) * wk
                else:
                    h.view(np.complex128)[:, :, 0] *= self._ek[i] * np.exp(1j * dq)
            h = h @ Ps[i].transpose(0, 2, 1)
        return h

    def split(self, h: Array) -> tuple[Array, Array]:
        """:meth:`predict_h`'s rows as points (S, m, k, 3), m, and the rotations of the
        oriented markers (S, m, o, 3, 3) in the measurement frame (columns: the marker axes)."""
        S = h.shape[0]
        k = self.chain.marker_p0.shape[0]
        E = h[..., :3].reshape(S, self.n_poses, self._n_entries, 3)
        o = len(self.chain.oriented)
        return E[:, :, :k], E[:, :, k:].reshape(S, self.n_poses, o, 3, 3).swapaxes(3, 4)

    def predict_batch(self, X: Array) -> Array:
        """Marker positions for a swarm: X (S, P) → (S, m, k, 3), measurement frame, m."""
        Xa = np.atleast_2d(np.asarray(X, dtype=float))
        return self.split(self.predict_h(Xa))[0]

    def predict(self, x: Array) -> Array:
        """(m, k, 3) marker positions in the measurement frame for one x (P,), m."""
        return self.predict_batch(np.asarray(x, dtype=float)[None])[0]

    # ------------------------------------------------------------------ Jacobian
    def _slot_twists(self, x: Array) -> tuple[list[Array], Array]:
        """Slot matrices (n+1 × (4,4)) and the (C, 6) twists of the geometric columns in their
        slot entry frames (column order ``_col_param``)."""
        c = self._c
        Xe = np.zeros(self.n_parameters + 1)
        Xe[:-1] = x
        if c.dh_index.size:
            rows, tw_rows = dh_single((c.dh_value + Xe[c.dh_index]).tolist(), c.dh_modified)
        else:
            rows, tw_rows = np.zeros((0, 4, 4)), np.zeros((0, 5, 6))
        deltas = [Xe[idx] for idx in c.ex_index]
        ex = [pin.exp6(dl).homogeneous for dl in deltas]
        want = self._want
        slots: list[Array] = []
        frames: list[Array] = []
        tws: list[Array] = []
        counts: list[int] = []
        for si, seq in enumerate(c.slot_blocks):
            acc: Array | None = None
            for pos, (kind, bid) in enumerate(seq):
                M = c.consts[bid] if kind == "const" else rows[bid] if kind == "dh" else ex[bid]
                keep = want.get((si, pos))
                if keep is not None and kind == "dh":
                    frames.append(_EYE4 if acc is None else acc)
                    tws.append(tw_rows[bid][list(keep)])
                    counts.append(len(keep))
                acc = M if acc is None else acc @ M
                if keep is not None and kind == "exp6":
                    frames.append(acc)
                    tws.append(pin.Jexp6(deltas[bid]).T)  # twists in the frame after the block
                    counts.append(6)
            assert acc is not None
            slots.append(acc)
        static = tw_rows[self._st_blk, self._st_par]  # (C1, 6)
        if not tws:
            return slots, static
        F = np.repeat(np.stack(frames), counts, axis=0)  # (C2, 4, 4)
        T = np.vstack(tws)  # (C2, 6)
        R = F[:, :3, :3]
        w = np.einsum("cab,cb->ca", R, T[:, 3:])
        v = np.einsum("cab,cb->ca", R, T[:, :3]) + cross3(F[:, :3, 3], w)
        return slots, np.vstack([static, np.hstack([v, w])])

    def jacobian(self, x: Array) -> tuple[Array, Array]:
        """d(points)/dx at one x: (J (m, k, 3, P), p (m, k, 3)), measurement frame, SI units."""
        J, p, _ = self.jacobian_joints(x, ())
        return J, p

    def jacobian_joints(self, x: Array, joints: tuple[int, ...]) -> tuple[Array, Array, Array]:
        """:meth:`jacobian` and the derivatives of the points w.r.t. the joint values
        ``joints`` (c indices): ``(J (m, k, 3, P), p (m, k, 3), Jq (m, k, 3, c))``. Joint i
        turns about (slides along) the z axis of its slot's exit frame, so
        ``∂p/∂q_i = z_i × (p − o_i)`` (revolute) or ``z_i`` (prismatic), from the same
        forward pass."""
        J, p, Jq, _ = self.jacobian_axes(x, joints, axes=False)
        return J, p, Jq

    def jacobian_axes(
        self, x: Array, joints: tuple[int, ...], *, axes: bool = True
    ) -> tuple[Array, Array, Array, tuple[Array, Array, Array] | None]:
        """:meth:`jacobian_joints` plus, for the oriented markers (``axes``), their rotations
        ``D (m, o, 3, 3)`` (columns: the marker axes in the measurement frame), the derivatives
        of the axes ``JD (m, o, 3, 3, P)`` (vector, axis, parameter) and w.r.t. the joints
        ``JDq (m, o, 3, 3, c)``: an axis d moves by ``ω × d`` (revolute joint: ``z_i × d``)."""
        xa = np.asarray(x, dtype=float)
        slots, tw = self._slot_twists(xa)
        A, A2, T_tool = self._entry_frames(slots)
        n, m, P = len(slots) - 1, self.n_poses, self.n_parameters
        k = self.chain.marker_p0.shape[0]
        ph = np.ones((4, k))
        ph[:3] = self.marker_points(xa[None])[0].T
        p = (T_tool.reshape(3 * m, 4) @ ph).reshape(m, 3, k).transpose(0, 2, 1)  # (m, k, 3)
        R_tool = T_tool[:, :, :3]
        J = np.zeros((m, k, 3, P))
        W = None
        if tw.shape[0]:
            # world twist of every column: ω_w = R ω, v_w = R v; the point moves by
            # R v + ω_w × (p - t) (t: slot entry origin). One batched GEMM per slot for R·[ω v].
            cm = self._cmax
            cs, cp = self._col_slot, self._col_pos
            Xi = np.zeros((n + 1, 4, 2 * cm))  # zero 4th row: A2 stays a contiguous operand
            Xi[cs, :3, cp] = tw[:, 3:]
            Xi[cs, :3, cm + cp] = tw[:, :3]
            WV = (A2 @ Xi).reshape(n + 1, m, 3, 2 * cm)
            W = WV[cs, :, :, cp].transpose(1, 2, 0)  # (m, 3, C) world ω of every column
            V = WV[cs, :, :, cm + cp].transpose(1, 2, 0)  # (m, 3, C) R v
            d = p[:, :, :, None] - A[cs, :, :, 3].transpose(1, 2, 0)[:, None]  # (m, k, 3, C)
            G = np.empty((m, k, 3, cs.size))
            w0, w1, w2 = W[:, None, 0], W[:, None, 1], W[:, None, 2]
            d0, d1, d2 = d[:, :, 0], d[:, :, 1], d[:, :, 2]
            G[:, :, 0] = V[:, None, 0] + w1 * d2 - w2 * d1
            G[:, :, 1] = V[:, None, 1] + w2 * d0 - w0 * d2
            G[:, :, 2] = V[:, None, 2] + w0 * d1 - w1 * d0
            J[..., self._col_param] = G
        for jm, a, col in self._marker_cols:
            J[:, jm, :, col] = R_tool[:, :, a]
        Jq = np.empty((m, k, 3, len(joints)))
        kinds = self.chain.joint_kinds
        for c, i in enumerate(joints):
            z = A[i + 1, :, :, 2]  # (m, 3) joint axis in the measurement frame
            if kinds[i] == "prismatic":
                Jq[..., c] = z[:, None, :]
            else:
                Jq[..., c] = cross3(z[:, None, :], p - A[i + 1, :, None, :, 3])
        if not axes or not self.chain.oriented:
            return J, p, Jq, None
        return J, p, Jq, self._axis_jacobian(xa, joints, A, R_tool, W)

    def _entry_frames(self, slots: list[Array]) -> tuple[Array, Array, Array]:
        """Entry frame ``A_i`` (rows 0..2) of every slot and pose, its (n+1, 3m, 4) view, and
        the tool frames (m, 3, 4): ``A_{i+1} = A_i · P_i · J_i(q_i)``. ``A · Rz(q)`` mixes
        columns 0 and 1: (col0 + i col1) · exp(-iq), one complex product on the row-major
        (…, 4, 2) complex view; the slot product is one GEMM on stacked rows."""
        n, m = len(slots) - 1, self.n_poses
        A = np.empty((n + 1, m, 3, 4))
        A[0] = _EYE4[:3]
        A[1] = slots[0][:3]
        A2 = A.reshape(n + 1, 3 * m, 4)
        Ac = A.view(np.complex128)[..., 0]  # (n+1, m, 3): col0 + i col1
        kinds = self.chain.joint_kinds
        for i in range(n):
            if i:
                np.matmul(A2[i], slots[i], out=A2[i + 1])
            if kinds[i] == "prismatic":
                A[i + 1, :, :, 3] += self.q[:, i, None] * A[i + 1, :, :, 2]
            else:
                Ac[i + 1] *= self._emq[i]
        return A, A2, (A2[n] @ slots[n]).reshape(m, 3, 4)

    def _axis_jacobian(
        self, xa: Array, joints: tuple[int, ...], A: Array, R_tool: Array, W: Array | None
    ) -> tuple[Array, Array, Array]:
        """Rotations, axis derivatives and joint derivatives of the oriented markers (see
        :meth:`jacobian_axes`)."""
        m, P = self.n_poses, self.n_parameters
        ri = self.chain.marker_rot_index
        D = R_tool[:, None] @ self.marker_rotations(xa[None])[0][None]  # (m, o, 3, 3)
        o = D.shape[1]
        JD = np.zeros((m, o, 3, 3, P))
        if W is not None:
            JD[..., self._col_param] = _cross_axes(W, D)
        for jo in range(o):
            Jl = pin.Jexp3(_rot_vector(xa, ri[jo])).T  # left Jacobian J_l(r) = J_r(r)ᵀ
            Wr = R_tool @ Jl  # (m, 3, 3): world ω of each rotation parameter
            cols = [a for a in range(3) if ri[jo, a] >= 0]
            if cols:
                JD[:, jo][..., ri[jo, cols]] = _cross_axes(Wr[:, :, cols], D[:, jo : jo + 1])[:, 0]
        JDq = np.zeros((m, o, 3, 3, len(joints)))
        for c, i in enumerate(joints):
            if self.chain.joint_kinds[i] != "prismatic":
                JDq[..., c : c + 1] = _cross_axes(A[i + 1, :, :, 2:3], D)
        return D, JD, JDq


def _rot_vector(xa: Array, index: NDArray[np.int64]) -> Array:
    """A marker's rotation vector (3,) from x (0 where held)."""
    return np.array([xa[i] if i >= 0 else 0.0 for i in index])


def _cross_axes(w: Array, D: Array) -> Array:
    """``ω_c × d`` for every column ω_c of ``w`` (m, 3, C) and every axis d of the rotations
    ``D`` (m, o, 3, 3) → (m, o, 3 vector, 3 axis, C)."""
    w0, w1, w2 = (w[:, None, i, None, :] for i in range(3))  # (m, 1, 1, C)
    d0, d1, d2 = (D[:, :, i, :, None] for i in range(3))  # (m, o, 3 axis, 1)
    return np.stack([w1 * d2 - w2 * d1, w2 * d0 - w0 * d2, w0 * d1 - w1 * d0], axis=2)


def _point_mask(m: int, k: int, K: int) -> Array | None:
    """(m·K,) 1 on the point entries, 0 on the axis entries; None when all are points."""
    if k == K:
        return None
    w = np.zeros((m, K))
    w[:, :k] = 1.0
    out = w.reshape(-1)
    out.flags.writeable = False
    return out

"""Fast evaluation of the parametrised chain: predictions, residuals, the identification
Jacobian, and a whole swarm at once.

The chain (see :mod:`kinecal.calib.error_model`) is ``P_0(x) J_1(q_1) P_1(x) ... J_n(q_n)
P_n(x) p(x)``. Evaluation propagates the marker points from the tool backwards to the
measurement frame: each slot is one batched 3×3 product plus a translation, each joint an
elementwise rotation about z (cos/sin of q precomputed) or a shift along z. Slot matrices are
built from their factors by column operations on (S, 3, 4) stacks, so a swarm of S particles over
m poses and k markers costs ``O(n)`` numpy calls on (S, m·k, 3) arrays — no Python loop over
particles or poses.

The analytic Jacobian uses the twist of every parameter: a parameter in slot i acts as a twist
ξ (in slot i's entry frame) and moves a point s (expressed in that frame) by ``R_A (ξ_v + ξ_ω ×
s)`` in the measurement frame, with ``R_A`` the rotation of the slot's entry frame. Elementary
factors have unit twists; ``exp6`` factors ``Jexp6(δ)`` (pinocchio's right Jacobian), moved to
the slot entry frame by the adjoint of the partial slot product.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from .error_model import Chain, Factor, exp6_batch

Array = NDArray[np.float64]

_UNIT_TWIST: dict[str, tuple[int, int]] = {
    # kind -> (twist component index in (v, ω) order, sign)
    "tx": (0, 1),
    "ty": (1, 1),
    "tz": (2, 1),
    "rx": (3, 1),
    "ry": (4, 1),
    "rz": (5, 1),
}


def _apply_factor(acc: Array | None, f: Factor, X: Array) -> Array:
    """``acc · F(X)`` for a stack acc (S, 3, 4) (None = identity) → (S, 3, 4)."""
    S = X.shape[0]
    if f.kind == "const":
        assert f.T is not None
        T = np.asarray(f.T)
        if acc is None:
            return np.broadcast_to(T[:3], (S, 3, 4)).copy()
        out = np.empty_like(acc)
        out[:, :, :3] = acc[:, :, :3] @ T[:3, :3]
        out[:, :, 3] = acc[:, :, :3] @ T[:3, 3] + acc[:, :, 3]
        return out
    if f.kind == "exp6":
        E = exp6_batch(X[:, list(f.index)])
        if acc is None:
            return E[:, :3].copy()
        out = np.empty_like(acc)
        out[:, :, :3] = acc[:, :, :3] @ E[:, :3, :3]
        out[:, :, 3] = np.einsum("sij,sj->si", acc[:, :, :3], E[:, :3, 3]) + acc[:, :, 3]
        return out
    v = X[:, f.index[0]] + f.value if f.index else np.full(S, f.value)
    if acc is None:
        acc = np.zeros((S, 3, 4))
        acc[:, 0, 0] = acc[:, 1, 1] = acc[:, 2, 2] = 1.0
    else:
        acc = acc.copy()
    if f.kind[0] == "t":
        a = "xyz".index(f.kind[1])
        acc[:, :, 3] += v[:, None] * acc[:, :, a]
        return acc
    c = np.cos(v)[:, None]
    s = np.sin(v)[:, None]
    i, j = {"rx": (1, 2), "ry": (2, 0), "rz": (0, 1)}[f.kind]
    # M · R about the third axis k: col_i' = c col_i + s col_j ; col_j' = -s col_i + c col_j
    ci = acc[:, :, i].copy()
    cj = acc[:, :, j]
    acc[:, :, i] = c * ci + s * cj
    acc[:, :, j] = -s * ci + c * cj
    return acc


def slot_matrices(chain: Chain, X: Array) -> list[Array]:
    """The slot transforms ``P_i(X)`` for a swarm X (S, P) → n+1 arrays (S, 3, 4)."""
    out = []
    for slot in chain.slots:
        acc: Array | None = None
        for f in slot:
            acc = _apply_factor(acc, f, X)
        assert acc is not None
        out.append(acc)
    return out


def marker_points(chain: Chain, X: Array) -> Array:
    """(S, k, 3) marker offsets in the tool frame for a swarm X (S, P), m."""
    S = X.shape[0]
    p = np.broadcast_to(chain.marker_p0, (S, *chain.marker_p0.shape)).copy()
    sel = chain.marker_index >= 0
    if sel.any():
        p[:, sel] += X[:, chain.marker_index[sel]]
    return p


@dataclass(frozen=True, eq=False)
class ChainEvaluator:
    """The chain bound to m joint configurations (precomputed cos/sin of q).

    Attributes:
        chain: the parametrised chain.
        q: (m, n) joint values, rad / m.
    """

    chain: Chain
    q: Array
    _cos: Array
    _sin: Array

    @classmethod
    def create(cls, chain: Chain, q: Array) -> ChainEvaluator:
        qa = np.ascontiguousarray(q, dtype=float)
        c, s = np.cos(qa), np.sin(qa)
        for a in (qa, c, s):
            a.flags.writeable = False
        return cls(chain, qa, c, s)

    @property
    def n_poses(self) -> int:
        return int(self.q.shape[0])

    def _joint(self, v: Array, i: int) -> Array:
        """Apply joint i's motion to points v (S, m, k, 3) in place of its child frame."""
        if self.chain.joint_kinds[i] == "prismatic":
            v[..., 2] += self.q[None, :, i, None]
            return v
        c = self._cos[None, :, i, None]
        s = self._sin[None, :, i, None]
        x = v[..., 0].copy()
        y = v[..., 1]
        v[..., 0] = c * x - s * y
        v[..., 1] = s * x + c * y
        return v

    def predict_batch(self, X: Array) -> Array:
        """Marker positions in the measurement frame for a swarm: X (S, P) → (S, m, k, 3), m."""
        Xa = np.asarray(X, dtype=float)
        if Xa.ndim == 1:
            Xa = Xa[None]
        S = Xa.shape[0]
        m = self.n_poses
        Ps = slot_matrices(self.chain, Xa)
        p = marker_points(self.chain, Xa)  # (S, k, 3)
        k = p.shape[1]
        n = len(Ps) - 1
        # v = P_n p, same for every pose
        Pn = Ps[n]
        v0 = p @ Pn[:, :, :3].transpose(0, 2, 1) + Pn[:, None, :, 3]  # (S, k, 3)
        v = np.repeat(v0[:, None], m, axis=1)  # (S, m, k, 3)
        for i in range(n - 1, -1, -1):
            v = self._joint(v, i)
            P = Ps[i]
            vf = v.reshape(S, m * k, 3)
            vf = vf @ P[:, :, :3].transpose(0, 2, 1) + P[:, None, :, 3]
            v = vf.reshape(S, m, k, 3)
        return v

    def predict(self, x: Array) -> Array:
        """(m, k, 3) marker positions in the measurement frame for one x (P,), m."""
        return self.predict_batch(np.asarray(x, dtype=float)[None])[0]

    def tool_rotations(self, x: Array) -> Array:
        """(m, 3, 3) rotation of the tool frame in the measurement frame."""
        return self.frames(x)[1]

    def frames(self, x: Array) -> tuple[list[Array], Array, list[Array], Array]:
        """Forward/backward quantities for the Jacobian at one x.

        Returns:
            R_entry: n+1 arrays (m, 3, 3), rotation of slot i's entry frame (measurement frame).
            R_tool: (m, 3, 3) rotation of the tool frame.
            s: n+1 arrays (m, k, 3): the marker points expressed in slot i's entry frame.
            p: (m, k, 3) predicted points (measurement frame).
        """
        xa = np.asarray(x, dtype=float)[None]
        Ps = [P[0] for P in slot_matrices(self.chain, xa)]
        pm = marker_points(self.chain, xa)[0]  # (k, 3)
        n = len(Ps) - 1
        m = self.n_poses
        # backward: ent_n = P_n p ; ent_i = P_i J_{i+1}(ent_{i+1})
        ent: list[Array] = [np.empty(0)] * (n + 1)
        v = np.repeat((pm @ Ps[n][:, :3].T + Ps[n][:, 3])[None], m, axis=0)  # (m, k, 3)
        ent[n] = v
        for i in range(n - 1, -1, -1):
            v = self._joint(v[None].copy(), i)[0]
            v = v @ Ps[i][:, :3].T + Ps[i][:, 3]
            ent[i] = v
        # forward: rotation of slot i entry frame
        R_entry: list[Array] = []
        R = np.broadcast_to(np.eye(3), (m, 3, 3)).copy()
        for i in range(n + 1):
            R_entry.append(R)
            R = R @ Ps[i][:, :3]
            if i < n and self.chain.joint_kinds[i] == "revolute":
                c, sn = self._cos[:, i], self._sin[:, i]
                Rz = np.zeros((m, 3, 3))
                Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1] = c, -sn, sn, c
                Rz[:, 2, 2] = 1.0
                R = R @ Rz
        return R_entry, R, ent, ent[0]


def slot_twists(chain: Chain, x: Array, P: int) -> list[tuple[Array, NDArray[np.int64]]]:
    """Per slot: (6, c) twists of its c parameters in the slot entry frame, and their indices."""
    xa = np.asarray(x, dtype=float)
    out = []
    X = xa[None]
    for slot in chain.slots:
        cols: list[Array] = []
        idx: list[int] = []
        acc: Array | None = None
        for f in slot:
            acc = _apply_factor(acc, f, X)
            if f.kind == "const" or not f.index:
                continue
            assert acc is not None
            L = acc[0]
            RL, tL = L[:, :3], L[:, 3]
            if f.kind == "exp6":
                xi = pin.Jexp6(xa[list(f.index)])  # (6, 6), columns in the frame after f
                ids = list(f.index)
            else:
                comp, sign = _UNIT_TWIST[f.kind]
                xi = np.zeros((6, 1))
                xi[comp, 0] = sign
                ids = [f.index[0]]
            w = RL @ xi[3:]
            vv = RL @ xi[:3] + np.cross(tL, w.T).T
            cols.append(np.vstack([vv, w]))
            idx += ids
        if cols:
            out.append((np.hstack(cols), np.array(idx, dtype=np.int64)))
        else:
            out.append((np.zeros((6, 0)), np.zeros(0, dtype=np.int64)))
    return out


def point_jacobian(ev: ChainEvaluator, x: Array, P: int) -> tuple[Array, Array]:
    """d(points)/dx at one x: returns (J (m, k, 3, P), p (m, k, 3)), measurement frame, SI."""
    R_entry, R_tool, ent, p = ev.frames(x)
    chain = ev.chain
    m, k = p.shape[0], p.shape[1]
    J = np.zeros((m, k, 3, P))
    twists = slot_twists(chain, x, P)
    for i, (Xi, idx) in enumerate(twists):
        if idx.size == 0:
            continue
        s = ent[i]  # (m, k, 3): the points in slot i's entry frame, where Xi acts
        U = Xi[None, None, :3, :] + np.cross(
            Xi[3:, :].T[None, None, :, :], s[:, :, None, :]
        ).transpose(0, 1, 3, 2)  # (m, k, 3, c)
        J[..., idx] += np.einsum("mab,mkbc->mkac", R_entry[i], U)
    mi = chain.marker_index
    for jm in range(k):
        for a in range(3):
            if mi[jm, a] >= 0:
                J[:, jm, :, mi[jm, a]] += R_tool[:, :, a]
    return J, p

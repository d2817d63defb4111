"""The parametrised kinematic chain of an error model: blocks (constant transforms, DH rows,
exp6 twists) in ``n + 1`` slots between the joints, and the batched SE(3) exponential they use.
SI (m, rad).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


BlockKind = Literal["const", "dh", "exp6"]


@dataclass(frozen=True, eq=False)
class Block:
    """One block of a chain slot.

    ``const``: the fixed transform ``T`` (4,4).
    ``dh``: one DH row without the joint motion, ``convention`` ``"standard"``
    (``Rz(θ) Tz(d) Tx(a) Rx(α) Ry(β)``) or ``"modified"`` (``Rx(α) Tx(a) Ry(β) Rz(θ) Tz(d)``),
    with values ``value + x[index]`` for (θ, d, a, α, β) (``index`` -1: held at ``value``).
    ``exp6``: ``exp6(x[index])``, ``index`` the six parameter indices of (v, ω).
    """

    kind: BlockKind
    T: Array | None = None
    index: tuple[int, ...] = ()
    value: tuple[float, ...] = ()
    convention: str = ""


@dataclass(frozen=True, eq=False)
class Chain:
    """The parametrised kinematic chain in measurement-frame coordinates.

    Attributes:
        slots: ``n + 1`` tuples of blocks, ``P_0 .. P_n``.
        joint_kinds: n, ``"revolute"`` (rotation about local z) or ``"prismatic"`` (along z).
        marker_p0: (k, 3) marker guesses in the tool frame, m.
        marker_index: (k, 3) parameter index of each marker coordinate, -1 when held fixed.
        oriented: markers whose frame orientation is measured (6-DoF), in marker order.
        marker_R0: (len(oriented), 3, 3) guesses of their rotations in the tool frame.
        marker_rot_index: (len(oriented), 3) parameter indices of the rotation vectors r
            (rad, tool frame): ``R_tool_marker = exp([r]×) · R0``; -1 when held at R0.
    """

    slots: tuple[tuple[Block, ...], ...]
    joint_kinds: tuple[str, ...]
    marker_p0: Array
    marker_index: NDArray[np.int64]
    oriented: tuple[int, ...] = ()
    marker_R0: Array = field(default_factory=lambda: np.zeros((0, 3, 3)))
    marker_rot_index: NDArray[np.int64] = field(
        default_factory=lambda: np.zeros((0, 3), dtype=np.int64)
    )


def axis_alignment(axis: Array) -> Array:
    """A rotation C (4,4) with ``C · e_z = axis`` (so a joint about ``axis`` is C·Rz·Cᵀ)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    C = np.eye(4)
    z = np.array([0.0, 0.0, 1.0])
    c = float(a @ z)
    if c > 1 - 1e-15:
        return C
    if c < -1 + 1e-15:
        C[:3, :3] = np.diag([1.0, -1.0, -1.0])
        return C
    v = np.cross(z, a)
    s = float(np.linalg.norm(v))
    k = v / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    C[:3, :3] = np.eye(3) + s * K + (1 - c) * (K @ K)
    return C


def exp6_batch(delta: Array) -> Array:
    """SE(3) exponential of twists ``delta`` (S, 6) = (v, ω) → (S, 4, 4); equals ``pin.exp6``.

    With θ = |ω|, A = sin θ/θ, B = (1 − cos θ)/θ², C = (θ − sin θ)/θ³ (series near 0) and
    [ω]² = ωωᵀ − θ² I: ``R = (1 − Bθ²) I + A [ω]x + B ωωᵀ``,
    ``t = (1 − Cθ²) v + B ω × v + C ω (ω·v)``, elementwise.
    """
    d = np.asarray(delta, dtype=float)
    vx, vy, vz, wx, wy, wz = np.ascontiguousarray(d.T)  # contiguous component rows
    th2 = wx * wx + wy * wy + wz * wz
    small = th2 < 1e-8
    th = np.sqrt(np.where(small, 1.0, th2))
    sn, cs = np.sin(th), np.cos(th)
    t4 = th2 * th2
    A = np.where(small, 1 - th2 / 6 + t4 / 120, sn / th)
    B = np.where(small, 0.5 - th2 / 24 + t4 / 720, (1 - cs) / (th * th))
    C = np.where(small, 1 / 6 - th2 / 120 + t4 / 5040, (th - sn) / (th * th * th))
    out = np.zeros((4, 4, d.shape[0]))  # component-major, transposed at the end
    diag = 1 - B * th2
    Bx, By, Bz = B * wx, B * wy, B * wz
    Ax, Ay, Az = A * wx, A * wy, A * wz
    out[0, 0] = diag + Bx * wx
    out[1, 1] = diag + By * wy
    out[2, 2] = diag + Bz * wz
    bxy, bxz, byz = Bx * wy, Bx * wz, By * wz
    out[0, 1] = bxy - Az
    out[1, 0] = bxy + Az
    out[0, 2] = bxz + Ay
    out[2, 0] = bxz - Ay
    out[1, 2] = byz - Ax
    out[2, 1] = byz + Ax
    wv = C * (wx * vx + wy * vy + wz * vz)
    dv = 1 - C * th2
    out[0, 3] = dv * vx + B * (wy * vz - wz * vy) + wv * wx
    out[1, 3] = dv * vy + B * (wz * vx - wx * vz) + wv * wy
    out[2, 3] = dv * vz + B * (wx * vy - wy * vx) + wv * wz
    out[3, 3] = 1.0
    return np.ascontiguousarray(out.transpose(2, 0, 1))


def merge_consts(blocks: Sequence[Block]) -> list[Block]:
    """Merge consecutive constant blocks (and drop identities)."""
    out: list[Block] = []
    for f in blocks:
        if f.kind == "const" and out and out[-1].kind == "const":
            prev = out.pop()
            assert prev.T is not None and f.T is not None
            f = Block("const", T=np.asarray(prev.T) @ np.asarray(f.T))
        out.append(f)
    out = [f for f in out if not (f.kind == "const" and np.array_equal(np.asarray(f.T), np.eye(4)))]
    if not out:
        out.append(Block("const", T=np.eye(4)))
    return out

"""What the data say about the flange (the tool frame a controller commands, e.g. ``tool0``).

The identification determines only what the measured points see. Directions of the parameter
space that leave every measured point where it is (the null space of the scaled measurement
Jacobian over the candidate parameters, with the identifiability's ``rtol``) are held at
nominal. Where such a direction moves the *tool frame* — the last link's length traded against
a free marker offset (``marker.z + d6``), the base traded against the registration, the
rotation about a marker's own axis — the exported tool frame keeps its nominal value there,
and the data cannot say whether that is right. :func:`flange_disclosure` finds those
directions (translations and rotations, in the tool frame when they are the same at every
pose, else in the base frame), names what takes them up (marker offsets, registration), and
says which measurement would resolve them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: A null direction of one column scale (1 mm / 1 mrad) that moves the tool frame by less than
#: this (m, or rad) is not reported.
MOVE_TOLERANCE = 2e-5
_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class FlangeDisclosure:
    """The tool-frame directions the data leave undetermined (held at nominal).

    Attributes:
        tool_frame: the robot's tool frame (e.g. ``tool0``).
        translations: unit vectors (3,), tool frame, along which the tool frame's position is
            not determined (with the registration held: what the robot's own data leave open).
        rotations: unit axes (3,), tool frame, about which its orientation is not determined.
        absorbed_by: parameter groups the undetermined directions trade against (``"marker"``,
            ``"registration"``, or the geometry alone: ``"geometry"``).
        combinations: the identifiability's combinations that involve marker or registration
            parameters (what the free ones really estimate).
        markers: the marker frames exported beside the tool frame (names).
    """

    tool_frame: str
    translations: tuple[tuple[float, float, float], ...]
    rotations: tuple[tuple[float, float, float], ...]
    absorbed_by: tuple[str, ...]
    combinations: tuple[str, ...]
    markers: tuple[str, ...]

    @property
    def determined(self) -> bool:
        """The data determine the tool frame's position and orientation completely."""
        return not self.translations and not self.rotations

    @property
    def position_determined(self) -> bool:
        return not self.translations

    @property
    def message(self) -> str:
        """What is undetermined, that it keeps its nominal value, and the marker frames."""
        registration = [c for c in self.combinations if "T_tracker_base" in c]
        base = (
            "; the base's placement is traded against the registration ("
            + ", ".join(registration)
            + "): the exported model is right together with the result's T_tracker_base"
            if registration
            else ""
        )
        if self.determined:
            return f"the data determine {self.tool_frame}'s position and orientation" + base
        parts = []
        if self.translations:
            parts.append(f"{self.tool_frame}'s position {_along(self.translations)}")
        if self.rotations:
            subject = "its" if self.translations else f"{self.tool_frame}'s"
            parts.append(f"{subject} orientation {_about(self.rotations)}")
        by = [g for g in self.absorbed_by if g == "marker"]
        text = (
            " and ".join(parts)
            + (" are" if len(parts) == 2 else " is")
            + " not determined by the data"
            + (" (the marker offsets take it up)" if by and self.translations else "")
            + f": {'they keep' if len(parts) == 2 else 'it keeps'} the nominal value"
            + " in the exported model"
        )
        if self.markers:
            text += (
                f"; the measured marker frame(s) {', '.join(self.markers)} are exported beside it"
            )
        return text + base

    @property
    def recommendation(self) -> str:
        """The measurement that would resolve the undetermined directions."""
        if self.determined:
            return ""
        tips = []
        if self.translations and "marker" in self.absorbed_by:
            tips.append(
                "hold the marker offset at its known value (over REST markers false with"
                " marker_offsets, on the CLI --no-markers --marker NAME=X,Y,Z; e.g. a reflector"
                " in a nest at the flange)"
            )
        if self.rotations:
            tips.append(
                "measure two or three markers at known places off the last joint's axis"
                " (they see the flange's orientation), or a 6-DoF probe whose rotation on the"
                " flange is known (its rotation parameters held)"
            )
        if not tips:
            tips.append("add poses that move the undetermined directions")
        return "; or ".join(tips)

    def to_json(self) -> dict[str, Any]:
        return {
            "tool_frame": self.tool_frame,
            "determined": self.determined,
            "undetermined_translations": [list(v) for v in self.translations],
            "undetermined_rotations": [list(v) for v in self.rotations],
            "frame": "tool",
            "absorbed_by": list(self.absorbed_by),
            "combinations": list(self.combinations),
            "markers": list(self.markers),
            "message": self.message,
            "recommendation": self.recommendation,
        }


def _axis(v: Any) -> int | None:
    a = np.abs(np.asarray(v, dtype=float))
    i = int(np.argmax(a))
    return i if a[i] > 0.99 else None


def _names(vectors: tuple[tuple[float, float, float], ...]) -> str | None:
    """Frame axes spanning ``vectors`` ("z", "x and y", "every"), or None."""
    if len(vectors) >= 3:
        return "every"
    if len(vectors) == 1:
        i = _axis(vectors[0])
        return None if i is None else _AXES[i]
    i = _axis(np.cross(vectors[0], vectors[1]))
    return None if i is None else " and ".join(a for k, a in enumerate(_AXES) if k != i)


def _vec(v: tuple[float, float, float]) -> str:
    return "(" + ", ".join(f"{c:.2f}" for c in v) + ")"


def _directions(vectors: tuple[tuple[float, float, float], ...], word: str, every: str) -> str:
    """``vectors`` in words after ``word`` ("along", "about"): named tool axes, or the vectors
    themselves; ``every`` when they span all three directions."""
    n = _names(vectors)
    if n == "every":
        return every
    if n is not None:
        return f"{word} its {n} axis" + ("es" if " and " in n else "")
    return f"{word} " + " and ".join(_vec(v) for v in vectors) + " (tool frame)"


def _along(vectors: tuple[tuple[float, float, float], ...]) -> str:
    return _directions(vectors, "along", "in every direction")


def _about(vectors: tuple[tuple[float, float, float], ...]) -> str:
    return _directions(vectors, "about", "(about every axis)")


def _axis_motion(axis: Array, kind: str, q: Array) -> Array:
    """(N, 4, 4) motions of one joint (rotation about / translation along ``axis``)."""
    N = q.shape[0]
    out = np.tile(np.eye(4), (N, 1, 1))
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    if kind == "prismatic":
        out[:, :3, 3] = q[:, None] * a
        return out
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    s, c = np.sin(q)[:, None, None], np.cos(q)[:, None, None]
    out[:, :3, :3] = np.eye(3) + s * K + (1 - c) * (K @ K)
    return out


def tool_poses(problem: Any, x: Array, q: Array) -> Array:
    """(N, 4, 4) tool-frame poses in the base frame of the geometry of ``x`` (no registration,
    no markers), from the error model's placements."""
    placements, T_last = problem.error_model.placements(np.asarray(x, dtype=float))
    joints = problem.model.joints
    Q = np.atleast_2d(np.asarray(q, dtype=float))
    T = np.tile(np.eye(4), (Q.shape[0], 1, 1))
    for i, (P, j) in enumerate(zip(placements, joints, strict=True)):
        T = T @ np.asarray(P) @ _axis_motion(np.asarray(j.axis), j.kind, Q[:, i])
    out: Array = T @ np.asarray(T_last)
    return out


def _span(vectors: Array, tol: float) -> tuple[tuple[float, float, float], ...]:
    """Orthonormal directions (3,) along which ``vectors`` (N, 3, k) move, RMS over the poses
    above ``tol``: the eigenvectors of (1/N) Σ_n V_n V_nᵀ (snapped to a frame axis when within
    ~8°, signs made positive)."""
    if vectors.size == 0:
        return ()
    N = vectors.shape[0]
    M = np.einsum("nak,nbk->ab", vectors, vectors) / N
    w, U = np.linalg.eigh(M)
    out = []
    for j in np.argsort(-w):
        if w[j] <= tol * tol:
            continue
        u = U[:, j]
        a = np.abs(u)
        i = int(np.argmax(a))
        u = np.eye(3)[i] if a[i] > 0.99 else u * np.sign(u[i])
        out.append((float(u[0]), float(u[1]), float(u[2])))
    return tuple(out)


def _restricted(null: Array, zero: NDArray[np.bool_]) -> Array:
    """The part of the null space ``null`` (p, k) whose components ``zero`` (p,) vanish."""
    if not zero.any() or null.shape[1] == 0:
        return null
    A = null[zero]
    _, s, Vt = np.linalg.svd(A, full_matrices=True)
    s_full = np.zeros(null.shape[1])
    s_full[: s.size] = s
    basis = Vt[s_full <= 1e-9 * max(1.0, float(s.max()) if s.size else 1.0)].T
    out: Array = null @ basis
    return out


def flange_disclosure(problem: Any, x: Array | None = None) -> FlangeDisclosure:
    """Which directions of the tool frame the data of ``problem`` leave at nominal (at ``x``,
    default the start; the answer depends on the poses and markers, hardly on x)."""
    xv = np.asarray(problem.x0 if x is None else x, dtype=float)
    groups = np.array([p.group for p in problem.parameters])
    scales = np.asarray(problem.scales, dtype=float)
    cand = ~np.asarray(problem.fixed, dtype=bool)
    n_meas = int(problem.n_measurement_residuals)
    ms = problem.measurements
    markers = tuple(ms.markers)
    ident = problem.identifiability
    combos = tuple(
        c
        for c in getattr(ident, "combinations", ())
        if any(g in c for g in (".x", ".y", ".z", "T_tracker_base"))
    )
    tool = str(problem.model.tool_frame)
    J = np.asarray(problem.jacobian(xv), dtype=float)[:n_meas][:, cand] * scales[cand]
    idx = np.flatnonzero(cand)
    if J.shape[1] == 0:
        return FlangeDisclosure(tool, (), (), (), combos, markers)
    _, s, Vt = np.linalg.svd(J, full_matrices=True)
    s_full = np.zeros(J.shape[1])
    s_full[: s.size] = s
    rtol = float(getattr(ident, "rtol", 1e-3))
    null = Vt[s_full <= rtol * (s.max() if s.size else 1.0)].T  # (p, k) scaled units
    if null.shape[1] == 0:
        return FlangeDisclosure(tool, (), (), (), combos, markers)
    q = np.asarray(ms.q, dtype=float)
    T0 = tool_poses(problem, xv, q)
    R0 = T0[:, :3, :3]
    g = groups[idx]
    reg = g == "registration"
    # directions the tool-frame data alone leave open (registration held), then those that
    # need the registration to stay unseen (the base's pose traded against the geometry)
    local = _restricted(null, reg)

    def moves(basis: Array) -> tuple[Array, Array]:
        """Tool-frame translation and rotation (N, 3, k) per unit step of each direction."""
        h = 1e-3  # in column scales: 1 µm / 1 µrad
        dV = np.zeros((q.shape[0], 3, basis.shape[1]))
        dW = np.zeros_like(dV)
        for k in range(basis.shape[1]):
            step = np.zeros_like(xv)
            step[idx] = basis[:, k] * scales[cand] * h
            Tp, Tm = tool_poses(problem, xv + step, q), tool_poses(problem, xv - step, q)
            dp = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
            dR = np.einsum("nba,nbc->nac", R0, Tp[:, :3, :3] - Tm[:, :3, :3]) / (2 * h)
            dV[:, :, k] = np.einsum("nba,nb->na", R0, dp)
            w = 0.5 * (dR - np.transpose(dR, (0, 2, 1)))
            dW[:, :, k] = np.stack([w[:, 2, 1], w[:, 0, 2], w[:, 1, 0]], axis=1)
        return dV, dW

    tol = MOVE_TOLERANCE
    dV, dW = moves(local)
    translations, rotations = _span(dV, tol), _span(dW, tol)
    registration = tuple(c for c in combos if "T_tracker_base" in c)
    absorbed: list[str] = []
    weight = np.abs(null).max(axis=1) if null.size else np.zeros(idx.size)
    if translations or rotations:
        for grp in ("marker", "registration"):
            if np.any(weight[g == grp] > 0.05):
                absorbed.append(grp)
        if not absorbed:
            absorbed.append("geometry")
    if not translations and not rotations and registration:
        absorbed.append("registration")
    return FlangeDisclosure(tool, translations, rotations, tuple(absorbed), combos, markers)

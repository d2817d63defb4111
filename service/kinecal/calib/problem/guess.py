"""Closed-form starting values of a calibration problem: the registration ``T_tracker_base0``
(Kabsch on the nominal predictions) and the marker offsets in the tool frame (linear least
squares), and the check of a user-given marker guess. SI throughout (m).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..data.measurements import MeasurementSet
from ..errors import InvalidInput
from ..robot.model import RobotModel

Array = NDArray[np.float64]


def fit_rigid(a: Array, b: Array) -> Array:
    """Least-squares rigid transform T (4,4) with ``b ≈ T · a`` (Kabsch/Horn, SVD).

    Args:
        a: (N, 3) points in the source frame, m. b: (N, 3) the same points in the target frame.
    """
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    H = (a - ca).T @ (b - cb)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(Vt.T @ U.T))) or 1.0])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = cb - R @ ca
    return T


def _marker_lsq(T_bt: Array, y: Array, seen: NDArray[np.bool_]) -> Array:
    """Marker offsets p (k, 3) in the tool frame from base-frame points y (m, k, 3):
    ``y_jk = R_j p_k + t_j`` solved linearly per marker (T_bt: (m, 4, 4) tool poses)."""
    k = y.shape[1]
    out = np.zeros((k, 3))
    for jm in range(k):
        s = seen[:, jm]
        if not s.any():
            continue
        A = T_bt[s, :3, :3].reshape(-1, 3)
        rhs = (y[s, jm] - T_bt[s, :3, 3]).reshape(-1)
        out[jm] = np.linalg.lstsq(A, rhs, rcond=None)[0]
    return out


def initial_guesses(
    model: RobotModel,
    ms: MeasurementSet,
    *,
    registration: bool,
    estimate_markers: bool,
    marker_guess: Array | None,
    T_tracker_base_guess: Array | None,
) -> tuple[Array, Array, list[str]]:
    """Closed-form starting registration ``T_tracker_base0`` (4,4) and marker offsets (k, 3).

    Points in the tracker frame with an unknown registration: the registration from Kabsch on
    the nominal predictions, alternated with linear least squares for unknown marker offsets
    (converges in a few iterations for spread poses). Points in the base frame: markers by
    linear least squares, registration identity.
    """
    notes: list[str] = []
    T_bt = model.fk(ms.q)
    seen = ms.seen
    k = ms.n_markers
    y = np.where(seen[..., None], ms.points, 0.0)
    p = np.zeros((k, 3)) if marker_guess is None else np.array(marker_guess, float)
    T0: Array = np.eye(4) if T_tracker_base_guess is None else np.array(T_tracker_base_guess, float)
    need_T = ms.frame == "tracker" and T_tracker_base_guess is None
    need_p = marker_guess is None and estimate_markers
    if not need_T and need_p:
        yb = y if ms.frame == "base" else _transform(np.linalg.inv(T0), y)
        p = _marker_lsq(T_bt, yb, seen)
    elif need_T:
        prev = math.inf
        for _ in range(200):
            pred = np.einsum("mab,kb->mka", T_bt[:, :3, :3], p) + T_bt[:, None, :3, 3]
            T0 = fit_rigid(pred[seen], ms.points[seen])
            if not need_p:
                break
            yb = _transform(np.linalg.inv(T0), y)
            p = _marker_lsq(T_bt, yb, seen)
            pred = np.einsum("mab,kb->mka", T_bt[:, :3, :3], p) + T_bt[:, None, :3, 3]
            err = float(np.sqrt(np.mean(np.sum((_transform(T0, pred) - y)[seen] ** 2, -1))))
            if prev - err < 1e-12:
                break
            prev = err
        notes.append("initial T_tracker_base from the nominal predictions (Kabsch)")
    if need_p:
        notes.append("initial marker offsets by linear least squares on the nominal model")
    if not registration and ms.frame == "tracker" and T_tracker_base_guess is None:
        raise InvalidInput(
            "points are in the tracker frame: identify the registration (registration=True) or "
            "give T_tracker_base",
            loc=["error_model", "registration"],
        )
    return T0, p, notes


def _transform(T: NDArray[Any], y: Array) -> Array:
    out: Array = y @ T[:3, :3].T + T[:3, 3]
    return out


def marker_array(guess: Any, markers: Sequence[str]) -> Array:
    if isinstance(guess, Mapping):
        missing = [m for m in markers if m not in guess]
        if missing:
            raise InvalidInput(f"marker_guess lacks markers {missing}", loc=["marker_guess"])
        arr = np.array([guess[m] for m in markers], dtype=float)
    else:
        arr = np.array(guess, dtype=float)
        if arr.ndim == 1:
            arr = arr[None]
    if arr.shape != (len(markers), 3) or not np.all(np.isfinite(arr)):
        raise InvalidInput(
            f"marker_guess must be finite ({len(markers)}, 3) in m (tool frame), got {arr.shape}",
            loc=["marker_guess"],
        )
    return arr


def marker_rotation_guess(
    model: RobotModel, ms: MeasurementSet, T_tracker_base0: Array, oriented: Sequence[int]
) -> Array:
    """(o, 3, 3) starting rotations ``R_tool_marker`` of the oriented markers: the rotation
    nearest (chordal mean, SVD) to ``(R_meas_tool(q))ᵀ · R_measured`` over the poses with an
    orientation, on the nominal model and the starting registration."""
    rot = ms.rotations
    out = np.tile(np.eye(3), (len(oriented), 1, 1))
    if rot is None:
        return out
    R_mt = T_tracker_base0[:3, :3] @ model.fk(ms.q)[:, :3, :3]  # (m, 3, 3)
    have = ms.oriented
    for jo, jm in enumerate(oriented):
        s = have[:, jm]
        if not s.any():
            continue
        M = np.einsum("mba,mbc->ac", R_mt[s], rot[s, jm])
        U, _, Vt = np.linalg.svd(M)
        D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt))) or 1.0])
        out[jo] = U @ D @ Vt
    return out


def marker_rotations_given(
    given: Mapping[str, Any] | None, markers: Sequence[str], oriented: Sequence[int]
) -> dict[str, Array]:
    """{marker: (3, 3) rotation} from user-given marker rotations (3×3 matrices or
    roll-pitch-yaw in rad, URDF convention); only markers with measured orientations."""
    from ..data.orientation import check_rotations, rpy_matrices

    if not given:
        return {}
    if not isinstance(given, Mapping):
        raise InvalidInput("marker rotations must be {marker: rotation}", loc=["marker_rotations"])
    names = {markers[j] for j in oriented}
    unknown = sorted(set(given) - names)
    if unknown:
        raise InvalidInput(
            f"marker rotations for {unknown}: not markers with measured orientations "
            f"({sorted(names)})",
            loc=["marker_rotations", unknown[0]],
        )
    out: dict[str, Array] = {}
    for name, value in given.items():
        R = np.array(value, dtype=float)
        if R.shape == (3,):
            R = rpy_matrices(R)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise InvalidInput(
                f"rotation of marker {name!r} must be roll, pitch, yaw or a 3×3 matrix",
                loc=["marker_rotations", name],
            )
        out[name] = check_rotations(R, lambda _i, n=name: ["marker_rotations", n])
    return out

"""Measured orientations (6-DoF measurements): unit quaternions and roll-pitch-yaw angles to
rotation matrices and back, vectorised, and the checks a measured rotation must pass.

A 6-DoF tracker probe (T-Mac style) or a motion-capture rigid body reports the orientation of
the marker's own frame in the measurement frame as a unit quaternion ``(w, x, y, z)`` or as
roll-pitch-yaw angles in the URDF convention ``R = Rz(yaw) · Ry(pitch) · Rx(roll)`` (fixed axes
x, y, z). Inside kinecal an orientation is a 3×3 rotation matrix; NaN marks a pose (or marker)
without one. Angles here are rad.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InvalidInput

Array = NDArray[np.float64]

#: a quaternion's norm may differ from 1 by this much (a tracker writes 6-8 digits); it is
#: normalised. Anything further off is not a unit quaternion and is refused.
QUATERNION_NORM_TOLERANCE = 1e-3
#: largest ‖RᵀR − I‖ (max entry) of a rotation matrix given directly
ROTATION_TOLERANCE = 1e-6


def quaternion_matrix(quat: Array) -> Array:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) ordered ``(w, x, y, z)``."""
    q = np.asarray(quat, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_quaternion(R: Array) -> Array:
    """Unit quaternions (..., 4) ``(w, x, y, z)`` with ``w >= 0`` of rotation matrices (..., 3, 3)
    (Shepperd's method: the largest of the four squared components is taken first, so the
    result is accurate for every rotation). NaN matrices give NaN quaternions."""
    Ra = np.asarray(R, dtype=float)
    flat = Ra.reshape(-1, 3, 3)
    out = np.full((flat.shape[0], 4), np.nan)
    ok = np.isfinite(flat).all(axis=(1, 2))
    M = flat[ok]
    tr = np.trace(M, axis1=1, axis2=2)
    d = np.stack([tr, M[:, 0, 0], M[:, 1, 1], M[:, 2, 2]], axis=1)
    big = np.argmax(d, axis=1)
    q = np.empty((M.shape[0], 4))
    for c in range(4):
        sel = big == c
        S = M[sel]
        if not sel.any():
            continue
        if c == 0:
            s = 2 * np.sqrt(1 + tr[sel])
            v = [s / 4, (S[:, 2, 1] - S[:, 1, 2]) / s, (S[:, 0, 2] - S[:, 2, 0]) / s]
            v.append((S[:, 1, 0] - S[:, 0, 1]) / s)
        else:
            i, j, k = (c - 1, c % 3, (c + 1) % 3)
            s = 2 * np.sqrt(1 + S[:, i, i] - S[:, j, j] - S[:, k, k])
            comp = np.empty((4, S.shape[0]))
            comp[0] = (S[:, k, j] - S[:, j, k]) / s
            comp[1 + i] = s / 4
            comp[1 + j] = (S[:, j, i] + S[:, i, j]) / s
            comp[1 + k] = (S[:, k, i] + S[:, i, k]) / s
            v = list(comp)
        q[sel] = np.stack(v, axis=1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    out[ok] = q
    return out.reshape(*Ra.shape[:-2], 4)


def rpy_matrices(rpy: Array) -> Array:
    """Rotation matrices (..., 3, 3) of roll-pitch-yaw angles (..., 3), rad, URDF convention
    ``Rz(yaw) · Ry(pitch) · Rx(roll)``."""
    a = np.asarray(rpy, dtype=float)
    cr, sr = np.cos(a[..., 0]), np.sin(a[..., 0])
    cp, sp = np.cos(a[..., 1]), np.sin(a[..., 1])
    cy, sy = np.cos(a[..., 2]), np.sin(a[..., 2])
    R = np.empty((*a.shape[:-1], 3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def normalised_quaternions(quat: Array, where: Any) -> Array:
    """Unit quaternions (..., 4) from measured ones: each norm within
    :data:`QUATERNION_NORM_TOLERANCE` of 1 is normalised, anything else is refused naming
    ``where(index)`` (a callable giving the location list of the first bad entry)."""
    q = np.asarray(quat, dtype=float)
    norm = np.linalg.norm(q, axis=-1)
    bad = np.abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE
    if bad.any():
        idx = tuple(int(v) for v in np.argwhere(bad)[0])
        raise InvalidInput(
            f"orientation quaternion has norm {norm[idx]:.6g}; a unit quaternion (w, x, y, z) "
            f"has norm 1 (tolerance {QUATERNION_NORM_TOLERANCE:g})",
            loc=where(idx),
        )
    exact = np.abs(norm - 1.0) <= 1e-12
    out: Array = np.where(exact[..., None], q, q / norm[..., None])
    return out


def check_rotations(R: Array, where: Any) -> Array:
    """``R`` (..., 3, 3) re-orthonormalised (nearest rotation, SVD) after checking that every
    finite matrix is a rotation within :data:`ROTATION_TOLERANCE` (orthonormal, det +1); NaN
    matrices stay NaN. ``where(index)`` gives the location of the first bad one."""
    Ra = np.array(R, dtype=float)
    flat = Ra.reshape(-1, 3, 3)
    ok = np.isfinite(flat).all(axis=(1, 2))
    M = flat[ok]
    if M.size:
        err = np.abs(np.swapaxes(M, 1, 2) @ M - np.eye(3)).max(axis=(1, 2))
        det = np.linalg.det(M)
        bad = (err > ROTATION_TOLERANCE) | (det < 0)
        if bad.any():
            b = int(np.flatnonzero(bad)[0])
            flat_index = int(np.flatnonzero(ok)[b])
            idx = tuple(int(v) for v in np.unravel_index(flat_index, Ra.shape[:-2]))
            raise InvalidInput(
                f"orientation is not a rotation matrix (max |RᵀR − I| = {err[b]:.3g}, "
                f"det = {det[b]:.6g})",
                loc=where(idx),
            )
        U, _, Vt = np.linalg.svd(M)
        flat[ok] = U @ Vt
    return flat.reshape(Ra.shape)


def rotation_error(R_model: Array, R_measured: Array) -> Array:
    """Rotation error vectors (..., 3), rad, model relative to measured, in the measurement
    frame: ``½ Σ_i a_i × b_i`` with ``a_i``, ``b_i`` the columns of the measured and the model
    rotation. It is ``sin(θ) · u`` for ``R_model = exp(θ [u]×) · R_measured``: the rotation
    vector to first order."""
    A = np.asarray(R_measured, dtype=float)
    B = np.asarray(R_model, dtype=float)
    out: Array = 0.5 * np.cross(A, B, axisa=-2, axisb=-2, axisc=-1).sum(axis=-2)
    return out

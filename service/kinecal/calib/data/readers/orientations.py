"""Measured orientations (6-DoF readings) in incoming files: the shared parts of the kinecal
CSV's orientation columns and the JSON records' ``orientations``.

An orientation is the rotation of a marker's own frame in the measurement frame, given as a
unit quaternion ``(w, x, y, z)`` or as roll-pitch-yaw angles in the URDF convention
``R = Rz(yaw) · Ry(pitch) · Rx(roll)``, in degrees or radians as the name says (``roll_deg``,
``rpy_rad``). Its σ is always in degrees (``sigma_rot_deg``), as a point's is always in mm.
Inside, orientations are unit quaternions and σ's are rad (see
:class:`~kinecal.calib.data.measurements.MeasurementSet`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ...errors import InvalidInput
from ..orientation import QUATERNION_NORM_TOLERANCE, matrix_quaternion, rpy_matrices

#: ``qw`` / ``<marker>_qw`` ... (group 1: the marker or None, group 2: the component)
QUATERNION_COLUMN = re.compile(r"^(?:(.+)_)?q([wxyz])$")
#: ``roll_deg`` / ``<marker>_pitch_rad`` ... (marker or None, angle, unit)
RPY_COLUMN = re.compile(r"^(?:(.+)_)?(roll|pitch|yaw)_(deg|rad)$")
#: ``sigma_rot_deg`` / ``<marker>_sigma_rot_deg`` (marker or None)
SIGMA_ROT_COLUMN = re.compile(r"^(?:(.+)_)?sigma_rot_deg$")

QUATERNION_PARTS = ("w", "x", "y", "z")
RPY_PARTS = ("roll", "pitch", "yaw")
#: rad per unit of roll-pitch-yaw angles
RPY_SCALE = {"deg": math.pi / 180.0, "rad": 1.0}

_RAD2DEG = 180.0 / math.pi


def rad_of_deg(deg: NDArray[np.float64]) -> NDArray[np.float64]:
    """Degrees to rad, an inverse of ``numpy.degrees``: ``deg / (180/π)``, moved by one ulp when
    that is what ``numpy.degrees`` maps onto ``deg``. So a σ read from a CSV writes back
    (:meth:`MeasurementSet.to_csv`) to the same text, and a σ written reads back to the same
    bits unless ``numpy.degrees`` maps a neighbouring float onto the same value (about one in
    ten arbitrary floats; values that came from degrees are always kept)."""
    d = np.asarray(deg, dtype=float)
    r = d / _RAD2DEG
    for toward in (np.inf, -np.inf):
        other = np.nextafter(r, toward)
        r = np.where((r * _RAD2DEG != d) & (other * _RAD2DEG == d), other, r)
    out: NDArray[np.float64] = r
    return out


def quaternion_norm_error(values: NDArray[np.float64]) -> str | None:
    """Why ``values`` (w, x, y, z) is not a unit quaternion, or None when its norm is within
    the tolerance of 1 (the set normalises it)."""
    norm = float(np.linalg.norm(values))
    if abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE:
        return None
    return (
        f"the quaternion (w, x, y, z) has norm {norm:.6g}; a unit quaternion has norm 1 "
        f"(tolerance {QUATERNION_NORM_TOLERANCE:g})"
    )


def rpy_quaternions(rpy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit quaternions (..., 4), ``w >= 0``, of roll-pitch-yaw angles (..., 3) in rad (URDF
    convention); NaN angles give NaN quaternions."""
    a = np.asarray(rpy, dtype=float)
    out: NDArray[np.float64] = matrix_quaternion(rpy_matrices(a))
    return out


def fill_unused_sigma(
    sigma_deg: NDArray[np.float64], missing: Callable[[], InvalidInput]
) -> NDArray[np.float64]:
    """(m, k) rotation σ's in degrees with NaN where no σ was given because the marker has no
    orientation there: each NaN takes the first σ of its pose, else the first of the set (the
    value is never used, but a set's σ's are all positive). ``missing()`` is raised when no σ
    is given at all."""
    s = np.array(sigma_deg, dtype=float)
    given = ~np.isnan(s)
    if not given.any():
        raise missing()
    first = s[given][0]
    for i in range(s.shape[0]):
        row = s[i]
        if np.isnan(row).any():
            have = row[~np.isnan(row)]
            row[np.isnan(row)] = have[0] if have.size else first
    return s


def orientation_sigma_error(
    oriented: NDArray[np.bool_], sigma_deg: NDArray[np.float64]
) -> tuple[int, int] | None:
    """The first (pose, marker) with an orientation but no σ, or None."""
    bad = oriented & np.isnan(sigma_deg)
    if not bad.any():
        return None
    i, j = (int(v) for v in np.argwhere(bad)[0])
    return i, j

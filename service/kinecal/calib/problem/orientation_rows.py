"""The residual rows of measured orientations (6-DoF measurements).

For a marker whose frame orientation ``A`` (3×3, measurement frame) was measured, the model's
rotation ``B`` of the same frame gives three rows, the rotation error vector
``r = ½ Σ_i a_i × b_i`` (rad; a_i, b_i the columns), equal to ``sin θ · u`` for
``B = exp(θ [u]×) · A``. Its derivative is ``δr = ½ Σ_i a_i × δb_i`` with ``δb_i = ω × b_i``
(:meth:`~.residuals.ChainEvaluator.jacobian_axes`); at ``A = B`` it is ``δr = ω``.

Rows follow the point rows, pose-major, then oriented marker, then axis (x, y, z of the
measurement frame). Weights are ``1/σ_rot`` times the factor that normalises the point weights
(``1/σ`` to RMS 1), so a weighted rotation row counts like a point row of the same number of
standard deviations, and the weighted cost stays in m² (a rotation of one σ_rot costs what a
point error of one σ does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..data.measurements import MeasurementSet
from ..data.orientation import rotation_error

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class OrientationRows:
    """Layout and weights of the orientation rows of one measurement set.

    Attributes:
        markers: (o,) indices (into the set's markers) of the oriented markers.
        measured: (m, o, 3, 3) measured rotations, identity where none was measured.
        rows: (R_o,) flat indices into (m, o, 3) of the measured rows.
        wgrid: (m, o, 3) weight of each row, 0 where none was measured.
        weights: (R_o,) weights of the measured rows.
        factor: the point weights' normalising factor (weights = factor / σ_rot).
    """

    markers: tuple[int, ...]
    measured: Array
    rows: NDArray[np.int64]
    wgrid: Array
    weights: Array
    factor: float

    @property
    def n_rows(self) -> int:
        return int(self.rows.size)

    def row_pose(self) -> NDArray[np.int64]:
        """(R_o,) pose index of each row."""
        out: NDArray[np.int64] = self.rows // (3 * len(self.markers))
        return out

    def row_marker(self) -> NDArray[np.int64]:
        """(R_o,) marker index (into the set's markers) of each row."""
        return np.asarray(self.markers, dtype=np.int64)[(self.rows // 3) % len(self.markers)]

    def row_axis(self) -> NDArray[np.int64]:
        """(R_o,) 3 + the axis of each row: rotation about x (3), y (4), z (5)."""
        out: NDArray[np.int64] = 3 + self.rows % 3
        return out

    def at(self, ms: MeasurementSet) -> OrientationRows | None:
        """The same markers and weighting factor for another set (validation); None when it
        has no orientations."""
        return orientation_rows(ms, self.factor, self.markers)

    def residuals(self, D: Array) -> Array:
        """(S, R_o) rotation error rows of model rotations ``D`` (S, m, o, 3, 3), rad."""
        S = D.shape[0]
        r = rotation_error(D, self.measured[None]).reshape(S, -1)
        out: Array = r[:, self.rows]
        return out

    def errors(self, D: Array) -> Array:
        """(m, o, 3) rotation errors of model rotations ``D`` (m, o, 3, 3), NaN where none
        was measured, rad."""
        r = rotation_error(D, self.measured)
        out: Array = np.where(self.wgrid > 0, r, np.nan)
        return out

    def jacobian(self, JD: Array) -> Array:
        """(R_o, c) derivatives of the rows from the axis derivatives ``JD`` (m, o, 3, 3, c)
        (vector, axis, column): ``½ Σ_i a_i × δb_i``."""
        return rows_jacobian(JD, self.measured)[self.rows]


def rows_jacobian(JD: Array, A: Array) -> Array:
    """(m·o·3, c) ``½ Σ_i a_i × δb_i`` for axis derivatives ``JD`` (m, o, 3, 3, c) and measured
    rotations ``A`` (m, o, 3, 3)."""
    a0, a1, a2 = (A[:, :, i, :, None] for i in range(3))  # (m, o, 3 axis, 1)
    d0, d1, d2 = JD[:, :, 0], JD[:, :, 1], JD[:, :, 2]  # (m, o, 3 axis, c)
    out = 0.5 * np.stack(
        [
            (a1 * d2 - a2 * d1).sum(axis=2),
            (a2 * d0 - a0 * d2).sum(axis=2),
            (a0 * d1 - a1 * d0).sum(axis=2),
        ],
        axis=2,
    )  # (m, o, 3, c)
    return (
        out.reshape(-1, JD.shape[-1])
        if out.size
        else np.zeros((out.shape[0] * out.shape[1] * 3, JD.shape[-1]))
    )


def orientation_rows(
    ms: MeasurementSet, factor: float, markers: tuple[int, ...] | None = None
) -> OrientationRows | None:
    """The orientation rows of ``ms`` (None for a set without orientations), weights
    ``factor / σ_rot``; ``markers`` the oriented markers (default: those with at least one
    orientation in ``ms``)."""
    if ms.orientations is None or ms.sigma_rotation is None:
        return None
    oriented = ms.oriented
    if markers is None:
        markers = tuple(int(j) for j in np.flatnonzero(oriented.any(axis=0)))
    if not markers:
        return None
    sel = list(markers)
    have = oriented[:, sel]  # (m, o)
    rot = ms.rotations
    assert rot is not None
    measured = np.where(have[..., None, None], np.nan_to_num(rot[:, sel]), np.eye(3))
    w = np.where(have, factor / ms.sigma_rotation[:, sel], 0.0)
    wgrid = np.repeat(w[..., None], 3, axis=2)
    rows = np.flatnonzero(wgrid.reshape(-1) > 0)
    for arr in (measured, wgrid, rows):
        arr.flags.writeable = False
    weights = wgrid.reshape(-1)[rows]
    weights.flags.writeable = False
    return OrientationRows(tuple(markers), measured, rows, wgrid, weights, factor)

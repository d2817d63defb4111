"""Measured marker positions at commanded joint configurations.

A :class:`MeasurementSet` is what a laser tracker (or a simulation) delivers: for each of ``m``
poses the joint values ``q`` and the position of each of ``k`` markers (SMRs) on the tool,
expressed either in the robot base frame (``frame="base"``) or in the tracker's own frame
(``frame="tracker"``; a registration ``T_tracker_base`` is then identified with the robot).

Everything inside is SI: joint values in rad (revolute) or m (prismatic), points in m, ``sigma``
in m (per-axis standard deviation of each point). A marker that was not seen in a pose (beam
lost) is NaN in ``points``.

6-DoF measurements (a tracker probe, a motion-capture rigid body) add the orientation of each
marker's frame in the measurement frame: ``orientations`` (m, k, 4) unit quaternions, NaN where
a marker reported no orientation (:attr:`MeasurementSet.rotations` gives matrices), weighted
against the points by ``sigma_rotation`` (m, k), the per-axis standard deviation of the rotation
in rad. A set with orientations always carries both σ's: without them rotation (rad) and
position (m) residuals cannot be weighed against each other.

Sets are validated once, at creation, and then immutable (arrays are read-only).

The kinecal CSV, JSON records and tracker files are read by :mod:`kinecal.calib.data.readers`
(one tokenizer, one number parser, one rule for missing readings); :meth:`MeasurementSet.to_csv`
writes the kinecal CSV.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..arrays import read_only
from ..errors import InvalidInput
from ..units import angle_scale, length_scale
from .measurement_checks import (
    DEFAULT_MARKER,
    duplicates,
    joint_array,
    marker_names,
    orientation_arrays,
    point_array,
    pose_ids_checked,
    quaternion_lists,
    seen_points,
    seen_warnings,
    sigma_array,
)
from .orientation import quaternion_matrix

Frame = Literal["base", "tracker"]
FRAMES: tuple[str, ...] = ("base", "tracker")


@dataclass(frozen=True, eq=False)
class MeasurementSet:
    """Validated measurements (SI). Build with :meth:`create`, :meth:`from_dict` or a reader of
    :mod:`kinecal.calib.data.readers`, never with the bare constructor.

    Attributes:
        joint_names: names of the ``n`` joints, the column order of ``q``.
        q: (m, n) joint values, rad (revolute) or m (prismatic).
        markers: names of the ``k`` markers.
        points: (m, k, 3) marker positions in ``frame``, m; NaN where a marker was not seen.
        sigma: (m, k) per-axis standard deviation of each point, m; or None (unweighted).
        frame: ``"base"`` (points in the robot base frame) or ``"tracker"`` (tracker frame).
        pose_ids: (m,) unique pose identifiers.
        warnings: things noticed while reading (lost beams, ...).
        orientations: (m, k, 4) unit quaternions ``(w, x, y, z)``, ``w >= 0``, of each marker's
            frame in ``frame`` (6-DoF measurements), NaN where none was reported; None for a
            set of points only. :attr:`rotations` gives them as matrices.
        sigma_rotation: (m, k) per-axis σ of each orientation, rad; None without orientations.
    """

    joint_names: tuple[str, ...]
    q: NDArray[np.float64]
    markers: tuple[str, ...]
    points: NDArray[np.float64]
    sigma: NDArray[np.float64] | None
    frame: Frame
    pose_ids: tuple[str, ...]
    warnings: tuple[str, ...] = field(default=())
    orientations: NDArray[np.float64] | None = field(default=None)
    sigma_rotation: NDArray[np.float64] | None = field(default=None)

    # ------------------------------------------------------------------ construction
    @classmethod
    def create(
        cls,
        joint_names: Sequence[str],
        q: ArrayLike,
        points: ArrayLike,
        *,
        frame: str,
        markers: Sequence[str] | None = None,
        sigma: ArrayLike | float | None = None,
        pose_ids: Sequence[str] | None = None,
        warnings: Iterable[str] = (),
        orientations: ArrayLike | None = None,
        sigma_rotation: ArrayLike | float | None = None,
    ) -> MeasurementSet:
        """Validate and freeze a measurement set (all arguments SI).

        Args:
            joint_names: n joint names (unique).
            q: (m, n) joint values, rad / m; finite.
            points: (m, k, 3) or (m, 3) (one marker) positions, m; NaN = marker not seen (all
                three coordinates NaN), never ±inf.
            frame: ``"base"`` or ``"tracker"``.
            markers: k marker names (default ``("marker",)`` for one marker, ``m1..mk``).
            sigma: per-axis σ in m: scalar, (m,), or (m, k); positive and finite; None = equal.
            pose_ids: m unique ids (default ``"1".."m"``).
            orientations: (m, k, 3, 3) rotation matrices or (m, k, 4) unit quaternions
                ``(w, x, y, z)`` of each marker's frame in ``frame`` ((m, 3, 3) / (m, 4) for one
                marker); NaN where no orientation was reported; only where the point was seen.
                Needs ``sigma`` and ``sigma_rotation``.
            sigma_rotation: per-axis σ of the orientations in rad: scalar, (m,) or (m, k).
        """
        names = tuple(str(n) for n in joint_names)
        if len(names) == 0:
            raise InvalidInput("at least one joint name is required", loc=["joint_names"])
        dup = duplicates(names)
        if dup:
            raise InvalidInput(f"duplicate joint names {dup}", loc=["joint_names"])
        if frame not in FRAMES:
            raise InvalidInput(f"frame must be one of {list(FRAMES)}, got {frame!r}", loc=["frame"])
        qa = joint_array(q, names)
        m = qa.shape[0]
        pa = point_array(points, m)
        mk = marker_names(markers, pa.shape[1])
        seen = seen_points(pa, mk)
        ids = pose_ids_checked(pose_ids, m)
        sg = None if sigma is None else read_only(sigma_array(sigma, m, mk))
        rot, sr = orientation_arrays(orientations, sigma_rotation, seen, mk, sg is not None)
        return cls(
            joint_names=names,
            q=read_only(qa),
            markers=mk,
            points=read_only(pa),
            sigma=sg,
            frame=cast(Frame, frame),
            pose_ids=ids,
            warnings=tuple(dict.fromkeys([*warnings, *seen_warnings(seen, ids, mk)])),
            orientations=rot,
            sigma_rotation=sr,
        )

    # ------------------------------------------------------------------ properties
    @property
    def n_poses(self) -> int:
        """Number of poses m."""
        return int(self.q.shape[0])

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return int(self.q.shape[1])

    @property
    def n_markers(self) -> int:
        """Number of markers k."""
        return int(self.points.shape[1])

    @property
    def seen(self) -> NDArray[np.bool_]:
        """(m, k) True where the marker was measured."""
        return ~np.isnan(self.points[:, :, 0])

    @property
    def n_points(self) -> int:
        """Number of measured points (seen pose × marker pairs)."""
        return int(self.seen.sum())

    @property
    def oriented(self) -> NDArray[np.bool_]:
        """(m, k) True where an orientation was measured (all False for a set of points)."""
        if self.orientations is None:
            return np.zeros(self.points.shape[:2], dtype=bool)
        return ~np.isnan(self.orientations[:, :, 0])

    @property
    def rotations(self) -> NDArray[np.float64] | None:
        """(m, k, 3, 3) the orientations as rotation matrices (NaN where none), or None."""
        if self.orientations is None:
            return None
        return quaternion_matrix(self.orientations)

    @property
    def n_orientations(self) -> int:
        """Number of measured orientations (pose × marker pairs)."""
        return int(self.oriented.sum())

    def __len__(self) -> int:
        return self.n_poses

    # ------------------------------------------------------------------ derived sets
    def subset(self, indices: Sequence[int] | NDArray[np.integer[Any]]) -> MeasurementSet:
        """The poses at ``indices`` (in that order), re-validated."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < -self.n_poses or idx.max() >= self.n_poses):
            raise InvalidInput(f"pose index out of range 0..{self.n_poses - 1}", loc=["indices"])

        def rows(a: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
            return None if a is None else a[idx]

        return self.replaced(
            q=self.q[idx],
            points=self.points[idx],
            sigma=rows(self.sigma),
            pose_ids=[self.pose_ids[int(i)] for i in idx],
            orientations=rows(self.orientations),
            sigma_rotation=rows(self.sigma_rotation),
            warnings=(),  # the subset's own (lost readings) are found again
        )

    def replaced(self, **changes: Any) -> MeasurementSet:
        """The same set with the :meth:`create` arguments ``changes`` (SI) in place of its own,
        re-validated: e.g. ``replaced(orientations=None, sigma_rotation=None)`` (the points
        alone) or ``replaced(q=...)``."""
        fields: dict[str, Any] = {
            "joint_names": self.joint_names, "q": self.q, "points": self.points,
            "frame": self.frame, "markers": self.markers, "sigma": self.sigma,
            "pose_ids": self.pose_ids, "warnings": self.warnings,
            "orientations": self.orientations, "sigma_rotation": self.sigma_rotation,
        }  # fmt: skip
        unknown = sorted(set(changes) - set(fields))
        if unknown:
            raise InvalidInput(f"unknown measurement set fields {unknown}", loc=[unknown[0]])
        fields.update(changes)
        names, q, points = fields.pop("joint_names"), fields.pop("q"), fields.pop("points")
        return MeasurementSet.create(names, q, points, **fields)

    def reorder_joints(self, joint_names: Sequence[str]) -> MeasurementSet:
        """The same set with the joint columns in the order ``joint_names`` (same names)."""
        names = tuple(joint_names)
        if names == self.joint_names:
            return self
        if sorted(names) != sorted(self.joint_names):
            raise InvalidInput(
                f"joint names {list(self.joint_names)} do not match {list(names)}",
                loc=["joint_names"],
            )
        perm = [self.joint_names.index(n) for n in names]
        return self.replaced(joint_names=names, q=self.q[:, perm])

    # ------------------------------------------------------------------ hashing, dicts
    def sha256(self) -> str:
        """Content hash (hex) of the SI arrays, the names, the frame and the pose ids.

        Independent of how the set was read (CSV units, column order of markers is kept);
        NaN is hashed canonically. ``warnings`` are not part of the content. Orientations (and
        their σ) are hashed only when present, so a set of points keeps its hash.
        """
        h = hashlib.sha256()
        h.update(b"kinecal.MeasurementSet.v1\0")
        for part in (self.joint_names, self.markers, self.pose_ids, (self.frame,)):
            h.update("\x1f".join(part).encode())
            h.update(b"\0")
        h.update(np.ascontiguousarray(self.q, dtype="<f8").tobytes())
        pts = np.where(np.isnan(self.points), np.nan, self.points).astype("<f8")
        h.update(np.ascontiguousarray(pts).tobytes())
        if self.sigma is None:
            h.update(b"nosigma")
        else:
            h.update(np.ascontiguousarray(self.sigma, dtype="<f8").tobytes())
        if self.orientations is not None and self.sigma_rotation is not None:
            h.update(b"orientations")
            rot = np.where(np.isnan(self.orientations), np.nan, self.orientations)  # one NaN
            h.update(np.ascontiguousarray(rot, dtype="<f8").tobytes())
            h.update(np.ascontiguousarray(self.sigma_rotation, dtype="<f8").tobytes())
        return h.hexdigest()

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict, SI units (``length_unit: "m"``, ``angle_unit: "rad"``); NaN → None."""
        pts: list[list[list[float | None]]] = [
            [[None if math.isnan(v) else float(v) for v in p] for p in pose]
            for pose in self.points.tolist()
        ]
        return {
            "joint_names": list(self.joint_names),
            "markers": list(self.markers),
            "frame": self.frame,
            "length_unit": "m",
            "angle_unit": "rad",
            "pose_ids": list(self.pose_ids),
            "q": self.q.tolist(),
            "points": pts,
            "sigma": None if self.sigma is None else self.sigma.tolist(),
            "warnings": list(self.warnings),
            **self._orientation_dict(),
        }

    def _orientation_dict(self) -> dict[str, Any]:
        """``orientations`` as unit quaternions (w, x, y, z), None where not measured, and
        ``sigma_rotation`` in rad; nothing for a set of points."""
        if self.orientations is None or self.sigma_rotation is None:
            return {}
        quat = self.orientations
        return {
            "orientations": [
                [None if math.isnan(qq[0]) else [float(v) for v in qq] for qq in pose]
                for pose in quat.tolist()
            ],
            "sigma_rotation": self.sigma_rotation.tolist(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> MeasurementSet:
        """Inverse of :meth:`to_dict` (the dict must say ``length_unit: "m"``,
        ``angle_unit: "rad"``)."""
        if not isinstance(d, Mapping):
            raise InvalidInput("measurement set must be an object", loc=[])
        for key in ("joint_names", "q", "points", "frame"):
            if key not in d:
                raise InvalidInput(f"missing field {key!r}", loc=[key])
        lu = length_scale(d.get("length_unit"), loc=["length_unit"])
        au = angle_scale(d.get("angle_unit"), loc=["angle_unit"])
        if lu != 1.0 or au != 1.0:
            raise InvalidInput(
                "a serialised measurement set is SI (length_unit 'm', angle_unit 'rad')",
                loc=["length_unit"],
            )
        pts = np.array(
            [[[np.nan if v is None else v for v in p] for p in pose] for pose in d["points"]],
            dtype=np.float64,
        )
        return cls.create(
            d["joint_names"],
            d["q"],
            pts,
            frame=d["frame"],
            markers=d.get("markers"),
            sigma=d.get("sigma"),
            pose_ids=d.get("pose_ids"),
            warnings=d.get("warnings", ()),
            orientations=quaternion_lists(d.get("orientations")),
            sigma_rotation=d.get("sigma_rotation"),
        )

    # ------------------------------------------------------------------ CSV
    def to_csv(
        self,
        *,
        length_unit: str,
        angle_unit: str,
        joint_kinds: Sequence[str] | None = None,
    ) -> str:
        """Write the CSV format (``pose_id``, joints, points, ``sigma_mm`` if σ is known; with
        orientations also the quaternion columns ``qw, qx, qy, qz`` (``<marker>_qw`` ... for
        several markers) and ``sigma_rot_deg``).

        Lost markers are written as empty cells. Values are written with 17 significant digits,
        so ``readers.read_kinecal_csv(to_csv(...))`` reproduces the set to the last bit up to
        unit rounding.
        """
        ascale = angle_scale(angle_unit, loc=["angle_unit"])
        lscale = length_scale(length_unit, loc=["length_unit"])
        kinds = tuple(joint_kinds) if joint_kinds is not None else ("revolute",) * self.n_joints
        single = self.n_markers == 1 and self.markers[0] == DEFAULT_MARKER
        header = ["pose_id", *self.joint_names]
        for mname in self.markers:
            header += list("xyz") if single else [f"{mname}_{a}" for a in "xyz"]
        per_marker_sigma = False
        if self.sigma is not None:
            per_marker_sigma = bool(np.any(self.sigma != self.sigma[:, :1]))
            if per_marker_sigma:
                header += [f"{mname}_sigma_mm" for mname in self.markers]
            else:
                header.append("sigma_mm")
        header += self._orientation_header(single)
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(header)

        def f(v: float) -> str:
            return "" if math.isnan(v) else format(v, ".17g")

        for i in range(self.n_poses):
            row = [self.pose_ids[i]]
            row += [
                f(self.q[i, j] / (lscale if kinds[j] == "prismatic" else ascale))
                for j in range(self.n_joints)
            ]
            for jm in range(self.n_markers):
                row += [f(v / lscale) for v in self.points[i, jm]]
            if self.sigma is not None:
                if per_marker_sigma:
                    row += [f(s * 1e3) for s in self.sigma[i]]
                else:
                    row.append(f(self.sigma[i, 0] * 1e3))
            row += self._orientation_cells(i, f)
            w.writerow(row)
        return out.getvalue()

    def _orientation_header(self, single: bool) -> list[str]:
        """CSV columns of the orientations: quaternions per marker, then σ in degrees (one
        column when every marker of a row has the same σ)."""
        if self.orientations is None or self.sigma_rotation is None:
            return []
        cols = [("" if single else f"{mname}_") + f"q{a}" for mname in self.markers for a in "wxyz"]
        if np.any(self.sigma_rotation != self.sigma_rotation[:, :1]):
            return cols + [f"{mname}_sigma_rot_deg" for mname in self.markers]
        return [*cols, "sigma_rot_deg"]

    def _orientation_cells(self, i: int, f: Any) -> list[str]:
        """The orientation cells of pose ``i`` (empty cells where none was measured)."""
        if self.orientations is None or self.sigma_rotation is None:
            return []
        quat = self.orientations[i]
        cells = [f(float(v)) for qq in quat for v in qq]
        sr = np.degrees(self.sigma_rotation[i])
        if np.any(self.sigma_rotation != self.sigma_rotation[:, :1]):
            return cells + [f(float(v)) for v in sr]
        return [*cells, f(float(sr[0]))]

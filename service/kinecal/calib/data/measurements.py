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
import re
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidInput
from ..units import angle_scale, length_scale
from .orientation import (
    check_rotations,
    matrix_quaternion,
    normalised_quaternions,
    quaternion_matrix,
)

Frame = Literal["base", "tracker"]
FRAMES: tuple[str, ...] = ("base", "tracker")
DEFAULT_MARKER = "marker"
_NAME_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a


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
        dup = _duplicates(names)
        if dup:
            raise InvalidInput(f"duplicate joint names {dup}", loc=["joint_names"])
        if frame not in FRAMES:
            raise InvalidInput(f"frame must be one of {list(FRAMES)}, got {frame!r}", loc=["frame"])
        qa = _joint_array(q, names)
        m = qa.shape[0]
        pa = _point_array(points, m)
        mk = _marker_names(markers, pa.shape[1])
        seen = _seen(pa, mk)
        ids = _pose_ids(pose_ids, m)
        sg = None if sigma is None else _readonly(_sigma_array(sigma, m, mk))
        rot, sr = _orientation_arrays(orientations, sigma_rotation, seen, mk, sg is not None)
        return cls(
            joint_names=names,
            q=_readonly(qa),
            markers=mk,
            points=_readonly(pa),
            sigma=sg,
            frame=cast(Frame, frame),
            pose_ids=ids,
            warnings=tuple(dict.fromkeys([*warnings, *_seen_warnings(seen, ids, mk)])),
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
        return MeasurementSet.create(
            self.joint_names,
            self.q[idx],
            self.points[idx],
            frame=self.frame,
            markers=self.markers,
            sigma=None if self.sigma is None else self.sigma[idx],
            pose_ids=[self.pose_ids[int(i)] for i in idx],
            orientations=None if self.orientations is None else self.orientations[idx],
            sigma_rotation=None if self.sigma_rotation is None else self.sigma_rotation[idx],
        )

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
        return MeasurementSet.create(
            names,
            self.q[:, perm],
            self.points,
            frame=self.frame,
            markers=self.markers,
            sigma=self.sigma,
            pose_ids=self.pose_ids,
            warnings=self.warnings,
            orientations=self.orientations,
            sigma_rotation=self.sigma_rotation,
        )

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
            orientations=_quaternion_lists(d.get("orientations")),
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


def _duplicates(names: Sequence[str]) -> list[str]:
    """The names that occur more than once, sorted (linear in the number of names)."""
    return sorted(n for n, c in Counter(names).items() if c > 1)


def _joint_array(q: ArrayLike, names: tuple[str, ...]) -> NDArray[np.float64]:
    """``q`` as a finite (m, n) array, m >= 1."""
    try:
        qa = np.array(q, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"q is not numeric: {exc}", loc=["q"]) from None
    if qa.ndim == 1 and len(names) == 1:
        qa = qa[:, None]
    if qa.ndim != 2:
        raise InvalidInput(f"q must be (m, n), got shape {qa.shape}", loc=["q"])
    m, n = qa.shape
    if n != len(names):
        raise InvalidInput(f"q has {n} columns but {len(names)} joint names were given", loc=["q"])
    if m == 0:
        raise InvalidInput("a measurement set needs at least one pose", loc=["q"])
    bad = np.argwhere(~np.isfinite(qa))
    if bad.size:
        i, j = (int(v) for v in bad[0])
        raise InvalidInput(
            f"joint value of pose {i} joint {names[j]!r} is not finite ({qa[i, j]})",
            loc=["q", i, names[j]],
        )
    return qa


def _point_array(points: ArrayLike, m: int) -> NDArray[np.float64]:
    """``points`` as an (m, k, 3) array, k >= 1 ((m, 3) is one marker)."""
    try:
        pa = np.array(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"points are not numeric: {exc}", loc=["points"]) from None
    if pa.ndim == 2:
        pa = pa[:, None, :]
    if pa.ndim != 3 or pa.shape[0] != m or pa.shape[2] != 3:
        raise InvalidInput(
            f"points must be (m, k, 3) with m = {m}, got shape {pa.shape}", loc=["points"]
        )
    if pa.shape[1] == 0:
        raise InvalidInput("at least one marker is required", loc=["points"])
    return pa


def _marker_names(markers: Sequence[str] | None, k: int) -> tuple[str, ...]:
    if markers is None:
        markers = (DEFAULT_MARKER,) if k == 1 else tuple(f"m{i + 1}" for i in range(k))
    mk = tuple(str(s) for s in markers)
    if len(mk) != k:
        raise InvalidInput(f"{len(mk)} marker names for {k} markers in points", loc=["markers"])
    dupm = _duplicates(mk)
    if dupm:
        raise InvalidInput(f"duplicate marker names {dupm[:50]}", loc=["markers"])
    for s in mk:
        if not _NAME_RE.match(s):
            raise InvalidInput(f"marker name {s!r} must match {_NAME_RE.pattern}", loc=["markers"])
    return mk


def _seen(pa: NDArray[np.float64], mk: tuple[str, ...]) -> NDArray[np.bool_]:
    """(m, k) True where a marker was seen; ±inf and partly NaN points are errors."""
    if np.isinf(pa).any():
        i, j, a = (int(v) for v in np.argwhere(np.isinf(pa))[0])
        raise InvalidInput(
            f"point of pose {i} marker {mk[j]!r} is infinite", loc=["points", i, mk[j], "xyz"[a]]
        )
    nan = np.isnan(pa)
    partial = nan.any(axis=2) & ~nan.all(axis=2)
    if partial.any():
        i, j = (int(v) for v in np.argwhere(partial)[0])
        raise InvalidInput(
            f"point of pose {i} marker {mk[j]!r} is partly NaN; a lost marker has all three "
            "coordinates NaN",
            loc=["points", i, mk[j]],
        )
    seen: NDArray[np.bool_] = np.asarray(~nan.all(axis=2))
    if not seen.any():
        raise InvalidInput("no marker was seen in any pose", loc=["points"])
    return seen


def _pose_ids(pose_ids: Sequence[str] | None, m: int) -> tuple[str, ...]:
    if pose_ids is None:
        return tuple(str(i + 1) for i in range(m))
    ids = tuple(str(s) for s in pose_ids)
    if len(ids) != m:
        raise InvalidInput(f"{len(ids)} pose ids for {m} poses", loc=["pose_ids"])
    seen_ids: set[str] = set()
    for i, s in enumerate(ids):
        if s in seen_ids:
            raise InvalidInput(f"duplicate pose id {s!r}", loc=["pose_ids", i])
        seen_ids.add(s)
    return ids


def _sigma_array(
    sigma: ArrayLike | float, m: int, mk: tuple[str, ...], name: str = "sigma"
) -> NDArray[np.float64]:
    """σ (field ``name``) as a positive, finite (m, k) array (from a scalar, (m,) or (m, k))."""
    k = len(mk)
    try:
        sa = np.array(sigma, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} is not numeric: {exc}", loc=[name]) from None
    if sa.ndim == 0:
        sa = np.full((m, k), float(sa))
    elif sa.ndim == 1 and sa.shape[0] == m:
        sa = np.repeat(sa[:, None], k, axis=1)
    if sa.shape != (m, k):
        raise InvalidInput(
            f"{name} must be a scalar, (m,) or (m, k) = ({m}, {k}), got {sa.shape}",
            loc=[name],
        )
    badm = ~(np.isfinite(sa) & (sa > 0))
    if badm.any():
        i, j = (int(v) for v in np.argwhere(badm)[0])
        raise InvalidInput(
            f"{name} of pose {i} marker {mk[j]!r} must be positive and finite (got {sa[i, j]})",
            loc=[name, i, mk[j]],
        )
    return sa


def _seen_warnings(seen: NDArray[np.bool_], ids: tuple[str, ...], mk: tuple[str, ...]) -> list[str]:
    warn: list[str] = []
    empty_poses = np.flatnonzero(~seen.any(axis=1))
    if empty_poses.size:
        warn.append(
            f"{empty_poses.size} pose(s) have no seen marker and contribute nothing: "
            + ", ".join(ids[i] for i in empty_poses[:10])
        )
    never = [mk[j] for j in np.flatnonzero(~seen.any(axis=0))]
    if never:
        warn.append(f"marker(s) {never} never seen; their offsets cannot be identified")
    return warn


def _orientation_arrays(
    orientations: ArrayLike | None,
    sigma_rotation: ArrayLike | float | None,
    seen: NDArray[np.bool_],
    mk: tuple[str, ...],
    has_sigma: bool,
) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]:
    """Checked, read-only (m, k, 4) unit quaternions (``w >= 0``) and (m, k) σ in rad, or
    (None, None).

    Quaternions are normalised (norms within the tolerance of :mod:`.orientation`; one within
    1e-12 of 1 is kept bit for bit, so a written set reads back with the same hash), matrices
    converted after the rotation check. An orientation
    needs a seen point at the same pose and marker, ``sigma`` and ``sigma_rotation``."""
    if orientations is None:
        if sigma_rotation is not None:
            raise InvalidInput(
                "sigma_rotation is given but there are no orientations", loc=["sigma_rotation"]
            )
        return None, None
    m, k = seen.shape
    oa = _orientation_shape(orientations, m, k)

    def where(idx: tuple[int, ...]) -> list[str | int]:
        return ["orientations", idx[0], mk[idx[1]]]

    per = tuple(range(2, oa.ndim))
    nan: NDArray[np.bool_] = np.asarray(np.isnan(oa).all(axis=per), dtype=bool)
    broken = (np.isnan(oa).any(axis=per) & ~nan) | np.isinf(oa).any(axis=per)
    if broken.any():
        i, j = (int(v) for v in np.argwhere(broken)[0])
        raise InvalidInput(
            f"orientation of pose {i} marker {mk[j]!r} is partly missing or infinite; a pose "
            "without orientation leaves every component empty",
            loc=["orientations", i, mk[j]],
        )
    if oa.ndim == 3:
        rot = np.full((m, k, 4), np.nan)
        good = np.argwhere(~nan)
        rot[~nan] = normalised_quaternions(oa[~nan], lambda c: where(tuple(good[c[0]])))
        rot *= np.where(rot[..., :1] < 0, -1.0, 1.0)
    else:
        rot = matrix_quaternion(check_rotations(np.where(nan[..., None, None], np.nan, oa), where))
    _orientation_needs_point(~nan, seen, mk)
    missing = [
        name
        for name, given in (("sigma", has_sigma), ("sigma_rotation", sigma_rotation is not None))
        if not given
    ]
    if missing:
        raise InvalidInput(
            "orientations need both the position σ (sigma, m) and the rotation σ "
            f"(sigma_rotation, rad) to weigh rotation against position; missing: {missing}",
            loc=[missing[0]],
        )
    assert sigma_rotation is not None
    sr = _sigma_array(sigma_rotation, m, mk, "sigma_rotation")
    return _readonly(rot), _readonly(sr)


def _orientation_shape(orientations: ArrayLike, m: int, k: int) -> NDArray[np.float64]:
    """``orientations`` as (m, k, 4) quaternions or (m, k, 3, 3) matrices ((m, 4) and
    (m, 3, 3) are one marker)."""
    try:
        oa = np.array(orientations, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"orientations are not numeric: {exc}", loc=["orientations"]) from None
    if k == 1 and oa.shape in ((m, 4), (m, 3, 3)):
        oa = oa[:, None]
    if oa.shape not in ((m, k, 4), (m, k, 3, 3)):
        raise InvalidInput(
            f"orientations must be (m, k, 3, 3) rotations or (m, k, 4) quaternions with "
            f"(m, k) = ({m}, {k}), got shape {oa.shape}",
            loc=["orientations"],
        )
    return oa


def _orientation_needs_point(
    oriented: NDArray[np.bool_], seen: NDArray[np.bool_], mk: tuple[str, ...]
) -> None:
    lone = oriented & ~seen
    if lone.any():
        i, j = (int(v) for v in np.argwhere(lone)[0])
        raise InvalidInput(
            f"pose {i} marker {mk[j]!r} has an orientation but no point; a 6-DoF reading gives "
            "both",
            loc=["orientations", i, mk[j]],
        )


def _quaternion_lists(value: Any) -> NDArray[np.float64] | None:
    """(m, k, 4) quaternions from :meth:`MeasurementSet.to_dict`'s lists (None → NaN)."""
    if value is None:
        return None
    if not isinstance(value, list):
        raise InvalidInput("orientations must be a list of poses", loc=["orientations"])
    try:
        return np.array(
            [[[np.nan] * 4 if qq is None else qq for qq in pose] for pose in value],
            dtype=np.float64,
        )
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"orientations are not numeric: {exc}", loc=["orientations"]) from None

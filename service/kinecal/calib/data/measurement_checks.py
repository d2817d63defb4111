"""The checks of a measurement set's arrays, each naming what is wrong (pose, marker, field):
joint values, points and lost readings, marker names, pose ids, σ's and measured orientations.
Used by :meth:`kinecal.calib.data.measurements.MeasurementSet.create`; SI throughout.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..arrays import read_only
from ..errors import InvalidInput
from .orientation import check_rotations, matrix_quaternion, normalised_quaternions

DEFAULT_MARKER = "marker"
NAME_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")


def duplicates(names: Sequence[str]) -> list[str]:
    """The names that occur more than once, sorted (linear in the number of names)."""
    return sorted(n for n, c in Counter(names).items() if c > 1)


def joint_array(q: ArrayLike, names: tuple[str, ...]) -> NDArray[np.float64]:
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


def point_array(points: ArrayLike, m: int) -> NDArray[np.float64]:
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


def marker_names(markers: Sequence[str] | None, k: int) -> tuple[str, ...]:
    if markers is None:
        markers = (DEFAULT_MARKER,) if k == 1 else tuple(f"m{i + 1}" for i in range(k))
    mk = tuple(str(s) for s in markers)
    if len(mk) != k:
        raise InvalidInput(f"{len(mk)} marker names for {k} markers in points", loc=["markers"])
    dupm = duplicates(mk)
    if dupm:
        raise InvalidInput(f"duplicate marker names {dupm[:50]}", loc=["markers"])
    for s in mk:
        if not NAME_RE.match(s):
            raise InvalidInput(f"marker name {s!r} must match {NAME_RE.pattern}", loc=["markers"])
    return mk


def seen_points(pa: NDArray[np.float64], mk: tuple[str, ...]) -> NDArray[np.bool_]:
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


def pose_ids_checked(pose_ids: Sequence[str] | None, m: int) -> tuple[str, ...]:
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


def sigma_array(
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


def seen_warnings(seen: NDArray[np.bool_], ids: tuple[str, ...], mk: tuple[str, ...]) -> list[str]:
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


def orientation_arrays(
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
    oa = orientation_shape(orientations, m, k)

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
    orientation_needs_point(~nan, seen, mk)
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
    sr = sigma_array(sigma_rotation, m, mk, "sigma_rotation")
    return read_only(rot), read_only(sr)


def orientation_shape(orientations: ArrayLike, m: int, k: int) -> NDArray[np.float64]:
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


def orientation_needs_point(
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


def quaternion_lists(value: Any) -> NDArray[np.float64] | None:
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

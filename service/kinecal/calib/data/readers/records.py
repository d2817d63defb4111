"""Measurements as JSON records (the REST upload's ``application/json`` body, decoded)::

    {"angle_unit": "deg", "length_unit": "mm", "frame": "base", "markers": ["smr1"],
     "joint_names": ["joint_1", ...],                       # optional: the order of q
     "poses": [{"id": "p1", "q": [0, 10, ...], "points": [[412.5, -80.25, -300.1]],
                "sigma_mm": 0.01}, ...]}

6-DoF readings add per pose ``"orientations": [{"quaternion": [w, x, y, z]}, ...]`` (one per
marker; or ``{"rpy_deg": [roll, pitch, yaw]}`` / ``{"rpy_rad": [...]}``, URDF convention; null
for none) and ``"sigma_rot_deg"`` (the rotation σ, degrees): see :mod:`.record_orientations`.

Units are required and never guessed; ``null`` for a point is a marker not seen, and a point of
three exact zeros is a lost beam as in the text formats (the rule of :mod:`.numbers`); ``sigma_mm``
is given for every pose or for none. Errors name the place in the document:
``loc = ["poses", <index>, "q", <index>]`` etc.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ...errors import CalibError, InvalidInput
from ...units import angle_scale, length_scale
from ..measurements import DEFAULT_MARKER, MeasurementSet
from .numbers import NumberError, json_number, marker_reading
from .record_orientations import record_orientations

_FIELDS = ("angle_unit", "length_unit", "frame", "markers", "joint_names", "poses")
_POSE_FIELDS = ("id", "q", "points", "sigma_mm", "orientations", "sigma_rot_deg")


def read_records(
    document: Mapping[str, Any],
    *,
    joint_names: Sequence[str],
    joint_kinds: Sequence[str],
    robot: str = "the robot",
) -> MeasurementSet:
    """The measurement set (SI, joints in the robot's order) of a decoded JSON document.

    Args:
        document: the object of the module docstring.
        joint_names: the robot's joint names; ``document["joint_names"]`` (if given) must hold
            each exactly once.
        joint_kinds: ``"revolute"``/``"prismatic"`` per robot joint.
        robot: the robot's name, for messages.
    """
    if not isinstance(document, Mapping):
        raise InvalidInput("the measurement document must be an object", loc=[])
    extra = sorted(set(document) - set(_FIELDS))
    if extra:
        raise InvalidInput(f"unknown field {extra[0]!r}", loc=[extra[0]])
    robot_names = list(joint_names)
    names = _joint_order(document.get("joint_names"), robot_names, robot)
    markers = _names(document.get("markers", [DEFAULT_MARKER]), "markers")
    kinds = dict(zip(robot_names, joint_kinds, strict=True))
    a_scale = angle_scale(document.get("angle_unit"), loc=["angle_unit"])
    l_scale = length_scale(document.get("length_unit"), loc=["length_unit"])
    column_scale = np.array([a_scale if kinds[nm] == "revolute" else l_scale for nm in names])
    poses = document.get("poses")
    if not isinstance(poses, list) or not poses:
        raise InvalidInput("poses must be a non-empty list of poses", loc=["poses"])
    for i, pose in enumerate(poses):
        if not isinstance(pose, Mapping):
            raise InvalidInput(f"pose {i} must be an object", loc=["poses", i])
        bad = sorted(set(pose) - set(_POSE_FIELDS)) or [
            f for f in ("id", "q", "points") if f not in pose
        ]
        if bad:
            raise InvalidInput(
                f"pose {i}: field {bad[0]!r} unknown or missing", loc=["poses", i, bad[0]]
            )
    has_sigma = [p.get("sigma_mm") is not None for p in poses]
    if any(has_sigma) and not all(has_sigma):
        i = has_sigma.index(False)
        raise InvalidInput(
            f"sigma_mm is given for some poses but not for pose {poses[i]['id']!r}: give it "
            "for every pose or for none",
            loc=["poses", i, "sigma_mm"],
        )
    m, n, k = len(poses), len(names), len(markers)
    q = np.empty((m, n))
    points = np.full((m, k, 3), np.nan)
    lost: list[str] = []
    for i, pose in enumerate(poses):
        q[i] = _pose_q(pose, i, n, names, robot) * column_scale
        for j, p in enumerate(_pose_points(pose, i, markers)):
            if p is not None:
                points[i, j] = np.asarray(p) * l_scale
            elif pose["points"][j] is not None:
                lost.append(f"{pose['id']}:{markers[j]}")
    order = [names.index(nm) for nm in robot_names]
    sigma = None
    if all(has_sigma):
        sigma = np.array([[_sigma_mm(p, i) * 1e-3] * k for i, p in enumerate(poses)])
    quat, sigma_rot = record_orientations(poses, markers, ~np.isnan(points[:, :, 0]))
    try:
        return MeasurementSet.create(
            robot_names,
            q[:, order],
            points,
            frame=document.get("frame"),  # type: ignore[arg-type]
            markers=markers,
            sigma=sigma,
            pose_ids=[_pose_id(p, i) for i, p in enumerate(poses)],
            warnings=_lost_warning(lost),
            orientations=quat,
            sigma_rotation=sigma_rot,
        )
    except CalibError as exc:
        raise _document_loc(exc, markers, names) from None


def _names(value: Any, field: str) -> list[str]:
    if not isinstance(value, list) or not value:
        raise InvalidInput(f"{field} must be a non-empty list of names", loc=[field])
    for j, v in enumerate(value):
        if not isinstance(v, str) or not v:
            raise InvalidInput(f"{field}[{j}] must be a non-empty string", loc=[field, j])
    return list(value)


def _joint_order(given: Any, robot_names: list[str], robot: str) -> list[str]:
    """The order of the q values: the document's ``joint_names`` (each robot joint once) or
    the robot's."""
    if given is None:
        return robot_names
    names = _names(given, "joint_names")
    known = set(robot_names)
    for j, name in enumerate(names):
        if name not in known:
            raise InvalidInput(
                f"unknown joint name {name!r}; robot {robot!r} has {robot_names}",
                loc=["joint_names", j],
            )
    if len(set(names)) != len(names):
        raise InvalidInput("duplicate joint names", loc=["joint_names"])
    missing = [nm for nm in robot_names if nm not in set(names)]
    if missing:
        raise InvalidInput(f"joint_names lacks the robot's joints {missing}", loc=["joint_names"])
    return names


def _pose_id(pose: Mapping[str, Any], i: int) -> str:
    pid = pose["id"]
    if not isinstance(pid, str) or not pid:
        raise InvalidInput(f"pose {i}: id must be a non-empty string", loc=["poses", i, "id"])
    return pid


def _pose_q(pose: Mapping[str, Any], i: int, n: int, names: list[str], robot: str) -> np.ndarray:
    q = pose["q"]
    if not isinstance(q, list) or len(q) != n:
        count = len(q) if isinstance(q, list) else "no list of"
        raise InvalidInput(
            f"pose {pose['id']!r} has {count} joint values; robot {robot!r} has {n} joints {names}",
            loc=["poses", i, "q"],
        )
    out = np.empty(n)
    for j, v in enumerate(q):
        value = _number(v, f"pose {pose['id']!r}, joint {names[j]!r}", ["poses", i, "q", j])
        if value is None:
            raise InvalidInput(
                f"pose {pose['id']!r}, joint {names[j]!r}: joint value missing (null)",
                loc=["poses", i, "q", j],
            )
        out[j] = value
    return out


def _number(v: Any, what: str, loc: list[str | int]) -> float | None:
    """The JSON number ``v`` (None for null); an :class:`InvalidInput` naming ``what`` and
    ``loc`` when it is not one."""
    try:
        return json_number(v)
    except NumberError as exc:
        raise InvalidInput(f"{what}: {exc.describe()}", loc=loc) from None


def _pose_points(
    pose: Mapping[str, Any], i: int, markers: list[str]
) -> list[tuple[float, float, float] | None]:
    """One reading per marker in the document's unit; None = not seen (null or zeros)."""
    points = pose["points"]
    k = len(markers)
    if not isinstance(points, list) or len(points) != k:
        count = len(points) if isinstance(points, list) else "no list of"
        raise InvalidInput(
            f"pose {pose['id']!r} has {count} points for {k} marker(s) {markers}",
            loc=["poses", i, "points"],
        )
    out: list[tuple[float, float, float] | None] = []
    for j, p in enumerate(points):
        if p is None:
            out.append(None)
            continue
        if not isinstance(p, list) or len(p) != 3:
            raise InvalidInput(
                f"pose {pose['id']!r}, marker {markers[j]!r}: a point is [x, y, z] or null",
                loc=["poses", i, "points", j],
            )
        values: list[float | None] = []
        for a, v in enumerate(p):
            what = f"pose {pose['id']!r}, marker {markers[j]!r}, {'xyz'[a]}"
            value = _number(v, what, ["poses", i, "points", j, a])
            if value is None:
                raise InvalidInput(
                    f"pose {pose['id']!r}, marker {markers[j]!r}, {'xyz'[a]}: null; a point not "
                    "seen is null as a whole",
                    loc=["poses", i, "points", j, a],
                )
            values.append(value)
        out.append(marker_reading(values))
    return out


def _sigma_mm(pose: Mapping[str, Any], i: int) -> float:
    try:
        s = json_number(pose["sigma_mm"])
    except NumberError as exc:
        raise InvalidInput(
            f"pose {i}: sigma_mm {exc.describe()}", loc=["poses", i, "sigma_mm"]
        ) from None
    if s is None or s <= 0:
        raise InvalidInput(f"pose {i}: sigma_mm must be > 0", loc=["poses", i, "sigma_mm"])
    return s


def _lost_warning(lost: Sequence[str]) -> list[str]:
    if not lost:
        return []
    shown = ", ".join(lost[:10]) + (" ..." if len(lost) > 10 else "")
    return [
        f"{len(lost)} marker reading(s) of three exact zeros (beam lost) treated as not seen: "
        f"{shown}"
    ]


#: the set's fields (in its locations) and the document's pose fields
_SET_FIELDS = {
    "q": "q",
    "points": "points",
    "sigma": "sigma_mm",
    "pose_ids": "id",
    "orientations": "orientations",
    "sigma_rotation": "sigma_rot_deg",
}


def _document_loc(exc: CalibError, markers: list[str], names: list[str]) -> CalibError:
    """Map the set's locations (``["q", i, joint]``, ``["points", i, marker, axis]``,
    ``["sigma", i, marker]``, ``["pose_ids", i]``, ``["orientations", i, marker]``, ...) to the
    document's (``["poses", i, "q", j]``, ...)."""
    items = []
    for item in exc.errors or ({"loc": [], "msg": exc.message},):
        loc = list(item.get("loc", []))
        head = loc[0] if loc else None
        if head in _SET_FIELDS and len(loc) >= 2:
            rest = loc[2:]
            if head == "q" and rest and rest[0] in names:
                rest = [names.index(rest[0])]
            if head in ("points", "orientations") and rest and rest[0] in markers:
                rest = [markers.index(rest[0]), *rest[1:]]
            if head in ("sigma", "pose_ids", "sigma_rotation"):
                rest = []
            field = _SET_FIELDS[head]
            new = ["poses", loc[1], field, *rest]
        elif head == "points":
            new = ["poses"]
        else:
            new = loc
        items.append({**item, "loc": new})
    exc.errors = tuple(items)
    return exc

"""The orientations of JSON records (6-DoF readings), per pose beside its ``points``::

    {"id": "p1", "q": [...], "points": [[412.5, -80.25, -300.1], null], "sigma_mm": 0.01,
     "orientations": [{"quaternion": [0.9239, 0, 0, 0.3827]}, null],
     "sigma_rot_deg": 0.05}

``orientations``: one entry per marker, in the order of ``markers`` (as ``points``): an object
with exactly one of ``quaternion`` (``[w, x, y, z]``, unit norm within 1e-3), ``rpy_deg`` or
``rpy_rad`` (``[roll, pitch, yaw]``, URDF convention ``R = Rz(yaw) · Ry(pitch) · Rx(roll)``), or
``null`` for no orientation; the field may be left out (or ``null``) for a pose without any.
``sigma_rot_deg``: per-axis σ of the pose's orientations, degrees, > 0; required on every pose
with an orientation, and orientations need ``sigma_mm`` on every pose. An orientation needs the
marker's point. Errors name the place: ``["poses", <i>, "orientations", <j>, ...]``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...errors import InvalidInput
from .numbers import NumberError, json_number
from .orientations import (
    RPY_SCALE,
    fill_unused_sigma,
    quaternion_norm_error,
    rad_of_deg,
    rpy_quaternions,
)

#: The forms of one orientation and their number of values.
FORMS = {"quaternion": 4, "rpy_deg": 3, "rpy_rad": 3}

Loc = list[str | int]


def record_orientations(
    poses: Sequence[Mapping[str, Any]], markers: Sequence[str], seen: NDArray[np.bool_]
) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]:
    """(m, k, 4) quaternions (NaN: none) and (m, k) rotation σ's in rad of the poses, or
    ``(None, None)`` when no pose has an orientation. ``seen``: (m, k) the points given."""
    m, k = len(poses), len(markers)
    quat = np.full((m, k, 4), np.nan)
    sigma_deg = np.full((m, k), np.nan)
    any_given = False
    for i, pose in enumerate(poses):
        entries = pose.get("orientations")
        if entries is None:
            continue
        if not isinstance(entries, list) or len(entries) != k:
            count = len(entries) if isinstance(entries, list) else "no list of"
            raise InvalidInput(
                f"pose {i}: {count} orientations for {k} marker(s) {list(markers)} (one per "
                "marker, null for none)",
                loc=["poses", i, "orientations"],
            )
        for j, entry in enumerate(entries):
            if entry is None:
                continue
            loc: Loc = ["poses", i, "orientations", j]
            what = f"pose {pose.get('id')!r}, marker {markers[j]!r}"
            quat[i, j] = _orientation(entry, what, loc)
            if not seen[i, j]:
                raise InvalidInput(
                    f"{what}: an orientation but no point; a 6-DoF reading gives both",
                    loc=loc,
                )
            any_given = True
    for i, pose in enumerate(poses):
        s = _sigma_rot(pose, i)
        if s is not None and not any_given:
            raise InvalidInput(
                f"pose {i}: sigma_rot_deg is given but no pose has an orientation",
                loc=["poses", i, "sigma_rot_deg"],
            )
        oriented = ~np.isnan(quat[i, :, 0])
        if s is None and oriented.any():
            raise InvalidInput(
                f"pose {i}: sigma_rot_deg (the rotation σ, degrees) is required with orientations",
                loc=["poses", i, "sigma_rot_deg"],
            )
        if s is not None:
            sigma_deg[i] = s
    if not any_given:
        return None, None
    no_point_sigma = [i for i, p in enumerate(poses) if p.get("sigma_mm") is None]
    if no_point_sigma:
        i = no_point_sigma[0]
        raise InvalidInput(
            f"pose {i}: sigma_mm (the position σ, mm) is required with orientations, to weigh "
            "rotation against position",
            loc=["poses", i, "sigma_mm"],
        )

    def never() -> InvalidInput:  # unreachable: a pose with an orientation has its σ
        return InvalidInput("sigma_rot_deg missing", loc=["poses"])

    return quat, rad_of_deg(fill_unused_sigma(sigma_deg, never))


def _orientation(entry: Any, what: str, loc: Loc) -> NDArray[np.float64]:
    """The unit quaternion (w, x, y, z) of one entry (``{"quaternion": ...}`` etc.)."""
    given = (
        {key: v for key, v in entry.items() if v is not None}
        if isinstance(entry, Mapping)
        else None
    )
    if given is None or len(given) != 1 or next(iter(given)) not in FORMS:
        extra = sorted(set(given or ()) - set(FORMS))
        raise InvalidInput(
            f"{what}: an orientation is an object with exactly one of {list(FORMS)}"
            + (f" (unknown field {extra[0]!r})" if extra else "")
            + ", or null",
            loc=[*loc, extra[0]] if extra else loc,
        )
    ((form, values),) = given.items()
    n = FORMS[form]
    if not isinstance(values, list) or len(values) != n:
        raise InvalidInput(f"{what}: {form} is a list of {n} numbers", loc=[*loc, form])
    out = np.empty(n)
    for a, v in enumerate(values):
        try:
            value = json_number(v)
        except NumberError as exc:
            raise InvalidInput(
                f"{what}, {form}[{a}]: {exc.describe()}", loc=[*loc, form, a]
            ) from None
        if value is None:
            raise InvalidInput(
                f"{what}, {form}[{a}]: null; an orientation not measured is null as a whole",
                loc=[*loc, form, a],
            )
        out[a] = value
    if form == "quaternion":
        why = quaternion_norm_error(out)
        if why is not None:
            raise InvalidInput(f"{what}: {why}", loc=[*loc, form])
        return out
    quaternion: NDArray[np.float64] = rpy_quaternions(out * RPY_SCALE[form[4:]])
    return quaternion


def _sigma_rot(pose: Mapping[str, Any], i: int) -> float | None:
    try:
        s = json_number(pose.get("sigma_rot_deg"))
    except NumberError as exc:
        raise InvalidInput(
            f"pose {i}: sigma_rot_deg {exc.describe()}", loc=["poses", i, "sigma_rot_deg"]
        ) from None
    if s is not None and s <= 0:
        raise InvalidInput(
            f"pose {i}: sigma_rot_deg must be > 0", loc=["poses", i, "sigma_rot_deg"]
        )
    return s

"""Unit conversion at the boundary. Inside kinecal everything is SI (m, rad).

Units are required and never guessed: ``None`` or an unknown name raises :class:`UnitError`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .errors import UnitError

LENGTH_UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3}
ANGLE_UNITS: dict[str, float] = {"rad": 1.0, "deg": math.pi / 180.0}


def length_scale(unit: str | None, *, loc: Sequence[str | int] = ("length_unit",)) -> float:
    """Metres per one ``unit`` (``"m"`` or ``"mm"``)."""
    if unit is None or unit == "":
        raise UnitError(
            f"length unit is required (one of {sorted(LENGTH_UNITS)}); it is never guessed",
            loc=loc,
        )
    try:
        return LENGTH_UNITS[unit]
    except (KeyError, TypeError):
        raise UnitError(
            f"unknown length unit {unit!r}; expected one of {sorted(LENGTH_UNITS)}", loc=loc
        ) from None


def angle_scale(unit: str | None, *, loc: Sequence[str | int] = ("angle_unit",)) -> float:
    """Radians per one ``unit`` (``"rad"`` or ``"deg"``)."""
    if unit is None or unit == "":
        raise UnitError(
            f"angle unit is required (one of {sorted(ANGLE_UNITS)}); it is never guessed",
            loc=loc,
        )
    try:
        return ANGLE_UNITS[unit]
    except (KeyError, TypeError):
        raise UnitError(
            f"unknown angle unit {unit!r}; expected one of {sorted(ANGLE_UNITS)}", loc=loc
        ) from None

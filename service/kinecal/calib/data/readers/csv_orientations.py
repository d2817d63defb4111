"""The orientation columns of the kinecal CSV (6-DoF readings): found in the header, checked,
and read row by row into unit quaternions with their σ (rad).

Per marker either a quaternion ``qw, qx, qy, qz`` or roll-pitch-yaw angles ``roll_deg,
pitch_deg, yaw_deg`` (or ``_rad``), prefixed ``<marker>_`` when the file has several markers;
``sigma_rot_deg`` (every marker of the row) or ``<marker>_sigma_rot_deg``. The rules are those of
:mod:`.kinecal_csv`; errors name the line and the column.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ...errors import InvalidInput
from ..measurements import DEFAULT_MARKER
from .numbers import NO_VALUE, NumberError, parse_number
from .orientations import (
    QUATERNION_COLUMN,
    QUATERNION_PARTS,
    RPY_COLUMN,
    RPY_PARTS,
    RPY_SCALE,
    SIGMA_ROT_COLUMN,
    fill_unused_sigma,
    quaternion_norm_error,
    rad_of_deg,
    rpy_quaternions,
)

#: A found column: its index and its name.
Column = tuple[int, str]


def cell_number(line: int, column: str, cell: str) -> float | None:
    """The cell's number (None for no value); an error naming line and column otherwise."""
    try:
        return parse_number(cell)
    except NumberError as exc:
        raise InvalidInput(
            f"line {line}, column {column!r}: {exc.describe()}", loc=["line", line, column]
        ) from None


@dataclass(frozen=True)
class MarkerOrientation:
    """The orientation columns of one marker: ``kind`` ``"quaternion"`` (w, x, y, z) or
    ``"rpy"`` (roll, pitch, yaw; ``scale`` rad per unit)."""

    kind: str
    columns: tuple[int, ...]
    names: tuple[str, ...]
    scale: float


@dataclass(frozen=True)
class OrientationLayout:
    """Per marker of the file (in its order): its orientation columns (None: none) and its
    rotation σ column (index and name; None: none)."""

    markers: tuple[MarkerOrientation | None, ...]
    sigmas: tuple[Column | None, ...]


def _named(prefix: str | None, base: str) -> str:
    return base if prefix is None else f"{prefix}_{base}"


class OrientationHeader:
    """Collects the orientation columns while the header is scanned (:meth:`take`), then
    checks them against the file's markers (:meth:`layout`)."""

    def __init__(self, hline: int) -> None:
        self.hline = hline
        self.quaternions: dict[str | None, dict[str, Column]] = {}
        self.rpy: dict[str | None, dict[str, dict[str, Column]]] = {}
        self.sigmas: dict[str | None, Column] = {}

    def take(self, j: int, name: str) -> bool:
        """True when column ``j`` (``name``) is an orientation or rotation σ column."""
        m = QUATERNION_COLUMN.match(name)
        if m:
            self.quaternions.setdefault(m.group(1), {})[m.group(2)] = (j, name)
            return True
        m = RPY_COLUMN.match(name)
        if m:
            units = self.rpy.setdefault(m.group(1), {})
            units.setdefault(m.group(3), {})[m.group(2)] = (j, name)
            return True
        m = SIGMA_ROT_COLUMN.match(name)
        if m:
            self.sigmas[m.group(1)] = (j, name)
            return True
        return False

    def _error(self, message: str, column: str) -> InvalidInput:
        return InvalidInput(message, loc=["line", self.hline, column])

    def _marker(self, prefix: str | None, column: str, markers: Sequence[str], single: bool) -> str:
        """The marker an orientation column belongs to."""
        if single:
            if prefix is not None:
                raise self._error(
                    f"column {column!r}: with one marker (columns x, y, z) the orientation "
                    "columns have no marker prefix (qw, ..., roll_deg, ..., sigma_rot_deg)",
                    column,
                )
            return DEFAULT_MARKER
        if prefix is None:
            raise self._error(
                f"column {column!r}: with several markers an orientation column is named "
                f"<marker>_{column}",
                column,
            )
        if prefix not in markers:
            raise self._error(
                f"orientation column {column!r} of unknown marker {prefix!r} (markers: "
                f"{list(markers)[:20]})",
                column,
            )
        return prefix

    def _quaternion(self, prefix: str | None, found: dict[str, Column]) -> MarkerOrientation:
        names = [_named(prefix, f"q{p}") for p in QUATERNION_PARTS]
        cols = self._complete(found, QUATERNION_PARTS, names, "a quaternion has the four")
        return MarkerOrientation(
            "quaternion", tuple(c for c, _ in cols), tuple(n for _, n in cols), 1.0
        )

    def _complete(
        self, found: dict[str, Column], parts: Sequence[str], names: list[str], what: str
    ) -> list[Column]:
        """The columns of ``parts`` in order; the first missing one is an error naming it
        (``what``: "a quaternion has the four", ...)."""
        for part, name in zip(parts, names, strict=True):
            if part not in found:
                raise self._error(f"column {name!r} missing: {what} columns {names}", name)
        return [found[p] for p in parts]

    def _rpy(self, prefix: str | None, units: dict[str, dict[str, Column]]) -> MarkerOrientation:
        if len(units) > 1:
            names = [n for _, n in sorted(c for u in units.values() for c in u.values())]
            raise self._error(
                f"roll-pitch-yaw columns {names} mix degrees and radians: use one unit",
                names[0],
            )
        ((unit, found),) = units.items()
        names = [_named(prefix, f"{p}_{unit}") for p in RPY_PARTS]
        cols = self._complete(found, RPY_PARTS, names, "roll-pitch-yaw has the three")
        return MarkerOrientation(
            "rpy", tuple(c for c, _ in cols), tuple(n for _, n in cols), RPY_SCALE[unit]
        )

    def layout(
        self, markers: Sequence[str], single: bool, point_sigma: bool
    ) -> OrientationLayout | None:
        """The checked orientation columns per marker; None when the file has none."""
        if not (self.quaternions or self.rpy or self.sigmas):
            return None
        found: dict[str, MarkerOrientation] = {}
        for prefix, parts in self.quaternions.items():
            first = sorted(parts.values())[0][1]
            found[self._marker(prefix, first, markers, single)] = self._quaternion(prefix, parts)
        for prefix, units in self.rpy.items():
            first = sorted(c for u in units.values() for c in u.values())[0][1]
            mk = self._marker(prefix, first, markers, single)
            if mk in found:
                raise self._error(
                    f"marker {mk!r} has both quaternion and roll-pitch-yaw columns: give one",
                    first,
                )
            found[mk] = self._rpy(prefix, units)
        own = {
            self._marker(prefix, col[1], markers, single): col
            for prefix, col in self.sigmas.items()
            if prefix is not None
        }
        row_sigma = self.sigmas.get(None)
        sigmas = tuple(own.get(mk, row_sigma) for mk in markers)
        self._check_sigmas(found, markers, sigmas, point_sigma)
        return OrientationLayout(tuple(found.get(mk) for mk in markers), sigmas)

    def _check_sigmas(
        self,
        found: dict[str, MarkerOrientation],
        markers: Sequence[str],
        sigmas: tuple[Column | None, ...],
        point_sigma: bool,
    ) -> None:
        if not found:
            col = sorted(self.sigmas.values())[0][1]
            raise self._error(
                f"column {col!r}: a rotation σ but no orientation columns (qw, qx, qy, qz or "
                "roll_deg, pitch_deg, yaw_deg)",
                col,
            )
        missing = [] if point_sigma else ["sigma_mm"]
        for mk, sig in zip(markers, sigmas, strict=True):
            if mk in found and sig is None:
                missing.append("sigma_rot_deg" if len(markers) == 1 else f"{mk}_sigma_rot_deg")
                break
        if missing:
            raise self._error(
                "orientation columns need the position σ (sigma_mm, mm) and the rotation σ "
                "(sigma_rot_deg, degrees) to weigh rotation against position; missing: "
                + ", ".join(missing),
                missing[0],
            )


class OrientationRows:
    """Reads the orientation cells row by row; :meth:`result` gives the set's (m, k, 4) unit
    quaternions (NaN: none) and (m, k) σ's in rad."""

    def __init__(self, layout: OrientationLayout, m: int) -> None:
        self.layout = layout
        k = len(layout.markers)
        self.values = np.full((m, k, 4), np.nan)
        self.sigma_deg = np.full((m, k), np.nan)
        self.first_line = 0

    def read(self, i: int, line: int, row: Sequence[str], seen: Sequence[bool]) -> None:
        """Row ``i`` (file line ``line``); ``seen[j]``: marker j's point is given."""
        if i == 0:
            self.first_line = line
        for j, mo in enumerate(self.layout.markers):
            oriented = False
            if mo is not None:
                values = _orientation(line, mo, row)
                if values is not None:
                    if not seen[j]:
                        raise InvalidInput(
                            f"line {line}, column {mo.names[0]!r}: an orientation but no point "
                            "of the marker; a 6-DoF reading gives both",
                            loc=["line", line, mo.names[0]],
                        )
                    self.values[i, j, : len(values)] = values
                    oriented = True
            sig = self.layout.sigmas[j]
            if sig is None:
                continue
            s = cell_number(line, sig[1], row[sig[0]])
            if s is None and oriented:
                raise InvalidInput(
                    f"line {line}, column {sig[1]!r}: rotation sigma missing",
                    loc=["line", line, sig[1]],
                )
            if s is not None and s <= 0:
                raise InvalidInput(
                    f"line {line}, column {sig[1]!r}: sigma must be > 0",
                    loc=["line", line, sig[1]],
                )
            if s is not None:
                self.sigma_deg[i, j] = s

    def result(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        quat = self.values.copy()
        for j, mo in enumerate(self.layout.markers):
            if mo is not None and mo.kind == "rpy":
                quat[:, j] = rpy_quaternions(self.values[:, j, :3] * mo.scale)
        name = next(s[1] for s in self.layout.sigmas if s is not None)

        def missing() -> InvalidInput:
            return InvalidInput(
                f"column {name!r}: no rotation sigma in any row",
                loc=["line", self.first_line, name],
            )

        return quat, rad_of_deg(fill_unused_sigma(self.sigma_deg, missing))


def _orientation(line: int, mo: MarkerOrientation, row: Sequence[str]) -> list[float] | None:
    """The marker's orientation values as written (quaternion or angles), or None when all its
    cells are empty; one empty among given cells is an error naming it."""
    cells = [row[c] for c in mo.columns]
    blank = [c.lower() in NO_VALUE for c in cells]
    if all(blank):
        return None
    if any(blank):
        at = blank.index(True)
        what = "empty cell" if cells[at] == "" else f"{cells[at]!r} is no value"
        raise InvalidInput(
            f"line {line}, column {mo.names[at]!r}: {what} while the other orientation "
            "columns of the marker are given",
            loc=["line", line, mo.names[at]],
        )
    values = [cell_number(line, n, c) for c, n in zip(cells, mo.names, strict=True)]
    numbers = [float(v) for v in values if v is not None]
    if mo.kind == "quaternion":
        why = quaternion_norm_error(np.array(numbers))
        if why is not None:
            raise InvalidInput(
                f"line {line}, columns {mo.names[0]!r}..{mo.names[-1]!r}: {why}",
                loc=["line", line, mo.names[0]],
            )
    return numbers

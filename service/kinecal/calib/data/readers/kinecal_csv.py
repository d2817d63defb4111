"""The kinecal measurement CSV (one header row; units are given by the caller, never guessed)::

    pose_id,joint_1,...,joint_n,x,y,z,sigma_mm              # one marker
    pose_id,joint_1,...,joint_n,A_x,A_y,A_z,B_x,B_y,B_z     # markers "A" and "B"
    pose_id,joint_1,...,joint_n,x,y,z,sigma_mm,qw,qx,qy,qz,sigma_rot_deg       # 6-DoF
    pose_id,joint_1,...,A_x,A_y,A_z,sigma_mm,A_roll_deg,A_pitch_deg,A_yaw_deg,A_sigma_rot_deg

* one column per robot joint, named as the robot's joints (any order, all required);
* ``x, y, z`` for a single marker (named ``"marker"``) or ``<marker>_x, <marker>_y, <marker>_z``
  per marker;
* optional ``pose_id`` (unique; default ``"1".."m"``), optional ``sigma_mm`` (per-axis σ of every
  point of the row, always millimetres) or ``<marker>_sigma_mm`` per marker;
* a marker missing in a pose: no value in its three cells (empty, ``nan``, ...), or all three
  exactly zero (what trackers write when the beam is lost) → NaN, with a warning (the rule of
  :mod:`.numbers`);
* blank lines and lines starting with ``#`` are ignored; line ends ``\\r\\n``, ``\\n`` or ``\\r``.

6-DoF readings (a tracker probe, motion capture) add the orientation of the marker's own frame
in the measurement frame (:mod:`.csv_orientations`), per marker either

* a unit quaternion ``qw, qx, qy, qz`` (``<marker>_qw, ...`` for several markers; a norm off 1
  by more than 1e-3 is an error, closer ones are normalised), or
* roll-pitch-yaw angles with the unit in the name, URDF convention
  ``R = Rz(yaw) · Ry(pitch) · Rx(roll)``: ``roll_deg, pitch_deg, yaw_deg`` or ``roll_rad,
  pitch_rad, yaw_rad`` (``<marker>_roll_deg, ...``);

all components of a marker or none, not both forms for one marker. Its σ: ``sigma_rot_deg``
(per-axis σ of every orientation of the row, always degrees) or ``<marker>_sigma_rot_deg``;
orientation columns need ``sigma_mm`` and ``sigma_rot_deg`` (both σ's weigh rotation against
position). A row with all orientation cells of a marker empty has no orientation for it (its
σ cell may then be empty too); some empty is an error; an orientation needs the marker's point.

Errors name the line and column: ``loc = ["line", <1-based line>, <column name>]``. Checks of the
header are linear in its number of columns.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ...errors import InvalidInput
from ...units import angle_scale, length_scale
from ..measurements import DEFAULT_MARKER, FRAMES, MeasurementSet
from .csv_orientations import OrientationHeader, OrientationLayout, OrientationRows, cell_number
from .numbers import NO_VALUE, marker_reading, short
from .text import MAX_BYTES, content_lines, decode, split_cells

_SIGMA_COLUMN = re.compile(r"^(.+)_sigma_mm$")
_AXIS_COLUMN = re.compile(r"^(.+)_([xyz])$")

#: One row of cells with its 1-based line number.
Row = tuple[int, list[str]]


@dataclass(frozen=True)
class _Marker:
    """Columns of one marker: x, y, z indices and names; σ index and name (or None)."""

    name: str
    axes: tuple[int, int, int]
    cells: tuple[str, str, str]
    sigma: int | None
    sigma_name: str


@dataclass(frozen=True)
class _Layout:
    line: int
    width: int
    joints: tuple[int, ...]
    pose: int | None
    markers: tuple[_Marker, ...]
    any_sigma: bool
    orientation: OrientationLayout | None


def read_kinecal_csv(
    text: str | bytes,
    *,
    joint_names: Sequence[str],
    angle_unit: str | None,
    length_unit: str | None,
    frame: str,
    joint_kinds: Sequence[str] | None = None,
    max_bytes: int = MAX_BYTES,
) -> MeasurementSet:
    """Read the kinecal CSV of the module docstring into a measurement set (SI).

    Args:
        text: the file content (bytes are decoded as :func:`.text.decode` does).
        joint_names: the robot's joint names; every one must be a column.
        angle_unit: ``"rad"`` or ``"deg"`` for revolute joint columns (required).
        length_unit: ``"m"`` or ``"mm"`` for points and prismatic joints (required).
        frame: ``"base"`` or ``"tracker"``.
        joint_kinds: ``"revolute"``/``"prismatic"`` per joint name (default all revolute).
    Raises:
        UnitError: a unit missing or unknown. InvalidInput: malformed content; the error's
        ``loc`` is ``["line", <1-based line number>, <column name>]``.
    """
    names = tuple(joint_names)
    scales, lscale = _scales(names, joint_kinds, angle_unit, length_unit)
    if frame not in FRAMES:
        raise InvalidInput(f"frame must be one of {list(FRAMES)}, got {frame!r}", loc=["frame"])
    rows = _rows(decode(text, source="measurements", loc=[], max_bytes=max_bytes))
    if not rows:
        raise InvalidInput("the CSV is empty (a header row is required)", loc=["line", 1])
    layout = _layout(rows[0], names)
    data = rows[1:]
    if not data:
        raise InvalidInput("the CSV has a header but no data rows", loc=["line", layout.line])
    m, k = len(data), len(layout.markers)
    q = np.empty((m, len(names)))
    pts = np.empty((m, k, 3))
    sig = np.full((m, k), np.nan)
    ids: list[str] = []
    lost: list[str] = []
    rotations = None if layout.orientation is None else OrientationRows(layout.orientation, m)
    for i, (line, row) in enumerate(data):
        if len(row) != layout.width:
            raise InvalidInput(
                f"line {line} has {len(row)} cells, the header has {layout.width}",
                loc=["line", line],
            )
        for jn, (name, c) in enumerate(zip(names, layout.joints, strict=True)):
            q[i, jn] = _joint_value(line, name, row[c]) * scales[jn]
        pid = row[layout.pose] if layout.pose is not None else str(i + 1)
        if pid == "":
            raise InvalidInput(
                f"line {line}, column 'pose_id': empty pose id", loc=["line", line, "pose_id"]
            )
        ids.append(pid)
        for jm, mk in enumerate(layout.markers):
            reading = _reading(line, mk, row)
            if reading is None:
                pts[i, jm] = np.nan
                lost.append(f"{pid}:{mk.name}")
            else:
                pts[i, jm] = np.array(reading) * lscale
        if layout.any_sigma:
            for jm, mk in enumerate(layout.markers):
                sig[i, jm] = _sigma(line, mk, row) * 1e-3
        if rotations is not None:
            rotations.read(i, line, row, [not np.isnan(p[0]) for p in pts[i]])
    quat, sig_rot = (None, None) if rotations is None else rotations.result()
    return MeasurementSet.create(
        names,
        q,
        pts,
        frame=frame,
        markers=tuple(mk.name for mk in layout.markers),
        sigma=sig if layout.any_sigma else None,
        pose_ids=_unique_ids(ids, data),
        warnings=_lost_warning(lost),
        orientations=quat,
        sigma_rotation=sig_rot,
    )


def _scales(
    names: tuple[str, ...],
    joint_kinds: Sequence[str] | None,
    angle_unit: str | None,
    length_unit: str | None,
) -> tuple[np.ndarray, float]:
    """SI per unit of each joint column, and metres per unit of the points."""
    ascale = angle_scale(angle_unit, loc=["angle_unit"])
    lscale = length_scale(length_unit, loc=["length_unit"])
    kinds = tuple(joint_kinds) if joint_kinds is not None else ("revolute",) * len(names)
    if len(kinds) != len(names):
        raise InvalidInput("one joint kind per joint name is required", loc=["joint_kinds"])
    return np.array([lscale if kind == "prismatic" else ascale for kind in kinds]), lscale


def _rows(text: str) -> list[Row]:
    """Content rows: comment (``#``) lines, blank lines and rows of blank cells dropped."""
    rows: list[Row] = []
    for line, content in content_lines(text, ("#",)):
        cells = split_cells(content, ",")
        if any(cells):
            rows.append((line, cells))
    return rows


def _layout(header_row: Row, names: tuple[str, ...]) -> _Layout:
    """The columns of the header, checked in linear time (one pass and dictionary lookups)."""
    hline, header = header_row
    for j, cname in enumerate(header):
        if cname == "":
            raise InvalidInput(
                f"empty column name at position {j + 1} of the header", loc=["line", hline, j + 1]
            )
    counts = Counter(header)
    if len(counts) != len(header):
        dups = sorted(c for c, n in counts.items() if n > 1)
        shown = [short(d) for d in dups[:20]] + (["..."] if len(dups) > 20 else [])
        raise InvalidInput(f"duplicate columns {shown} in the header", loc=["line", hline])
    col = {c: j for j, c in enumerate(header)}
    missing = [n for n in names if n not in col]
    if missing:
        raise InvalidInput(
            f"joint column(s) {missing} missing; the header must name every robot joint "
            f"({list(names)})",
            loc=["line", hline, missing[0]],
        )
    single = bool({"x", "y", "z"} & col.keys())
    if single:
        for a in "xyz":
            if a not in col:
                raise InvalidInput(
                    f"column {a!r} missing (x, y, z come together)", loc=["line", hline, a]
                )
    turns = OrientationHeader(hline)
    axes, sigmas = _marker_columns(header, hline, names, single, turns)
    if not axes and not single:
        raise InvalidInput("no point columns (x, y, z or <marker>_x, ...)", loc=["line", hline])
    if single and axes:
        raise InvalidInput(
            "use either x, y, z (one marker) or <marker>_x, ... (several), not both",
            loc=["line", hline],
        )
    if single:
        axes = {DEFAULT_MARKER: {a: col[a] for a in "xyz"}}
    for mname, found in axes.items():
        for a in "xyz":
            if a not in found:
                raise InvalidInput(
                    f"column {mname}_{a!r} missing for marker {mname!r}",
                    loc=["line", hline, f"{mname}_{a}"],
                )
    for mname in sigmas:
        if mname not in axes:
            raise InvalidInput(
                f"sigma column for unknown marker {mname!r}",
                loc=["line", hline, f"{mname}_sigma_mm"],
            )
    row_sigma = col.get("sigma_mm")
    markers = tuple(
        _Marker(
            name=mname,
            axes=(found["x"], found["y"], found["z"]),
            cells=("x", "y", "z") if single else (f"{mname}_x", f"{mname}_y", f"{mname}_z"),
            sigma=sigmas.get(mname, row_sigma),
            sigma_name=f"{mname}_sigma_mm" if mname in sigmas else "sigma_mm",
        )
        for mname, found in axes.items()
    )
    any_sigma = row_sigma is not None or bool(sigmas)
    return _Layout(
        line=hline,
        width=len(header),
        joints=tuple(col[n] for n in names),
        pose=col.get("pose_id"),
        markers=markers,
        any_sigma=any_sigma,
        orientation=turns.layout(tuple(axes), single, any_sigma),
    )


def _marker_columns(
    header: Sequence[str],
    hline: int,
    names: tuple[str, ...],
    single: bool,
    turns: OrientationHeader,
) -> tuple[dict[str, dict[str, int]], dict[str, int]]:
    """``<marker>_x/_y/_z`` and ``<marker>_sigma_mm`` columns by marker (orientation columns
    go to ``turns``); any other column that is not a joint, ``pose_id``, ``sigma_mm`` (or
    ``x, y, z``) is an error."""
    known = set(names) | {"sigma_mm", "pose_id"} | ({"x", "y", "z"} if single else set())
    axes: dict[str, dict[str, int]] = {}
    sigmas: dict[str, int] = {}
    for j, c in enumerate(header):
        if c in known:
            continue
        mm = _SIGMA_COLUMN.match(c)
        if mm:
            sigmas[mm.group(1)] = j
            continue
        mm = _AXIS_COLUMN.match(c)
        if mm:
            axes.setdefault(mm.group(1), {})[mm.group(2)] = j
            continue
        if turns.take(j, c):
            continue
        raise InvalidInput(
            f"unknown column {short(c)!r}; expected joint names {list(names)}, x/y/z or "
            "<marker>_x/_y/_z, pose_id, sigma_mm, <marker>_sigma_mm, orientation columns "
            "(qw/qx/qy/qz, roll_deg/pitch_deg/yaw_deg or _rad, sigma_rot_deg)",
            loc=["line", hline, short(c)],
        )
    return axes, sigmas


_number = cell_number


def _joint_value(line: int, column: str, cell: str) -> float:
    v = _number(line, column, cell)
    if v is None:
        what = "" if cell == "" else f" ({cell!r} is no value)"
        raise InvalidInput(
            f"line {line}, column {column!r}: joint value missing{what}",
            loc=["line", line, column],
        )
    return v


def _reading(line: int, mk: _Marker, row: Sequence[str]) -> tuple[float, float, float] | None:
    """The marker's (x, y, z) in the file's unit, or None when not seen. Cells with no value
    are looked at before numbers are parsed (so a partly empty reading is named first)."""
    cells = [row[c] for c in mk.axes]
    blank = [c.lower() in NO_VALUE for c in cells]
    if all(blank):
        return None
    if any(blank):
        axis = blank.index(True)
        cn, cell = mk.cells[axis], cells[axis]
        what = "empty cell" if cell == "" else f"{cell!r} is no value"
        raise InvalidInput(
            f"line {line}, column {cn!r}: {what} while the other coordinates of the marker "
            "are given",
            loc=["line", line, cn],
        )
    return marker_reading([_number(line, cn, c) for c, cn in zip(cells, mk.cells, strict=True)])


def _sigma(line: int, mk: _Marker, row: Sequence[str]) -> float:
    """The marker's σ in mm (> 0)."""
    s = None if mk.sigma is None else _number(line, mk.sigma_name, row[mk.sigma])
    if s is None:
        raise InvalidInput(
            f"line {line}, column {mk.sigma_name!r}: sigma missing",
            loc=["line", line, mk.sigma_name],
        )
    if s <= 0:
        raise InvalidInput(
            f"line {line}, column {mk.sigma_name!r}: sigma must be > 0",
            loc=["line", line, mk.sigma_name],
        )
    return s


def _unique_ids(ids: list[str], data: Sequence[Row]) -> list[str]:
    first: dict[str, int] = {}
    for i, pid in enumerate(ids):
        if pid in first:
            raise InvalidInput(
                f"line {data[i][0]}, column 'pose_id': duplicate pose id {pid!r} "
                f"(first on line {data[first[pid]][0]})",
                loc=["line", data[i][0], "pose_id"],
            )
        first[pid] = i
    return ids


def _lost_warning(lost: Sequence[str]) -> list[str]:
    if not lost:
        return []
    shown = ", ".join(lost[:10]) + (" ..." if len(lost) > 10 else "")
    return [
        f"{len(lost)} marker reading(s) missing (empty or all-zero cells, beam lost) "
        f"treated as not seen: {shown}"
    ]

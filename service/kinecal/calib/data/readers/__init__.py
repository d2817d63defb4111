"""Readers of incoming measurements: one tokenizer, one number parser, one rule for missing
readings, and a reader per input that yields a
:class:`~kinecal.calib.data.measurements.MeasurementSet` (SI).

Inputs:

* the kinecal CSV (:func:`read_kinecal_csv`; :mod:`.kinecal_csv`);
* JSON records, the REST upload's body (:func:`read_records`; :mod:`.records`);
* tracker point exports: column-mapped point files such as Leica's with ``U(95)`` columns
  (:func:`read_points`) and SpatialAnalyzer's ASCII export (:func:`read_spatial_analyzer`;
  :mod:`.points`);
* joint logs of the controller (:func:`read_joint_log`; :mod:`.joint_log`), joined with a point
  file by pose id or row order (:func:`join_measurements`; the steps in :mod:`.join`);
* :func:`import_measurements`, the one entry point of the CLI's ``kinecal import`` and the REST
  form upload (:mod:`.imports`).

6-DoF readings (the orientation of each marker's frame: a unit quaternion or roll-pitch-yaw
angles, with a rotation σ in degrees) come in the kinecal CSV's orientation columns
(:mod:`.csv_orientations`) and the JSON records' ``orientations`` (:mod:`.record_orientations`);
:mod:`.orientations` holds what they share.

Shared by all: :mod:`.text` (decoding, line ends ``\\r\\n`` / ``\\n`` / ``\\r``, comments, quoted
cells, delimiters) and :mod:`.numbers` (cells to numbers).

**Missing readings and ``nan``** — one rule for every format:

* ``nan`` in a text cell means *no value*, as do an empty cell and ``na``, ``n/a``, ``-``,
  ``--``, ``none``, ``null``, ``lost`` (any case). In JSON, no value is ``null``; JSON has no
  NaN and the non-standard ``NaN`` / ``Infinity`` literals are refused.
* A marker reading with no value in x, y and z, or with x, y and z all exactly zero (a tracker's
  lost beam), is a marker not seen in that pose (NaN in the set, named in its warnings). No value
  in only one or two of them is an error naming the first such cell.
* A joint value, a σ or an uncertainty of a seen point with no value is an error ("missing").
* ``inf`` and numbers beyond the float range are errors ("not finite"), never missing readings.

Errors are :class:`~kinecal.calib.errors.InvalidInput` (units: ``UnitError``; size:
``InputTooLarge``) naming the place: ``["line", <line>, <column>]`` in the kinecal CSV,
``[<file>, "line", <line>, <role>]`` in tracker files and joint logs, ``["poses", <i>, ...]`` in
JSON records, ``["options", <name>]`` for import options.
"""

from __future__ import annotations

from .imports import FORMATS, MAX_OPTIONS_DEPTH, import_measurements, options_from_json
from .join import ImportedMeasurements, join_measurements, join_records
from .joint_log import JointLog, JointLogColumns, read_joint_log
from .kinecal_csv import read_kinecal_csv
from .numbers import NO_VALUE, marker_reading, parse_number
from .points import PointColumns, PointRecord, PointTable, read_points, read_spatial_analyzer
from .records import read_records
from .table import ColumnSpec, Table, TableFormat, read_table
from .text import MAX_BYTES, decode

__all__ = [
    "FORMATS",
    "MAX_BYTES",
    "MAX_OPTIONS_DEPTH",
    "NO_VALUE",
    "ColumnSpec",
    "ImportedMeasurements",
    "JointLog",
    "JointLogColumns",
    "PointColumns",
    "PointRecord",
    "PointTable",
    "Table",
    "TableFormat",
    "decode",
    "import_measurements",
    "join_measurements",
    "join_records",
    "marker_reading",
    "options_from_json",
    "parse_number",
    "read_joint_log",
    "read_kinecal_csv",
    "read_points",
    "read_records",
    "read_spatial_analyzer",
    "read_table",
]

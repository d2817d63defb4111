"""Export of a calibrated robot: corrected URDF, corrected DH table, and the consistency check.

The corrected URDF is the input URDF with corrected joint origins and nothing else changed
(names, limits, inertias, visuals, mesh paths kept: see :meth:`RobotModel.with_chain`). Marker
frames may be added as fixed child links of the tool frame: at the identified offset, and for a
marker whose orientation was measured (6-DoF) with the identified rotation ``R_tool_marker``
(URDF rpy), else with the tool frame's orientation. The tracker registration
``T_tracker_base`` is *not* baked into the robot: it belongs to the measurement setup and is
reported in the result.

:func:`check` reloads the written XML with Pinocchio's own URDF parser and measures how far the
marker positions it predicts are from the identified model's, on given configurations. This is
the *export* check; held-out accuracy is a different number, reported with the statistics.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InvalidInput
from ..robot.model import RobotModel, urdf_fk
from ..robot.urdf_text import fmt, insert_before_root_end

Array = NDArray[np.float64]

_NAME_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")


def _comment(text: str) -> str:
    """An XML comment of ``text`` (``--`` cannot appear inside one)."""
    return "<!-- " + text.replace("--", "- -") + " -->"


def add_marker_frames(
    xml: str,
    tool_frame: str,
    markers: Mapping[str, Sequence[float] | Array],
    notes: Sequence[str] = (),
    rotations: Mapping[str, Array] | None = None,
) -> str:
    """``xml`` with one fixed link ``<marker>`` per marker under ``tool_frame`` (offsets in m,
    tool frame) and the ``notes`` as comments, inserted before ``</robot>``; the rest of the
    text is kept as written. Names must be URDF-safe and must not clash with existing links.
    ``rotations``: ``{marker: R_tool_marker (3, 3)}`` of the markers whose frame orientation was
    identified (their joint's rpy); the others keep the tool frame's orientation (rpy 0)."""
    if not markers and not notes:
        return xml
    rotations = rotations or {}
    root = ET.fromstring(xml)
    existing = {el.get("name") for el in root.findall("link")}
    lines = [f"  {_comment('kinecal: ' + note)}" for note in notes]
    for name, p in markers.items():
        if not _NAME_RE.match(name):
            raise InvalidInput(f"marker name {name!r} is not a valid URDF link name")
        link = name if name not in existing else f"{name}_marker"
        if link in existing:
            raise InvalidInput(f"marker link {link!r} clashes with an existing link")
        existing.add(link)
        v = np.asarray(p, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise InvalidInput(f"marker {name!r} offset must be 3 finite numbers (m)")
        xyz = " ".join(fmt(c) for c in v)
        rpy = _marker_rpy(name, rotations.get(name))
        lines += [
            f"  {_comment(f'kinecal: calibrated marker {name} (fixed frame on {tool_frame})')}",
            f'  <link name="{link}"/>',
            f'  <joint name="{link}_fixed_joint" type="fixed">',
            f'    <parent link="{tool_frame}"/>',
            f'    <child link="{link}"/>',
            f'    <origin xyz="{xyz}" rpy="{rpy}"/>',
            "  </joint>",
        ]
    return insert_before_root_end(xml, "\n".join(lines) + "\n")


def _marker_rpy(name: str, R: Array | None) -> str:
    """The URDF rpy text (rad) of a marker frame's rotation in the tool frame; "0 0 0" without."""
    if R is None:
        return "0 0 0"
    from ..robot.transforms import matrix_rpy

    Ra = np.asarray(R, dtype=float)
    if Ra.shape != (3, 3) or not np.all(np.isfinite(Ra)):
        raise InvalidInput(f"marker {name!r} rotation must be a finite 3x3 matrix")
    return " ".join(fmt(a) for a in matrix_rpy(Ra))


@dataclass(frozen=True)
class ExportCheck:
    """Reloaded-URDF consistency: max and RMS deviation (m) over poses × markers."""

    max_deviation_m: float
    rms_deviation_m: float
    n_points: int
    tolerance_m: float

    @property
    def passed(self) -> bool:
        return self.max_deviation_m <= self.tolerance_m

    def to_json(self) -> dict[str, Any]:
        return {
            "max_deviation_mm": self.max_deviation_m * 1e3,
            "rms_deviation_mm": self.rms_deviation_m * 1e3,
            "n_points": self.n_points,
            "tolerance_mm": self.tolerance_m * 1e3,
            "passed": self.passed,
        }


def check(
    xml: str,
    model: RobotModel,
    q: Array,
    marker_offsets: Array | None = None,
    *,
    tolerance_m: float = 1e-9,
) -> ExportCheck:
    """Reload ``xml`` in Pinocchio (its URDF parser) and compare the positions of each marker
    offset (k,3 in the tool frame, m; default the tool origin) on configurations q (N,n) with
    ``model``'s. ``model`` is the identified robot."""
    offsets = np.zeros((1, 3)) if marker_offsets is None else np.atleast_2d(marker_offsets)
    Q = np.atleast_2d(np.asarray(q, dtype=float))
    devs = []
    for p in offsets:
        ref = model.positions(Q, p)
        got = urdf_fk(xml, model.joint_names, model.base_frame, model.tool_frame, Q, p)
        devs.append(np.linalg.norm(got - ref, axis=1))
    d = np.concatenate(devs)
    return ExportCheck(
        max_deviation_m=float(d.max()),
        rms_deviation_m=float(np.sqrt(np.mean(d**2))),
        n_points=int(d.size),
        tolerance_m=tolerance_m,
    )


def corrected_urdf(
    model: RobotModel,
    markers: Mapping[str, Sequence[float] | Array] | None = None,
    notes: Sequence[str] = (),
    rotations: Mapping[str, Array] | None = None,
) -> str:
    """The URDF of the identified ``model`` (already corrected through ``with_chain``), with
    the calibrated marker frames added when given (name -> offset in the tool frame, m; the
    ``rotations`` name -> R_tool_marker of those with a measured orientation) and ``notes`` as
    comments (e.g. the flange disclosure)."""
    return add_marker_frames(model.urdf, model.tool_frame, markers or {}, notes, rotations)


def corrected_dh(
    model: RobotModel, *, length_unit: str = "mm", angle_unit: str = "deg"
) -> dict[str, Any] | None:
    """The corrected DH table of a DH robot identified with the ``dh`` error model (the schema
    of the robot-models issue, in the given units); None for robots without a table."""
    if model.dh is None:
        return None
    return model.dh.to_dict(length_unit=length_unit, angle_unit=angle_unit)


#: Largest deviation (m) the reloaded corrected URDF may show against the identified model.
EXPORT_CHECK_TOLERANCE_M = 1e-9


@dataclass(frozen=True)
class ExportedModel:
    """The corrected robot of a result, as files: ``urdf`` (text, with the marker frames and
    the flange note), ``dh`` (the corrected table, lengths mm, angles deg) or None, the
    reload ``check`` and the ``flange`` disclosure (the problem's, or the stored one)."""

    urdf: str
    dh: dict[str, Any] | None
    check: ExportCheck
    flange: dict[str, Any] | None

    def check_document(self) -> dict[str, Any]:
        """The export check as stored in a result document (SI keys)."""
        c = self.check
        return {
            "max_deviation_m": c.max_deviation_m,
            "rms_deviation_m": c.rms_deviation_m,
            "n_points": c.n_points,
            "tolerance_m": c.tolerance_m,
            "passed": bool(c.passed),
        }


def flange_notes(flange: Mapping[str, Any] | None) -> list[str]:
    """The URDF comment saying what the data leave at nominal (a flange disclosure's JSON)."""
    if not flange or flange.get("determined", True):
        return []
    return [f"{flange['message']}. To determine it: {flange['recommendation']}."]


def export_result(
    result: Any,
    *,
    q: Array,
    flange: Mapping[str, Any] | None = None,
    tolerance_m: float = EXPORT_CHECK_TOLERANCE_M,
) -> ExportedModel:
    """The corrected URDF (and DH table for a ``dh`` error model on a DH robot) of ``result``,
    with its calibrated marker frames (URDF-safe names only; oriented by the identified
    rotations of 6-DoF markers, ``result.marker_rotations``) and the flange disclosure as a
    comment, reloaded by Pinocchio and compared on the configurations ``q`` (N, n).
    ``flange``: the disclosure's JSON; default computed from the result's problem."""
    from ..problem.flange import flange_disclosure

    model = result.corrected_model
    offsets = np.asarray(result.marker_offsets, dtype=float).reshape(-1, 3)
    markers = dict(zip(result.markers, offsets, strict=True))
    if not all(_NAME_RE.match(name) for name in markers):
        markers = {}  # names that are not URDF link names: the offsets stay in the result
    if flange is None:
        geometric = result.problem
        while hasattr(geometric, "base"):  # robust / compliant wrappers: the geometry
            geometric = geometric.base
        x = np.asarray(result.x, dtype=float)[: len(geometric.parameters)]
        flange = flange_disclosure(geometric, x).to_json()
    identified = getattr(result, "marker_rotations", None) or {}
    rotations = {name: R for name, R in identified.items() if name in markers}
    urdf = corrected_urdf(model, markers, notes=flange_notes(flange), rotations=rotations)
    options = getattr(result.problem, "options", None)
    kind = getattr(options, "kind", None)
    if kind is None:
        kind = getattr(getattr(result.problem, "error_model", None), "options", None)
        kind = getattr(kind, "kind", None)
    dh = corrected_dh(model) if kind == "dh" else None
    found = check(urdf, model, q, offsets, tolerance_m=tolerance_m)
    return ExportedModel(urdf=urdf, dh=dh, check=found, flange=dict(flange))


# --------------------------------------------------------------------------- controller formats
def _geometric_problem(result: Any) -> Any:
    problem = result.problem
    while hasattr(problem, "base"):  # robust / compliant wrappers: the geometry
        problem = problem.base
    return problem


def nominal_of(result: Any) -> RobotModel:
    """The nominal robot ``result`` was identified on."""
    model: RobotModel = _geometric_problem(result).model
    return model


def error_model_kind(result: Any) -> str | None:
    """The error model kind (``dh`` / ``joint-placement``) of ``result``."""
    problem = _geometric_problem(result)
    options = getattr(problem, "options", None)
    kind = getattr(options, "kind", None)
    if kind is None:
        kind = getattr(
            getattr(getattr(problem, "error_model", None), "options", None), "kind", None
        )
    return None if kind is None else str(kind)


@dataclass(frozen=True)
class DHExport:
    """A corrected DH table (lengths mm, angles deg) and where it comes from: ``source``
    ``"error-model"`` (the identified rows of a DH robot's ``dh`` model) or ``"dh-form"`` (the
    DH form of the corrected chain, :mod:`kinecal.calib.robot.dh_form`), with its FK check and
    what a reader should know."""

    table: dict[str, Any]
    source: str
    max_deviation_m: float
    warnings: tuple[str, ...]


def corrected_dh_table(
    result: Any,
    *,
    convention: str | None = None,
    hayati: bool = True,
    length_unit: str = "mm",
    angle_unit: str = "deg",
) -> DHExport:
    """The corrected DH table of ``result``: the identified table for a DH robot calibrated with
    the ``dh`` error model (in its own convention, unless another is asked for), else the DH form
    of the corrected chain (``convention`` default: the nominal table's, else standard).
    ``hayati=False``: plain four-parameter rows. Raises
    :class:`~kinecal.calib.robot.dh_form.NoDHForm` when no well-conditioned form exists."""
    from ..robot.dh_form import dh_form

    model = result.corrected_model
    nominal = nominal_of(result)
    own = nominal.dh.convention if nominal.dh is not None else "standard"
    conv = convention or own
    if (
        error_model_kind(result) == "dh"
        and model.dh is not None
        and conv == model.dh.convention
        and (hayati or all(j.beta == 0.0 for j in model.dh.joints))
    ):
        return DHExport(
            model.dh.to_dict(length_unit=length_unit, angle_unit=angle_unit),
            "error-model",
            0.0,
            (),
        )
    form = dh_form(model, convention=conv, hayati=hayati)  # type: ignore[arg-type]
    return DHExport(
        form.table.to_dict(length_unit=length_unit, angle_unit=angle_unit),
        "dh-form",
        form.max_deviation_m,
        form.warnings,
    )


def ur_kinematics_of(result: Any) -> Any:
    """The UR kinematics YAML of ``result`` (:func:`kinecal.calib.data.ur_kinematics.
    ur_kinematics`, checked through UR's xacro chain)."""
    from .ur_kinematics import ur_kinematics

    nominal = nominal_of(result)
    header = (
        f"kinecal: calibrated kinematics of {nominal.name} (method {result.method}, verdict "
        f"{result.verdict.status}); load with ur_description's ur.urdf.xacro "
        "kinematics_params:=<this file>. Lengths m, angles rad (URDF rpy)."
    )
    return ur_kinematics(result.corrected_model, nominal, header=header)


def joint_offsets_of(result: Any, *, measurements: Any = None, validation: Any = None) -> Any:
    """The joint zero offsets of ``result`` with their accuracy
    (:func:`kinecal.calib.data.joint_offsets.joint_offsets`); the measurements default to the
    result's own (a result read back from JSON has none: give them, or the accuracy is stated
    against the full model only)."""
    from .joint_offsets import joint_offsets

    problem = _geometric_problem(result)
    if measurements is None:
        measurements = getattr(problem, "measurements", None)
        if validation is None:
            validation = getattr(problem, "validation", None)
    outliers = None
    if measurements is not None and np.shape(result.outliers) == np.shape(measurements.points)[:2]:
        outliers = np.asarray(result.outliers, dtype=bool)
    st = result.statistics
    reported = {"train": st.train_after, "validation": st.validation_after}
    return joint_offsets(
        nominal_of(result),
        result.corrected_model,
        marker_offsets=np.asarray(result.marker_offsets, dtype=float).reshape(-1, 3),
        T_tracker_base=np.asarray(result.T_tracker_base, dtype=float),
        measurements=measurements,
        validation=validation,
        outliers=outliers,
        reported=reported if measurements is not None else None,
    )


def geometric_document(doc: Mapping[str, Any]) -> dict[str, Any]:
    """A stored result document without its joint compliance parameters: what
    ``CalibrationResult.from_json`` reads back for the exports (every exported model is
    geometric; the compliances stay in the result's ``compliance`` section)."""
    out = dict(doc)
    params = out.get("parameters")
    if isinstance(params, list):
        out["parameters"] = [
            p for p in params if not (isinstance(p, Mapping) and p.get("group") == "compliance")
        ]
    return out

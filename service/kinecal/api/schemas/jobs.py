"""Schemas of the job resource: a calibration job request (error model, verdict, compliance
options) and the job as listed and read.
"""

from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, Field, model_validator

from ...calib.identify.residual_model import RESIDUAL_MODELS, ResidualModelOptions
from ...calib.problem.compliance import ComplianceOptions, Payload
from ..option_schemas import method_options_schema, schema_model
from .common import ErrorModelName, JobStatus, LengthUnit, Name, Point3, PositiveFinite, StrictModel
from .plans import JobError
from .results import CalibrationResultPublic, ComplianceOptionsPublic


def _no_default(schema: dict[str, Any]) -> None:
    """Drop the ``default`` of an optional field whose absence has a meaning of its own."""
    schema.pop("default", None)


#: A job's learned residual model: generated from the core's declaration
#: (``ResidualModelOptions``: kind, folds, seed, min_improvement).
if TYPE_CHECKING:
    ResidualModelCreate = BaseModel
else:
    ResidualModelCreate = schema_model(ResidualModelOptions, name="ResidualModelCreate")
ResidualModelKind = Literal[RESIDUAL_MODELS]  # type: ignore[valid-type]


#: A job's compliance options: generated from the core's declaration (``ComplianceOptions``,
#: ``Payload``: names, units, defaults, bounds); without joints the default ones are chosen.
if TYPE_CHECKING:  # generated classes are not types to a static checker
    CompliancePayload = BaseModel
    ComplianceCreate = BaseModel
else:
    CompliancePayload = schema_model(Payload, name="CompliancePayload")
    ComplianceCreate = schema_model(
        ComplianceOptions,
        name="ComplianceCreate",
        fields={
            "joints": {
                "annotation": list[Name] | None,
                "default": None,
                # not given: the automatic joints (the core's default () means none)
                "json_schema_extra": _no_default,
                "description": "Joints that get one compliance each (rad/(N*m); m/N if"
                " prismatic); default: the two joints holding the largest gravity torques; []:"
                " none (geometry only).",
            },
            "payload": {"annotation": CompliancePayload | None},
        },
    )


class ErrorModelOptionsCreate(StrictModel):
    """Which parameters the job identifies (the core's `ErrorModelOptions`; the error model's
    kind is the job's `error_model`)."""

    markers: bool = Field(
        default=True,
        description="Identify the marker offsets (and the rotations of 6-DoF markers). false:"
        " hold them at marker_offsets (default the tool frame origin) and"
        " marker_rotations_deg, e.g. a reflector on the flange at a known place.",
    )
    marker_offsets: dict[Name, Point3] | None = Field(
        default=None,
        description="Marker offsets in the tool frame by marker name, in length_unit: the held"
        " values (markers false) or the starting guesses (markers true).",
    )
    length_unit: LengthUnit | None = Field(
        default=None, description="Unit of marker_offsets (required with them)."
    )
    marker_rotations_deg: dict[Name, Point3] | None = Field(
        default=None,
        description="Rotations of the frames of 6-DoF markers (measured orientations) in the"
        " tool frame by marker name, roll-pitch-yaw in deg (URDF convention): the held values"
        " (markers false; default the tool frame's orientation) or the starting guesses"
        " (markers true).",
    )
    registration: bool | None = Field(
        default=None,
        description="Identify T_tracker_base (default: iff the measurements are in the tracker"
        " frame).",
    )
    fixed: list[Name] = Field(
        default_factory=list,
        max_length=1000,
        description="Parameters held at nominal: names (d6), groups (marker, registration) or"
        " globs (theta*, joint_1.*).",
    )
    selection: Literal["identifiable", "all-ridge"] = Field(
        default="identifiable",
        description="identifiable: only the parameters the data determine are free (QR with"
        " column pivoting); all-ridge: every parameter not fixed, with ridge rows toward"
        " nominal.",
    )
    ridge: PositiveFinite = Field(
        default=1e-6,
        description="Weight of the ridge rows of all-ridge: a deviation of 1 mm / 1 mrad costs"
        " like a residual of sqrt(ridge) mm.",
    )
    hayati: bool = Field(
        default=True, description="Hayati's beta instead of d on nearly parallel DH axes."
    )
    parallel_tolerance_deg: float = Field(
        default=5.0,
        gt=0,
        lt=90,
        description="Axes closer than this to parallel count as parallel (deg).",
    )
    rank_rtol: float = Field(
        default=1e-3,
        gt=0,
        lt=1,
        description="Singular values below rank_rtol x the largest (scaled Jacobian) count as"
        " zero: those directions are held at nominal.",
    )

    @model_validator(mode="after")
    def _unit_with_offsets(self) -> ErrorModelOptionsCreate:
        if self.marker_offsets and self.length_unit is None:
            raise ValueError("marker_offsets need length_unit ('mm' or 'm')")
        return self


class VerdictCreate(StrictModel):
    """Bounds of the verdict's plausibility gates (the core's `VerdictOptions`)."""

    max_length_correction_mm: PositiveFinite | None = Field(
        default=None,
        description="Largest plausible correction of one geometric length, mm (default:"
        " max(5 mm, 2 % of the robot's reach)).",
    )
    max_angle_correction_deg: PositiveFinite = Field(
        default=2.0, description="Largest plausible correction of one geometric angle, deg."
    )
    assumed_sigma_mm: PositiveFinite = Field(
        default=0.05,
        description="Per-axis noise assumed when the measurements carry no sigma_mm, mm.",
    )
    residual_suspect: PositiveFinite = Field(
        default=3.0, description="Training residual (RMS per axis) / noise above: suspect."
    )
    residual_reject: PositiveFinite = Field(
        default=30.0, description="Training residual (RMS per axis) / noise above: rejected."
    )
    validation_suspect: PositiveFinite = Field(
        default=2.0, description="Validation mean error / training mean error above: suspect."
    )
    validation_reject: PositiveFinite = Field(
        default=5.0, description="Validation mean error / training mean error above: rejected."
    )
    limit_tolerance_deg: PositiveFinite = Field(
        default=1.0,
        description="How far a joint value may lie outside its limits, deg (mm if prismatic).",
    )


class JobCreate(StrictModel):
    robot_id: Name
    measurement_id: Name
    validation_measurement_id: Name | None = None
    method: str = Field(default="pso-lm", description="pso-lm (default), lm, ls or pso.")
    error_model: ErrorModelName | None = Field(
        default=None, description="Default: dh for DH robots, joint-placement otherwise."
    )
    options: dict[str, Any] = Field(
        default_factory=dict,
        description="Options of the method (SI units): LSOptions for ls, LMOptions for lm,"
        " PSOOptions for pso, PSOLMOptions for pso-lm; checked against the core's declarations"
        " (a value out of bounds is a 422 naming the bound).",
        json_schema_extra=method_options_schema(),
    )
    robust: bool | None = Field(
        default=None,
        description="Robust fit (the default of lm and pso-lm, unless options set a loss: then"
        " one solve with"
        " that loss; false: one plain least-squares solve): soft-L1"
        " loss, then outlier poses and points flagged (studentised error above 5 robust"
        " scales), re-weighted and re-admitted when they fit; the flags are in result.robust."
        " On clean data it gives the plain fit's answer.",
    )
    compliance: ComplianceCreate | None = Field(
        default=None,
        description="Joint compliance identified with the geometry: each chosen joint deflects"
        " by -compliance x gravity torque. Default (null): the two joints holding the largest"
        " gravity torques (shoulder, elbow) where the robot's URDF has inertias or a payload is"
        " given, else none; an object without joints chooses them the same way with its"
        ' payload; {"joints": []}: geometry only. Reported in result.compliance; the corrected'
        " URDF stays geometric.",
    )
    error_model_options: ErrorModelOptionsCreate | None = Field(
        default=None,
        description="Which parameters are identified: markers, marker_offsets, registration,"
        " fixed, selection, ridge, hayati, parallel_tolerance_deg, rank_rtol.",
    )
    verdict_options: VerdictCreate | None = Field(
        default=None, description="Bounds of the verdict's plausibility gates."
    )
    residual_model: ResidualModelKind | ResidualModelCreate | None = Field(
        default=None,
        description="A learned residual model on top of the geometric (+ compliance) fit:"
        ' "kernel-ridge", "gp" or "mlp", or an object (kind, folds, seed, min_improvement).'
        " Features sin q, cos q; hyperparameters by K-fold cross-validation on the training"
        " poses (outliers left out); used only when its cross-validated error is below the"
        " geometric model's, else the result says so. Applied by POST"
        " /v1/jobs/{id}/compensate, reported in result.residual_model and"
        " result.statistics.validation.compensated; the corrected URDF stays geometric."
        " Default null: none.",
    )
    seed: int | None = Field(default=None, ge=0, le=2**32 - 1)
    time_limit_s: PositiveFinite | None = Field(
        default=None, description="Wall-clock limit, s (default and cap: the service's)."
    )


class JobProgress(BaseModel):
    phase: str | None
    iteration: int | None
    cost: float | None = Field(
        description="Objective: the mean over the training poses of the squared point error (m²;"
        " points weighted by 1/sigma_mm where the data give it)."
    )


class JobLinks(BaseModel):
    self: str
    cancel: str
    urdf: str
    dh: str
    report: str | None = None


class JobPublic(BaseModel):
    id: str
    status: JobStatus
    robot_id: str
    measurement_id: str
    validation_measurement_id: str | None
    method: str
    error_model: str
    options: dict[str, Any]
    robust: bool
    compliance: ComplianceOptionsPublic | None = Field(
        description="Compliance options (SI), or null."
    )
    error_model_options: dict[str, Any] | None = Field(
        default=None,
        description="Error model options as applied (marker_offsets in m,"
        " marker_rotations_rpy_rad in rad), or null: defaults.",
    )
    verdict_options: dict[str, Any] | None = Field(
        default=None, description="The verdict's bounds (mm, deg), or null: the defaults."
    )
    residual_model: dict[str, Any] | None = Field(
        default=None, description="The residual model's options, or null: none."
    )
    seed: int | None
    time_limit_s: float
    attempts: int
    cancel_requested: bool
    progress: JobProgress
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    updated_at: datetime
    error: JobError | None
    result: CalibrationResultPublic | None = Field(
        default=None,
        description="Calibration result once succeeded, with its verdict (result.verdict:"
        " accepted, suspect or rejected, with reasons).",
    )
    links: JobLinks


class JobList(BaseModel):
    items: list[JobPublic]
    total: int
    limit: int
    offset: int

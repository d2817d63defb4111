"""Schemas of the sampling-plan resource: a plan request and the plan (poses, summary)."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from .common import (
    AngleUnit,
    ErrorModelName,
    Frame,
    JobStatus,
    LengthUnit,
    Name,
    Point3,
    PositiveFinite,
    StrictModel,
)


class PlanCreate(StrictModel):
    """Options of a sampling plan. Lengths in `length_unit`, the plan's
    joint values in `angle_unit` (prismatic joints in `length_unit`)."""

    length_unit: LengthUnit
    angle_unit: AngleUnit
    strategy: Literal["fibonacci", "random", "optimal"] = "fibonacci"
    points: int = Field(default=45, ge=1, le=5000, description="Training poses N.")
    layers: int = Field(
        default=4, ge=1, le=50, description="Radial layers, equally spaced from r_max in to r_min."
    )
    r_min: PositiveFinite | None = Field(
        default=None, description="Inner radius (length_unit); default 270 mm."
    )
    r_max: PositiveFinite | None = Field(
        default=None, description="Outer radius (length_unit); default 850 mm."
    )
    attenuation: float = Field(
        default=0.7,
        gt=0,
        lt=1,
        description="Each layer gets α times the points of the next outer one.",
    )
    rounding: Literal["paper", "ceil", "largest-remainder"] = "paper"
    validation: int = Field(
        default=10,
        ge=0,
        le=5000,
        description="Validation poses (with `iso-cube`: cycles of the cube's five poses, at most"
        " 1000).",
    )
    validation_strategy: Literal["random", "fibonacci", "iso-cube"] = Field(
        default="random",
        description="iso-cube: the ISO 9283 test cube (P1-P5 on a diagonal plane, one tool"
        " orientation) of `cube_centre` / `cube_side`, visited `validation` times.",
    )
    cube_centre: Point3 | None = Field(
        default=None, description="Centre of the ISO 9283 test cube (length_unit, base frame)."
    )
    cube_side: PositiveFinite | None = Field(
        default=None, description="Side of the ISO 9283 test cube (length_unit)."
    )
    centre: Point3 | Literal["base", "shoulder"] | None = Field(
        default=None, description="Hemisphere centre (length_unit, base frame) or a name."
    )
    axis: Point3 | None = Field(default=None, description="Hemisphere axis (base frame).")
    unreachable: Literal["drop", "nearest", "fail"] = "nearest"
    shell: bool = False
    candidates: int = Field(default=1000, ge=1, le=20000, description="Pool of `optimal`.")
    criterion: Literal["o1", "condition"] = Field(
        default="condition",
        description="What the observability-aware selection optimises: o1 (D-optimal, det JᵀJ)"
        " or condition (then the condition number).",
    )
    configuration: Literal["observability", "manipulability"] = Field(
        default="observability",
        description="Which IK solution per target: the one that helps identification most, or"
        " the most manipulable.",
    )
    error_model: ErrorModelName | None = None
    frame: Frame = "base"
    markers: list[Point3] | None = Field(
        default=None, description="Marker offsets in the tool frame (length_unit)."
    )
    marker_names: list[Name] | None = None
    seed: int = Field(default=0, ge=0, le=2**32 - 1)


class JobError(BaseModel):
    model_config = ConfigDict(extra="allow")

    code: str
    message: str
    errors: list[dict[str, Any]] = Field(default_factory=list)


OptionalPoint = list[float] | None


class PlanPosePublic(BaseModel):
    id: str
    set: Literal["train", "validation"]
    q: list[float] = Field(description="Joint values (angle_unit; prismatic: length_unit).")
    reachable: bool
    target: OptionalPoint = Field(
        default=None, description="Target position (length_unit, base frame); null if none."
    )
    predicted: OptionalPoint = Field(
        default=None, description="Position the configuration reaches (length_unit, base frame)."
    )
    layer: int | None = Field(default=None, description="Radial layer (1 = outermost).")
    manipulability_m3: float | None = Field(default=None, description="Yoshikawa measure, m³.")
    error: float | None = Field(
        default=None, description="Distance predicted - target (length_unit)."
    )
    replaced_target: OptionalPoint = Field(
        default=None, description="Original target replaced by a reachable one (length_unit)."
    )
    reason: str = Field(default="", description="Why the pose is unreachable or replaced.")


class PlanLayerPublic(BaseModel):
    layer: int
    radius: float = Field(description="length_unit")
    allocated: int
    reachable: int
    replaced: int
    dropped: int


class PlanHemispherePublic(BaseModel):
    label: str
    source: str
    centre: list[float] = Field(description="length_unit, base frame")
    axis: list[float]


class PlanSurveyPublic(BaseModel):
    label: str
    centre: list[float] = Field(description="length_unit, base frame")
    axis: list[float]
    reachable: int
    total: int


class PlanIdentifiabilityPublic(BaseModel):
    error_model: str
    frame: str
    markers: int
    rank: int
    n_parameters: int
    condition_number: float | None
    o1: float | None
    unidentifiable: list[str]


class PlanSummaryPublic(BaseModel):
    requested: int
    train: int
    validation: int
    reachable: int
    unreachable: list[str]
    replaced: list[str]
    allocation: list[int]
    rounding: str
    radii: list[float] = Field(description="length_unit")
    layers: list[PlanLayerPublic]
    hemisphere: PlanHemispherePublic | None
    hemisphere_survey: list[PlanSurveyPublic]
    shell_centre: OptionalPoint = Field(description="length_unit, base frame")
    identifiability: PlanIdentifiabilityPublic | None
    min_manipulability_m3: float | None
    ik_tolerance_m: float | None
    elapsed_s: float
    notes: list[str]


class PlanPublic(BaseModel):
    id: str
    robot_id: str
    status: JobStatus = Field(
        default="succeeded",
        description="Plans are computed in the worker pool: queued / running until done; the"
        " poses are there once succeeded; failed or canceled (time limit) with an error.",
    )
    error: JobError | None = None
    angle_unit: AngleUnit
    length_unit: LengthUnit
    joint_names: list[str] = Field(default_factory=list)
    strategy: str
    options: dict[str, Any] = Field(description="The plan options used (length_unit).")
    poses: list[PlanPosePublic] = Field(default_factory=list)
    summary: PlanSummaryPublic | None = Field(
        default=None, description="null until the plan has been computed."
    )
    created_at: datetime

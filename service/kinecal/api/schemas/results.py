"""Schemas of a calibration result as a job returns it: statistics, parameters,
identifiability, outliers, robust fit, compliance, export check, verdict (mm and degrees).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field


class AxisRangeMM(BaseModel):
    x: float | None
    y: float | None
    z: float | None


class ErrorStatisticsPublic(BaseModel):
    """Position errors (norms) of the points of one set, mm."""

    n_points: int
    mean_mm: float | None
    std_mm: float | None
    max_mm: float | None
    rms_mm: float | None
    axis_min_mm: AxisRangeMM
    axis_max_mm: AxisRangeMM


class BeforeAfterPublic(BaseModel):
    before: ErrorStatisticsPublic
    after: ErrorStatisticsPublic


class ValidationStatisticsPublic(BeforeAfterPublic):
    compensated: ErrorStatisticsPublic | None = Field(
        default=None,
        description="With a residual model: the validation errors of the geometric + learned"
        " residual prediction (the same as after when the model was not used).",
    )


class StatisticsPublic(BaseModel):
    train: BeforeAfterPublic
    validation: ValidationStatisticsPublic | None = Field(
        description="null without a validation set."
    )


class RotationErrorStatisticsPublic(BaseModel):
    """Rotation errors of the measured orientations (6-DoF) of one set: the angle between the
    model's and the measured marker frame (|r| = sin θ of the rotation error vector r), deg."""

    n_orientations: int = Field(description="Number of measured orientations.")
    mean_deg: float | None = Field(description="Mean rotation error angle, deg.")
    std_deg: float | None = Field(description="Its standard deviation (population), deg.")
    max_deg: float | None = Field(description="Largest rotation error angle, deg.")
    rms_deg: float | None = Field(description="RMS rotation error angle, deg.")


class RotationBeforeAfterPublic(BaseModel):
    before: RotationErrorStatisticsPublic = Field(
        description="Nominal robot, guessed registration and marker frames."
    )
    after: RotationErrorStatisticsPublic = Field(description="The calibrated model.")


class RotationStatisticsPublic(BaseModel):
    angle_unit: str = Field(description="deg")
    train: RotationBeforeAfterPublic
    validation: RotationBeforeAfterPublic | None = Field(
        description="null without a validation set with orientations."
    )


class MarkerRotationPublic(BaseModel):
    """The identified frame of a marker whose orientation was measured: R_tool_marker, the
    rotation of the marker frame in the tool frame."""

    quaternion_wxyz: list[float] = Field(
        min_length=4, max_length=4, description="Unit quaternion [w, x, y, z], w >= 0."
    )
    rpy_deg: list[float] = Field(
        min_length=3,
        max_length=3,
        description="URDF roll, pitch, yaw (R = Rz(yaw) Ry(pitch) Rx(roll)), deg.",
    )


class ParameterPublic(BaseModel):
    name: str
    group: str
    unit: str = Field(description="Unit of nominal, identified, delta and std (mm, deg, ...).")
    nominal: float | None
    identified: float | None = Field(description="null when the data did not determine it.")
    delta: float | None
    value: float | None = Field(default=None, description="What the corrected model uses.")
    std: float | None = Field(description="Standard deviation; null if not estimated.")
    identifiable: bool
    estimated: bool


class IdentifiabilityPublic(BaseModel):
    rank: int
    n_parameters: int
    condition_number: float | None
    o1: float | None
    unidentifiable: list[str]
    combinations: list[str] = Field(description="What the kept parameters really estimate.")


class NoisePublic(BaseModel):
    sigma_mm: float | None
    source: str | None = Field(description="given (σ of the data) or estimated (residuals).")


class PoseResidualPublic(BaseModel):
    pose_id: str
    error_mm: list[float | None] = Field(description="Per marker; null where not seen.")
    residual_mm: list[list[float | None]] = Field(description="Per marker [x, y, z], mm.")
    outlier: list[bool]


class OutlierPublic(BaseModel):
    pose_id: str
    marker: str
    error_mm: float | None


class HistoryPublic(BaseModel):
    phase: str
    iteration: int
    cost: float | None


class TimingPublic(BaseModel):
    total_s: float
    solve_s: float


class RobustPosePublic(BaseModel):
    pose_id: str
    error_mm: float
    errors_mm: dict[str, float] = Field(description="marker -> error, mm")
    markers: list[str]


class RobustPointPublic(BaseModel):
    pose_id: str
    marker: str
    error_mm: float
    score: float = Field(description="Studentised error, robust scales.")


class RobustInliersPublic(BaseModel):
    count: int
    mean_mm: float | None
    max_mm: float | None


class RobustPublic(BaseModel):
    method: str
    status: str
    outlier_poses: list[RobustPosePublic]
    outlier_points: list[RobustPointPublic]
    readmitted: list[str] = Field(description='"pose/marker" re-admitted after the robust loss.')
    scale: float | None
    threshold: float | None
    scale_unit: str
    sigma_weighted: bool
    rounds: int
    stable: bool
    inliers: RobustInliersPublic


class CompliancePayloadPublic(BaseModel):
    mass_kg: float
    com_m: list[float]


class ComplianceOptionsPublic(BaseModel):
    auto: bool | None = Field(
        default=None,
        description="true: the joints are chosen when the job runs (the two holding the largest"
        " gravity torques, where they can be computed).",
    )
    joints: list[str] | None = Field(
        default=None, description="The joints given; [] means geometry only."
    )
    source: str | None = None
    payload: CompliancePayloadPublic | None = None
    gravity_m_s2: list[float] | None = None


class ComplianceJointPublic(BaseModel):
    joint: str
    compliance: float | None
    compliance_unit: str
    std: float | None
    stiffness: float | None
    stiffness_unit: str
    max_deflection: float | None
    max_deflection_unit: str
    max_torque: float | None
    max_torque_unit: str
    identified: bool


class ComplianceResultPublic(BaseModel):
    options: ComplianceOptionsPublic
    joints: list[ComplianceJointPublic]
    note: str


class ExportCheckPublic(BaseModel):
    max_deviation_m: float | None
    rms_deviation_m: float | None
    n_points: int
    tolerance_m: float
    passed: bool


class RegistrationPublic(BaseModel):
    T_tracker_base: list[list[float | None]] = Field(
        description="Pose of the base in the tracker, 4x4 (translation in length_unit)."
    )
    length_unit: str
    identified: bool | None = Field(default=None, description="Whether it was estimated.")
    note: str


class ResultJobPublic(BaseModel):
    id: str
    attempt: int
    worker_pid: int
    pipeline_s: float


class VerdictReasonPublic(BaseModel):
    code: str
    severity: Literal["suspect", "rejected"]
    message: str
    details: dict[str, Any] = Field(description="The numbers behind the reason (units named).")


class VerdictPublic(BaseModel):
    status: Literal["accepted", "suspect", "rejected"]
    reasons: list[VerdictReasonPublic]


class AxesMmPublic(BaseModel):
    x: float | None
    y: float | None
    z: float | None


class PoseAccuracyPublic(BaseModel):
    pose: str = Field(description="The id of the pose's first visit.")
    marker: str
    n_visits: int
    pose_ids: list[str]
    ap_before_mm: float | None = Field(description="Pose accuracy against the nominal model.")
    ap_after_mm: float | None = Field(description="Pose accuracy against the calibrated model.")
    ap_axes_before_mm: AxesMmPublic
    ap_axes_after_mm: AxesMmPublic
    rp_mm: float | None = Field(description="Pose repeatability l̄ + 3 S_l.")
    l_mean_mm: float | None
    s_l_mm: float | None


class AccuracyTestSummaryPublic(BaseModel):
    ap_before_max: float | None
    ap_after_max: float | None
    ap_before_mean: float | None
    ap_after_mean: float | None
    rp_max: float | None


class AccuracyTestPublic(BaseModel):
    standard: str
    tolerance_rad: float = Field(description="Joint tolerance that groups visits of one pose.")
    min_visits: int
    standard_cycles: int
    cycles_short: bool = Field(description="Some pose has fewer visits than the standard's 30.")
    n_poses: int
    summary_mm: AccuracyTestSummaryPublic
    poses: list[PoseAccuracyPublic]
    single_visit_pose_ids: list[str]


class CalibrationResultPublic(BaseModel):
    """The result of a succeeded job: lengths mm, angles deg, each unit named. The fields below
    are typed; the document also carries the flange disclosure, the error-model options, the
    marker offsets and the pose ids (not yet typed here)."""

    model_config = ConfigDict(extra="allow")

    method: str
    status: str = Field(description="converged | max-iterations | stalled | diverged")
    message: str
    length_unit: str
    angle_unit: str
    statistics: StatisticsPublic
    parameters: list[ParameterPublic]
    identifiability: IdentifiabilityPublic
    noise: NoisePublic
    pose_residuals: list[PoseResidualPublic]
    outliers: list[OutlierPublic]
    history: list[HistoryPublic]
    cost_unit: str
    cost_before: float | None
    cost_after: float | None
    iterations: int
    options: dict[str, Any] = Field(description="The method's options as used.")
    timing: TimingPublic
    robust: RobustPublic | None = Field(default=None, description="With robust: true only.")
    compliance: ComplianceResultPublic | None = Field(
        default=None, description="With compliance only."
    )
    residual_model: dict[str, Any] | None = Field(
        default=None,
        description="With a residual model only: kind, used, reason (the cross-validated"
        " decision), cross_validation (geometric_mean_mm, model_mean_mm), hyperparameters,"
        " training and excluded poses, and its fitted state (explicit coefficients).",
    )
    rotation_statistics: RotationStatisticsPublic | None = Field(
        default=None,
        description="With measured orientations (6-DoF) only: the rotation errors before and"
        " after, deg (absent for position-only measurements).",
    )
    marker_rotations: dict[str, MarkerRotationPublic] | None = Field(
        default=None,
        description="With measured orientations (6-DoF) only: marker -> its identified frame"
        " in the tool frame (the markers whose orientation was measured).",
    )
    marker_rotations_unit: str | None = Field(
        default=None, description="How marker_rotations are given (with them only)."
    )
    export_check: ExportCheckPublic
    registration: RegistrationPublic
    job: ResultJobPublic
    verdict: VerdictPublic | None = Field(
        default=None, description="accepted, suspect or rejected, with reasons."
    )
    accuracy_test: AccuracyTestPublic | None = Field(
        default=None,
        description="ISO 9283-style pose accuracy (AP) and repeatability (RP) of the validation"
        " poses visited more than once; null when no validation pose is repeated.",
    )

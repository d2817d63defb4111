"""Schemas of the measurement resource: poses with tracker points (and, for 6-DoF readings,
the orientations of the marker frames), as sent and as stored."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field

from .common import (
    AngleUnit,
    FiniteFloat,
    Frame,
    LengthUnit,
    Name,
    Point3,
    PositiveFinite,
    StrictModel,
)

Quaternion4 = Annotated[list[FiniteFloat], Field(min_length=4, max_length=4)]


class OrientationCreate(StrictModel):
    """A measured orientation of a marker's own frame in `frame` (6-DoF reading: a tracker
    probe, a motion-capture rigid body): exactly one of the three fields."""

    quaternion: Quaternion4 | None = Field(
        default=None,
        description="Unit quaternion [w, x, y, z] (norm within 1e-3 of 1; normalised).",
    )
    rpy_deg: Point3 | None = Field(
        default=None,
        description="[roll, pitch, yaw], degrees, URDF convention R = Rz(yaw)·Ry(pitch)·Rx(roll).",
    )
    rpy_rad: Point3 | None = Field(
        default=None,
        description="[roll, pitch, yaw], rad, URDF convention R = Rz(yaw)·Ry(pitch)·Rx(roll).",
    )


class MeasurementPoseCreate(StrictModel):
    id: Name
    q: list[FiniteFloat] = Field(
        min_length=1, description="Joint values (angle_unit; prismatic: length_unit)."
    )
    points: list[Point3 | None] = Field(
        min_length=1,
        description="One [x, y, z] per marker (length_unit, in `frame`); null = not seen.",
    )
    sigma_mm: PositiveFinite | None = Field(
        default=None, description="Per-axis standard deviation of this pose's points, mm."
    )
    orientations: list[OrientationCreate | None] | None = Field(
        default=None,
        min_length=1,
        description="6-DoF readings: one orientation per marker (as `points`; null = none, and "
        "only where the point is given). Orientations need `sigma_mm` on every pose and "
        "`sigma_rot_deg` on this one.",
    )
    sigma_rot_deg: PositiveFinite | None = Field(
        default=None,
        description="Per-axis standard deviation of this pose's orientations, degrees.",
    )


class MeasurementCreate(StrictModel):
    angle_unit: AngleUnit
    length_unit: LengthUnit
    frame: Frame = Field(description="Frame of the points: robot base or tracker.")
    markers: list[Name] = Field(default_factory=lambda: ["marker"], min_length=1)
    joint_names: list[Name] | None = Field(
        default=None, description="Order of the q values (default: the robot's joint order)."
    )
    poses: list[MeasurementPoseCreate] = Field(min_length=1)


class MeasurementPublic(BaseModel):
    id: str
    robot_id: str
    sha256: str = Field(description="Content hash of the SI measurement set.")
    n_poses: int
    n_markers: int
    n_orientations: int = Field(
        default=0,
        description="Measured orientations (pose × marker pairs of 6-DoF readings); 0 for a set "
        "of points.",
    )
    sigma_rotation_unit: Literal["rad"] | None = Field(
        default=None,
        description="Unit of `data.sigma_rotation`, the per-axis σ of the orientations (`data."
        "orientations`: unit quaternions [w, x, y, z], null = none): rad; null without "
        "orientations.",
    )
    frame: Frame
    markers: list[str]
    joint_names: list[str]
    warnings: list[str]
    created_at: datetime
    data: dict[str, Any] | None = Field(
        default=None, description="The measurement set, SI (m, rad); on GET only."
    )

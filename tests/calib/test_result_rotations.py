"""What a result says about measured orientations (6-DoF): the rotation errors before and
after, the identified marker frames, their JSON (degrees, quaternions) and its round trip
through ``CalibrationResult.from_json``; a position-only result has none of it."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from kinecal.calib.identify.result import CalibrationResult
from kinecal.calib.identify.rotation_result import (
    RotationErrorStatistics,
    rotation_error_statistics,
)
from tests.support.six_dof import calibration

ROTATION_KEYS = {"rotation_statistics", "marker_rotations", "marker_rotations_unit"}


def test_rotation_statistics_of_a_6dof_result():
    _, problem, result = calibration()
    rs = result.rotation_statistics
    assert rs is not None and result.converged
    assert rs.train_before.n == rs.train_after.n == 20
    assert rs.validation_before is not None and rs.validation_after is not None
    assert rs.validation_after.n == 10
    # the fit brings the orientations to their noise (0.01° per orientation)
    assert rs.train_after.mean < 0.05 * rs.train_before.mean
    assert rs.train_after.rms < math.radians(0.05)
    angles = np.linalg.norm(problem.rotation_errors(result.x), axis=-1)
    assert rs.train_after.max == pytest.approx(float(np.nanmax(angles)), rel=1e-12)
    val = np.linalg.norm(problem.rotation_errors(result.x, problem.validation), axis=-1)
    assert rs.validation_after.mean == pytest.approx(float(np.nanmean(val)), rel=1e-12)
    R = problem.error_model.marker_rotations(result.x)
    assert list(result.marker_rotations) == ["marker"]
    assert np.abs(result.marker_rotations["marker"] - R[0]).max() < 1e-15


def test_rotation_error_statistics_skip_missing_orientations():
    e = np.array([[[3e-3, 4e-3, 0.0]], [[np.nan] * 3]])
    st = rotation_error_statistics(e)
    assert st.n == 1 and st.mean == pytest.approx(5e-3) and st.std == 0.0
    assert rotation_error_statistics(np.full((2, 1, 3), np.nan)).n == 0
    assert RotationErrorStatistics.from_json(st.to_json()).max == pytest.approx(5e-3, rel=1e-15)


def test_the_json_is_in_degrees_and_reads_back():
    nominal, problem, result = calibration()
    doc = json.loads(json.dumps(result.to_json(), allow_nan=False))
    rs = doc["rotation_statistics"]
    assert rs["angle_unit"] == "deg"
    after = rs["train"]["after"]
    assert set(after) == {"n_orientations", "mean_deg", "std_deg", "max_deg", "rms_deg"}
    assert after["mean_deg"] == pytest.approx(
        math.degrees(result.rotation_statistics.train_after.mean)
    )
    assert rs["validation"]["after"]["n_orientations"] == 10
    frame = doc["marker_rotations"]["marker"]
    assert set(frame) == {"quaternion_wxyz", "rpy_deg"}
    assert "tool frame" in doc["marker_rotations_unit"]
    q = np.array(frame["quaternion_wxyz"])
    assert abs(np.linalg.norm(q) - 1) < 1e-12 and q[0] >= 0

    loaded = CalibrationResult.from_json(doc, nominal)
    R = result.marker_rotations["marker"]
    assert np.abs(loaded.marker_rotations["marker"] - R).max() < 1e-12
    # the stored problem carries the marker frame parameters: the model rebuilt is the same
    assert loaded.problem.error_model.names == problem.error_model.names
    got = loaded.problem.error_model.marker_rotations(loaded.x)[0]
    assert np.abs(got - R).max() < 1e-12
    lr = loaded.rotation_statistics
    assert lr is not None and lr.train_after.n == 20
    assert lr.validation_after.rms == pytest.approx(result.rotation_statistics.validation_after.rms)
    again = json.loads(json.dumps(loaded.to_json(), allow_nan=False))
    assert _close(again["rotation_statistics"], doc["rotation_statistics"])
    assert _close(again["marker_rotations"], doc["marker_rotations"])
    assert again["marker_rotations_unit"] == doc["marker_rotations_unit"]


def test_a_position_only_result_has_no_rotation_keys():
    nominal, _, result = calibration(oriented=False)
    assert result.rotation_statistics is None and dict(result.marker_rotations) == {}
    doc = json.loads(json.dumps(result.to_json(), allow_nan=False))
    assert not ROTATION_KEYS & set(doc)
    loaded = CalibrationResult.from_json(doc, nominal)
    assert loaded.rotation_statistics is None and dict(loaded.marker_rotations) == {}
    assert not ROTATION_KEYS & set(loaded.to_json())


def _close(a, b) -> bool:
    """Equal JSON, floats to 1e-9 relative (unit conversions round)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b

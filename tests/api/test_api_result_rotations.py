"""The job result document of a 6-DoF calibration carries the rotation errors and the identified
marker frames, as the OpenAPI document declares them (CalibrationResultPublic); a position-only
one has none of these fields.

The document is built by the job pipeline's own builder from a result computed here: measurement
uploads do not take orientations yet, so no job can be run on a 6-DoF set through the server."""

from __future__ import annotations

import copy
import json
import time
from typing import Any

import jsonschema
import numpy as np

from kinecal.api.openapi import openapi_document
from kinecal.api.schemas.results import MarkerRotationPublic, RotationErrorStatisticsPublic
from kinecal.calib.data.export import export_result
from kinecal.jobs.pipeline import JobSpec, _result_document
from tests.support.six_dof import calibration

ROTATION_FIELDS = {"rotation_statistics", "marker_rotations", "marker_rotations_unit"}


def _document(oriented: bool) -> dict[str, Any]:
    _, problem, result = calibration(oriented)
    out = export_result(result, q=np.asarray(problem.measurements.q))
    spec = JobSpec(
        job_id="job_1",
        robot_id="space-manipulator",
        measurement_id="ms_1",
        validation_measurement_id="ms_2",
        method="lm",
        error_model="dh",
        options={},
        seed=None,
        time_limit_s=60.0,
    )
    doc = _result_document(
        result, spec, None, out.check_document(), out.flange, "job_1", 1, time.perf_counter()
    )
    return json.loads(json.dumps(doc, allow_nan=False))


def _strict_validator(name: str) -> jsonschema.Draft202012Validator:
    """A validator of components schema ``name`` where the rotation objects allow no other
    property than the ones declared."""
    components = copy.deepcopy(openapi_document()["components"])
    for schema in ("RotationStatisticsPublic", "RotationBeforeAfterPublic", "MarkerRotationPublic"):
        components["schemas"][schema]["additionalProperties"] = False
    components["schemas"]["RotationErrorStatisticsPublic"]["additionalProperties"] = False
    root = {"$ref": f"#/components/schemas/{name}", "components": components}
    return jsonschema.Draft202012Validator(root)


def test_the_job_result_carries_rotation_errors_and_marker_frames() -> None:
    doc = _document(oriented=True)
    errors = [e.message for e in _strict_validator("CalibrationResultPublic").iter_errors(doc)]
    assert errors == []
    rs = doc["rotation_statistics"]
    assert rs["angle_unit"] == "deg"
    after = rs["train"]["after"]
    assert set(after) == set(RotationErrorStatisticsPublic.model_fields)
    assert after["n_orientations"] == 20 and rs["validation"]["after"]["n_orientations"] == 10
    assert after["mean_deg"] < 0.05 * rs["train"]["before"]["mean_deg"]
    frame = doc["marker_rotations"]["marker"]
    assert set(frame) == set(MarkerRotationPublic.model_fields)
    assert len(frame["quaternion_wxyz"]) == 4 and len(frame["rpy_deg"]) == 3
    assert "deg" in doc["marker_rotations_unit"]


def test_a_position_only_job_result_has_no_rotation_fields() -> None:
    doc = _document(oriented=False)
    assert not ROTATION_FIELDS & set(doc)
    assert list(_strict_validator("CalibrationResultPublic").iter_errors(doc)) == []


def test_the_schema_declares_the_fields_with_units() -> None:
    props = openapi_document()["components"]["schemas"]["CalibrationResultPublic"]["properties"]
    assert set(props) >= ROTATION_FIELDS
    stats = openapi_document()["components"]["schemas"]["RotationErrorStatisticsPublic"]
    for name in ("mean_deg", "std_deg", "max_deg", "rms_deg"):
        assert "deg" in stats["properties"][name]["description"]

"""The exported URDF's marker frames: a marker whose orientation was measured (6-DoF) gets the
identified rotation R_tool_marker, from the result and from its JSON read back (``kinecal
export``); a position-only marker keeps the tool frame's orientation."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin

from kinecal.calib.data.export import export_result
from kinecal.calib.identify.result import CalibrationResult
from tests.support.six_dof import calibration


def _marker_frame(urdf: str, tool: str, marker: str, q: np.ndarray) -> np.ndarray:
    """R_tool_marker (3, 3) of the reloaded URDF at joint values q."""
    model = pin.buildModelFromXML(urdf)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    T_tool = data.oMf[model.getFrameId(tool)]
    T_marker = data.oMf[model.getFrameId(marker)]
    return np.asarray((T_tool.inverse() * T_marker).rotation)


def test_the_marker_frame_carries_the_identified_rotation():
    nominal, problem, result = calibration()
    q = np.asarray(problem.measurements.q)
    R = result.marker_rotations["marker"]
    out = export_result(result, q=q)
    assert out.check.passed
    tool = result.corrected_model.tool_frame
    for qi in q[:3]:
        assert np.abs(_marker_frame(out.urdf, tool, "marker", qi) - R).max() < 1e-9
    # the same from the result file (kinecal export)
    doc = json.loads(json.dumps(result.to_json(), allow_nan=False))
    loaded = CalibrationResult.from_json(doc, nominal)
    again = export_result(loaded, q=q, flange=out.flange)
    assert np.abs(_marker_frame(again.urdf, tool, "marker", q[0]) - R).max() < 1e-9


def test_a_position_only_marker_keeps_the_tool_orientation():
    _, problem, result = calibration(oriented=False)
    out = export_result(result, q=np.asarray(problem.measurements.q))
    assert 'rpy="0 0 0"/>\n  </joint>' in out.urdf.split("calibrated marker marker")[1]
    tool = result.corrected_model.tool_frame
    got = _marker_frame(out.urdf, tool, "marker", np.asarray(problem.measurements.q)[0])
    assert np.abs(got - np.eye(3)).max() < 1e-12

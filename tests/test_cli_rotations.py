"""``kinecal calibrate``'s summary line names the rotation errors (deg) of measured orientations
next to the position errors, and nothing of them for position-only sets.

Built from a result computed here: the CSV reader does not take orientation columns yet, so the
command itself cannot be run on a 6-DoF set."""

from __future__ import annotations

import math

from kinecal.commands.calibrate import _summary
from tests.support.six_dof import calibration


def test_the_summary_names_the_rotation_errors() -> None:
    _, _, result = calibration()
    rs = result.rotation_statistics
    line = _summary(result, "", None, None)
    train = (
        f"; train rotation mean {math.degrees(rs.train_before.mean):.4f} -> "
        f"{math.degrees(rs.train_after.mean):.4f} deg"
    )
    val = (
        f"; validation rotation mean {math.degrees(rs.validation_before.mean):.4f} -> "
        f"{math.degrees(rs.validation_after.mean):.4f} deg"
    )
    assert train + val in line
    # right after the position errors
    assert line.index("validation mean") < line.index("train rotation mean")
    assert line.index("validation rotation mean") < line.index("parameters free")


def test_a_position_only_summary_has_no_rotation() -> None:
    _, _, result = calibration(oriented=False)
    assert "rotation" not in _summary(result, "", None, None)

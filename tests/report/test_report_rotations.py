"""The report of a 6-DoF calibration shows the rotation errors before / after and the
identified marker frames, in degrees with the report's number format; a position-only report
has neither."""

from __future__ import annotations

import json
import re
from typing import Any

from kinecal.report import render_report
from kinecal.report.cells import _f
from tests.support.six_dof import calibration


def _table(page: str, table_id: str) -> str:
    found = re.search(rf"<table id='{table_id}'>.*?</table>", page)
    assert found is not None, table_id
    return found.group(0)


def test_the_report_shows_rotation_errors_and_marker_frames() -> None:
    _, _, result = calibration()
    doc = json.loads(json.dumps(result.to_json(), allow_nan=False))
    page = render_report(doc)
    assert "<h2 id='rotation-statistics'>Rotation error before / after (deg)</h2>" in page
    stats = _table(page, "rotation-stats-table")
    rs: dict[str, Any] = doc["rotation_statistics"]
    for key in ("train", "validation"):
        for stage in ("before", "after"):
            st = rs[key][stage]
            row = (
                f"<tr><td class='l'>{key}</td><td class='l'>{stage}</td>"
                f"<td>{st['n_orientations']}</td><td>{_f(st['mean_deg'])}</td>"
                f"<td>{_f(st['std_deg'])}</td><td>{_f(st['max_deg'])}</td>"
                f"<td>{_f(st['rms_deg'])}</td></tr>"
            )
            assert row in stats, (key, stage)
    frames = _table(page, "marker-rotations-table")
    rpy = doc["marker_rotations"]["marker"]["rpy_deg"]
    assert "<td class='l'>marker</td>" + "".join(f"<td>{_f(v)}</td>" for v in rpy) in frames
    w = doc["marker_rotations"]["marker"]["quaternion_wxyz"][0]
    assert f"({_f(w)}, " in frames
    # the domain result gives the same sections
    page = render_report(result, export_check=False)
    assert "id='rotation-stats-table'" in page and "id='marker-rotations-table'" in page


def test_a_position_only_report_has_no_rotation_sections(result_json: dict[str, Any]) -> None:
    page = render_report(result_json)
    assert "rotation-stat" not in page and "marker-rotations" not in page
    _, _, result = calibration(oriented=False)
    page = render_report(result.to_json())
    assert "rotation-stat" not in page and "marker-rotations" not in page

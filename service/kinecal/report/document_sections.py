"""Sections that make the report a document to hand to a customer: where it comes from
(provenance), the set-up as identified (absolute registration and marker positions), the
ISO 9283-style accuracy test, and what the problem build warned about (Hayati rows, guesses).

Mixed into the page (:class:`kinecal.report.html._Page`); ``self.d`` is the result JSON (mm,
deg), ``self.c`` the :class:`~kinecal.report.context.ReportContext`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .cells import _e, _f, _get
from .context import ReportContext


class DocumentSections:
    d: Mapping[str, Any]
    c: ReportContext

    def _provenance(self) -> str:
        from .. import __version__

        p = dict(self.c.provenance)
        inputs = p.pop("inputs", None)
        rows = [("kinecal", __version__)]
        rows.append(("generated (UTC)", str(p.pop("generated", "not recorded"))))
        robot = (self.c.robot or {}).get("name") or self.d.get("robot")
        if robot:
            rows.append(("robot", str(robot)))
        if self.d.get("robot_sha256"):
            rows.append(("robot model SHA-256", str(self.d["robot_sha256"])))
        rows.append(("method", str(self.d.get("method", "?"))))
        em = self.d.get("error_model_options")
        if isinstance(em, Mapping) and em.get("kind"):
            rows.append(("error model", str(em["kind"])))
        for key, value in p.items():
            rows.append((str(key), str(value)))
        body = "".join(
            f"<tr><th class='l'>{_e(k)}</th><td class='l'>{_e(v)}</td></tr>" for k, v in rows
        )
        out = [
            "<h2 id='provenance'>Provenance</h2>",
            f"<table id='provenance-table'>{body}</table>",
        ]
        if isinstance(inputs, Mapping) and inputs:
            out.append(
                "<table id='inputs-table'><tr><th class='l'>input</th>"
                "<th class='l'>SHA-256</th></tr>"
            )
            for label, digest in inputs.items():
                out.append(
                    f"<tr><td class='l'>{_e(label)}</td><td class='l'><code>{_e(digest)}"
                    "</code></td></tr>"
                )
            out.append("</table>")
        options = self.d.get("options")
        if isinstance(options, Mapping) and options:
            shown = ", ".join(f"{k} = {_plain(v)}" for k, v in sorted(options.items()))
            out.append(f"<p class='note' id='options'>Solver options as used: {_e(shown)}.</p>")
        return "".join(out)

    def _setup_identified(self) -> str:
        reg = self.d.get("registration")
        offsets = self.d.get("marker_offsets")
        if not isinstance(reg, Mapping) and not isinstance(offsets, Mapping):
            return ""
        out = ["<h2 id='setup'>Measurement set-up as identified</h2>"]
        T = reg.get("T_tracker_base") if isinstance(reg, Mapping) else None
        if isinstance(reg, Mapping) and isinstance(T, list) and len(T) == 4:
            t = [T[i][3] for i in range(3)]
            rpy = _rpy_deg(T)
            how = "identified" if reg.get("identified") else "given (not identified)"
            out.append(
                "<p>Robot base in the measurement frame "
                f"({_e(how)}): position ({', '.join(_f(v, 3) for v in t)}) mm, orientation "
                f"roll / pitch / yaw ({', '.join(_f(v, 4) for v in rpy)}) deg.</p>"
            )
        if isinstance(offsets, Mapping) and offsets:
            out.append(
                "<table id='markers-table'><tr><th class='l'>marker</th><th>x (mm)</th>"
                "<th>y (mm)</th><th>z (mm)</th></tr>"
            )
            for name, xyz in offsets.items():
                cells = "".join(f"<td>{_f(v, 3)}</td>" for v in (xyz or [None] * 3)[:3])
                out.append(f"<tr><td class='l'>{_e(name)}</td>{cells}</tr>")
            out.append(
                "</table><p class='note'>Marker positions in the tool frame, absolute (not the"
                " change from the nominal guess).</p>"
            )
        out.append(self._marker_rotations())
        return "".join(out)

    def _marker_rotations(self) -> str:
        """The identified frames of the markers whose orientation was measured (6-DoF)."""
        rotations = self.d.get("marker_rotations")
        if not isinstance(rotations, Mapping) or not rotations:
            return ""
        out = [
            "<table id='marker-rotations-table'><tr><th class='l'>marker</th><th>roll (deg)</th>"
            "<th>pitch (deg)</th><th>yaw (deg)</th><th class='l'>quaternion (w, x, y, z)</th>"
            "</tr>"
        ]
        for name, entry in rotations.items():
            if not isinstance(entry, Mapping):
                continue
            rpy = "".join(f"<td>{_f(v)}</td>" for v in (entry.get("rpy_deg") or [None] * 3)[:3])
            quat = ", ".join(_f(v) for v in entry.get("quaternion_wxyz") or ())
            out.append(f"<tr><td class='l'>{_e(name)}</td>{rpy}<td class='l'>({quat})</td></tr>")
        out.append(
            "</table><p class='note'>Marker frame orientations in the tool frame, identified "
            "from the measured orientations (URDF roll / pitch / yaw, R = Rz(yaw) Ry(pitch) "
            "Rx(roll)).</p>"
        )
        return "".join(out)

    def _accuracy_test(self) -> str:
        iso = self.d.get("accuracy_test")
        if not isinstance(iso, Mapping) or not iso.get("poses"):
            return ""
        s = iso.get("summary_mm") or {}
        out = [
            "<h2 id='accuracy-test'>Pose accuracy and repeatability (ISO 9283, position)</h2>",
            f"<p>{_e(iso.get('n_poses'))} validation poses visited several times. Pose accuracy"
            " AP: distance from the mean attained position to the commanded one, with the"
            " nominal model (before) and the calibrated model (after). Repeatability RP: radius"
            " l̄ + 3 S_l of the sphere around the mean that holds the attained positions."
            f" Worst AP {_f(_get(s, 'ap_before_max'), 3)} mm before, "
            f"{_f(_get(s, 'ap_after_max'), 3)} mm after; worst RP "
            f"{_f(_get(s, 'rp_max'), 3)} mm.</p>",
            "<table id='accuracy-table'><tr><th class='l'>pose</th><th class='l'>marker</th>"
            "<th>visits</th><th>AP before (mm)</th><th>AP after (mm)</th><th>RP (mm)</th></tr>",
        ]
        for p in iso["poses"]:
            if not isinstance(p, Mapping):
                continue
            out.append(
                f"<tr><td class='l'>{_e(p.get('pose'))}</td><td class='l'>{_e(p.get('marker'))}"
                f"</td><td>{_e(p.get('n_visits'))}</td><td>{_f(p.get('ap_before_mm'), 3)}</td>"
                f"<td>{_f(p.get('ap_after_mm'), 3)}</td><td>{_f(p.get('rp_mm'), 3)}</td></tr>"
            )
        out.append("</table>")
        if iso.get("cycles_short"):
            out.append(
                f"<p class='note'>Fewer visits per pose than the standard's "
                f"{_e(iso.get('standard_cycles', 30))} cycles: the repeatability is less certain"
                " than the standard's.</p>"
            )
        single = iso.get("single_visit_pose_ids") or []
        if single:
            out.append(
                f"<p class='note'>{len(single)} validation poses were visited once and are not"
                " in the test.</p>"
            )
        return "".join(out)

    def _warnings(self) -> str:
        if not self.c.warnings:
            return ""
        items = "".join(f"<li>{_e(w)}</li>" for w in self.c.warnings)
        return (
            "<h2 id='warnings'>What the problem set-up noticed</h2>"
            f"<ul id='warnings-list'>{items}</ul>"
        )


def _plain(v: Any) -> str:
    if isinstance(v, float):
        return _f(v)
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{k}: {_plain(x)}" for k, x in v.items()) + "}"
    return str(v)


def _rpy_deg(T: list[list[Any]]) -> tuple[float, float, float]:
    """Roll, pitch, yaw (deg, URDF convention: :func:`~kinecal.calib.robot.transforms.matrix_rpy`)
    of a 4x4 list; NaN when it holds no rotation."""
    from ..calib.robot.transforms import matrix_rpy

    try:
        R = np.array([[float(T[i][j]) for j in range(3)] for i in range(3)])
    except (TypeError, ValueError, IndexError):
        return (math.nan, math.nan, math.nan)
    roll, pitch, yaw = matrix_rpy(R)
    return (math.degrees(roll), math.degrees(pitch), math.degrees(yaw))

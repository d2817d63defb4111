"""The report sections on what the fit found: statistics before/after (positions, and rotations
of measured orientations), the parameter table,
identifiability, outliers, residual structure and compliance.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

from .cells import _axis_value, _display_unit, _e, _f, _outlier_items, _param
from .context import PageSections


def _stages(
    statistics: Mapping[str, Any],
) -> Iterator[tuple[str, str, Mapping[str, Any], Mapping[str, Any]]]:
    """``(set, stage, set block, stage statistics)`` of a statistics document: train then
    validation, before then after, skipping what is absent."""
    for key in ("train", "validation"):
        block = statistics.get(key)
        if not isinstance(block, Mapping):
            continue
        for stage in ("before", "after"):
            st = block.get(stage)
            if isinstance(st, Mapping):
                yield key, stage, block, st


class FitSections(PageSections):
    """Fit sections of the report page (mixed into the page)."""

    def _statistics(self) -> str:
        s = self.d.get("statistics") or {}
        if not s:
            return ""
        out = [
            "<h2 id='statistics'>Position error before / after (mm)</h2>",
            "<table id='stats-table'><tr><th class='l'>set</th><th class='l'>stage</th>"
            "<th>poses</th><th>mean</th><th>std</th><th>max</th><th>RMS</th>"
            "<th>x range</th><th>y range</th><th>z range</th></tr>",
        ]
        for key, stage, block, st in _stages(s):
            ranges = []
            for k, ax in enumerate("xyz"):
                lo = _axis_value(st.get("axis_min_mm"), ax, k)
                hi = _axis_value(st.get("axis_max_mm"), ax, k)
                ranges.append("—" if lo is None else f"{_f(lo, 3)} … {_f(hi, 3)}")
            n = st.get("n_points", st.get("n_poses", block.get("n_poses")))
            out.append(
                f"<tr><td class='l'>{_e(key)}</td><td class='l'>{stage}</td>"
                f"<td>{_e(n) if n is not None else '—'}</td><td>{_f(st.get('mean_mm'))}</td>"
                f"<td>{_f(st.get('std_mm'))}</td><td>{_f(st.get('max_mm'))}</td>"
                f"<td>{_f(st.get('rms_mm'))}</td>"
                + "".join(f"<td>{r}</td>" for r in ranges)
                + "</tr>"
            )
        out.append("</table>")
        noise = self.d.get("noise")
        if isinstance(noise, Mapping) and noise.get("sigma_mm") is not None:
            out.append(
                f"<p class='note'>measurement noise σ = {_f(noise['sigma_mm'], 5)} mm per axis "
                f"({_e(noise.get('source', ''))})</p>"
            )
        truth = s.get("validation_truth") or s.get("truth")
        if isinstance(truth, Mapping):
            out.append(
                f"<p class='note'>against the noise-free truth: mean {_f(truth.get('mean_mm'))} "
                f"mm, max {_f(truth.get('max_mm'))} mm</p>"
            )
        return "".join(out)

    def _rotation_statistics(self) -> str:
        """Rotation errors of measured orientations (6-DoF sets only), deg."""
        s = self.d.get("rotation_statistics")
        if not isinstance(s, Mapping):
            return ""
        out = [
            "<h2 id='rotation-statistics'>Rotation error before / after (deg)</h2>",
            "<table id='rotation-stats-table'><tr><th class='l'>set</th><th class='l'>stage</th>"
            "<th>orientations</th><th>mean</th><th>std</th><th>max</th><th>RMS</th></tr>",
        ]
        for key, stage, _block, st in _stages(s):
            n = st.get("n_orientations")
            out.append(
                f"<tr><td class='l'>{_e(key)}</td><td class='l'>{stage}</td>"
                f"<td>{_e(n) if n is not None else '—'}</td><td>{_f(st.get('mean_deg'))}</td>"
                f"<td>{_f(st.get('std_deg'))}</td><td>{_f(st.get('max_deg'))}</td>"
                f"<td>{_f(st.get('rms_deg'))}</td></tr>"
            )
        out.append(
            "</table><p class='note'>Angle between the model's and the measured marker frame of "
            "each measured orientation (6-DoF measurements).</p>"
        )
        return "".join(out)

    def _parameters(self) -> str:
        params = self.d.get("parameters") or []
        if not params:
            return ""
        out = [
            "<h2 id='parameters'>Identified parameters</h2>",
            "<p class='note'>lengths in mm, angles in degrees; σ from σ²(JᵀJ)⁻¹. Parameters the "
            "data cannot determine are held at nominal and shown greyed, without a value.</p>",
            "<table id='param-table'><tr><th class='l'>parameter</th><th class='l'>group</th>"
            "<th class='l'>unit</th><th>nominal</th><th>identified</th><th>Δ</th><th>σ</th>"
            "<th class='l'>identifiable</th></tr>",
        ]
        for p in params:
            if not isinstance(p, Mapping):
                continue
            unit, scale = _display_unit(p)
            ident = p.get("identifiable")
            nominal = _param(p, "nominal", scale)
            identified = _param(p, "identified", scale)
            delta = _param(p, "delta", scale)
            std = _param(p, "std", scale)
            if std is None:
                std = _param(p, "stddev", scale)
            if std is None:
                std = _param(p, "sigma", scale)
            if ident is not False and p.get("estimated") is False:
                row = (
                    f"<tr class='unid'><td class='l'>{_e(p.get('name'))}</td>"
                    f"<td class='l'>{_e(p.get('group', ''))}</td><td class='l'>{unit}</td>"
                    f"<td>{_f(nominal)}</td><td colspan='3' class='l'>fixed at nominal "
                    f"(by the error-model options)</td><td class='l'>yes</td></tr>"
                )
            elif ident is False:
                row = (
                    f"<tr class='unid'><td class='l'>{_e(p.get('name'))}</td>"
                    f"<td class='l'>{_e(p.get('group', ''))}</td><td class='l'>{unit}</td>"
                    f"<td>{_f(nominal)}</td><td colspan='3' class='l'>held at nominal "
                    f"(not identifiable from these poses)</td><td class='l'>no</td></tr>"
                )
            else:
                row = (
                    f"<tr><td class='l'>{_e(p.get('name'))}</td>"
                    f"<td class='l'>{_e(p.get('group', ''))}</td><td class='l'>{unit}</td>"
                    f"<td>{_f(nominal)}</td><td>{_f(identified)}</td><td>{_f(delta)}</td>"
                    f"<td>{_f(std)}</td><td class='l'>{'yes' if ident else _e(ident)}</td></tr>"
                )
            out.append(row)
        out.append("</table>")
        return "".join(out)

    def _identifiability(self) -> str:
        idf = self.d.get("identifiability")
        if not isinstance(idf, Mapping):
            return ""
        rank, n = idf.get("rank"), idf.get("n_parameters")
        cls = "ok" if rank is not None and rank == n else "warn"
        out = [
            "<h2 id='identifiability'>Identifiability</h2><p>",
            f"rank <span class='badge {cls}'>{_e(rank)} / {_e(n)}</span> · condition number "
            f"{_f(idf.get('condition_number'), 3)} · observability index O1 "
            f"{_f(idf.get('o1'), 5)}</p>",
        ]
        un = idf.get("unidentifiable") or []
        if un:
            out.append(f"<p>not identifiable (held at nominal): {_e(', '.join(map(str, un)))}</p>")
        combos = idf.get("combinations") or []
        if combos:
            out.append("<p>combinations the data determines:</p><ul>")
            out.extend(f"<li><code>{_e(c)}</code></li>" for c in combos)
            out.append("</ul>")
        return "".join(out)

    def _outliers(self) -> str:
        flags = self.d.get("outliers")
        out = ["<h2 id='outliers'>Outliers</h2>"]
        if flags is None:
            res = self.d.get("residuals")
            flags = res.get("outliers") if isinstance(res, Mapping) else None
        if flags is None:
            out.append("<p class='note'>no outlier information in this result.</p>")
            return "".join(out)
        items = _outlier_items(flags, self.c.pose_ids.get("train"))
        if not items:
            out.append("<p><span class='badge ok'>none flagged</span></p>")
        else:
            out.append(
                f"<p><span class='badge warn'>{len(items)} flagged</span> (down-weighted by the "
                "robust loss)</p><ul>"
            )
            out.extend(f"<li>{_e(i)}</li>" for i in items)
            out.append("</ul>")
        return "".join(out)

    def _residual_structure(self) -> str:
        """Residual vs joint angles, distance, pose order, gravity torques, and the diagnosis."""
        doc = self.d.get("residual_structure")
        if not isinstance(doc, Mapping):
            return ""
        from .figures import residual_structure_figure, svg_for_html

        items = "".join(f"<li>{_e(t)}</li>" for t in doc.get("diagnosis", []))
        svg = svg_for_html(residual_structure_figure(doc))
        return (
            "<h2 id='residual-structure'>Residual structure</h2>"
            f"<ul id='residual-diagnosis'>{items}</ul>"
            f"<figure id='fig-residual-structure' class='fig'>{svg}<figcaption>Per-pose error "
            "after the fit against each joint angle, the distance from the tracker, the pose "
            "order and the gravity torques; red: a trend (Spearman rho) or a dependence (eta2, "
            "8 bins) that is significant and large.</figcaption></figure>"
        )

    def _compliance(self) -> str:
        """Joint compliance, reported apart from the geometry (jobs with compliance only)."""
        doc = self.d.get("compliance")
        if isinstance(doc, Mapping):
            joints, options = doc.get("joints"), doc.get("options")
        else:  # a list of per-joint entries (wu2015_study.Wu2015Evaluation.to_json)
            joints, options = doc, None
        if not joints:
            return ""
        out = ["<h2 id='compliance'>Joint compliance</h2>"]
        if isinstance(options, Mapping):
            payload = options.get("payload")
            load = ""
            if isinstance(payload, Mapping):
                com = ", ".join(_f(float(v) * 1e3, 1) for v in payload.get("com_m") or ())
                load = f"; payload {_f(payload.get('mass_kg'), 3)} kg at ({com}) mm, tool frame"
            out.append(
                f"<p class='note'>deflection = −compliance × gravity torque (source "
                f"<code>{_e(options.get('source', '?'))}</code>{load}). Not in the corrected "
                "URDF, which stays geometric.</p>"
            )
        out.append(
            "<table id='compliance-table'><tr><th class='l'>joint</th><th>compliance</th>"
            "<th>σ</th><th class='l'>unit</th><th>stiffness</th><th class='l'>unit</th>"
            "<th>max deflection</th><th>max torque</th><th class='l'>identified</th></tr>"
        )
        for j in joints:
            if not isinstance(j, Mapping):
                continue
            out.append(
                f"<tr><td class='l'>{_e(j.get('joint'))}</td><td>{_f(j.get('compliance'))}</td>"
                f"<td>{_f(j.get('std'))}</td><td class='l'>{_e(j.get('compliance_unit', ''))}</td>"
                f"<td>{_f(j.get('stiffness'), 1)}</td>"
                f"<td class='l'>{_e(j.get('stiffness_unit', ''))}</td>"
                f"<td>{_f(j.get('max_deflection'), 3)} {_e(j.get('max_deflection_unit', ''))}</td>"
                f"<td>{_f(j.get('max_torque'), 2)} {_e(j.get('max_torque_unit', ''))}</td>"
                f"<td class='l'>{'yes' if j.get('identified') else 'no'}</td></tr>"
            )
        out.append("</table>")
        return "".join(out)

"""The calibration report: one self-contained HTML page a person can read at a glance.

:func:`render_report` takes either domain objects (a ``CalibrationResult`` and, optionally, its
``CalibrationProblem``, the sampling plan, the nominal robot) or the stored JSON of a result
(``CalibrationResult.to_json()``, as the job store keeps it) and returns the page as a ``str``:
robot, plan, statistics before/after, parameter table with uncertainties and identifiability,
outliers, export check and figures. Figures are inline SVG; the page loads nothing (no network,
no scripts; a Content-Security-Policy forbids both), so it can be mailed or archived as is.

Inside everything is SI; the page shows millimetres and degrees, and says so in every header.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .cells import _e, _f, _get
from .context import ReportContext, _derive_context, _merge, _result_json
from .document_sections import DocumentSections
from .fit_sections import FitSections
from .output_sections import OutputSections
from .setup_sections import SetupSections

__all__ = ["render_report"]

_CSP = "default-src 'none'; style-src 'unsafe-inline'; img-src data:"

_STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#1c1c1c;
background:#fafafa}
main{max-width:1100px;margin:0 auto;padding:18px 28px 60px}
h1{font-size:1.6em;margin:.3em 0 .1em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:2px solid
#dde3ea;padding-bottom:3px}h3{font-size:1.02em;margin:1.1em 0 .4em}
.sub{color:#555;margin:0 0 1em}
table{border-collapse:collapse;margin:.4em 0 1em;font-size:.88em;background:#fff}
th,td{border:1px solid #d6dbe1;padding:3px 8px;text-align:right}
th{background:#eef2f6}td.l,th.l{text-align:left}
tr.unid td{color:#888;font-style:italic}
.badge{display:inline-block;padding:2px 9px;border-radius:10px;font-weight:600;font-size:.85em}
.ok{background:#d7f0d8;color:#1d5e22}.warn{background:#fbecc5;color:#7a5300}
.bad{background:#f7d4d4;color:#8a1c1c}
.kpi{display:flex;gap:14px;flex-wrap:wrap;margin:.6em 0}
.kpi div{background:#fff;border:1px solid #d6dbe1;border-radius:6px;padding:8px 14px;
min-width:150px}
.kpi b{display:block;font-size:1.35em}
figure{margin:1em 0;background:#fff;border:1px solid #d6dbe1;border-radius:6px;padding:8px}
figure svg{width:100%;max-width:900px;height:auto;display:block}
figcaption{color:#444;font-size:.88em;margin-top:4px}
.note{color:#555;font-size:.9em}code{background:#eef2f6;padding:0 3px;border-radius:3px}
"""


def render_report(
    result: Any,
    *,
    problem: Any = None,
    robot: Any = None,
    plan: Any = None,
    context: ReportContext | None = None,
    export_check: bool = True,
    title: str | None = None,
) -> str:
    """The self-contained HTML report of one calibration.

    ``result``: a ``CalibrationResult`` or its JSON (``to_json()``, a mapping). ``problem``: the
    ``CalibrationProblem`` it was solved on (gives per-point errors before/after for the
    figures, the nominal robot and the measurement layout; with a JSON result the solution is
    read back from its parameter table, :func:`.context.x_from_json`). ``robot``: the nominal
    ``RobotModel`` (defaults to ``problem.model`` when there is one). ``plan``: a sampling plan
    (a ``SamplingPlan``, or a mapping with ``points`` (N,3) m and ``layers`` (N,)).
    ``context``: precomputed extras (:class:`ReportContext`) that override what is derived
    here. ``export_check``: run the export consistency check (reload the corrected URDF) on a
    domain result when no value is
    given. Returns the page (UTF-8 text).
    """
    data = _result_json(result)
    if problem is None and not isinstance(result, Mapping):
        problem = getattr(result, "problem", None)
    if "compliance" not in data and not isinstance(result, Mapping):
        from ..calib.problem.compliant import compliance_document

        compliance = compliance_document(result)
        if compliance is not None:
            data["compliance"] = compliance
    if "residual_structure" not in data and not isinstance(result, Mapping):
        from ..calib.identify.residual_structure import residual_structure

        structure = residual_structure(result)
        if structure is not None:
            data["residual_structure"] = structure.to_json()
    ctx = _derive_context(result, data, problem, robot, plan, export_check)
    if context is not None:
        ctx = _merge(ctx, context)
    if title is not None:
        ctx = _merge(ctx, ReportContext(title=title))
    if "generated" not in ctx.provenance:
        from datetime import UTC, datetime

        now = datetime.now(UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")
        ctx = _merge(ctx, ReportContext(provenance={**ctx.provenance, "generated": now}))
    return _Page(data, ctx).render()


class _Page(SetupSections, FitSections, OutputSections, DocumentSections):
    """The page: header, summary and verdict here; the other sections from the mixins
    (:mod:`.setup_sections`, :mod:`.fit_sections`, :mod:`.output_sections`,
    :mod:`.document_sections`)."""

    def __init__(self, data: Mapping[str, Any], ctx: ReportContext):
        self.d = data
        self.c = ctx
        self.parts: list[str] = []

    def render(self) -> str:
        method = self.d.get("method", "?")
        title = self.c.title or f"Calibration report — {method}"
        body = [
            self._header(title),
            self._summary(),
            self._verdict(),
            self._provenance(),
            self._robot(),
            self._plan(),
            self._statistics(),
            self._rotation_statistics(),
            self._accuracy_test(),
            self._parameters(),
            self._setup_identified(),
            self._identifiability(),
            self._warnings(),
            self._outliers(),
            self._compliance(),
            self._export(),
            self._flange(),
            self._comparison(),
            self._figures(),
            self._residual_structure(),
            *self.c.sections,
            self._notes(),
        ]
        return (
            "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            f"<meta http-equiv='Content-Security-Policy' content=\"{_CSP}\">"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>{_e(title)}</title><style>{_STYLE}</style></head>"
            f"<body><main>{''.join(b for b in body if b)}</main></body></html>\n"
        )

    # -- sections ------------------------------------------------------------------------------

    def _header(self, title: str) -> str:
        status = str(self.d.get("status", "?"))
        cls = "ok" if status == "converged" else ("warn" if status == "max-iterations" else "bad")
        msg = self.d.get("message") or ""
        return (
            f"<h1>{_e(title)}</h1><p class='sub'>method <code>{_e(self.d.get('method', '?'))}"
            f"</code> · status <span class='badge {cls}' id='status'>{_e(status)}</span>"
            f"{' · ' + _e(msg) if msg else ''}</p>"
        )

    def _summary(self) -> str:
        s = self.d.get("statistics") or {}
        cells = []
        for label, path in (
            ("train before, mean", ("train", "before", "mean_mm")),
            ("train after, mean", ("train", "after", "mean_mm")),
            ("validation after, mean", ("validation", "after", "mean_mm")),
            ("validation after, max", ("validation", "after", "max_mm")),
        ):
            v = _get(s, *path)
            if v is not None:
                cells.append(f"<div>{_e(label)}<b>{_f(v)} mm</b></div>")
        t = _get(self.d, "timing", "total_s")
        if t is not None:
            cells.append(f"<div>wall time<b>{_f(float(t) * 1e3, 1)} ms</b></div>")
        it = self.d.get("iterations")
        if it is not None:
            cells.append(f"<div>iterations<b>{_e(it)}</b></div>")
        return f"<div class='kpi' id='summary'>{''.join(cells)}</div>" if cells else ""

    def _verdict(self) -> str:
        v = self.d.get("verdict")
        if not isinstance(v, Mapping):
            return ""
        status = str(v.get("status", "?"))
        cls = {"accepted": "ok", "suspect": "warn"}.get(status, "bad")
        out = [
            "<h2 id='verdict'>Verdict</h2>",
            f"<p><span class='badge {cls}' id='verdict-status'>{_e(status)}</span> ",
        ]
        if status == "accepted":
            out.append("every plausibility gate passed.</p>")
        elif status == "suspect":
            out.append("have an expert look at the reasons before using the model.</p>")
        else:
            out.append(
                "do not hand this model to a controller; the reasons name the likely mistake.</p>"
            )
        reasons = [r for r in v.get("reasons") or [] if isinstance(r, Mapping)]
        if reasons:
            out.append("<ul id='verdict-reasons'>")
            for r in reasons:
                sev = str(r.get("severity", ""))
                out.append(
                    f"<li><span class='badge {'bad' if sev == 'rejected' else 'warn'}'>"
                    f"{_e(sev)}</span> <code>{_e(r.get('code'))}</code> {_e(r.get('message'))}"
                    "</li>"
                )
            out.append("</ul>")
        return "".join(out)

    def _notes(self) -> str:
        if not self.c.notes:
            return ""
        return "<h2 id='notes'>Notes</h2>" + "".join(f"<p>{_e(n)}</p>" for n in self.c.notes)

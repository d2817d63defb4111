"""The printed text of a study (what ``kinecal demo`` prints): the set-up, the comparison table,
the noise-level checks, the §6 before/after statistics next to the paper's, and the paragraphs
explaining where and why this run's numbers differ from the paper's. Numbers arrive SI and print
in mm / s.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..calib.identify.metrics import ErrorStatistics
from .study import PAPER, MethodRow, StudyResult


def fmt_mm(v: float | None, digits: int = 4) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v * 1e3:.{digits}f}"


def _time(t: float | None) -> str:
    if t is None:
        return "—"
    return f"{t * 1e3:.1f} ms" if t < 1 else f"{t:.2f} s"


def _stat_line(s: ErrorStatistics | None, digits: int = 4) -> str:
    if s is None:
        return "—"
    return f"{fmt_mm(s.mean, digits)} ± {fmt_mm(s.std, digits)} (max {fmt_mm(s.max, digits)})"


def _paper_line(d: dict[str, float]) -> str:
    return f"{d['mean_mm']:.2f} ± {d['std_mm']:.2f} (max {d['max_mm']:.2f})"


def format_text(study: StudyResult, wall_s: float | None = None) -> str:
    """The demo's printed text: set-up, comparison, §6 before/after next to the paper, and the
    explanation of the differences."""
    lines: list[str] = []
    add = lines.append
    for section in (_add_setup, _add_comparison, _add_noise_check, _add_before_after):
        section(study, add)
    add("")
    add("Why the numbers differ from the paper's")
    for para in explanation(study):
        add(_wrap(para))
    if study.notes:
        add("")
        add("notes: " + "; ".join(study.notes))
    if wall_s is not None:
        add("")
        add(f"wall time: {wall_s:.1f} s")
    return "\n".join(lines) + "\n"


def _add_setup(study: StudyResult, add: Callable[[str], None]) -> None:
    """The set-up: robot, truth, plan, identifiability and noise."""
    o = study.options
    s = study.plan.summary
    ident = study.problem.identifiability
    truth = "Table 3 (the paper's identified robot)" if o.truth == "paper" else (
        f"random errors ±{o.length_error * 1e3:g} mm / ±{math.degrees(o.angle_error):g}°"
    )  # fmt: skip
    nominal = "nominal Table 1" if o.robot == "space-manipulator" else "nominal model"
    add(f"kinecal demo — {o.robot}, {nominal}, truth: {truth}")
    layout = (
        f" ({'/'.join(map(str, s.allocation))} per layer, {o.layers} layers, α = {o.attenuation:g})"
        if o.strategy == "fibonacci" and s.allocation
        else ""
    )
    add(
        f"plan: {o.strategy}, {study.train.q.shape[0]} training poses{layout}, "
        f"{study.validation.q.shape[0]} random validation poses; σ = {o.sigma * 1e3:g} mm per "
        f"axis, frame {o.frame}"
        + (f", {o.outlier_fraction:.0%} outliers" if o.outlier_fraction else "")
    )
    add(
        f"identifiability: rank {ident.rank} of {ident.n_parameters} parameters; held at "
        f"nominal: {', '.join(ident.unidentifiable) or 'none'}"
    )
    combos = tuple(getattr(ident, "combinations", ()))
    if combos:
        add(f"  the data determine only: {'; '.join(combos)}")
    add(
        f"mean noise norm on the validation set: {fmt_mm(study.noise_mean_norm)} mm "
        f"(expected σ·2√2/√π = {fmt_mm(study.expected_noise_mean_norm)} mm)"
    )


def _add_comparison(study: StudyResult, add: Callable[[str], None]) -> None:
    """The comparison table on the validation set, with the paper's simulation numbers."""
    add("")
    add("Comparison on the validation set (mm; param. error: max |Δ| vs the noise-free "
        "reference, mm / deg)")  # fmt: skip
    head = (
        f"{'method':<8} {'status':<15} {'mean':>8} {'std':>8} {'max':>8} {'vs truth':>9} "
        f"{'param. error':>18} {'time':>10}"
    )
    add(head)
    add("-" * len(head))
    for r in study.rows:
        if r.skipped is not None:
            add(f"{r.method:<8} {'SKIPPED':<15} {r.skipped}")
            continue
        v, vt = r.validation, r.validation_truth
        pe = (
            "—"
            if r.param_error_length is None or r.param_error_angle is None
            else f"{r.param_error_length * 1e3:.4f} / {math.degrees(r.param_error_angle):.5f}"
        )
        add(
            f"{r.method:<8} {r.status:<15} {fmt_mm(v.mean if v else None):>8} "
            f"{fmt_mm(v.std if v else None):>8} {fmt_mm(v.max if v else None):>8} "
            f"{fmt_mm(vt.mean if vt else None):>9} {pe:>18} {_time(r.time_s):>10}"
        )
    ps = PAPER["simulation"]
    add(
        f"paper (simulation): LM {ps['lm']['mean_mm']} mm in {ps['lm']['time_s']} s, PSO "
        f"{ps['pso']['mean_mm']} mm in {ps['pso']['time_s']} s, PSO-LM {ps['pso-lm']['mean_mm']}"
        f" mm in {ps['pso-lm']['time_s']} s; NN-based methods > {ps['nn']['time_s']:.0f} s"
    )


def _add_noise_check(study: StudyResult, add: Callable[[str], None]) -> None:
    """The noise-level checks of the lm / pso-lm rows (none: no lines)."""
    checks = noise_level_checks(study)
    if checks:
        add("")
        add(
            "Noise-level check (bounds for random poses: validation mean ≤ σ against the truth,"
            " ≤ 1.15× the noise against the measurements):"
        )
        for c in checks:
            add("  " + c)


def _add_before_after(study: StudyResult, add: Callable[[str], None]) -> None:
    """Before / after calibration (§6) of the main method next to the paper, and the
    per-axis ranges."""
    main = main_method(study)
    if main is not None:
        st = study.results[main].statistics
        add("")
        add(f"Before / after calibration, method {main}, mm: mean ± std (max)")
        add(f"{'':<20} {'this run':<34} {'paper':<28}")
        for label, ours, paper in (
            ("train before", st.train_before, PAPER["before"]["train"]),
            ("train after", st.train_after, PAPER["after"]["train"]),
            ("validation before", st.validation_before, PAPER["before"]["validation"]),
            ("validation after", st.validation_after, PAPER["after"]["validation"]),
        ):
            digits = 2 if "before" in label else 4
            add(f"{label:<20} {_stat_line(ours, digits):<34} {_paper_line(paper):<28}")
        add("per-axis error ranges, this run (mm, min … max):")
        for label, ours in (
            ("train before", st.train_before),
            ("train after", st.train_after),
            ("validation before", st.validation_before),
            ("validation after", st.validation_after),
        ):
            if ours is None:
                continue
            digits = 2 if "before" in label else 4
            rng = ", ".join(
                f"{ax} {fmt_mm(lo, digits)} … {fmt_mm(hi, digits)}"
                for ax, lo, hi in zip("xyz", ours.axis_min, ours.axis_max, strict=True)
            )
            add(f"  {label:<18} {rng}")


def noise_level_checks(study: StudyResult) -> list[str]:
    """One line per lm / pso-lm row: validation mean against the noise-free truth ≤ σ, and
    against the measurements ≤ 1.15 × the mean noise norm (issue 3, scenario S)."""
    out = []
    sigma = study.options.sigma
    noise = study.noise_mean_norm
    for r in study.rows:
        if r.method not in ("lm", "pso-lm") or r.validation is None or r.validation_truth is None:
            continue
        ok_t = r.validation_truth.mean <= sigma
        ok_m = r.validation.mean <= 1.15 * noise
        out.append(
            f"{r.method:<7} vs truth {fmt_mm(r.validation_truth.mean)} mm ≤ σ = {fmt_mm(sigma)}: "
            f"{'yes' if ok_t else 'NO'}; vs measurements {fmt_mm(r.validation.mean)} mm ≤ 1.15 × "
            f"{fmt_mm(noise)} = {fmt_mm(1.15 * noise)}: {'yes' if ok_m else 'NO'}"
        )
    return out


def main_method(study: StudyResult) -> str | None:
    for m in ("pso-lm", "lm", "ls", "pso"):
        if m in study.results:
            return m
    return next(iter(study.results), None)


def explanation(study: StudyResult) -> list[str]:
    """Paragraphs, with this run's numbers, on where and why the results differ from the
    paper's (noise, stop threshold, identifiability, time, PSO alone, the NN baseline)."""
    good = [r for r in study.rows if r.method in ("lm", "pso-lm") and r.validation is not None]
    return [
        *_noise_paragraph(study, good),
        *_identifiability_paragraph(study),
        *_floor_paragraph(study, good),
        *_comparison_paragraphs(study),
    ]


def _noise_paragraph(study: StudyResult, good: list[MethodRow]) -> list[str]:
    """Noise and stop threshold, with the lm / pso-lm rows ``good`` (none: no paragraph)."""
    o = study.options
    noise = study.noise_mean_norm
    paras: list[str] = []
    if good:
        best = ", ".join(
            f"{r.method} {fmt_mm(r.validation.mean if r.validation else None)} mm against the "
            f"measurements ({(r.validation.mean if r.validation else 0) / noise:.2f}× the mean "
            f"noise norm) and {fmt_mm(r.validation_truth.mean if r.validation_truth else None)} "
            "mm against the noise-free truth"
            for r in good
        ) if noise > 0 else ", ".join(
            f"{r.method} {fmt_mm(r.validation.mean if r.validation else None)} mm" for r in good
        )  # fmt: skip
        paras.append(
            f"Noise and stop threshold: the simulated tracker has σ = {o.sigma * 1e3:g} mm per "
            f"axis, a mean noise norm of {fmt_mm(noise)} mm. Here {best}: the identification "
            "converges to the noise. The paper's 0.41–0.47 mm after calibration is about "
            f"{0.41 / max(noise * 1e3, 1e-9):.0f}× that noise. Its numbers come from a real "
            "arm and a real tracker, where noise, joint compliance, gear backlash and thermal "
            "drift leave errors no geometric model absorbs; and its PSO-LM stops as soon as the "
            f"error is below δ = {PAPER['delta_mm']} mm, while kinecal's default δ = 0 "
            "iterates to the noise (use --delta 0.5 --length-unit mm to stop like the paper)."
        )
    return paras


def _identifiability_paragraph(study: StudyResult) -> list[str]:
    """What the data identify and why values are compared with the reference solution."""
    o = study.options
    ident = study.problem.identifiability
    n_free = int(np.count_nonzero(study.problem.free))
    paras: list[str] = []
    hayati = [w for w in study.notes if w.startswith("Hayati")]
    combos = tuple(getattr(ident, "combinations", ()))
    text = (
        f"Identifiability: from the positions of one point per pose measured in the "
        f"{o.frame} frame, the data identify {ident.rank} of the {ident.n_parameters} error "
        f"parameters; {', '.join(ident.unidentifiable) or 'none'} "
        f"{'is' if len(ident.unidentifiable) == 1 else 'are'} held at nominal"
    )
    if combos:
        text += f" (the data determine only {'; '.join(combos)})"
    text += "."
    if hayati:
        text += (
            f" On the parallel axes, d of the common normal is ill-conditioned and Hayati's β "
            f"replaces it ({len(hayati)} row{'s' if len(hayati) > 1 else ''})"
            + (
                ": together the parallel axes 2–3–4 fix only d2 − d3 + d4."
                if o.robot == "space-manipulator"
                else "."
            )
        )
    text += (
        " The errors of the parameters held at nominal are absorbed by the identified ones, so "
        "an identified value is compared with the noise-free reference solution (the same "
        f"{n_free} free parameters fitted to exact data), not with its true value. The paper "
        "identifies all 24 DH parameters; the data cannot determine them all, so its parameter "
        "values are one of infinitely many solutions that fit equally well."
    )
    paras.append(text)
    return paras


def _floor_paragraph(study: StudyResult, good: list[MethodRow]) -> list[str]:
    """The noise floor of the plan against the first of ``good`` that predicts one."""
    o = study.options
    paras: list[str] = []
    floor = [r for r in good if r.predicted_validation_rms is not None]
    if floor:
        r0 = floor[0]
        vt = r0.validation_truth
        versus = _versus_floor(vt.rms if vt else None, r0.predicted_validation_rms)
        summ = study.plan.summary
        text = (
            f"Noise floor of this plan: the parameter covariance σ²(JᵀJ)⁻¹ predicts an RMS "
            f"error of {fmt_mm(r0.predicted_validation_rms)} mm on the validation poses even for "
            f"a perfect identification; {r0.method} has {fmt_mm(vt.rms if vt else None)} mm RMS "
            f"against the truth, {versus}: what remains is the measurement noise propagated "
            "through this set of poses, not a solver shortfall."
        )
        failed = any("NO" in c for c in noise_level_checks(study))
        if failed and o.strategy == "fibonacci" and summ.hemisphere is not None:
            text += (
                f" The layered Fibonacci plan covers one hemisphere ({summ.hemisphere.label}; "
                f"{len(summ.replaced)} of {summ.requested} targets were out of reach at these "
                "radii and replaced by the nearest reachable point), while the validation "
                "poses are drawn over the whole joint space, so the fit extrapolates. The "
                "noise-level bounds (≤ σ against the truth, ≤ 1.15× the noise against the "
                "measurements) assume poses spread over the workspace: compare with "
                "`kinecal demo --strategy random`."
            )
        paras.append(text)
    return paras


def _comparison_paragraphs(study: StudyResult) -> list[str]:
    """Before calibration against the paper, PSO alone, and the NN baseline."""
    o = study.options
    n_free = int(np.count_nonzero(study.problem.free))
    paras: list[str] = []
    st = study.results.get(main_method(study) or "")
    if st is not None and o.truth == "paper":
        b = st.statistics.train_before
        paras.append(
            f"Before calibration: {fmt_mm(b.mean, 2)} mm here against the paper's 11.63 mm on the "
            "training set: the same Table 3 errors, but other poses (this plan's hemisphere, "
            "IK solutions and replaced targets), so the error magnitudes agree and the exact "
            "values do not."
        )
    rows = {r.method: r for r in study.rows}
    pso = rows.get("pso")
    if pso is not None and pso.validation is not None:
        paras.append(
            f"PSO alone stalls at {fmt_mm(pso.validation.mean)} mm (the paper: 0.78 mm): a swarm "
            f"in a {n_free}-dimensional box cannot reach a minimum of the noise's size (µm) in "
            "its iteration budget; "
            "LM, from the swarm's best, does. Times are milliseconds instead of the paper's "
            "seconds: the swarm's cost is evaluated in one vectorised call and the Jacobian is "
            "analytic."
        )
    nn = rows.get("nn-mlp")
    if nn is not None and nn.skipped is not None:
        paras.append(f"NN baseline skipped: {nn.skipped}.")
    elif nn is not None and nn.validation is not None:
        paras.append(
            f"The MLP compensation reaches {fmt_mm(nn.validation.mean)} mm on the validation set "
            f"in {_time(nn.time_s)}: with {study.train.q.shape[0]} poses in a 6-D joint space "
            "it interpolates, it does not learn the geometry (the paper found the NN-based "
            "methods slower, > 38 s, and less accurate)."
        )
    return paras


def _versus_floor(rms: float | None, floor: float | None) -> str:
    if rms is None or floor is None or floor <= 0:
        return "against an unknown floor"
    ratio = rms / floor
    if ratio < 0.8:
        return f"below that floor ({ratio:.2f}×, a favourable noise draw)"
    if ratio <= 1.5:
        return f"at that floor ({ratio:.2f}×)"
    return f"above that floor ({ratio:.2f}×)"


def _wrap(text: str, width: int = 96) -> str:
    words = text.split()
    lines, cur = [], ""
    for w in words:
        if cur and len(cur) + 1 + len(w) > width:
            lines.append(cur)
            cur = w
        else:
            cur = f"{cur} {w}" if cur else w
    if cur:
        lines.append(cur)
    return "\n".join(lines)

"""``kinecal demo`` and the evaluation platform behind it (issue 6).

The default study is the paper's: Table 3 truth, the layered Fibonacci plan (45 points, 4
layers, α = 0.7), 10 random validation poses, σ = 0.01 mm. Tolerances come from the noise:
issue 3's scenario S bounds (validation mean ≤ σ against the truth, ≤ 1.15 × the mean noise
norm against the measurements), and the covariance σ²(JᵀJ)⁻¹ of the identified parameters,
which predicts the RMS error a perfect identification still has on the validation poses (the
plan's noise floor). Scenario S proper (poses spread over the workspace) is checked too.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from kinecal.calib.errors import InvalidInput
from kinecal.cli import main
from kinecal.evaluation import nn_baseline
from kinecal.evaluation.study import MEAN_NORM_FACTOR, StudyOptions, run_study

SIGMA = 1e-5  # m, the paper's study


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    out = tmp_path_factory.mktemp("demo")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["demo", "--out", str(out)])
    assert rc == 0
    return buf.getvalue(), out


def test_demo_default_study_prints_the_comparison_and_the_paper(demo_run):
    text, out = demo_run
    for method in ("ls", "lm", "pso", "pso-lm", "nn-mlp"):
        assert re.search(rf"^{re.escape(method)}\s+(converged|max-iterations)\s", text, re.M), (
            method
        )
    # the §6 before/after table next to the paper's numbers
    assert "11.63 ± 4.12 (max 18.83)" in text and "10.87 ± 2.89 (max 15.04)" in text
    assert "0.41 ± 0.05 (max 0.48)" in text and "0.47 ± 0.03 (max 0.49)" in text
    assert "LM 0.52 mm in 1.8 s" in text and "PSO-LM 0.41 mm in 5.3 s" in text
    assert re.search(r"train before\s+\d+\.\d\d ± \d+\.\d\d \(max \d+\.\d\d\)", text)
    assert re.search(r"validation after\s+0\.0\d{3} ± 0\.0\d{3}", text)
    assert "per-axis error ranges" in text
    # the explanation names the reasons, with this run's numbers
    why = " ".join(text.split("Why the numbers differ from the paper's", 1)[1].split())
    for word in ("δ = 0.5 mm", "Identifiability", "Noise floor", "Hayati", "theta6"):
        assert word in why, word
    assert re.search(r"^wall time: [0-9.]+ s$", text, re.M)  # the ≤ 30 s target: bench/
    names = {p.name for p in out.iterdir()}
    assert {
        "fig4-sample-points.svg", "fig6-7-errors-train.svg", "fig8-errors-validation.svg",
        "fig3-comparison.svg", "convergence.svg", "study.json", "report.html", "train.csv",
        "validation.csv",
    } <= names  # fmt: skip
    page = (out / "report.html").read_text()
    assert re.findall(r"<figure id='([\w-]+)'", page) == [
        "fig-plan", "fig-errors-train", "fig-errors-validation", "fig-comparison",
        "fig-convergence", "fig-residual-structure",
    ]  # fmt: skip
    assert "<table id='comparison-table'>" in page and "nn-mlp" in page
    # user-facing text: no section or equation numbers of the paper
    for shown in (text, page):
        assert not re.search(r"§|\beqs?\.? ?\(?\d|\bsection \d", shown)


def test_demo_lm_and_pso_lm_reach_the_noise_floor(demo_run):
    _, out = demo_run
    data = json.loads((out / "study.json").read_text())
    rows = {r["method"]: r for r in data["rows"]}
    sigma_mm = SIGMA * 1e3
    noise_mm = data["noise_mean_norm_mm"]
    assert abs(noise_mm / (sigma_mm * MEAN_NORM_FACTOR) - 1.0) < 0.25  # the simulated noise
    for m in ("lm", "pso-lm", "ls"):
        r = rows[m]
        assert r["status"] == "converged"
        floor = r["predicted_validation_rms_mm"]
        assert 0.2 * sigma_mm < floor < 2.0 * sigma_mm  # what this plan allows
        # against the noise-free truth: at the floor the covariance predicts
        assert r["validation_truth"]["rms_mm"] <= 1.5 * floor
        assert r["validation_truth"]["mean_mm"] <= 1.5 * sigma_mm
        # against the measurements: the noise plus the floor, in quadrature (per axis)
        bound = 1.15 * noise_mm * math.sqrt(1.0 + floor**2 / (3.0 * sigma_mm**2))
        assert r["validation"]["mean_mm"] <= bound
        # issue 3 scenario S bounds, on the default (paper's) study
        assert r["validation_truth"]["mean_mm"] <= sigma_mm
        assert r["validation"]["mean_mm"] <= 1.15 * noise_mm
        # the identified parameters match the noise-free reference to a few σ-equivalents
        assert r["param_error_mm"] < 0.05 and r["param_error_deg"] < 0.02
    # the three converging identifiers agree; PSO alone stalls far above the noise
    assert rows["lm"]["validation"]["mean_mm"] == pytest.approx(
        rows["pso-lm"]["validation"]["mean_mm"], rel=1e-3
    )
    assert rows["pso"]["validation_truth"]["mean_mm"] > 10 * sigma_mm
    # the NN baseline fits its training poses better than the poses it has not seen, and stays
    # far from a geometric calibration on those
    nn = rows["nn-mlp"]
    assert nn["train"]["mean_mm"] < nn["validation"]["mean_mm"]
    assert nn["validation"]["mean_mm"] > 20 * rows["lm"]["validation"]["mean_mm"]


def test_scenario_s_bounds_on_poses_spread_over_the_workspace():
    """Issue 3 scenario S: 45 random training poses, 10 validation, σ = 0.01 mm."""
    study = run_study(StudyOptions(strategy="random", methods=("lm", "pso-lm"), nn=False))
    for m in ("lm", "pso-lm"):
        r = study.row(m)
        assert r.status == "converged"
        assert r.validation_truth is not None and r.validation is not None
        assert r.validation_truth.mean <= SIGMA
        assert r.validation.mean <= 1.15 * study.noise_mean_norm
    d = study.to_json()
    assert d["study"]["train_poses"] == 45 and d["study"]["validation_poses"] == 10
    with pytest.raises(dataclasses.FrozenInstanceError):
        study.rows = ()  # type: ignore[misc]


def test_demo_options_and_a_visible_nn_skip(tmp_path: Path, capsys, monkeypatch):
    monkeypatch.setattr(nn_baseline, "available", lambda: False)
    rc = main(
        [
            "demo", "--out", str(tmp_path), "--points", "24", "--layers", "3", "--validation", "5",
            "--methods", "lm", "--sigma", "0.02", "--delta", "0.5", "--length-unit", "mm",
            "--figure-format", "png",
            "--no-report", "--seed", "3",
        ]
    )  # fmt: skip
    assert rc == 0
    text = capsys.readouterr().out
    assert re.search(r"^nn-mlp\s+SKIPPED\s+scikit-learn is not installed", text, re.M)
    assert "NN baseline skipped" in text
    assert "σ = 0.02 mm per axis" in text and "24 training poses" in text
    data = json.loads((tmp_path / "study.json").read_text())
    assert data["study"]["sigma_mm"] == pytest.approx(0.02)
    assert [r["method"] for r in data["rows"]] == ["lm", "nn-mlp"]
    # δ = 0.5 mm: LM stops as soon as the RMS error is below it, like the paper
    assert 0.02 < data["rows"][0]["train"]["mean_mm"] < 0.5
    assert (tmp_path / "fig3-comparison.png").read_bytes()[:4] == b"\x89PNG"
    assert not (tmp_path / "report.html").exists()


def test_demo_rejects_bad_options(tmp_path: Path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--option", "nope"]) == 2
    assert "METHOD.KEY=VALUE" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path), "--robot", "ur5", "--truth", "paper"]) == 2
    assert "Table 3" in capsys.readouterr().err
    with pytest.raises(InvalidInput):
        StudyOptions(methods=("gauss",))


def test_nn_baseline_learns_and_is_deterministic(monkeypatch):
    study = run_study(
        StudyOptions(strategy="random", points=30, validation=8, methods=("ls",), nn=False)
    )
    a = nn_baseline.fit_nn_baseline(study.problem)
    b = nn_baseline.fit_nn_baseline(study.problem)
    assert a.validation is not None and b.validation is not None
    assert a.validation.mean == b.validation.mean
    # it fits the training set far better than the nominal model, and helps on held-out poses
    assert a.train.mean < 0.2 * a.train_before.mean
    assert a.validation_before is not None and a.validation.mean < a.validation_before.mean
    np.testing.assert_allclose(
        a.correction(study.train.q), np.asarray(study.train.points) + a.train_errors
        - np.asarray(study.problem.predict(study.problem.x0, study.train.q)), atol=1e-12
    )  # fmt: skip
    monkeypatch.setattr(nn_baseline, "available", lambda: False)
    with pytest.raises(nn_baseline.NNUnavailable):
        nn_baseline.fit_nn_baseline(study.problem)


def test_demo_compares_the_plan_strategies_on_independent_validation_poses(demo_run):
    """Issue 16 item 4: the demo measures every plan strategy on the same truth and noise,
    validation poses drawn independently of every plan, and says what the numbers show."""
    text, out = demo_run
    section = text.split("Plan strategies on the same truth and noise", 1)[1]
    for strategy in ("fibonacci", "random", "optimal"):
        assert re.search(rf"^\s+{strategy}\s+median \d\.\d{{3}}x", section, re.M), strategy
    doc = json.loads((out / "plan-comparison.json").read_text())
    assert doc["options"]["seeds"] == 3 and doc["options"]["truth"] == "paper"
    assert len(doc["runs"]) == 9
    for run in doc["runs"]:
        # an identified model cannot beat the noise by much, and lm reaches it here
        assert 0.8 < run["ratio"] < 1.5, run
        assert run["oracle_mean_mm"] == pytest.approx(SIGMA * 1e3 * MEAN_NORM_FACTOR, rel=0.15)
    oracle = {r["seed"]: r["oracle_mean_mm"] for r in doc["runs"]}
    assert all(r["oracle_mean_mm"] == oracle[r["seed"]] for r in doc["runs"])  # same noise
    assert doc["conclusion"] in section
    assert "layered fibonacci" in doc["conclusion"].lower()

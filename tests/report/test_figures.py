"""Figures: valid SVG / PNG, the right content, deterministic output, shape checks."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from kinecal.report import figures

SVG_NS = "{http://www.w3.org/2000/svg}"


def _texts(svg: bytes) -> list[str]:
    root = ET.fromstring(svg)
    return ["".join(t.itertext()) for t in root.iter(f"{SVG_NS}text")]


def test_sample_points_figure_labels_layers_and_counts():
    rng = np.random.default_rng(1)
    pts = rng.normal(scale=0.4, size=(45, 3))
    layers = np.repeat(np.arange(4), [18, 13, 9, 5])
    svg = figures.sample_points_figure(pts, layers, validation=pts[:10])
    texts = _texts(svg)
    for label in ("layer 1 (18)", "layer 2 (13)", "layer 3 (9)", "layer 4 (5)", "validation (10)"):
        assert label in texts
    assert "x (mm)" in texts and "z (mm)" in texts
    with pytest.raises(ValueError):
        figures.sample_points_figure(pts[:, :2], layers)
    with pytest.raises(ValueError):
        figures.sample_points_figure(pts, layers[:-1])


def test_axis_errors_figure_scales_to_mm_and_has_both_panels():
    before = np.tile([[0.010, -0.020, 0.005]], (12, 1))  # 10 mm, -20 mm, 5 mm
    after = np.tile([[1e-5, -2e-5, 5e-6]], (12, 1))
    svg = figures.axis_errors_figure(before, after, title="train points")
    texts = _texts(svg)
    assert "error before (mm)" in texts and "error after (mm)" in texts
    assert "train points" in texts
    # y tick labels of the before panel reach −20 mm (values were converted from m to mm)
    assert any(t.replace("−", "-") == "-20" for t in texts)
    with pytest.raises(ValueError):
        figures.axis_errors_figure(before, after[:3])


def test_comparison_figure_shows_methods_times_and_missing_rows():
    rows = [
        {"method": "lm", "mean_mm": 0.016, "std_mm": 0.007, "max_mm": 0.03, "time_s": 0.012},
        {"method": "pso", "mean_mm": 1.9, "std_mm": 0.8, "max_mm": 3.4, "time_s": 0.045},
        {"method": "nn-mlp", "mean_mm": None, "std_mm": None, "max_mm": None, "time_s": None},
    ]
    texts = _texts(figures.comparison_figure(rows))
    assert {"lm", "pso", "nn-mlp"} <= set(texts)
    assert "12 ms" in texts and "45 ms" in texts
    assert "n/a" in texts
    with pytest.raises(ValueError):
        figures.comparison_figure([])


def test_convergence_figure_marks_phases():
    hist = [("pso", i, 1e-4 * 0.9**i) for i in range(10)] + [("lm", i, 1e-9) for i in range(3)]
    svg = figures.convergence_figure({"pso-lm": hist, "lm": [("lm", 0, 1e-4), ("lm", 1, 1e-9)]})
    texts = _texts(svg)
    assert "PSO (pso-lm)" in texts and "LM (pso-lm)" in texts
    assert "cost f (mm²)" in texts
    root = ET.fromstring(svg)
    # one shaded band per contiguous phase run: two rectangles-as-paths with the phase colours
    styles = [p.get("style", "") for p in root.iter(f"{SVG_NS}path")]
    assert any("#f4d8a8" in s for s in styles) and any("#c9dff2" in s for s in styles)
    # mappings are accepted as history entries, and an empty history still draws
    as_dicts = [{"phase": p, "iteration": i, "cost": c} for p, i, c in hist]
    assert _texts(figures.convergence_figure({"m": as_dicts})) == _texts(
        figures.convergence_figure({"m": hist})
    )
    assert "no convergence history" in _texts(figures.convergence_figure({"x": []}))


def test_png_output_and_determinism():
    pts = np.random.default_rng(2).normal(size=(8, 3))
    png = figures.axis_errors_figure(pts, pts * 0.01, fmt="png")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    a = figures.axis_errors_figure(pts, pts * 0.01)
    b = figures.axis_errors_figure(pts, pts * 0.01)
    assert a == b
    with pytest.raises(ValueError):
        figures.axis_errors_figure(pts, fmt="jpg")  # type: ignore[arg-type]


def test_svg_for_html_strips_prolog_and_metadata():
    svg = figures.convergence_figure({"lm": [("lm", 0, 1.0), ("lm", 1, 0.5)]}, cost_unit="1")
    inline = figures.svg_for_html(svg)
    assert inline.startswith("<svg")
    assert "<?xml" not in inline and "<!DOCTYPE" not in inline and "<metadata>" not in inline
    ET.fromstring(inline)  # still well-formed
    with pytest.raises(ValueError):
        figures.svg_for_html(b"<html></html>")

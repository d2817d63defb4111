"""Calibration history: drift between runs by hand on small documents, comparability, the
document checks, and seeded round trips (three recalibrations of one arm with a known change;
the z of noise-only changes is a standard normal variate)."""

from __future__ import annotations

import copy
import math
from datetime import UTC, datetime, timedelta, timezone
from typing import Any

import numpy as np
import pytest

from kinecal.calib import build_problem, load_robot, solve
from kinecal.calib.data.measurements import MeasurementSet
from kinecal.calib.errors import InvalidInput
from kinecal.calib.identify.history import (
    CalibrationRun,
    calibration_history,
    check_k,
    compare,
    parse_date,
)
from kinecal.calib.robot.model import RobotModel
from kinecal.evaluation.simulate import perturb_dh

T0 = datetime(2026, 3, 1, 8, 0, tzinfo=UTC)


def _stats() -> dict[str, Any]:
    s = {
        "n_points": 10,
        "mean_mm": 0.01,
        "std_mm": 0.005,
        "max_mm": 0.03,
        "rms_mm": 0.011,
        "axis_min_mm": {"x": -0.02, "y": -0.02, "z": -0.02},
        "axis_max_mm": {"x": 0.02, "y": 0.02, "z": 0.02},
    }
    return {"train": {"before": s, "after": s}, "validation": {"before": s, "after": s}}


def _param(name: str, group: str, unit: str, value: float, std: float | None) -> dict[str, Any]:
    held = std is None
    return {
        "name": name,
        "group": group,
        "unit": unit,
        "nominal": 0.0,
        "identified": None if held else value,
        "delta": 0.0 if held else value,
        "value": 0.0 if held else value,
        "std": std,
        "identifiable": True,
        "estimated": not held,
    }


def _doc(theta_deg: float, d_mm: float, *, std_theta: float = 0.001, **over: Any) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "method": "lm",
        "status": "converged",
        "statistics": _stats(),
        "parameters": [
            _param("theta2", "dh", "deg", theta_deg, std_theta),
            _param("d2", "dh", "mm", d_mm, 0.002),
            _param("a2", "dh", "mm", 0.0, None),
            _param("registration.tx", "registration", "mm", 100.0 * theta_deg, 0.001),
        ],
        "error_model_options": {"kind": "dh"},
        "robot": "arm",
        "robot_sha256": "a" * 64,
        "verdict": {"status": "accepted", "reasons": []},
        "noise": {"sigma_mm": 0.01, "source": "given"},
    }
    doc.update(over)
    return doc


def _run(run_id: str, doc: dict[str, Any], hours: float) -> CalibrationRun:
    return CalibrationRun.from_document(doc, run_id=run_id, finished_at=T0 + timedelta(hours=hours))


def test_drift_by_hand() -> None:
    a = _run("r1", _doc(0.10, 1.000, std_theta=0.003), 0)
    b = _run("r2", _doc(0.12, 1.004, std_theta=0.004), 24)
    comp = compare(a, b, k=3)
    by = {d.name: d for d in comp.drifts}
    assert set(by) == {"theta2", "d2"}  # a2 held, registration never compared
    theta = by["theta2"]
    assert theta.unit == "rad"
    assert theta.change == pytest.approx(math.radians(0.02), rel=1e-12)
    assert theta.sigma == pytest.approx(math.radians(0.005), rel=1e-12)  # hypot(3, 4) = 5
    assert theta.z == pytest.approx(4.0, rel=1e-9)
    assert theta.flagged
    d = by["d2"]
    assert d.change == pytest.approx(4e-6, rel=1e-9)
    assert d.sigma == pytest.approx(math.sqrt(2) * 2e-6, rel=1e-12)
    assert d.z == pytest.approx(4 / (2 * math.sqrt(2)), rel=1e-9)
    assert not d.flagged  # 1.414 sigma
    assert comp.flagged == ("theta2",)
    assert comp.not_compared == (
        ("a2", "held at nominal (fixed) in the earlier run; held at nominal (fixed) in this run"),
    )
    assert comp.expected_false_flags == pytest.approx(2 * 0.0026998, rel=1e-3)
    # k moves the flag: z = 4 is not above 4.5
    assert compare(a, b, k=4.5).flagged == ()
    doc = comp.to_json()
    row = next(p for p in doc["parameters"] if p["name"] == "theta2")
    assert row["unit"] == "deg"
    assert row["change"] == pytest.approx(0.02, rel=1e-9)
    assert row["sigma"] == pytest.approx(0.005, rel=1e-9)
    assert row["reference"] == pytest.approx(0.10) and row["value"] == pytest.approx(0.12)
    row = next(p for p in doc["parameters"] if p["name"] == "d2")
    assert row["unit"] == "mm" and row["change"] == pytest.approx(0.004, rel=1e-9)


def test_marker_rotations_of_6dof_runs_are_passed_over_with_the_reason() -> None:
    def doc(rx: float) -> dict[str, Any]:
        d = _doc(0.0, 1.0)
        d["parameters"] = [*d["parameters"], _param("probe.rx", "marker", "deg", rx, 0.001)]
        return d

    cmp = compare(_run("r1", doc(0.0), 0), _run("r2", doc(5.0), 1))
    assert "probe.rx" not in {d.name for d in cmp.drifts}
    assert any(name == "probe.rx" and "6-DoF" in why for name, why in cmp.not_compared)


def test_angle_changes_wrap() -> None:
    a = _run("r1", _doc(179.99, 1.0), 0)
    b = _run("r2", _doc(-179.99, 1.0), 1)
    theta = compare(a, b).drifts[0]
    assert theta.change == pytest.approx(math.radians(0.02), abs=1e-12)


def test_history_orders_by_date_and_compares_with_previous_and_first() -> None:
    docs = {"r3": (_doc(0.10, 1.0), 48), "r1": (_doc(0.10, 1.0), 0), "r2": (_doc(0.2, 1.0), 24)}
    history = calibration_history([_run(i, d, h) for i, (d, h) in docs.items()], k=3)
    assert [rh.run.run_id for rh in history.runs] == ["r1", "r2", "r3"]
    r1, r2, r3 = history.runs
    assert r1.previous is None and r1.first is None and r1.note == "the first run"
    assert r2.previous is not None and r2.first is not None
    assert r2.previous.against == "r1" and r2.first.against == "r1"
    assert r2.previous.flagged == ("theta2",)  # 0.1 deg at sigma 0.0014 deg
    assert r3.previous is not None and r3.first is not None
    assert r3.previous.against == "r2" and r3.previous.flagged == ("theta2",)
    assert r3.first.against == "r1" and r3.first.flagged == ()  # back where it was
    flags = [(f.run_id, f.comparison, f.against, f.drift.name) for f in history.flags]
    assert flags == [("r2", "previous", "r1", "theta2"), ("r2", "first", "r1", "theta2"),
                     ("r3", "previous", "r2", "theta2")]  # fmt: skip
    doc = history.to_json()
    assert doc["total"] == 3 and doc["k"] == 3.0
    assert doc["excluded_groups"][0]["group"] == "registration"
    assert [i["run_id"] for i in doc["items"]] == ["r1", "r2", "r3"]
    assert doc["items"][0]["finished_at"] == "2026-03-01T08:00:00Z"
    item = doc["items"][1]
    states = {p["name"]: p["state"] for p in item["parameters"]}
    assert states == {"theta2": "identified", "d2": "identified", "a2": "held",
                      "registration.tx": "identified"}  # fmt: skip
    assert item["parameters"][0]["unit"] == "deg" and item["parameters"][1]["unit"] == "mm"
    assert item["parameters"][0]["std"] == pytest.approx(0.001)
    assert item["statistics"]["validation"]["after"]["mean_mm"] == pytest.approx(0.01)
    assert item["verdict"] == {"status": "accepted", "reasons": []}


def test_incomparable_runs_are_passed_over_with_the_reason() -> None:
    other_model = _doc(5.0, 9.0, error_model_options={"kind": "joint-placement"})
    other_params = _doc(5.0, 9.0)
    other_params["parameters"][1]["name"] = "beta2"
    other_robot = _doc(5.0, 9.0, robot_sha256="b" * 64)
    rejected = _doc(
        5.0,
        9.0,
        verdict={"status": "rejected", "reasons": [{"code": "correction-too-large"}]},
    )
    runs = [
        _run("base", _doc(0.1, 1.0), 0),
        _run("jp", other_model, 1),
        _run("beta", other_params, 2),
        _run("robot", other_robot, 3),
        _run("bad", rejected, 4),
        _run("again", _doc(0.1, 1.0), 5),
    ]
    history = calibration_history(runs)
    again = history.run("again")
    assert again.previous is not None and again.previous.against == "base"
    reasons = dict(again.previous.passed_over)
    assert list(reasons) == ["bad", "robot", "beta", "jp"]  # nearest first
    assert reasons["jp"] == "error model 'joint-placement', not 'dh'"
    assert reasons["beta"] == (
        "other parameters: 1 only in this run (d2); 1 only in that run (beta2)"
    )
    assert reasons["robot"] == "calibrated on another robot (its nominal model differs)"
    assert reasons["bad"].startswith("its verdict is rejected (correction-too-large)")
    assert history.skipped == (("bad", reasons["bad"]),)
    assert history.run("bad").previous is None and "rejected" in history.run("bad").note
    # a run with no comparable predecessor is the first of its own series
    jp = history.run("jp")
    assert jp.previous is None and jp.note.startswith("the first comparable run")
    assert "base: error model 'dh', not 'joint-placement'" in jp.note
    with pytest.raises(ValueError, match="cannot be compared"):
        compare(runs[0], runs[1])


def test_passed_over_runs_are_named_up_to_a_bound() -> None:
    runs = [_run("base", _doc(0.1, 1.0), 0)]
    runs += [
        _run(f"jp{i:02d}", _doc(0.1, 1.0, error_model_options={"kind": "joint-placement"}), i)
        for i in range(1, 14)
    ]
    runs.append(_run("last", _doc(0.1, 1.0), 20))
    comp = calibration_history(runs).run("last").previous
    assert comp is not None and comp.against == "base"
    assert len(comp.passed_over) == 10 and comp.passed_over_more == 3
    assert comp.passed_over[0][0] == "jp13"
    # and the joint-placement runs form their own series
    jp = calibration_history(runs).run("jp05").previous
    assert jp is not None and jp.against == "jp04" and jp.passed_over == ()


def test_bad_documents_and_k_are_refused_naming_the_field() -> None:
    with pytest.raises(InvalidInput, match="no 'parameters'") as exc:
        CalibrationRun.from_document({"method": "lm"}, run_id="x.json", finished_at=T0)
    assert exc.value.errors[0]["loc"] == ["x.json", "parameters"]
    doc = _doc(0.1, 1.0)
    doc["parameters"][1]["std"] = "big"
    with pytest.raises(InvalidInput, match="'d2': std must be a finite number") as exc:
        CalibrationRun.from_document(doc, run_id="x.json", finished_at=T0)
    assert exc.value.errors[0]["loc"] == ["x.json", "parameters", 1, "std"]
    doc = _doc(0.1, 1.0)
    del doc["parameters"][0]["unit"]
    with pytest.raises(InvalidInput, match="parameter 0 has no 'unit'"):
        CalibrationRun.from_document(doc, run_id="x.json", finished_at=T0)
    with pytest.raises(InvalidInput, match="no date"):
        CalibrationRun.from_document(_doc(0.1, 1.0), run_id="x.json")
    with pytest.raises(InvalidInput, match="no time zone"):
        CalibrationRun.from_document(
            _doc(0.1, 1.0, finished_at="2026-03-01T08:00:00"), run_id="x.json"
        )
    with pytest.raises(InvalidInput, match="not an ISO 8601"):
        parse_date("yesterday", loc=["x"])
    run = CalibrationRun.from_document(
        _doc(0.1, 1.0, finished_at="2026-03-01T09:00:00+01:00"), run_id="x.json"
    )
    assert run.finished_at == T0 and run.date_source == "result"
    doc = _doc(0.1, 1.0, error_model_options=None)
    with pytest.raises(InvalidInput, match="names no error model"):
        CalibrationRun.from_document(doc, run_id="x.json", finished_at=T0)
    doc = _doc(0.1, 1.0, noise={"sigma_mm": "small"})
    with pytest.raises(InvalidInput, match=r"noise\.sigma_mm must be a finite number"):
        CalibrationRun.from_document(doc, run_id="x.json", finished_at=T0)
    doc = _doc(0.1, 1.0, statistics={"validation": None})
    with pytest.raises(InvalidInput, match="'statistics' is not the statistics") as exc:
        CalibrationRun.from_document(doc, run_id="x.json", finished_at=T0)
    assert exc.value.errors[0]["loc"] == ["x.json", "statistics"]
    doc = _doc(0.1, 1.0, verdict={"status": "fine"})
    with pytest.raises(InvalidInput, match="verdict status 'fine'"):
        CalibrationRun.from_document(doc, run_id="x.json", finished_at=T0)
    for k in (0.0, -1.0, 0.4, 101.0, math.nan, math.inf):
        with pytest.raises(InvalidInput, match="k must be") as exc:
            check_k(k)
        assert exc.value.errors[0]["loc"] == ["k"]
    assert check_k(3) == 3.0
    with pytest.raises(InvalidInput, match="run ids repeat"):
        calibration_history([_run("a", _doc(0.1, 1.0), 0), _run("a", _doc(0.1, 1.0), 1)])
    other_tz = timezone(timedelta(hours=-5))
    run = CalibrationRun.from_document(
        _doc(0.1, 1.0), run_id="y", finished_at=datetime(2026, 3, 1, 3, tzinfo=other_tz)
    )
    assert run.to_json()["finished_at"] == "2026-03-01T08:00:00Z"


# ---------------------------------------------------------------- seeded simulated recalibrations

SIGMA_M = 1e-5  # 0.01 mm per axis


@pytest.fixture(scope="module")
def arm() -> tuple[RobotModel, Any]:
    nominal = load_robot("space-manipulator")
    assert nominal.dh is not None
    truth = perturb_dh(nominal.dh, np.random.default_rng(0))
    return nominal, truth


def _calibrate(nominal: RobotModel, truth: RobotModel, seed: int) -> dict[str, Any]:
    """45 random training and 10 validation poses of ``truth`` measured with SIGMA_M noise;
    the ``lm`` result document."""
    rng = np.random.default_rng(seed)
    q = np.asarray(nominal.random_configurations(55, rng))
    points = np.asarray(truth.positions(q)) + rng.normal(0.0, SIGMA_M, (55, 3))
    train = MeasurementSet.create(nominal.joint_names, q[:45], points[:45], frame="base")
    valid = MeasurementSet.create(nominal.joint_names, q[45:], points[45:], frame="base")
    problem = build_problem(nominal, train, error_model="dh", validation=valid)
    return solve(problem, "lm", seed=0).to_json()


def _with_theta(table: Any, joint: int, change_deg: float) -> RobotModel:
    from kinecal.calib.robot.dh import DHTable

    data = copy.deepcopy(table.to_dict(length_unit="mm", angle_unit="deg"))
    data["joints"][joint]["theta"] += change_deg
    return RobotModel.from_dh(DHTable.from_dict(data))


def test_three_recalibrations_flag_exactly_the_changed_joint_offset(arm: Any) -> None:
    nominal, table = arm
    truth = RobotModel.from_dh(table)
    changed = _with_theta(table, 2, 0.05)  # joint 3's offset moves by 0.05 deg
    docs = [_calibrate(nominal, truth, 11), _calibrate(nominal, truth, 12)]
    docs.append(_calibrate(nominal, changed, 13))
    runs = [
        CalibrationRun.from_document(d, run_id=f"run{i + 1}", finished_at=T0 + timedelta(days=i))
        for i, d in enumerate(docs)
    ]
    history = calibration_history(runs, k=3)
    r2, r3 = history.run("run2"), history.run("run3")
    assert r2.previous is not None and r2.previous.flagged == ()
    assert len(r2.previous.drifts) >= 20
    assert r3.previous is not None and r3.first is not None
    assert r3.previous.flagged == ("theta3",) and r3.first.flagged == ("theta3",)
    theta = next(d for d in r3.first.drifts if d.name == "theta3")
    assert math.degrees(theta.change) == pytest.approx(0.05, abs=4 * math.degrees(theta.sigma))
    assert abs(theta.z) > 20
    assert [(f.run_id, f.drift.name) for f in history.flags] == [
        ("run3", "theta3"),
        ("run3", "theta3"),
    ]


def test_noise_only_changes_are_standard_normal(arm: Any) -> None:
    """Pairs of recalibrations of the same arm (independent poses and noise): the z of every
    compared parameter has mean ~0 and standard deviation ~1 (the covariances are right and
    σ_Δ = sqrt(σ1² + σ2²) holds), so k = 3 flags ~0.27 % of unchanged parameters."""
    nominal, table = arm
    truth = RobotModel.from_dh(table)
    z: list[float] = []
    for pair in range(14):
        a, b = (
            CalibrationRun.from_document(
                _calibrate(nominal, truth, 100 + 2 * pair + i),
                run_id=str(i),
                finished_at=T0 + timedelta(hours=i),
            )
            for i in (0, 1)
        )
        z += [d.z for d in compare(a, b).drifts]
    zs = np.asarray(z)
    assert zs.size >= 14 * 20
    # ~300 samples (correlated within a pair): generous bounds, still far from a factor-2 error
    assert abs(float(zs.mean())) < 0.2
    assert 0.8 < float(zs.std()) < 1.2
    assert int(np.sum(np.abs(zs) > 4)) == 0

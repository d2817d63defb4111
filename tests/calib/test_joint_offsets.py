"""Joint zero offsets alone: the Jacobian of the fit against finite differences, a truth made
of offsets only comes back exactly, and on a hidden truth with general errors the accuracy
stated for the offsets (against the full model and against the measurements) is recomputed
here independently and sits between the full model's and the nominal robot's."""

from __future__ import annotations

import json
import math

import numpy as np
import pinocchio as pin
import pytest

from kinecal.calib.data.export import joint_offsets_of
from kinecal.calib.data.joint_offsets import (
    OffsetsModel,
    _residuals_and_jacobian,
    _step,
    fit_offsets,
    joint_offsets,
)
from kinecal.calib.identify import solve
from kinecal.calib.problem.build import build_problem
from kinecal.calib.robot import registry as robots
from kinecal.evaluation import simulate as sim

MARKERS = np.array([[0.015, 0.150, -0.020], [-0.03, -0.08, 0.04]])


def with_offsets(model, delta):
    moved = [
        np.asarray(j.T_parent_joint) @ pin.exp6(np.r_[0, 0, 0, np.asarray(j.axis) * d]).homogeneous
        for j, d in zip(model.joints, delta, strict=True)
    ]
    return model.with_chain(moved, model.T_last_tool)


def test_jacobian_matches_finite_differences():
    ur5 = robots.load("ur5")
    rng = np.random.default_rng(0)
    T = pin.exp6(np.r_[0.3, -0.1, 0.2, 0.1, -0.2, 0.3]).homogeneous
    om = OffsetsModel(ur5, rng.normal(scale=1e-2, size=6), T, MARKERS)
    q = ur5.random_configurations(6, rng)
    target = rng.normal(size=(6, 2, 3))
    target[2, 1] = np.nan  # an unseen point drops out
    r0, J = _residuals_and_jacobian(om, q, target)
    assert r0.shape == (33,) and J.shape == (33, 6 + 6 + 6)
    h = 1e-6
    num = np.empty_like(J)
    for c in range(J.shape[1]):
        e = np.zeros(J.shape[1])
        e[c] = h
        plus = _residuals_and_jacobian(_step(om, e), q, target)[0]
        minus = _residuals_and_jacobian(_step(om, -e), q, target)[0]
        num[:, c] = (plus - minus) / (2 * h)
    assert np.abs(J - num).max() < 1e-8


def test_an_offsets_only_truth_comes_back():
    ur10 = robots.load("ur10")
    delta = np.radians([0.1, -0.2, 0.05, 0.1, -0.1, 0.2])
    truth = with_offsets(ur10, delta)
    jo = joint_offsets(ur10, truth, marker_offsets=MARKERS, T_tracker_base=np.eye(4))
    assert np.abs(jo.offsets - delta).max() < 1e-12
    assert jo.vs_model.max < 1e-12 and jo.vs_measurements is None
    doc = jo.to_json()
    assert doc["angle_unit"] == "deg"
    got = [j["offset"] for j in doc["joint_offsets"]]
    assert got == pytest.approx([0.1, -0.2, 0.05, 0.1, -0.1, 0.2], abs=1e-9)
    assert "256 configurations" in doc["accuracy"]["vs_full_model"]["configurations"]
    csv = jo.to_csv().splitlines()
    assert csv[0].startswith("# joint zero offsets") and "joint,type,offset,unit" in csv
    row = next(r for r in csv if r.startswith("shoulder_lift_joint,"))
    assert row.endswith(",deg") and float(row.split(",")[2]) == pytest.approx(-0.2, abs=1e-9)


@pytest.fixture(scope="module")
def calibrated():
    ur10 = robots.load("ur10")
    rng = np.random.default_rng(3)
    truth = sim.perturb_model(
        ur10, rng, kind="joint-placement", length_error=5e-4, angle_error=math.radians(0.2)
    )
    truth = with_offsets(truth, np.radians([0.3, -0.2, 0.25, 0.1, -0.15, 0.2]))
    T = np.eye(4)
    T[:3, 3] = [1.5, -0.3, 0.1]
    q = ur10.random_configurations(100, rng)
    markers = dict(zip(("a", "b"), MARKERS.tolist(), strict=True))
    kw = {"rng": rng, "sigma": 2e-5, "markers": markers, "T_tracker_base": T}
    train = sim.simulate_measurements(truth, q[:70], **kw)
    val = sim.simulate_measurements(truth, q[70:], **kw)
    problem = build_problem(ur10, train, error_model="joint-placement", validation=val)
    return ur10, solve(problem, "lm"), train, val


def test_offsets_accuracy_is_stated_next_to_the_full_model(calibrated):
    ur10, result, train, val = calibrated
    jo = joint_offsets_of(result)
    assert jo.fit_on == "the 70 training configurations"
    full = result.corrected_model
    # vs the full model, recomputed: nominal at q + offsets against the corrected model
    qv = np.asarray(val.q)
    Tn, Tc = ur10.fk(qv + jo.offsets), full.fk(qv)
    offs = result.marker_offsets
    pn = np.einsum("mij,kj->mki", Tn[:, :3, :3], offs) + Tn[:, None, :3, 3]
    pc = np.einsum("mij,kj->mki", Tc[:, :3, :3], offs) + Tc[:, None, :3, 3]
    assert jo.vs_model_validation is not None
    assert jo.vs_model_validation.mean == pytest.approx(
        np.linalg.norm(pn - pc, axis=-1).mean(), rel=1e-9
    )
    assert jo.vs_measurements is not None
    v = jo.vs_measurements["validation"]
    # the full model's held-out error is the calibration's own statistic
    assert v["full_model"].mean == pytest.approx(result.statistics.validation_after.mean, rel=1e-6)
    # offsets alone: worse than the full model (the truth has placement errors too), better
    # than the nominal robot
    assert v["full_model"].mean < 0.1e-3 < v["offsets_only"].mean < 0.75 * v["nominal"].mean
    # and as good as offsets can be: offsets, registration and TCP fitted straight to the
    # training measurements give the same held-out error
    start = OffsetsModel(ur10, np.zeros(6), result.T_tracker_base, result.marker_offsets)
    best = fit_offsets(start, np.asarray(train.q), np.asarray(train.points))
    err = np.linalg.norm(best.points(qv) - np.asarray(val.points), axis=-1).mean()
    assert v["offsets_only"].mean == pytest.approx(err, rel=0.02)
    t = jo.vs_measurements["train"]
    assert t["full_model"].mean < t["offsets_only"].mean < t["nominal"].mean
    doc = json.loads(json.dumps(jo.to_json(), allow_nan=False))
    meas = doc["accuracy"]["vs_measurements"]["validation"]
    assert set(meas) == {"offsets_only", "full_model", "nominal", "calibration_reported"}
    assert meas["offsets_only"]["mean_mm"] == pytest.approx(v["offsets_only"].mean * 1e3)
    lines = jo.accuracy_lines()
    assert any(line.startswith("validation measurements: offsets_only mean") for line in lines)


def test_an_offset_the_points_do_not_see_is_held_and_named():
    """One point at tool0, on the UR10's wrist_3 axis: that joint's offset is undetermined."""
    ur10 = robots.load("ur10")
    truth = with_offsets(ur10, np.radians([0.1, -0.2, 0.05, 0.1, -0.1, 0.3]))
    jo = joint_offsets(ur10, truth, marker_offsets=np.zeros((1, 3)), T_tracker_base=np.eye(4))
    assert jo.undetermined == ("wrist_3_joint",) and jo.offsets[5] == 0.0
    assert np.degrees(jo.offsets[:5]) == pytest.approx([0.1, -0.2, 0.05, 0.1, -0.1], abs=1e-9)
    assert jo.vs_model.max < 1e-12  # invisible to the points, so no error either
    assert jo.to_json()["undetermined"] == ["wrist_3_joint"]
    assert any("wrist_3_joint" in line for line in jo.accuracy_lines())


def test_an_offset_the_points_barely_see_is_held_not_fitted_wild():
    """The marker identified a few µm off the UR10's wrist_3 axis (a reflector at tool0 with its
    offset free) and a truth with general errors: that offset is held at 0 and named, not
    fitted to hundreds of turns through a µm lever."""
    from tests.support.scenarios import perturbed_placements

    ur10 = robots.load("ur10")
    truth = perturbed_placements(ur10, np.random.default_rng(3))
    near_axis = np.array([[1.9e-6, -0.4e-6, 0.6e-3]])
    jo = joint_offsets(ur10, truth, marker_offsets=near_axis, T_tracker_base=np.eye(4))
    assert jo.undetermined == ("wrist_3_joint",) and jo.offsets[5] == 0.0
    assert np.all(np.abs(np.degrees(jo.offsets)) < 5.0)


def test_measurements_of_other_markers_are_refused(calibrated):
    _, result, train, _ = calibrated
    from kinecal.calib.data.measurements import MeasurementSet
    from kinecal.calib.errors import InvalidInput

    one = MeasurementSet.create(
        train.joint_names, train.q, np.asarray(train.points)[:, :1], frame="tracker"
    )
    with pytest.raises(InvalidInput, match="1 marker") as exc:
        joint_offsets_of(result, measurements=one)
    assert exc.value.errors[0]["loc"] == ["measurements"]

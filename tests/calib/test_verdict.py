"""The verdict: every reason of every gate, on simulated space-manipulator campaigns.

Each test makes one mistake a user makes (a unit, a frame, a bad validation set, ...) and checks
the reason that names it, with its severity, and that a correct campaign is accepted.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from kinecal.calib.data.measurements import MeasurementSet
from kinecal.calib.errors import InvalidInput
from kinecal.calib.identify import solve
from kinecal.calib.identify.verdict import (
    CODES,
    Reason,
    Verdict,
    VerdictOptions,
    check_measurements,
    reach,
)
from kinecal.calib.problem.build import build_problem
from kinecal.calib.robot import registry
from kinecal.evaluation import simulate as sim

SIGMA = 1e-5  # 0.01 mm


@pytest.fixture(scope="module")
def setup():
    nominal = registry.load("space-manipulator")
    truth = sim.paper_truth(nominal)
    rng = np.random.default_rng(7)
    q = nominal.random_configurations(40, rng)
    train = sim.simulate_measurements(truth, q[:30], rng=rng, sigma=SIGMA)
    val = sim.simulate_measurements(truth, q[30:], rng=rng, sigma=SIGMA)
    return nominal, truth, q, train, val


def with_points(ms: MeasurementSet, points: np.ndarray, *, frame: str | None = None):
    return MeasurementSet.create(
        ms.joint_names, ms.q, points, frame=frame or ms.frame, pose_ids=ms.pose_ids
    )


def with_q(ms: MeasurementSet, q: np.ndarray) -> MeasurementSet:
    return MeasurementSet.create(ms.joint_names, q, ms.points, frame=ms.frame, pose_ids=ms.pose_ids)


def fit(nominal, train, val=None, *, method="lm", options=None, **kw):
    problem = build_problem(nominal, train, error_model="dh", validation=val, **kw)
    return solve(problem, method, options)


def reason(verdict: Verdict, code: str) -> Reason:
    found = [r for r in verdict.reasons if r.code == code]
    assert found, f"{code} not in {verdict.codes}"
    return found[0]


def test_correct_campaign_is_accepted(setup):
    nominal, _, _, train, val = setup
    result = fit(nominal, train, val)
    assert result.verdict.status == "accepted", result.verdict.summary()
    assert result.verdict.reasons == ()
    doc = result.to_json()["verdict"]
    assert doc == {"status": "accepted", "reasons": []}


def test_degrees_declared_as_radians(setup):
    nominal, _, _, train, val = setup
    bad = with_q(train, np.degrees(train.q))  # the numbers of a degree column, read as rad
    result = fit(nominal, bad, with_q(val, np.degrees(val.q)))
    assert result.verdict.status == "rejected"
    r = reason(result.verdict, "angles-look-like-degrees")
    assert r.severity == "rejected" and "angle_unit=deg" in r.message
    assert result.verdict.reasons[0].code == "angles-look-like-degrees"  # the cause comes first
    assert "frame-looks-like-tracker" not in result.verdict.codes  # explained by the unit


def test_radians_declared_as_degrees(setup):
    nominal, _, _, train, _ = setup
    bad = with_q(train, np.radians(train.q))  # radian numbers read as degrees
    reasons = check_measurements(nominal, bad)
    assert [r.code for r in reasons] == ["angles-look-like-radians"]
    assert reasons[0].severity == "rejected" and "angle_unit=rad" in reasons[0].message


def test_impossible_joint_values(setup):
    nominal, _, _, train, _ = setup
    q = np.array(train.q)
    q[4, 1] = 500.0  # rad: outside the limits read as rad and as deg (8.7 rad)
    reasons = check_measurements(nominal, with_q(train, q))
    r = next(r for r in reasons if r.code == "joint-values-impossible")
    assert r.severity == "rejected" and r.details["pose_index"] == 4
    assert "joint_2" in r.message


def test_declared_degrees_are_never_degrees_declared_as_rad(setup):
    nominal, _, _, train, _ = setup
    q = np.array(train.q)
    q[4, 1] = math.radians(2745.0)  # a degree column's value 15x outside the limits
    bad = with_q(train, q)
    # the declared unit unknown (a job): read as rad, it looks like degrees
    assert "angles-look-like-degrees" in [r.code for r in check_measurements(nominal, bad)]
    reasons = check_measurements(nominal, bad, angle_unit="deg")
    assert [r.code for r in reasons] == ["joint-values-impossible", "joints-outside-limits"]
    r = reasons[0]
    assert r.severity == "rejected" and r.details["pose_index"] == 4
    assert "2745°" in r.message and "joint_2" in r.message and "angle_unit" not in r.message
    # a few degrees outside: suspect only, in either declaration
    q[4, 1] = math.radians(200.0)
    for unit in (None, "deg"):
        reasons = check_measurements(nominal, with_q(train, q), angle_unit=unit)
        assert [r.code for r in reasons] == ["joints-outside-limits"], unit
        assert reasons[0].message.startswith("joint values of the measurements lie outside")
    # radian numbers declared as degrees are still seen
    reasons = check_measurements(nominal, with_q(train, np.radians(train.q)), angle_unit="deg")
    assert [r.code for r in reasons] == ["angles-look-like-radians"]


def test_joints_outside_limits_is_suspect(setup):
    nominal, _, _, train, _ = setup
    q = np.array(train.q)
    q[3, 0] = nominal.joints[0].upper + math.radians(5.0)
    reasons = check_measurements(nominal, with_q(train, q))
    assert [r.code for r in reasons] == ["joints-outside-limits"]
    r = reasons[0]
    assert r.severity == "suspect" and r.details["joints"][0]["joint"] == "joint_1"
    assert r.details["joints"][0]["count"] == 1
    # inside the tolerance (1°): nothing
    q[3, 0] = nominal.joints[0].upper + math.radians(0.5)
    assert check_measurements(nominal, with_q(train, q)) == ()


def test_millimetres_declared_as_metres(setup):
    nominal, _, _, train, val = setup
    big_train = with_points(train, train.points * 1e3)
    result = fit(nominal, big_train, with_points(val, val.points * 1e3))
    assert result.verdict.status == "rejected"
    r = reason(result.verdict, "lengths-look-like-millimetres")
    assert "length_unit=mm" in r.message and r.details["ratio"] == pytest.approx(1000, rel=0.05)


def test_metres_declared_as_millimetres(setup):
    nominal, _, _, train, _ = setup
    reasons = check_measurements(nominal, with_points(train, train.points * 1e-3))
    assert [r.code for r in reasons] == ["lengths-look-like-metres"]
    assert reasons[0].severity == "rejected" and "length_unit=m" in reasons[0].message


def test_length_scale_mismatch_is_suspect(setup):
    nominal, _, _, train, _ = setup
    reasons = check_measurements(nominal, with_points(train, train.points * 10.0))
    assert [r.code for r in reasons] == ["length-scale-mismatch"]
    assert reasons[0].severity == "suspect"


def test_tracker_data_declared_base(setup):
    nominal, truth, q, _, _ = setup
    T = np.eye(4)
    c, s = math.cos(math.radians(35)), math.sin(math.radians(35))
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [2.0, 0.0, 0.0]
    rng = np.random.default_rng(3)
    tracker = sim.simulate_measurements(truth, q[:30], rng=rng, sigma=SIGMA, T_tracker_base=T)
    declared = with_points(tracker, tracker.points, frame="base")
    result = fit(nominal, declared)
    assert result.verdict.status == "rejected"
    r = reason(result.verdict, "frame-looks-like-tracker")
    assert "frame=tracker" in r.message
    assert r.details["rigid_shift_mm"] > 1000 and r.details["rigid_rotation_deg"] > 10
    assert "correction-too-large" in result.verdict.codes
    # declared right, the same points are accepted
    assert fit(nominal, tracker).verdict.status == "accepted"


def test_correction_too_large(setup):
    nominal, _, _, train, val = setup
    result = fit(nominal, train, val)
    tight = result.assessed(VerdictOptions(max_length_correction=1e-4))  # 0.1 mm
    assert tight.verdict.status == "rejected"
    r = reason(tight.verdict, "correction-too-large")
    assert r.details["bound_mm"] == pytest.approx(0.1)
    names = {p["name"] for p in r.details["parameters"]}
    assert names and all(result.parameter(n).estimated for n in names)
    assert all(abs(result.parameter(n).delta) > 1e-4 for n in names if not n.startswith("alpha"))
    # the angle bound alone (0.1°): only angle parameters turned by more are named
    turned = result.assessed(VerdictOptions(max_angle_correction=math.radians(0.1)))
    r = reason(turned.verdict, "correction-too-large")
    assert r.details["bound_deg"] == pytest.approx(0.1) and r.details["parameters"]
    assert all(p["unit"] == "deg" and abs(p["delta"]) > 0.1 for p in r.details["parameters"])
    # the defaults: 2° per angle; no correction of this campaign reaches them
    assert VerdictOptions().max_angle_correction == pytest.approx(math.radians(2.0))
    assert "correction-too-large" not in result.verdict.codes
    # the default bound is derived from the robot: max(5 mm, 2 % of the stretched-out arm)
    assert VerdictOptions().length_bound(nominal) == pytest.approx(0.02 * reach(nominal))
    assert 1.0 < reach(nominal) < 1.6


@pytest.mark.parametrize(("noise", "severity"), [(5e-4, "suspect"), (5e-3, "rejected")])
def test_residual_above_noise(setup, noise, severity):
    nominal, truth, q, _, _ = setup
    rng = np.random.default_rng(11)
    noisy = sim.simulate_measurements(truth, q[:30], rng=rng, sigma=noise)
    result = fit(nominal, noisy)
    r = reason(result.verdict, "residual-above-noise")
    assert r.severity == severity
    assert r.details["sigma_mm"] == pytest.approx(0.05)  # assumed: no sigma in the data
    # with the σ given in the data, it is compared with that σ
    given = sim.simulate_measurements(
        truth, q[:30], rng=np.random.default_rng(11), sigma=noise, attach_sigma=True
    )
    assert "residual-above-noise" not in fit(nominal, given).verdict.codes


@pytest.mark.parametrize(("offset", "severity"), [(4e-5, "suspect"), (1e-3, "rejected")])
def test_validation_above_training(setup, offset, severity):
    nominal, _, _, train, val = setup
    moved = with_points(val, val.points + np.array([offset, 0.0, 0.0]))  # another setup
    result = fit(nominal, train, moved)
    r = reason(result.verdict, "validation-above-training")
    assert r.severity == severity and r.details["ratio"] > 2


def test_not_converged(setup):
    nominal, _, _, train, _ = setup
    result = fit(nominal, train, options={"max_iterations": 1})
    assert result.status == "max-iterations"
    r = reason(result.verdict, "not-converged")
    assert r.severity == "suspect"
    diverged = replace(result, status="diverged").assessed()
    assert reason(diverged.verdict, "not-converged").severity == "rejected"
    assert diverged.verdict.status == "rejected"


def test_every_code_is_tested():
    source = Path(__file__).read_text(encoding="utf-8")
    assert all(f'"{code}"' in source for code in CODES)


def test_verdict_json_round_trip_and_order():
    reasons = [
        Reason("not-converged", "suspect", "a", {"status": "max-iterations"}),
        Reason("correction-too-large", "rejected", "b", {"bound_mm": 5.0}),
    ]
    v = Verdict.of(reasons)
    assert v.status == "rejected" and v.codes == ("correction-too-large", "not-converged")
    assert Verdict.from_json(v.to_json()) == v
    assert Verdict.of([]).status == "accepted"
    assert Verdict.of(reasons[:1]).status == "suspect"
    with pytest.raises(InvalidInput):
        Verdict.from_json({"status": "fine"})


def test_verdict_options_validate_and_convert():
    o = VerdictOptions.from_json({"max_length_correction_mm": 3, "max_angle_correction_deg": 1})
    assert o.max_length_correction == pytest.approx(3e-3)
    assert o.max_angle_correction == pytest.approx(math.radians(1))
    assert VerdictOptions.from_json(o.to_json()) == o
    assert VerdictOptions.from_json(None) == VerdictOptions()
    with pytest.raises(InvalidInput) as exc:
        VerdictOptions.from_json({"max_correction": 1})
    assert exc.value.errors[0]["loc"] == ["verdict_options", "max_correction"]
    with pytest.raises(InvalidInput):
        VerdictOptions(residual_suspect=10, residual_reject=5)
    with pytest.raises(InvalidInput):
        VerdictOptions(max_angle_correction=-1)


@pytest.mark.parametrize(("mistake", "severity"), [("xyzw", "rejected"), ("sigma/10", "suspect")])
def test_rotation_residual_above_noise(setup, mistake, severity):
    """6-DoF data: quaternions written (x, y, z, w) are rejected, a rotation σ declared 10×
    too small is suspect, the data as measured are accepted."""
    nominal, truth, q, _, _ = setup
    sigma_rad = math.radians(0.01)
    six = sim.simulate(
        truth, q[:30], rng=np.random.default_rng(3), sigma=SIGMA, attach_sigma=True,
        orientation_sigma=sigma_rad, marker_rotations=np.array([[0.3, -0.2, 0.9]]),
    ).measurements  # fmt: skip
    assert "rotation-residual-above-noise" not in fit(nominal, six).verdict.codes
    quat, sig_rot = np.array(six.orientations), np.array(six.sigma_rotation)
    if mistake == "xyzw":
        quat = np.roll(quat, -1, axis=-1)
    else:
        sig_rot = sig_rot / 10
    wrong = MeasurementSet.create(
        six.joint_names, six.q, six.points, frame=six.frame, sigma=six.sigma,
        orientations=quat, sigma_rotation=sig_rot,
    )  # fmt: skip
    r = reason(fit(nominal, wrong).verdict, "rotation-residual-above-noise")
    assert r.severity == severity and r.details["ratio"] > 2

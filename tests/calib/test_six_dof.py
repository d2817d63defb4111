"""6-DoF measurements on hidden-truth simulations: what the orientations identify (fewer poses,
the marker frame's rotation, the tool's own rotation when the marker's is held), the round trip
of the identified parameters against the truth within their standard deviations, the tracker
frame with registration against the fit's own covariance, and what a wrongly declared σ_rot
does."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from kinecal.calib.identify import solve
from kinecal.calib.problem.calibration_problem import CalibrationProblem
from kinecal.calib.robot import registry as robots
from kinecal.calib.robot.model import RobotModel
from kinecal.evaluation import six_dof
from kinecal.evaluation.simulate import simulate

SIGMA = 1e-5  # 0.01 mm
SIGMA_ROT = math.radians(0.01)
R_MARKER = np.array([0.4, -1.1, 0.7])  # the marker frame in the tool frame, rotation vector


@pytest.fixture(scope="module")
def sm() -> RobotModel:
    return robots.load("space-manipulator")


def _campaign(model: RobotModel, seed: int, n: int) -> six_dof.Campaign:
    return six_dof.campaign(model, seed, n, sigma=SIGMA, sigma_rotation=SIGMA_ROT, n_validation=50)


def _rot_rms(problem: CalibrationProblem, x: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(problem.rotation_errors(x) ** 2)))


# ---------------------------------------------------------------------------- identifiability
def test_orientations_identify_everything_from_fewer_poses(sm: RobotModel) -> None:
    """Space manipulator, base frame: 6 poses of points are refused (18 equations for 25
    parameters), the same 6 readings with their orientations identify all 28 parameters that
    well-spread poses identify; points need 9 poses. Held marker rotation: θ6 too."""
    for seed in (0, 1, 2):
        c = _campaign(sm, seed, six_dof.GENERIC_POSES)
        generic = {
            k: six_dof.build(sm, c.train[k], k).identifiability  # type: ignore[union-attr]
            for k in six_dof.KINDS
        }
        assert [generic[k].rank for k in six_dof.KINDS] == [25, 28, 26]
        six = c.train[six_dof.SIX_DOF].subset(range(6))
        assert six_dof.build(sm, c.train[six_dof.POINTS].subset(range(6)), six_dof.POINTS) is None
        p = six_dof.build(sm, six, six_dof.SIX_DOF)
        assert p is not None
        assert p.identifiability.rank == 28
        assert set(p.identifiability.selected) == set(generic[six_dof.SIX_DOF].selected)
        # the same points (one noise draw), only the orientations differ
        np.testing.assert_array_equal(six.points, c.train[six_dof.POINTS].points[:6])
        assert six_dof.min_poses(sm, c.train[six_dof.POINTS], six_dof.POINTS, 25) == 9
    gained = set(generic[six_dof.SIX_DOF].selected) - set(generic[six_dof.POINTS].selected)
    assert gained == {"marker.rx", "marker.ry", "marker.rz"}
    held = set(generic[six_dof.HELD].selected) - set(generic[six_dof.POINTS].selected)
    assert held == {"theta6"}
    assert "theta6" in generic[six_dof.POINTS].unidentifiable


def test_held_rotation_holds_exactly_the_rotation_parameters(sm: RobotModel) -> None:
    c = _campaign(sm, 0, 12)
    p = six_dof.build(sm, c.train[six_dof.HELD], six_dof.HELD)
    assert p is not None
    held = [q.name for q, f in zip(p.parameters, p.fixed, strict=True) if f]
    assert held == ["marker.rx", "marker.ry", "marker.rz"]


# ---------------------------------------------------------------------------- round trip
def _truth_in_model(
    sm: RobotModel, rng: np.random.Generator
) -> tuple[RobotModel, dict[str, float]]:
    """A truth the error model represents exactly: random corrections (≤ 1 mm, ≤ 0.5°) of the
    generically identifiable geometry, the rest (θ6, d6) at nominal."""
    c = _campaign(sm, 99, six_dof.GENERIC_POSES)
    p = six_dof.build(sm, c.train[six_dof.SIX_DOF], six_dof.SIX_DOF)
    assert p is not None
    x = np.zeros(p.n_parameters)
    truth: dict[str, float] = {}
    for i, spec in enumerate(p.parameters):
        if spec.group == "dh" and spec.name in p.identifiability.selected:
            bound = 1e-3 if spec.unit == "m" else math.radians(0.5)
            x[i] = truth[spec.name] = float(rng.uniform(-bound, bound))
    return p.apply(x), truth


def _round_trip(sm: RobotModel, sigma_rotation_declared: float) -> dict[str, float]:
    """Fit 20 noisy 6-DoF poses (σ_rot = 0.01°) of a hidden truth, the orientations declared
    with ``sigma_rotation_declared``: the worst |identified − true| / std over the estimated
    geometry, marker offsets and marker rotation (and over the geometry alone), and the RMS
    rotation residual in declared σ."""
    truth, dx = _truth_in_model(sm, np.random.default_rng(5))
    q = sm.random_configurations(20, np.random.default_rng(6))
    sim = simulate(
        truth,
        q,
        rng=np.random.default_rng(7),
        sigma=SIGMA,
        markers=[six_dof.MARKER],
        attach_sigma=True,
        orientation_sigma=SIGMA_ROT,
        marker_rotations=[R_MARKER],
    )
    ms = sim.measurements
    if sigma_rotation_declared != SIGMA_ROT:
        ms = ms.replaced(sigma_rotation=sigma_rotation_declared)
    problem = six_dof.build(sm, ms, six_dof.SIX_DOF)
    assert problem is not None
    result = solve(problem, "lm")
    assert result.converged
    z = []  # |identified - true| / std of every estimated parameter with a known truth
    for name, true_delta in dx.items():
        pr = result.parameter(name)
        if pr.std is not None:
            z.append(abs(pr.delta - true_delta) / pr.std)
    z_geometry = max(z)
    for a, v in zip("xyz", six_dof.MARKER, strict=True):
        pr = result.parameter(f"marker.{a}")
        if pr.std is not None:
            z.append(abs(pr.value - v) / pr.std)
    R_id = problem.error_model.marker_rotations(result.x)[0]
    err = pin.log3(R_id @ pin.exp3(R_MARKER).T)
    for a in range(3):
        std = result.parameter(f"marker.r{'xyz'[a]}").std
        if std is not None:
            z.append(abs(err[a]) / std)
    return {
        "z_max": max(z),
        "z_geometry": z_geometry,
        "n": len(z),
        "rotation_residual": _rot_rms(problem, result.x) / sigma_rotation_declared,
        "marker_rotation_error_deg": math.degrees(float(np.linalg.norm(err))),
    }


def test_round_trip_recovers_the_hidden_truth_within_its_std(sm: RobotModel) -> None:
    """22 DH corrections, 3 marker offsets and the marker frame's rotation (a turn of 77°) come
    back within 4.5 standard deviations of the fit's covariance; the rotation residual is at
    σ_rot (orientations ignored would leave the marker rotation at its start, several tenths
    of a degree off; weighted wrongly, the std would not hold them)."""
    out = _round_trip(sm, SIGMA_ROT)
    assert out["n"] == 22 + 3 + 3
    assert out["z_max"] < 4.5, out
    assert 0.7 < out["rotation_residual"] < 1.2, out
    assert out["marker_rotation_error_deg"] < 0.01, out


def test_rotation_sigma_declared_100x_too_small_shows(sm: RobotModel) -> None:
    """The fit still converges, but the rotation residual is ~100 declared σ and the covariance,
    believing the orientations 100× too much, no longer covers the true geometry (the same
    data declared right: within 4.5 std, previous test)."""
    out = _round_trip(sm, SIGMA_ROT / 100)
    assert out["rotation_residual"] > 50, out
    assert out["z_geometry"] > 10, out


# ---------------------------------------------------------------------------- tracker frame
def test_tracker_frame_registration_fit_is_as_good_as_its_covariance() -> None:
    """UR10 (joint-placement, unknown registration, 6-DoF): at 8 poses the points are refused and
    the 6-DoF set identifies all 30 parameters; at 10 poses the validation errors (vs the truth,
    50 poses) are as large as the covariance of the fit predicts (pooled over 4 seeds, within
    1.5×, so neither fitted to noise nor weighted too strongly), the predicted error is below
    the points-only fit's on every seed, and the actual error well below it."""
    ur = robots.load("ur10")
    act, pred, act_pts = [], [], []
    for seed in range(4):
        c = _campaign(ur, seed, 10)
        assert six_dof.build(ur, c.train[six_dof.POINTS].subset(range(8)), six_dof.POINTS) is None
        p8 = six_dof.build(ur, c.train[six_dof.SIX_DOF].subset(range(8)), six_dof.SIX_DOF)
        assert p8 is not None and p8.identifiability.rank == 30
        six = six_dof.evaluate(ur, c, six_dof.SIX_DOF, 10, 30, seed)
        pts = six_dof.evaluate(ur, c, six_dof.POINTS, 10, 27, seed)
        assert six.converged and pts.converged
        assert six.predicted_rms_mm < pts.predicted_rms_mm
        act.append(six.validation_rms_mm)
        pred.append(six.predicted_rms_mm)
        act_pts.append(pts.validation_rms_mm)
    ratio = math.sqrt(np.mean(np.square(act)) / np.mean(np.square(pred)))
    assert 1 / 1.5 < ratio < 1.5, (act, pred)
    assert np.sqrt(np.mean(np.square(act))) < 0.85 * np.sqrt(np.mean(np.square(act_pts)))
    assert max(act) < 0.05  # mm; the nominal robot is off by millimetres

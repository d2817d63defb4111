"""6-DoF measurements in the core: orientation conversions and checks, the rotation-error rows
(residuals, analytic Jacobians against central differences, swarm evaluation, joint
derivatives), their weights, the marker rotation guess, compliance and the robust fit."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from _robots import prismatic_robot

from kinecal.calib.data.measurements import MeasurementSet
from kinecal.calib.data.orientation import (
    matrix_quaternion,
    quaternion_matrix,
    rotation_error,
    rpy_matrices,
)
from kinecal.calib.errors import InvalidInput
from kinecal.calib.identify.robust_fit import robust_fit
from kinecal.calib.problem.build import build_problem
from kinecal.calib.problem.calibration_problem import CalibrationProblem
from kinecal.calib.problem.compliance import ComplianceOptions, Payload
from kinecal.calib.problem.compliant import with_compliance
from kinecal.calib.problem.error_model import ErrorModelOptions
from kinecal.calib.robot import registry as robots
from kinecal.calib.robot.model import RobotModel
from kinecal.calib.robot.transforms import rpy_matrix
from kinecal.evaluation.simulate import perturb_model, simulate

MARKERS = np.array([[0.01, 0.02, 0.05], [0.03, -0.01, 0.04]])
R_TOOL_MARKER = pin.exp3(np.array([0.3, -0.2, 1.0]))
SIGMA_M = 1e-5
SIGMA_RAD = 1e-4


def _rotations(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([pin.exp3(rng.normal(size=3) * 1.5) for _ in range(n)])


def test_quaternions_matrices_and_rpy_agree_with_pinocchio():
    R = _rotations(400, 0)
    R[:4] = (
        np.diag([1.0, -1.0, -1.0]),
        np.diag([-1.0, 1.0, -1.0]),
        np.diag([-1.0, -1.0, 1.0]),
        np.eye(3),
    )
    q = matrix_quaternion(R)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(quaternion_matrix(q), R, atol=1e-15)
    for Ri, qi in zip(R[4:20], q[4:20], strict=True):  # pinocchio's (x, y, z, w) order
        np.testing.assert_allclose(
            pin.Quaternion(qi[0], qi[1], qi[2], qi[3]).matrix(), Ri, atol=1e-15
        )
    rpy = np.random.default_rng(1).uniform(-3, 3, size=(50, 3))
    for a, Ra in zip(rpy, rpy_matrices(rpy), strict=True):
        np.testing.assert_allclose(Ra, rpy_matrix(*a), atol=1e-15)
    # NaN stays NaN
    assert np.isnan(matrix_quaternion(np.full((1, 3, 3), np.nan))).all()


def test_rotation_error_is_the_rotation_vector_to_first_order():
    A = _rotations(20, 2)
    rng = np.random.default_rng(3)
    for Ai in A:
        w = rng.normal(size=3) * 1e-4
        np.testing.assert_allclose(rotation_error(pin.exp3(w) @ Ai, Ai), w, atol=1e-11)
    w = np.array([0.0, 0.0, 0.7])  # a large angle: sin θ · u
    np.testing.assert_allclose(
        rotation_error(pin.exp3(w) @ A[0], A[0]), [0, 0, math.sin(0.7)], atol=1e-15
    )


def _set(model: RobotModel, m: int, frame: str, seed: int = 3, **kw) -> MeasurementSet:
    rng = np.random.default_rng(seed)
    q = model.random_configurations(m, rng)
    T = model.fk(q)
    T_tb = np.eye(4)
    if frame == "tracker":
        T_tb[:3, :3] = pin.exp3(np.array([0.1, 0.2, -0.5]))
        T_tb[:3, 3] = [1.0, -2.0, 0.3]
    R_tool = T_tb[:3, :3] @ T[:, :3, :3]
    pts = np.einsum("mab,kb->mka", R_tool, MARKERS) + (T_tb[:3, :3] @ T[:, :3, 3].T).T[:, None]
    pts = pts + T_tb[:3, 3] + rng.normal(size=pts.shape) * SIGMA_M
    rot = np.full((m, 2, 3, 3), np.nan)
    rot[:, 0] = R_tool @ R_TOOL_MARKER
    rot[3, 0] = np.nan  # one pose without orientation
    return MeasurementSet.create(
        model.joint_names, q, pts, frame=frame, markers=["a", "b"], sigma=SIGMA_M,
        orientations=rot, sigma_rotation=SIGMA_RAD, **kw,
    )  # fmt: skip


def test_measurement_set_orientation_checks_name_what_is_wrong():
    model = robots.load("space-manipulator")
    ms = _set(model, 6, "base")
    assert ms.n_orientations == 5 and ms.oriented[:, 1].sum() == 0
    np.testing.assert_allclose(ms.rotations[0, 0], ms.rotations[0, 0] @ np.eye(3))
    back = MeasurementSet.from_dict(ms.to_dict())
    assert back.sha256() == ms.sha256()
    assert ms.subset([0, 3]).n_orientations == 1
    pts_only = ms.replaced(orientations=None, sigma_rotation=None)
    assert "orientations" not in pts_only.to_dict() and pts_only.n_orientations == 0
    assert ms.replaced().sha256() == ms.sha256()
    with pytest.raises(InvalidInput, match="unknown measurement set fields"):
        ms.replaced(colour="red")
    args = (ms.joint_names, ms.q, ms.points)
    quat = np.array(ms.orientations)
    with pytest.raises(InvalidInput, match=r"missing: \['sigma'\]"):
        MeasurementSet.create(*args, frame="base", markers=ms.markers, orientations=quat,
                              sigma_rotation=SIGMA_RAD)  # fmt: skip
    with pytest.raises(InvalidInput, match="sigma_rotation"):
        MeasurementSet.create(*args, frame="base", markers=ms.markers, sigma=SIGMA_M,
                              orientations=quat)  # fmt: skip
    bad = quat.copy()
    bad[2, 0] *= 1.01
    with pytest.raises(InvalidInput, match=r"norm 1\.01") as exc:
        MeasurementSet.create(*args, frame="base", markers=ms.markers, sigma=SIGMA_M,
                              orientations=bad, sigma_rotation=SIGMA_RAD)  # fmt: skip
    assert exc.value.errors[0]["loc"] == ["orientations", 2, "a"]
    bad = quat.copy()
    bad[1, 0, 2] = np.nan
    with pytest.raises(InvalidInput, match="partly missing"):
        MeasurementSet.create(*args, frame="base", markers=ms.markers, sigma=SIGMA_M,
                              orientations=bad, sigma_rotation=SIGMA_RAD)  # fmt: skip
    shear = np.tile(np.eye(3), (6, 2, 1, 1))
    shear[4, 1, 0, 1] = 0.01
    with pytest.raises(InvalidInput, match="not a rotation") as exc:
        MeasurementSet.create(*args, frame="base", markers=ms.markers, sigma=SIGMA_M,
                              orientations=shear, sigma_rotation=SIGMA_RAD)  # fmt: skip
    assert exc.value.errors[0]["loc"] == ["orientations", 4, "b"]
    lost = np.array(ms.points)
    lost[0, 0] = np.nan
    with pytest.raises(InvalidInput, match="orientation but no point"):
        MeasurementSet.create(ms.joint_names, ms.q, lost, frame="base", markers=ms.markers,
                              sigma=SIGMA_M, orientations=quat,
                              sigma_rotation=SIGMA_RAD)  # fmt: skip
    with pytest.raises(InvalidInput, match="sigma_rotation of pose 0"):
        MeasurementSet.create(*args, frame="base", markers=ms.markers, sigma=SIGMA_M,
                              orientations=quat, sigma_rotation=-1.0)  # fmt: skip


def _central_differences(f, x: np.ndarray, steps: np.ndarray) -> np.ndarray:
    cols = []
    for i, h in enumerate(steps):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


CASES = [
    ("space-manipulator", "dh", "base"),
    ("space-manipulator", "dh", "tracker"),
    ("ur10", "joint-placement", "tracker"),
    ("rpr", "dh", "base"),  # a prismatic joint: axes turn with the joints but never shift
]


def _model(name: str) -> RobotModel:
    return prismatic_robot() if name == "rpr" else robots.load(name)


@pytest.mark.parametrize(("name", "kind", "frame"), CASES)
def test_rotation_rows_jacobians_match_central_differences(name, kind, frame):
    model = _model(name)
    ms = _set(model, 10, frame)
    prob = build_problem(model, ms, error_model=ErrorModelOptions(kind=kind))
    rot_params = [p.name for p in prob.parameters if p.group == "marker" and p.unit == "rad"]
    assert rot_params == ["a.rx", "a.ry", "a.rz"]
    n_pts = prob.n_point_residuals
    assert prob.n_measurement_residuals == n_pts + 3 * 9
    assert np.all(prob.row_axis[n_pts:] >= 3) and np.all(prob.row_marker[n_pts:] == 0)
    rng = np.random.default_rng(4)
    x = rng.normal(size=prob.n_parameters) * prob.scales * 3
    J = prob.jacobian(x)
    Jfd = _central_differences(prob.residuals, x, prob.scales * 1e-3)
    np.testing.assert_allclose(J, Jfd, atol=1e-8 * max(1.0, np.abs(J).max()))
    assert np.abs(J[n_pts:]).max() > 0.1  # the rotation rows do depend on the parameters
    # the swarm agrees with single evaluations, the cost with the weighted rows
    X = np.stack([x, 0.5 * x, np.zeros_like(x)])
    R = prob.residuals_batch(X, weighted=True)
    for Xi, Ri in zip(X, R, strict=True):
        np.testing.assert_allclose(Ri, prob.residuals(Xi, weighted=True), atol=1e-15)
    np.testing.assert_allclose(prob.cost_batch(X), (R**2).sum(axis=1) / ms.n_poses, rtol=1e-12)
    # joint derivatives (the compliance hook) and shifted joints
    joints = (1, 2)
    _, Jq = prob.jacobian_joints(x, joints)
    q = np.array(ms.q)

    def at_joint(j: int):
        def f(v: np.ndarray) -> np.ndarray:
            qq = q.copy()
            qq[:, j] += v[0]
            return prob.at_joint_values(qq).residuals(x)

        return f

    for c, j in enumerate(joints):
        fd = _central_differences(at_joint(j), np.zeros(1), np.array([1e-6]))[:, 0]
        np.testing.assert_allclose(Jq[:, c], fd, atol=1e-8)
    shift = np.zeros((1, 2, ms.n_poses))
    shift[0, 0] = 2e-3
    qq = q.copy()
    qq[:, 1] += 2e-3
    np.testing.assert_allclose(
        prob.residuals_shifted(x[None], shift, joints)[0],
        prob.at_joint_values(qq).residuals(x),
        atol=1e-14,
    )


def test_rotation_rows_are_weighted_by_the_rotation_sigma_and_start_at_the_guess():
    model = robots.load("ur10")
    ms = _set(model, 10, "tracker")
    prob = build_problem(model, ms, error_model=ErrorModelOptions(kind="joint-placement"))
    n_pts = prob.n_point_residuals
    w = np.asarray(prob.weights)
    # points: RMS 1 over the point rows; rotations: the same factor over σ_rot
    np.testing.assert_allclose(w[:n_pts], 1.0)
    np.testing.assert_allclose(w[n_pts : prob.n_measurement_residuals], SIGMA_M / SIGMA_RAD)
    # nominal robot = truth here: the registration and the marker rotation guesses explain the
    # orientations (R_TOOL_MARKER is 65° from the identity) to the point noise's level
    r0 = prob.residuals(prob.x0)[n_pts:]
    assert np.abs(r0).max() < 1e-5
    R_tm = prob.error_model.marker_rotations(prob.x0)[0]
    assert np.linalg.norm(pin.log3(R_tm.T @ R_TOOL_MARKER)) < 1e-5


def _simulated(
    m: int, seed: int, **kw
) -> tuple[RobotModel, RobotModel, MeasurementSet, MeasurementSet]:
    nominal = robots.load("space-manipulator")
    truth = perturb_model(nominal, np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 1)
    q, qv = nominal.random_configurations(m, rng), nominal.random_configurations(20, rng)
    common = dict(sigma=SIGMA_M, markers=MARKERS[:1], attach_sigma=True,
                  orientation_sigma=SIGMA_RAD,
                  marker_rotations=np.array([[0.2, -0.4, 1.3]]))  # fmt: skip
    train = simulate(truth, q, rng=np.random.default_rng(seed + 2), **common, **kw)
    val = simulate(truth, qv, rng=np.random.default_rng(seed + 3), **common)
    return nominal, truth, train.measurements, val.exact


def test_lm_round_trip_reaches_the_noise_in_position_and_rotation():
    nominal, _, train, val = _simulated(15, 10)
    prob = build_problem(nominal, train, validation=val)
    from kinecal.calib.identify import solve

    res = solve(prob, "lm")
    assert res.status == "converged"
    e = np.linalg.norm(prob.errors(res.x, val), axis=-1)
    assert e.mean() < 3 * SIGMA_M  # the tool point on new poses, at the noise level
    rot = np.linalg.norm(prob.rotation_errors(res.x), axis=-1)[:, 0]
    # training rotation residual: a 3-D error of σ per axis has RMS norm √3 σ (less the fit)
    assert 0.5 * SIGMA_RAD < math.sqrt(np.mean(rot**2)) < 2.0 * SIGMA_RAD
    before = np.linalg.norm(prob.rotation_errors(prob.x0), axis=-1)[:, 0]
    assert before.mean() > 10 * rot.mean()  # the perturbed robot turns the tool visibly


def test_robust_fit_flags_a_pose_whose_orientation_is_a_blunder():
    nominal, _, train, val = _simulated(20, 20)
    quat = np.array(train.orientations)
    bad = 7
    R = quaternion_matrix(quat[bad, 0])
    quat[bad, 0] = matrix_quaternion(pin.exp3(np.array([0.0, math.radians(1.0), 0.0])) @ R)
    ms = MeasurementSet.create(
        train.joint_names, train.q, train.points, frame=train.frame, markers=train.markers,
        sigma=train.sigma, orientations=quat, sigma_rotation=train.sigma_rotation,
    )  # fmt: skip
    fit = robust_fit(build_problem(nominal, ms, validation=val))
    assert fit.outlier_pose_ids == (ms.pose_ids[bad],)
    assert not fit.outlier_points
    # the flagged pose's error is the point error in metres (its rotation rows are not mixed in)
    assert fit.errors[bad, 0] < 1e-4


def test_compliant_problem_with_orientations_matches_central_differences():
    model = robots.load("abb-irb120")
    ms = _set(model, 10, "base")
    prob = build_problem(model, ms, error_model=ErrorModelOptions(kind="joint-placement"))
    opts = ComplianceOptions(joints=("joint_2", "joint_3"), payload=Payload(3.0, (0.0, 0.0, 0.05)))
    comp = with_compliance(prob, opts)
    assert not isinstance(comp, CalibrationProblem)
    x = np.random.default_rng(5).normal(size=comp.n_parameters) * comp.scales
    J = comp.jacobian(x)
    Jfd = _central_differences(comp.residuals, x, np.asarray(comp.scales) * 1e-3)
    np.testing.assert_allclose(J, Jfd, atol=1e-8 * max(1.0, np.abs(J).max()))
    n_pts = prob.n_point_residuals
    assert np.abs(J[n_pts:, prob.n_parameters :]).max() > 0  # compliance turns the tool too
    re = comp.rotation_errors(x)
    assert np.isfinite(re[:, 0]).sum() == 3 * 9 and np.isnan(re[:, 1]).all()


def test_orientations_determine_what_points_leave_open_at_the_flange():
    """One marker at the flange of the space manipulator: points leave tool0's orientation
    open; a 6-DoF probe determines all of it but the turn about the marker's own rotation
    (taken up by the probe's rotation parameters), and with the probe's pose on the flange
    known, everything."""
    from kinecal.calib.problem.flange import flange_disclosure

    nominal = robots.load("space-manipulator")
    rng = np.random.default_rng(0)
    q = nominal.random_configurations(20, rng)

    def disclosure(orientation_sigma, **options):
        sim = simulate(nominal, q, rng=rng, sigma=SIGMA_M, attach_sigma=True,
                       orientation_sigma=orientation_sigma)  # fmt: skip
        prob = build_problem(nominal, sim.measurements, error_model=ErrorModelOptions(**options))
        return prob.identifiability.unidentifiable, flange_disclosure(prob)

    points, f_points = disclosure(None, markers=False)
    assert set(points) == {"theta5", "theta6", "alpha6"} and len(f_points.rotations) == 3
    assert f_points.message.startswith("tool0's orientation (about every axis)")
    assert "6-DoF probe" in f_points.recommendation
    six, f_six = disclosure(SIGMA_RAD, fixed=("marker.x", "marker.y", "marker.z"))
    # the turn about the flange axis: θ6 or the probe's own rz (either one is held)
    assert six in (("theta6",), ("marker.rz",)) and len(f_six.rotations) == 1
    assert not f_six.translations
    # the probe's pose on the flange known (held at the tool frame: the truth here)
    known, f_known = disclosure(SIGMA_RAD, markers=False)
    assert known == () and f_known.determined
    held, _ = disclosure(SIGMA_RAD, fixed=("marker.r*",))
    assert held == ("d6",)

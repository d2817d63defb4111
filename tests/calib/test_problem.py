"""build_problem: validation at the front door, closed-form initial guesses (registration by
Kabsch, marker offsets by linear least squares), boxes, validation sets."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from kinecal.calib import robots
from kinecal.calib.error_model import ErrorModelOptions
from kinecal.calib.errors import InvalidInput, NotIdentifiable
from kinecal.calib.measurements import MeasurementSet
from kinecal.calib.model import RobotModel
from kinecal.calib.problem import build_problem, fit_rigid


@pytest.fixture(scope="module")
def ur() -> RobotModel:
    return robots.load("ur10")


def _tracker() -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(math.radians(35)), math.sin(math.radians(35))
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [1.8, 0.9, 0.3]
    return T


def _ms(
    model: RobotModel,
    m: int,
    *,
    frame: str = "tracker",
    marker=(0.015, 0.15, -0.02),
    sigma: float = 0.0,
    seed: int = 0,
) -> MeasurementSet:
    rng = np.random.default_rng(seed)
    q = model.random_configurations(m, rng)
    T = _tracker() if frame == "tracker" else np.eye(4)
    pts = model.positions(q, marker) @ T[:3, :3].T + T[:3, 3]
    pts = pts + rng.normal(size=pts.shape) * sigma
    return MeasurementSet.create(model.joint_names, q, pts, frame=frame)


def test_closed_form_registration_and_marker_guess(ur: RobotModel) -> None:
    ms = _ms(ur, 30, sigma=2e-5)
    pr = build_problem(ur, ms, error_model="joint-placement")
    x0 = pr.x0
    assert np.all(x0 == 0)
    T0 = pr.T_tracker_base(x0)
    T = _tracker()
    assert np.abs(T0[:3, 3] - T[:3, 3]).max() < 1e-4
    ang = np.linalg.norm(pin.log3(T0[:3, :3].T @ T[:3, :3]))
    assert ang < 1e-4
    assert np.abs(pr.marker_offsets(x0)[0] - [0.015, 0.15, -0.02]).max() < 1e-4
    assert any("Kabsch" in w for w in pr.warnings)
    # exact data, nominal robot: the guesses already fit to the noise
    rms = math.sqrt(pr.cost(x0) / 1.0)
    assert rms < 5 * 2e-5 * math.sqrt(3)


def test_base_frame_marker_guess_is_linear_least_squares(ur: RobotModel) -> None:
    ms = _ms(ur, 10, frame="base", marker=(0.1, -0.05, 0.2))
    pr = build_problem(ur, ms, error_model="joint-placement")
    assert np.abs(pr.marker_offsets(pr.x0)[0] - [0.1, -0.05, 0.2]).max() < 1e-12
    assert np.allclose(pr.T_tracker_base(pr.x0), np.eye(4))
    assert "T_tracker_base.tx" not in pr.names  # registration is off in the base frame
    assert pr.cost(pr.x0) < 1e-24


def test_given_guesses_are_used(ur: RobotModel) -> None:
    ms = _ms(ur, 10)
    T = _tracker()
    pr = build_problem(
        ur,
        ms,
        error_model=ErrorModelOptions(kind="joint-placement", registration=False, markers=False),
        marker_guess={"marker": [0.015, 0.15, -0.02]},
        T_tracker_base_guess=T,
    )
    assert np.array_equal(pr.T_tracker_base(pr.x0), T)
    assert pr.cost(pr.x0) < 1e-24
    assert all(p.group == "joint" for p in pr.parameters)


def test_free_box_and_specs(ur: RobotModel) -> None:
    pr = build_problem(ur, _ms(ur, 30), error_model="joint-placement")
    half = dict(zip(pr.names, pr.upper - pr.x0, strict=True))
    assert half["elbow_joint.tx"] == pytest.approx(2e-3)
    assert half["elbow_joint.rz"] == pytest.approx(math.radians(1))
    assert half["T_tracker_base.tx"] == pytest.approx(20e-3)
    assert half["marker.x"] == pytest.approx(5e-3)
    assert np.all(pr.lower < pr.x0) and np.all(pr.free <= pr.identifiable)
    assert not pr.free.flags.writeable and not pr.x0.flags.writeable
    x = pr.expand(np.ones(int(pr.free.sum())))
    assert np.all(x[pr.free] == 1) and np.all(x[~pr.free] == 0)


def test_fixed_groups_are_never_free(ur: RobotModel) -> None:
    opts = ErrorModelOptions(kind="joint-placement", fixed=("marker", "wrist_3_joint.*"))
    pr = build_problem(ur, _ms(ur, 30), error_model=opts)
    for n, fx, fr in zip(pr.names, pr.fixed, pr.free, strict=True):
        if n.startswith(("marker.", "wrist_3_joint.")):
            assert fx and not fr
    assert pr.identifiability.n_parameters == int((~pr.fixed).sum())


def test_too_few_poses_says_how_many(ur: RobotModel) -> None:
    with pytest.raises(NotIdentifiable, match=r"at least (\d+) poses") as err:
        build_problem(ur, _ms(ur, 5), error_model="joint-placement")
    needed = int(err.value.message.split("at least ")[1].split()[0])
    # the data identifies 27 parameters (see identifiability); 3 rows per pose
    assert needed == 27 // 3 + 1
    build_problem(ur, _ms(ur, needed), error_model="joint-placement")


def test_degenerate_poses_warn(ur: RobotModel) -> None:
    q = np.tile(ur.random_configurations(1, np.random.default_rng(0)), (40, 1))
    q[:, 0] += np.linspace(0, 1, 40)  # only joint 1 moves
    ms = MeasurementSet.create(ur.joint_names, q, ur.positions(q), frame="base")
    pr = build_problem(ur, ms, error_model="joint-placement")
    assert any("determine only" in w for w in pr.warnings)
    assert pr.identifiability.rank < 27


def test_measurement_joints_must_match(ur: RobotModel) -> None:
    ms = _ms(ur, 30)
    with pytest.raises(InvalidInput, match=r"6 joint columns but robot .panda. has 7 joints"):
        build_problem(robots.load("panda"), ms, error_model="joint-placement")
    wrong = MeasurementSet.create(("a", "b", "c", "d", "e", "f"), ms.q, ms.points, frame="tracker")
    with pytest.raises(InvalidInput, match="do not match"):
        build_problem(ur, wrong, error_model="joint-placement")
    perm = [5, 4, 3, 2, 1, 0]
    shuffled = MeasurementSet.create(
        [ur.joint_names[i] for i in perm], ms.q[:, perm], ms.points, frame="tracker"
    )
    a = build_problem(ur, ms, error_model="joint-placement")
    b = build_problem(ur, shuffled, error_model="joint-placement")
    assert b.cost(b.x0) == pytest.approx(a.cost(a.x0), rel=1e-12)


def test_tracker_frame_without_registration_needs_a_guess(ur: RobotModel) -> None:
    with pytest.raises(InvalidInput, match="tracker frame"):
        build_problem(
            ur,
            _ms(ur, 30),
            error_model=ErrorModelOptions(kind="joint-placement", registration=False),
        )


def test_validation_set_must_conform(ur: RobotModel) -> None:
    ms = _ms(ur, 30)
    val = _ms(ur, 8, seed=3)
    pr = build_problem(ur, ms, error_model="joint-placement", validation=val)
    assert pr.validation is not None
    e = pr.errors(pr.x0, pr.validation)
    assert e.shape == (8, 1, 3) and np.abs(e).max() < 1e-3
    base_val = _ms(ur, 8, frame="base")
    with pytest.raises(InvalidInput, match="frame"):
        build_problem(ur, ms, error_model="joint-placement", validation=base_val)
    with pytest.raises(InvalidInput, match="marker_guess"):
        build_problem(ur, ms, error_model="joint-placement", marker_guess=np.zeros((2, 3)))


def test_fit_rigid_recovers_a_transform() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(20, 3))
    T = pin.exp6(rng.normal(size=6)).homogeneous
    b = a @ T[:3, :3].T + T[:3, 3]
    assert np.abs(fit_rigid(a, b) - T).max() < 1e-12

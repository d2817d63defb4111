"""The learned residual model (kinecal.calib.identify.residual_fit / residual_model): on a
hidden-truth arm with a non-geometric (periodic joint) error it recovers most of it on held-out
poses and compensation through the true arm gets better; on clean data it falls back; its
stored form reads back to the same predictions without executing anything."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kinecal.calib import build_problem, solve
from kinecal.calib.compensation import compensate, targets_from_points
from kinecal.calib.errors import InvalidInput
from kinecal.calib.identify.residual_fit import fit_residual_model
from kinecal.calib.identify.residual_model import (
    FALLBACK,
    ResidualModel,
    ResidualModelOptions,
)
from kinecal.calib.identify.result import CalibrationResult
from kinecal.calib.option_data import from_mapping
from tests.support.nongeometric import HOME, SPAN_RAD, campaign


def _geometric(c):
    problem = build_problem(
        c.nominal, c.train, error_model="joint-placement", validation=c.validation
    )
    return solve(problem, "lm")


@pytest.fixture(scope="module")
def eccentric():
    c = campaign()
    return c, _geometric(c)


#: The fitted models' cross-validation: 3 folds (outer and inner) instead of the default 5 fit
#: about a third as many models; the default is fitted on the clean campaign below.
FOLDS = 3


@pytest.fixture(scope="module")
def fitted(eccentric):
    _, geometric = eccentric
    return {
        kind: fit_residual_model(geometric, ResidualModelOptions(kind=kind, folds=FOLDS))
        for kind in ("kernel-ridge", "gp", "mlp")
    }


@pytest.mark.parametrize("kind", ["kernel-ridge", "gp", "mlp"])
def test_residual_model_recovers_most_of_a_periodic_joint_error(eccentric, fitted, kind):
    _c, geometric = eccentric
    result = fitted[kind]
    rm = result.residual_model
    assert rm is not None and rm.used, rm.reason
    assert "residual model used" in rm.reason and rm.cv_model_m < rm.cv_geometric_m
    st = result.statistics
    noise = 1.6e-5  # mean norm of the 3-D noise of σ = 10 µm
    after, comp = st.validation_after.mean, st.validation_compensated.mean
    assert after > 8 * noise  # the geometric model cannot take the periodic error up
    # most of the non-geometric error is gone on the held-out poses
    assert comp - noise < 0.4 * (after - noise), (after, comp)
    # the same geometry: the residual model is reported apart, the corrected model unchanged
    assert np.array_equal(result.x, geometric.x)
    assert result.corrected_model.urdf == geometric.corrected_model.urdf


def test_clean_data_falls_back_and_says_so():
    c = campaign(amplitude_rad=0.0, n_train=120, n_val=40)
    geometric = _geometric(c)
    result = fit_residual_model(geometric, ResidualModelOptions(kind="kernel-ridge"))
    rm = result.residual_model
    assert rm is not None and not rm.used
    assert rm.reason.startswith(FALLBACK)
    q = c.validation.q
    assert np.array_equal(rm.predict(q), np.zeros((q.shape[0], 3)))
    st = result.statistics
    assert st.validation_compensated == st.validation_after  # the geometric prediction
    doc = result.to_json()
    assert doc["residual_model"]["used"] is False and doc["residual_model"]["state"] is None
    assert (
        doc["statistics"]["validation"]["compensated"] == doc["statistics"]["validation"]["after"]
    )


def test_outlier_poses_are_left_out(eccentric):
    _c, geometric = eccentric
    result = fit_residual_model(
        geometric,
        ResidualModelOptions(kind="kernel-ridge", folds=FOLDS),
        exclude_poses=["t000", "t001"],
    )
    rm = result.residual_model
    assert rm is not None
    assert {"t000", "t001"} <= set(rm.excluded_poses)
    assert "t000" not in rm.training_poses and len(rm.training_poses) == 198


def test_fit_is_deterministic_and_the_stored_model_predicts_the_same(eccentric, fitted):
    c, geometric = eccentric
    b = fit_residual_model(geometric, ResidualModelOptions(kind="kernel-ridge", folds=FOLDS))
    q = HOME + np.random.default_rng(1).uniform(-SPAN_RAD, SPAN_RAD, (20, 6))
    a = fitted["kernel-ridge"]
    assert np.array_equal(a.residual_model.predict(q), b.residual_model.predict(q))
    for kind in ("kernel-ridge", "gp", "mlp"):
        r = fitted[kind]
        text = json.dumps(r.to_json(), allow_nan=False)  # JSON only: no pickle
        back = CalibrationResult.from_json(json.loads(text), c.nominal)
        assert back.residual_model is not None and back.residual_model.used
        np.testing.assert_allclose(
            back.residual_model.predict(q), r.residual_model.predict(q), rtol=1e-9, atol=1e-15
        )
        comp = back.statistics.validation_compensated
        assert comp is not None
        assert comp.mean == pytest.approx(r.statistics.validation_compensated.mean, rel=1e-6)


def test_compensation_with_the_residual_model_lands_closer_on_the_true_arm(eccentric, fitted):
    c, _ = eccentric
    result = fitted["kernel-ridge"]
    rng = np.random.default_rng(5)
    prog = HOME + rng.uniform(-0.8 * SPAN_RAD, 0.8 * SPAN_RAD, (150, 6))
    points = np.asarray(c.nominal.positions(prog))
    targets = targets_from_points(c.nominal, points, seeds=prog)
    tool = result.marker_offsets[0]
    plain = compensate(result.corrected_model, targets, p_tool=tool)
    learned = compensate(
        result.corrected_model, targets, p_tool=tool, residual=result.residual_model
    )
    ok = plain.reached & learned.reached
    assert ok.mean() > 0.95
    assert learned.residual_correction_m is not None and plain.residual_correction_m is None
    # the calibrated model + correction lands on the targets (the predicted residual)
    assert learned.residual_m[ok].max() <= 1e-6
    err_plain = np.linalg.norm(c.true_positions(plain.q[ok]) - points[ok], axis=1)
    err_learned = np.linalg.norm(c.true_positions(learned.q[ok]) - points[ok], axis=1)
    assert err_learned.mean() < 0.5 * err_plain.mean(), (err_learned.mean(), err_plain.mean())
    # the nominal error includes the learned correction as well
    assert np.all(learned.nominal_error_m > 0)


def test_options_and_stored_documents_are_checked():
    with pytest.raises(InvalidInput, match="kind"):
        ResidualModelOptions(kind="forest")
    with pytest.raises(InvalidInput, match="folds"):
        ResidualModelOptions(kind="gp", folds=1)
    with pytest.raises(InvalidInput) as e:
        from_mapping(ResidualModelOptions, {"kind": "mlp", "min_improvement": 1.0})
    assert e.value.errors[0]["loc"] == ["residual_model", "min_improvement"]
    good = {
        "kind": "kernel-ridge",
        "used": True,
        "target_scale_mm": 1.0,
        "features": {"revolute": [True], "center": [0.0], "scale": [1.0]},
        "state": {"X": [[0.0, 1.0]], "dual": [[1.0, 2.0, 3.0]], "length_scale": 1.0},
    }
    m = ResidualModel.from_json(good)
    np.testing.assert_allclose(m.predict(np.zeros((1, 1))), [[1e-3, 2e-3, 3e-3]])
    for bad, where in (
        ({**good, "state": {**good["state"], "X": [[0.0]]}}, "state"),
        ({**good, "state": {**good["state"], "length_scale": "__import__('os')"}}, "length_scale"),
        ({**good, "kind": "pickle"}, "kind"),
        ({**good, "state": {**good["state"], "dual": [[float("nan")] * 3]}}, "dual"),
    ):
        with pytest.raises(InvalidInput) as e:
            ResidualModel.from_json(bad)
        assert where in str(e.value.errors[0]["loc"])


def test_kernel_models_are_bounded_on_large_sets(monkeypatch):
    """Beyond MAX_KERNEL_POSES a kernel model is fitted on a seeded subset (its stored state
    bounded), and the inner choice of hyperparameters runs on MAX_SELECTION_POSES poses."""
    import kinecal.calib.identify.residual_fit as rf

    monkeypatch.setattr(rf, "MAX_KERNEL_POSES", 40)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(90, 4))
    Y = np.sin(X[:, :3])
    for kind, cand in (("kernel-ridge", {"alpha": 0.1, "length_scale_factor": 1.0}),
                       ("gp", {"kernel": "rbf"})):  # fmt: skip
        a = rf._fit(kind, cand, X, Y, seed=1)
        b = rf._fit(kind, cand, X, Y, seed=1)
        assert a.state["X"].shape == (40, 4) and np.array_equal(a.state["X"], b.state["X"])
        assert np.isfinite(a.f(X)).all()
    seen: list[int] = []
    monkeypatch.setattr(rf, "MAX_SELECTION_POSES", 30)
    real = rf._predict

    def spy(kind, cand, X, data, train, test, seed):
        seen.append(train.size + test.size)
        return real(kind, cand, X, data, train, test, seed)

    monkeypatch.setattr(rf, "_predict", spy)
    E = np.zeros((90, 1, 3))
    E[:, 0] = -Y
    data = rf._Data(E, np.ones((90, 1), dtype=bool), np.eye(3))
    rf._select("kernel-ridge", X, data, np.arange(90), 3, 0)
    assert seen and max(seen) == 30


def test_gravity_features_are_gravity_in_every_joint_frame_and_read_back():
    """The gravity feature set: R_0i(q)ᵀ ĝ of the nominal chain (checked against Pinocchio's
    joint placements), standardised, constant components dropped; its JSON reads back to the
    same features and a malformed block is an error naming it."""
    import pinocchio as pin

    from kinecal.calib.errors import InvalidInput
    from kinecal.calib.identify.residual_features import Features, GravityFrames
    from kinecal.calib.robot import registry

    model = registry.load("abb-irb120")
    q = model.random_configurations(30, np.random.default_rng(4))
    frames = GravityFrames.fit(model, q)
    raw = GravityFrames.raw(
        np.array([j.T_parent_joint[:3, :3] for j in model.joints]),
        np.array([j.axis for j in model.joints]),
        [True] * model.n_dof,
        np.array([0.0, 0.0, -1.0]),
        q,
    )
    pm = model.pin_model
    data = pm.createData()
    for k, qk in enumerate(q):
        pin.forwardKinematics(pm, data, qk)
        expected = np.concatenate(
            [data.oMi[i].rotation.T @ [0.0, 0.0, -1.0] for i in range(1, pm.njoints)]
        )
        np.testing.assert_allclose(raw[k], expected, atol=1e-12)
    # joint 1 turns about the vertical: gravity in its frame never changes, and is left out
    assert frames.keep[:3] == (False, False, False) and frames.n_features == sum(frames.keep)
    X = frames(q)
    np.testing.assert_allclose(X.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(X.std(axis=0), 1.0, atol=1e-12)
    kinds = [j.kind for j in model.joints]
    features = Features.fit(kinds, q, gravity_model=model)
    back = Features.from_json(features.to_json())
    np.testing.assert_array_equal(back(q), features(q))
    doc = features.to_json()
    doc["gravity"]["scale"] = doc["gravity"]["scale"][:-1]
    with pytest.raises(InvalidInput, match=r"features\.gravity"):
        Features.from_json(doc)

"""The built calibration problem, :class:`CalibrationProblem`: residuals, analytic Jacobians, swarm
batches and cost of a robot, an error model and measurements in delta coordinates (built by
:func:`kinecal.calib.problem.build.build_problem`, whose module docstring defines the layout of
the residuals, the weights and the cost).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..arrays import read_only as read_only  # re-exported: build, masked
from ..data.measurements import MeasurementSet
from ..errors import InvalidInput
from ..robot.model import RobotModel
from .error_model import ErrorModel, ErrorModelOptions, ParameterSpec
from .identifiability import Identifiability
from .orientation_rows import OrientationRows
from .residuals import ChainEvaluator
from .views import CachedJacobian, Parametrised

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class CalibrationProblem(Parametrised, CachedJacobian):
    """A built calibration problem (see the module docstring). Build with :func:`build_problem`.

    Attributes:
        model: the nominal robot.
        measurements: the training set (joints in the robot's order).
        validation: a held-out set, or None.
        options: the error model options.
        error_model: parameters and the parametrised chain.
        parameters: P parameter specs. x0: (P,) start (zeros). scales: (P,) column scales, SI.
        fixed: (P,) held by the options. identifiable: (P,) selected by QR on the real poses.
        free: (P,) parameters a solver changes: identifiable & not fixed (``"identifiable"``)
            or all not fixed (``"all-ridge"``).
        lower, upper: (P,) default PSO box in delta coordinates, ``x0 ± half``. The nominal
            half-width ``half_p`` is :data:`~.box.BOX_HALF_WIDTH` (±2 mm, ±1° geometry; ±20 mm, ±2°
            registration around its guess; ±5 mm markers). A free parameter s that absorbs
            parameters held at nominal (candidates, i.e. not fixed, that are unidentifiable and
            not free) estimates ``s + Σ_u c_su · u`` (:attr:`Identifiability.absorption`, SI),
            so its half-width is ``half_s + Σ_u |c_su| · half_u`` (same unit as s): the box
            then contains the effective truth for every truth inside the nominal boxes. Without
            held parameters (none unidentifiable, or ``"all-ridge"``) the box is the nominal
            one; ``PSOOptions.box`` / ``PSOLMOptions.box`` overrides still replace it.
        weights: (R,) per-residual weights (∝ 1/σ, RMS 1 on measurement rows; 1 on ridge rows).
        identifiability: rank, singular values, O1, unidentifiable names, combinations.
        warnings: what was noticed while building (Hayati rows, guesses, degenerate poses).
    """

    model: RobotModel
    measurements: MeasurementSet
    validation: MeasurementSet | None
    options: ErrorModelOptions
    error_model: ErrorModel
    parameters: tuple[ParameterSpec, ...]
    x0: Array
    scales: Array
    fixed: NDArray[np.bool_]
    identifiable: NDArray[np.bool_]
    free: NDArray[np.bool_]
    lower: Array
    upper: Array
    weights: Array
    identifiability: Identifiability
    warnings: tuple[str, ...]
    _ev: ChainEvaluator = field(repr=False)
    _ev_val: ChainEvaluator | None = field(repr=False)
    _meas0: Array = field(repr=False)  # (m, k, 3) measured, 0 where unseen
    _wgrid: Array = field(repr=False)  # (m, k, 3) weight per coordinate, 0 where unseen
    _rows: NDArray[np.int64] = field(repr=False)  # (R_meas,) flat index into (m*k*3)
    _measM: Array = field(repr=False)  # (m*k, 3) measured, 0 where unseen
    _wM: Array = field(repr=False)  # (m*k, 3) weights, 0 where unseen
    _ridge_idx: NDArray[np.int64] = field(repr=False)
    _ridge_w: Array = field(repr=False)
    _m_eff: int = field(repr=False, default=1)  # poses with at least one seen marker
    #: rotation rows of measured orientations (6-DoF), after the point rows; None without
    _orient: OrientationRows | None = field(repr=False, default=None)
    _orient_val: OrientationRows | None = field(repr=False, default=None)
    #: the last unweighted Jacobian, keyed by x (LM, the robust fit's scores and the
    #: covariance often ask for the same x one after the other)
    _jcache: dict[bytes, Array] = field(repr=False, default_factory=dict)

    # ------------------------------------------------------------------ sizes and names
    @property
    def n_poses(self) -> int:
        return self.measurements.n_poses

    @property
    def n_point_residuals(self) -> int:
        """Rows from measured points (3 per seen point), m; the first measurement rows."""
        return int(self._rows.size)

    @property
    def n_measurement_residuals(self) -> int:
        """Rows from measurements: 3 per seen point, then 3 per measured orientation (6-DoF);
        ridge rows follow them."""
        return int(self._rows.size + self._n_orient)

    @property
    def n_residuals(self) -> int:
        """R = measurement rows + ridge rows."""
        return int(self.n_measurement_residuals + self._ridge_idx.size)

    @property
    def _n_orient(self) -> int:
        return 0 if self._orient is None else self._orient.n_rows

    @property
    def row_pose(self) -> NDArray[np.int64]:
        """(R_meas,) pose index of each measurement row."""
        k = self.measurements.n_markers
        pts = self._rows // (3 * k)
        return pts if self._orient is None else np.concatenate([pts, self._orient.row_pose()])

    @property
    def row_marker(self) -> NDArray[np.int64]:
        """(R_meas,) marker index of each measurement row."""
        k = self.measurements.n_markers
        pts = (self._rows // 3) % k
        return pts if self._orient is None else np.concatenate([pts, self._orient.row_marker()])

    @property
    def row_axis(self) -> NDArray[np.int64]:
        """(R_meas,) axis of each measurement row: 0 x, 1 y, 2 z (points, m), 3, 4, 5 the
        rotation about x, y, z (orientations, rad)."""
        pts = self._rows % 3
        return pts if self._orient is None else np.concatenate([pts, self._orient.row_axis()])

    def expand(self, x_free: ArrayLike, base: ArrayLike | None = None) -> Array:
        """Full x (P,) from values of the free parameters (others from ``base``, default x0)."""
        x = np.array(self.x0 if base is None else base, dtype=float)
        x[self.free] = np.asarray(x_free, dtype=float)
        return x

    # ------------------------------------------------------------------ evaluation
    def predict(self, x: ArrayLike, q: ArrayLike | None = None) -> Array:
        """Marker positions in the measurement frame, m: (N, k, 3) for q (N, n) (default:
        the training poses)."""
        xa = self._check_x(x)
        if q is None:
            return self._ev.predict(xa)
        qa = np.atleast_2d(np.asarray(q, dtype=float))
        if qa.shape[1] != self.model.n_dof:
            raise InvalidInput(f"q must have {self.model.n_dof} columns", loc=["q"])
        return ChainEvaluator.create(self.error_model.chain, qa, self.n_parameters).predict(xa)

    def errors(self, x: ArrayLike, measurements: MeasurementSet | None = None) -> Array:
        """(m, k, 3) model − measured, m, NaN where unseen (default: the training set; pass
        ``problem.validation`` for the held-out set)."""
        xa = self._check_x(x)
        if measurements is None:
            return self._ev.predict(xa) - self.measurements.points
        ms = self._conform(measurements, "measurements")
        if ms is self.validation and self._ev_val is not None:
            pred = self._ev_val.predict(xa)
        else:
            pred = ChainEvaluator.create(self.error_model.chain, ms.q, self.n_parameters).predict(
                xa
            )
        return pred - ms.points

    def rotation_errors(
        self, x: ArrayLike, measurements: MeasurementSet | None = None, q: ArrayLike | None = None
    ) -> Array:
        """(m, k, 3) rotation error vectors (rad) of the model against the measured
        orientations, NaN where none was measured (every marker of a set of points)
        (default: the training set; pass ``problem.validation`` for the held-out set).
        ``q`` (m, n): evaluate at these joint values instead of the set's (a deflection)."""
        xa = self._check_x(x)
        ms = self.measurements if measurements is None else self._conform(measurements, "m")
        out = np.full((ms.n_poses, ms.n_markers, 3), np.nan)
        if self._orient is None:
            return out
        # the training and validation sets' rows and evaluators are built once, with the problem
        rows: OrientationRows | None
        if ms is self.measurements:
            rows, ev = self._orient, self._ev
        elif ms is self.validation and self._ev_val is not None:
            rows, ev = self._orient_val, self._ev_val
        else:
            rows, ev = self._orient.at(ms), self._ev.at(ms.q)
        if rows is None:
            return out
        if q is not None:
            ev = ev.at(np.asarray(q, dtype=float))
        _, D = ev.split(ev.predict_h(xa[None]))
        out[:, list(rows.markers)] = rows.errors(D[0])
        return out

    def residuals(self, x: ArrayLike, *, weighted: bool = False) -> Array:
        """(R,) residuals model − measured (m) for seen (pose, marker, axis), then the
        rotation errors of measured orientations (rad), then ridge rows. ``weighted=True``
        multiplies by :attr:`weights`."""
        xa = self._check_x(x)
        if self._orient is not None:
            return self._batch_rows(self._ev.predict_h(xa[None]), xa[None], weighted)[0]
        r = (self._ev.predict(xa) - self._meas0).reshape(-1)
        if self._rows.size != r.size:
            r = r[self._rows]
        if weighted:
            r = r * self.weights[: r.size]
        if self._ridge_idx.size:
            r = np.concatenate(
                [r, self._ridge_w * (xa[self._ridge_idx] - self.x0[self._ridge_idx])]
            )
        return r

    def jacobian(self, x: ArrayLike, *, weighted: bool = False) -> Array:
        """(R, P) analytic d residuals / dx (m per SI unit), all P columns (read-only)."""
        return self._cached_jacobian(self._check_x(x), self._jacobian, weighted)

    def _jacobian(self, xa: Array) -> Array:
        if self._orient is not None:
            return self.jacobian_joints(xa, ())[0]
        Jp, _ = self._ev.jacobian(xa)
        J = Jp.reshape(-1, self.n_parameters)
        if self._rows.size != J.shape[0]:
            J = J[self._rows]
        if self._ridge_idx.size:
            Jr = np.zeros((self._ridge_idx.size, self.n_parameters))
            Jr[np.arange(self._ridge_idx.size), self._ridge_idx] = self._ridge_w
            J = np.vstack([J, Jr])
        return np.ascontiguousarray(J)

    def residuals_batch(self, X: ArrayLike, *, weighted: bool = False) -> Array:
        """(S, R) residuals for a swarm X (S, P), vectorised over particles and poses."""
        Xa = self._check_X(X)
        return self._batch_rows(self._ev.predict_h(Xa), Xa, weighted)

    def cost(self, x: ArrayLike) -> float:
        """Eq 9: mean over poses of the (weighted) squared error norm, m²; ridge included."""
        return float(self.cost_batch(self._check_x(x)[None])[0])

    def cost_batch(self, X: ArrayLike) -> Array:
        """(S,) :meth:`cost` for a swarm X (S, P)."""
        Xa = self._check_X(X)
        S = Xa.shape[0]
        h = self._ev.predict_h(Xa)
        if self._orient is not None:
            pts, D = self._ev.split(h)
            d = ((pts.reshape(S, -1, 3) - self._measM) * self._wM).reshape(S, -1)
            ro = self._orient.residuals(D) * self._orient.weights
            c = np.einsum("si,si->s", d, d) + np.einsum("si,si->s", ro, ro)
        else:
            d = ((h[..., :3] - self._measM) * self._wM).reshape(S, -1)
            c = np.einsum("si,si->s", d, d)
        if self._ridge_idx.size:
            rr = self._ridge_w * (Xa[:, self._ridge_idx] - self.x0[self._ridge_idx])
            c = c + np.einsum("si,si->s", rr, rr)
        out: Array = c / self._m_eff
        return out

    # ------------------------------------------------------------------ corrected pieces
    def apply(self, x: ArrayLike) -> RobotModel:
        """The corrected robot (:meth:`RobotModel.with_chain`)."""
        return self.error_model.apply(self._check_x(x))

    def T_tracker_base(self, x: ArrayLike) -> Array:
        """(4,4) registration for x (identity for base-frame measurements)."""
        return self.error_model.T_tracker_base(self._check_x(x))

    def marker_offsets(self, x: ArrayLike) -> Array:
        """(k, 3) marker offsets in the tool frame, m."""
        return self.error_model.marker_offsets(self._check_x(x))

    def at_joint_values(self, q: ArrayLike) -> CalibrationProblem:
        """The same problem (points, rows, weights, parameters) evaluated at joint values ``q``
        (m, n) instead of the training ones (rad / m): the hook for non-geometric models that
        move the joints (joint compliance, :mod:`kinecal.calib.problem.compliance`)."""
        from dataclasses import replace

        qa = np.asarray(q, dtype=float)
        if qa.shape != self.measurements.q.shape or not np.all(np.isfinite(qa)):
            raise InvalidInput(
                f"q must be finite with shape {self.measurements.q.shape}", loc=["q"]
            )
        return replace(self, _ev=self._ev.at(qa), _jcache={})

    def jacobian_joints(self, x: ArrayLike, joints: tuple[int, ...]) -> tuple[Array, Array]:
        """:meth:`jacobian` (R, P) and the derivatives of the residuals w.r.t. the training
        joint values ``joints`` (R, c) (zero on ridge rows), from one forward pass."""
        xa = self._check_x(x)
        Jp, _, Jq, axes = self._ev.jacobian_axes(xa, tuple(joints), axes=self._orient is not None)
        J = Jp.reshape(-1, self.n_parameters)
        Q = Jq.reshape(J.shape[0], len(joints))
        if self._rows.size != J.shape[0]:
            J, Q = J[self._rows], Q[self._rows]
        if self._orient is not None and axes is not None:
            J = np.vstack([J, self._orient.jacobian(axes[1])])
            Q = np.vstack([Q, self._orient.jacobian(axes[2])])
        if self._ridge_idx.size:
            Jr = np.zeros((self._ridge_idx.size, self.n_parameters))
            Jr[np.arange(self._ridge_idx.size), self._ridge_idx] = self._ridge_w
            J = np.vstack([J, Jr])
            Q = np.vstack([Q, np.zeros((self._ridge_idx.size, Q.shape[1]))])
        return J, Q

    def residuals_shifted(
        self, X: ArrayLike, shift: Array, joints: tuple[int, ...], *, weighted: bool = False
    ) -> Array:
        """(S, R) residuals of a swarm X (S, P) whose training joint values ``joints`` are
        moved by ``shift (S, c, m)`` per particle (rad / m), vectorised over both."""
        Xa = self._check_X(X)
        h = self._ev.predict_h(Xa, np.asarray(shift, dtype=float), tuple(joints))
        return self._batch_rows(h, Xa, weighted)

    def _batch_rows(self, h: Array, Xa: Array, weighted: bool) -> Array:
        """(S, R) residual rows of a swarm from its predicted points ``h`` (S, m·K, ≥3) m:
        model − measured on the seen coordinates, then the rotation errors of the measured
        orientations (times the weights), then the ridge rows."""
        S = Xa.shape[0]
        if self._orient is not None:
            pts, D = self._ev.split(h)
            r = (pts.reshape(S, -1, 3) - self._measM).reshape(S, -1)
            r = np.concatenate([r[:, self._rows], self._orient.residuals(D)], axis=1)
        else:
            r = (h[..., :3] - self._measM).reshape(S, -1)
            if self._rows.size != r.shape[1]:
                r = r[:, self._rows]
        if weighted:
            r = r * self.weights[None, : r.shape[1]]
        if self._ridge_idx.size:
            rr = self._ridge_w * (Xa[:, self._ridge_idx] - self.x0[self._ridge_idx])
            r = np.concatenate([r, rr], axis=1)
        return r

    # ------------------------------------------------------------------ helpers
    def _check_x(self, x: ArrayLike) -> Array:
        xa = np.asarray(x, dtype=float)
        if xa.shape != (self.n_parameters,):
            raise InvalidInput(
                f"x must have shape ({self.n_parameters},), got {xa.shape}", loc=["x"]
            )
        return xa

    def _check_X(self, X: ArrayLike) -> Array:
        Xa = np.asarray(X, dtype=float)
        if Xa.ndim != 2 or Xa.shape[1] != self.n_parameters:
            raise InvalidInput(
                f"X must have shape (S, {self.n_parameters}), got {Xa.shape}", loc=["X"]
            )
        return Xa

    def _conform(self, ms: MeasurementSet, what: str) -> MeasurementSet:
        if ms is self.validation or ms is self.measurements:
            return ms
        return conform_measurements(
            self.model, ms, what, markers=self.measurements.markers, frame=self.measurements.frame
        )


def conform_measurements(
    model: RobotModel,
    ms: MeasurementSet,
    what: str,
    *,
    markers: Sequence[str] | None = None,
    frame: str | None = None,
) -> MeasurementSet:
    """Check a measurement set against the robot (joint count and names; reorder columns)."""
    if not isinstance(ms, MeasurementSet):
        raise InvalidInput(f"{what} must be a MeasurementSet", loc=[what])
    if ms.n_joints != model.n_dof:
        raise InvalidInput(
            f"{what}: {ms.n_joints} joint columns but robot {model.name!r} has {model.n_dof} "
            f"joints {list(model.joint_names)}",
            loc=[what, "joint_names"],
        )
    if set(ms.joint_names) != set(model.joint_names):
        missing = [n for n in model.joint_names if n not in ms.joint_names]
        extra = [n for n in ms.joint_names if n not in model.joint_names]
        raise InvalidInput(
            f"{what}: joint names do not match the robot: missing {missing}, unknown {extra}",
            loc=[what, "joint_names"],
        )
    ms = ms.reorder_joints(model.joint_names)
    if markers is not None and tuple(ms.markers) != tuple(markers):
        raise InvalidInput(
            f"{what}: markers {list(ms.markers)} differ from the training markers {list(markers)}",
            loc=[what, "markers"],
        )
    if frame is not None and ms.frame != frame:
        raise InvalidInput(
            f"{what}: frame {ms.frame!r} differs from the training frame {frame!r}",
            loc=[what, "frame"],
        )
    return ms

"""The evaluation platform: "true" robots and simulated tracker measurements.

* :func:`paper_truth` — the actual robot of the paper's Table 3 for the bundled
  ``space-manipulator`` (values in :data:`TABLE3_MM_DEG`);
* :func:`perturb_dh` / :func:`perturb_model` — random geometric errors of given magnitudes per
  parameter group (DH: θ, α within ±angle, d, a within ±length; joint placements: every joint
  origin moved by ``length`` and turned by ``angle`` in random directions, composed exactly as
  the ``joint-placement`` error model composes, ``T_parent_joint · exp6(δ)``);
* :func:`simulate` / :func:`simulate_measurements` — noisy marker positions (Gaussian, σ per
  axis) in the base or the tracker frame, several markers, optional outliers (a fraction or
  explicit poses, displaced by ``outlier_size`` in a random direction) and dropped marker
  readings (beam lost → NaN); with ``orientation_sigma`` also each marker frame's orientation
  (6-DoF: a tracker probe, a motion-capture body), rotated by Gaussian noise of σ per axis.

Everything is SI (m, rad) and seeded by the ``rng`` the caller passes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import ParamSpec

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from ..calib.data.measurements import DEFAULT_MARKER, MeasurementSet
from ..calib.errors import InvalidInput
from ..calib.problem.error_model import default_kind
from ..calib.robot.dh import DHJoint, DHTable
from ..calib.robot.model import RobotModel

Array = NDArray[np.float64]
P = ParamSpec("P")

#: The paper's Table 3 (the actual robot): (theta deg, d mm, a mm, alpha deg) per row, modified DH.
TABLE3_MM_DEG: tuple[tuple[float, float, float, float], ...] = (
    (0.25, -270.37, 0.32, 0.76),
    (-90.22, -128.22, 0.79, 90.38),
    (-0.23, -127.63, 248.77, 179.77),
    (-89.78, -146.46, 208.14, 179.52),
    (179.49, -166.44, 0.45, 89.29),
    (0.73, -157.21, 0.23, 91.17),
)


def paper_truth_table(nominal: DHTable | None = None) -> DHTable:
    """The Table 3 DH table (SI) on the structure of ``nominal`` (default: the bundled
    ``space-manipulator`` table; names, limits, kinds and tool are kept)."""
    if nominal is None:
        from ..calib.robot import registry as robots

        dh = robots.load("space-manipulator").dh
        assert dh is not None
        nominal = dh
    if nominal.n_dof != len(TABLE3_MM_DEG) or nominal.convention != "modified":
        raise InvalidInput(
            "Table 3 is a 6-row modified DH table (the space manipulator)", loc=["nominal"]
        )
    rows = [
        DHJoint(
            theta=math.radians(th),
            d=d * 1e-3,
            a=a * 1e-3,
            alpha=math.radians(al),
            kind=j.kind,
            lower=j.lower,
            upper=j.upper,
            name=j.name,
        )
        for j, (th, d, a, al) in zip(nominal.joints, TABLE3_MM_DEG, strict=True)
    ]
    return nominal.with_joints(rows)


def paper_truth(nominal: RobotModel | None = None) -> RobotModel:
    """The paper's actual robot (Table 3) as a :class:`RobotModel` with the same URDF structure
    (joint names, frames) as ``nominal`` (default: the bundled ``space-manipulator``)."""
    if nominal is None:
        from ..calib.robot import registry as robots

        nominal = robots.load("space-manipulator")
    if nominal.dh is None:
        raise InvalidInput("the nominal robot has no DH table", loc=["nominal"])
    table = paper_truth_table(nominal.dh)
    placements, tool = table.chain()
    return nominal.with_chain(placements, tool, dh=table)


def _magnitude(rng: np.random.Generator, value: float | tuple[float, float], size: int) -> Array:
    """|error| per draw: ``value`` → uniform in [0, value]; ``(lo, hi)`` → uniform in [lo, hi]."""
    if isinstance(value, tuple):
        lo, hi = (float(v) for v in value)
    else:
        lo, hi = 0.0, float(value)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
        raise InvalidInput(f"error magnitude must be >= 0 (or 0 <= lo <= hi), got {value!r}")
    return rng.uniform(lo, hi, size=size)


def perturb_dh(
    table: DHTable,
    rng: np.random.Generator,
    *,
    length_error: float | tuple[float, float] = 1e-3,
    angle_error: float | tuple[float, float] = math.radians(0.5),
) -> DHTable:
    """A random "true" DH table: θ, α moved by up to ``angle_error``, d, a by up to ``length_error``
    (random signs; a ``(lo, hi)`` pair draws magnitudes in [lo, hi]). β is left unchanged."""
    n = table.n_dof
    sgn = rng.choice([-1.0, 1.0], size=(n, 4))
    ang = _magnitude(rng, angle_error, 2 * n).reshape(n, 2)
    lin = _magnitude(rng, length_error, 2 * n).reshape(n, 2)
    rows = []
    for i, j in enumerate(table.joints):
        rows.append(
            DHJoint(
                theta=j.theta + sgn[i, 0] * ang[i, 0],
                d=j.d + sgn[i, 1] * lin[i, 0],
                a=j.a + sgn[i, 2] * lin[i, 1],
                alpha=j.alpha + sgn[i, 3] * ang[i, 1],
                kind=j.kind,
                lower=j.lower,
                upper=j.upper,
                name=j.name,
                beta=j.beta,
            )
        )
    return table.with_joints(rows)


def _unit(rng: np.random.Generator, n: int) -> Array:
    u = rng.standard_normal((n, 3))
    out: Array = u / np.linalg.norm(u, axis=1, keepdims=True)
    return out


def perturb_model(
    model: RobotModel,
    rng: np.random.Generator,
    *,
    kind: str | None = None,
    length_error: float | tuple[float, float] = 1e-3,
    angle_error: float | tuple[float, float] = math.radians(0.5),
    length_m: float | tuple[float, float] | None = None,
    angle_rad: float | tuple[float, float] | None = None,
) -> RobotModel:
    """A random "true" robot near ``model``.

    Args:
        kind: ``"dh"`` (perturb the DH table, see :func:`perturb_dh`; needs ``model.dh``) or
            ``"joint-placement"`` (every joint origin ``T_parent_joint · exp6(δ)``, δ = (v, ω)
            with |v| and |ω| drawn from ``length_error`` / ``angle_error`` in random directions).
            Default: ``"dh"`` when the robot has a DH table.
        length_error: bound (or ``(lo, hi)`` range) of the length errors, m.
        angle_error: bound (or range) of the angle errors, rad.
        length_m, angle_rad: the same two bounds under unit-named spellings (when given, they
            take precedence).
    """
    if length_m is not None:
        length_error = length_m
    if angle_rad is not None:
        angle_error = angle_rad
    kind = kind or default_kind(model)
    if kind == "dh":
        if model.dh is None:
            raise InvalidInput(
                f"robot {model.name!r} has no DH table; use kind='joint-placement'", loc=["kind"]
            )
        table = perturb_dh(model.dh, rng, length_error=length_error, angle_error=angle_error)
        placements, tool = table.chain()
        return model.with_chain(placements, tool, dh=table)
    if kind != "joint-placement":
        raise InvalidInput(f"kind must be 'dh' or 'joint-placement', got {kind!r}", loc=["kind"])
    n = model.n_dof
    v = _unit(rng, n) * _magnitude(rng, length_error, n)[:, None]
    w = _unit(rng, n) * _magnitude(rng, angle_error, n)[:, None]
    moved = [
        np.asarray(j.T_parent_joint) @ pin.exp6(np.concatenate([v[i], w[i]])).homogeneous
        for i, j in enumerate(model.joints)
    ]
    return model.with_chain(moved, model.T_last_tool)


@dataclass(frozen=True, eq=False)
class Simulation:
    """A simulated measurement campaign.

    Attributes:
        measurements: what the tracker reports (noise, outliers, lost markers).
        exact: the same poses without noise, outliers or losses (the truth), same frame.
        outlier_poses: indices of the poses carrying a blunder.
        dropped: (m, k) True where a marker reading was dropped.
        T_tracker_base: (4,4) the true registration (identity in the base frame).
        marker_offsets: (k, 3) the true marker offsets in the tool frame, m.
        marker_rotations: (k, 3, 3) the true rotations of the marker frames in the tool frame
            (identity unless given; used only for 6-DoF measurements).
    """

    measurements: MeasurementSet
    exact: MeasurementSet
    outlier_poses: tuple[int, ...]
    dropped: NDArray[np.bool_]
    T_tracker_base: Array
    marker_offsets: Array
    marker_rotations: Array | None = None


def _marker_offsets(
    markers: ArrayLike | Mapping[str, Sequence[float]] | None, marker_names: Sequence[str] | None
) -> tuple[tuple[str, ...], Array]:
    """(names, offsets (k, 3) m) of the simulated markers (default: one at the tool origin)."""
    if isinstance(markers, Mapping):
        names = tuple(str(k) for k in markers)
        P = np.array([markers[k] for k in markers], dtype=float).reshape(-1, 3)
    else:
        P = np.zeros((1, 3)) if markers is None else np.array(markers, dtype=float).reshape(-1, 3)
        k0 = P.shape[0]
        if marker_names is not None:
            names = tuple(marker_names)
        else:
            names = (DEFAULT_MARKER,) if k0 == 1 else tuple(f"m{i + 1}" for i in range(k0))
    if len(names) != P.shape[0]:
        raise InvalidInput(
            f"{len(names)} marker names for {P.shape[0]} markers", loc=["marker_names"]
        )
    return names, P


def _outlier_poses(
    rng: np.random.Generator,
    outliers: int | Sequence[int] | None,
    outlier_fraction: float,
    m: int,
) -> NDArray[np.int_]:
    """Sorted indices of the poses that get a blunder (drawn from ``rng`` unless given)."""
    if outliers is None:
        idx = rng.choice(m, size=round(outlier_fraction * m), replace=False)
    elif isinstance(outliers, int | np.integer):
        if not 0 <= int(outliers) <= m:
            raise InvalidInput(f"outliers must be in [0, {m}]", loc=["outliers"])
        idx = rng.choice(m, size=int(outliers), replace=False)
    else:
        idx = np.asarray(outliers, dtype=int)
        if idx.size and (idx.min() < 0 or idx.max() >= m):
            raise InvalidInput(f"outlier pose index out of range 0..{m - 1}", loc=["outliers"])
    return np.unique(idx)


def _dropped_readings(
    rng: np.random.Generator,
    drop_fraction: float,
    drop: Sequence[tuple[int, int]],
    m: int,
    k: int,
) -> NDArray[np.bool_]:
    """(m, k) True where a marker reading is lost: random drops (each pose keeps one reading)
    and the explicit ``(pose, marker)`` pairs."""
    dropped = np.zeros((m, k), dtype=bool)
    if drop_fraction > 0:
        dropped = rng.random((m, k)) < drop_fraction
    for ip, jm in drop:
        if not (0 <= ip < m and 0 <= jm < k):
            raise InvalidInput(f"drop ({ip}, {jm}) out of range", loc=["drop"])
        dropped[ip, jm] = True
    if k > 1 and drop_fraction > 0:
        # keep at least one reading per pose among random drops
        for ie in np.flatnonzero(dropped.all(axis=1)):
            dropped[ie, rng.integers(k)] = False
    return dropped


def _arm_joints(Q: Array, deflection: ArrayLike | None) -> Array:
    """Where the arm stands, (m, n): the commanded ``Q`` plus the checked deflection."""
    if deflection is None:
        return Q
    D = np.asarray(deflection, dtype=float)
    if D.shape != Q.shape or not np.all(np.isfinite(D)):
        raise InvalidInput(
            f"deflection must be finite with the shape of q {Q.shape}, got {D.shape}",
            loc=["deflection"],
        )
    return Q + D


def _registration(T_tracker_base: ArrayLike | None, frame: str | None) -> tuple[Array, str]:
    """The checked (4,4) registration and the frame the points are reported in."""
    T = np.eye(4) if T_tracker_base is None else np.array(T_tracker_base, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InvalidInput("T_tracker_base must be a finite 4×4 matrix", loc=["T_tracker_base"])
    is_identity = bool(np.allclose(T, np.eye(4), atol=0.0))
    fr = frame or ("base" if is_identity else "tracker")
    if fr == "base" and not is_identity:
        raise InvalidInput(
            "frame 'base' with a non-identity T_tracker_base is contradictory", loc=["frame"]
        )
    return T, fr


def _noise_sigma(
    sigma: float | Sequence[float],
    k: int,
    outlier_size: float,
    outlier_fraction: float,
    drop_fraction: float,
) -> Array:
    """(k,) per-marker σ (m), after checking the noise, outlier and drop settings."""
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), (k,)).copy()
    if not np.all(np.isfinite(sig) & (sig >= 0)):
        raise InvalidInput("sigma must be >= 0 and finite", loc=["sigma"])
    if not (math.isfinite(outlier_size) and outlier_size >= 0):
        raise InvalidInput("outlier_size must be >= 0", loc=["outlier_size"])
    if not 0.0 <= outlier_fraction <= 1.0 or not 0.0 <= drop_fraction < 1.0:
        raise InvalidInput("fractions must be in [0, 1)", loc=["outlier_fraction"])
    return sig


def simulate(
    true_model: RobotModel,
    q: ArrayLike,
    *,
    rng: np.random.Generator,
    sigma: float | Sequence[float] = 0.0,
    markers: ArrayLike | Mapping[str, Sequence[float]] | None = None,
    marker_names: Sequence[str] | None = None,
    T_tracker_base: ArrayLike | None = None,
    frame: str | None = None,
    outliers: int | Sequence[int] | None = None,
    outlier_fraction: float = 0.0,
    outlier_size: float = 5e-3,
    drop_fraction: float = 0.0,
    drop: Sequence[tuple[int, int]] = (),
    attach_sigma: bool = False,
    pose_ids: Sequence[str] | None = None,
    deflection: ArrayLike | None = None,
    orientation_sigma: float | None = None,
    marker_rotations: ArrayLike | None = None,
) -> Simulation:
    """Simulate tracker measurements of ``true_model`` at configurations q.

    Args:
        q: (m, n) joint configurations, rad / m.
        rng: the random generator (noise, outlier choice and directions, drops).
        sigma: per-axis Gaussian σ (m), one value or one per marker.
        markers: (k, 3) marker offsets in the tool frame (m) or {name: xyz}; default one marker
            at the tool frame origin.
        marker_names: names for an array of markers (default ``"marker"`` / ``m1..mk``).
        T_tracker_base: (4,4) registration; points are reported as ``T_tracker_base · p_base``.
        frame: ``"base"`` or ``"tracker"``; default ``"tracker"`` iff a non-identity
            ``T_tracker_base`` is given.
        outliers: number of outlier poses (chosen at random) or their explicit indices.
        outlier_fraction: alternatively, the fraction of outlier poses (rounded).
        outlier_size: displacement of an outlier pose's points (random direction), m.
        drop_fraction: fraction of marker readings lost at random (each pose keeps >= 1 marker).
        drop: explicit (pose, marker) readings lost.
        attach_sigma: store σ in the measurement set (weights).
        pose_ids: optional pose ids.
        deflection: (m, n) joint deflections (rad / m): the arm stands at ``q + deflection``
            while the measurement set reports the commanded ``q`` (e.g. joint compliance under
            gravity, :func:`kinecal.calib.problem.compliance.deflections`).
        orientation_sigma: per-axis σ of measured orientations (rad): every marker also
            reports the orientation of its frame (6-DoF), rotated by ``exp([σ n]×)``, n
            standard normal; both σ's are stored in the set. None = points only.
        marker_rotations: (k, 3, 3) rotations of the marker frames in the tool frame, or
            (k, 3) rotation vectors (rad); default identity.
    """
    Q = np.atleast_2d(np.asarray(q, dtype=float))
    m = Q.shape[0]
    Q_arm = _arm_joints(Q, deflection)
    names, P = _marker_offsets(markers, marker_names)
    k = P.shape[0]
    T, fr = _registration(T_tracker_base, frame)
    sig = _noise_sigma(sigma, k, outlier_size, outlier_fraction, drop_fraction)

    T_bt = true_model.fk(Q_arm)  # (m, 4, 4)
    base = np.einsum("mab,kb->mka", T_bt[:, :3, :3], P) + T_bt[:, None, :3, 3]
    exact = base @ T[:3, :3].T + T[:3, 3]
    noisy = exact + rng.standard_normal(exact.shape) * sig[None, :, None]

    idx = _outlier_poses(rng, outliers, outlier_fraction, m)
    if idx.size:
        noisy[idx] += (_unit(rng, idx.size) * outlier_size)[:, None, :]

    dropped = _dropped_readings(rng, drop_fraction, drop, m, k)
    noisy[dropped] = np.nan

    meas, truth, R_tm = _sets(
        true_model,
        Q,
        (noisy, exact, dropped),
        (fr, names, pose_ids),
        (sig, attach_sigma),
        (rng, T[:3, :3] @ T_bt[:, :3, :3], marker_rotations, orientation_sigma),
    )
    for arr in (T, P, dropped):
        arr.flags.writeable = False
    return Simulation(meas, truth, tuple(int(i) for i in idx), dropped, T, P, R_tm)


def _sets(
    true_model: RobotModel,
    Q: Array,
    points: tuple[Array, Array, NDArray[np.bool_]],
    naming: tuple[str, tuple[str, ...], Sequence[str] | None],
    noise: tuple[Array, bool],
    orientation: tuple[np.random.Generator, Array, ArrayLike | None, float | None],
) -> tuple[MeasurementSet, MeasurementSet, Array | None]:
    """(measured set, exact set, true marker rotations or None) of a simulation: points
    ``(noisy, exact, dropped)``, ``(frame, markers, pose ids)``, ``(σ (k,), attach σ)`` and
    ``(rng, R_meas_tool (m, 3, 3), marker rotations, orientation σ)``."""
    noisy, exact, dropped = points
    fr, names, pose_ids = naming
    sig, attach_sigma = noise
    rng, R_meas_tool, marker_rotations, orientation_sigma = orientation
    m, k = noisy.shape[:2]
    kw: dict[str, object] = {"frame": fr, "markers": names, "pose_ids": pose_ids}
    sig_set = np.broadcast_to(np.maximum(sig, 1e-12), (m, k))
    R_tm = None
    if orientation_sigma is not None:
        R_tm, rot_exact, rot_noisy = _orientations(
            rng, R_meas_tool, marker_rotations, k, orientation_sigma
        )
        rot_noisy[dropped] = np.nan
        osig = max(float(orientation_sigma), 1e-12)
        kw_exact = {**kw, "sigma": sig_set, "orientations": rot_exact, "sigma_rotation": osig}
        kw_noisy = {**kw, "sigma": sig_set, "orientations": rot_noisy, "sigma_rotation": osig}
    else:
        kw_exact = kw
        kw_noisy = {**kw, "sigma": sig_set if attach_sigma else None}
    meas = MeasurementSet.create(true_model.joint_names, Q, noisy, **kw_noisy)  # type: ignore[arg-type]
    truth = MeasurementSet.create(true_model.joint_names, Q, exact, **kw_exact)  # type: ignore[arg-type]
    return meas, truth, R_tm


def _orientations(
    rng: np.random.Generator,
    R_meas_tool: Array,
    marker_rotations: ArrayLike | None,
    k: int,
    sigma: float,
) -> tuple[Array, Array, Array]:
    """(true marker rotations (k, 3, 3), exact orientations (m, k, 3, 3), noisy ones): the
    marker frames in the measurement frame, noise ``exp([σ n]×)`` applied on the left."""
    if not (math.isfinite(sigma) and sigma >= 0):
        raise InvalidInput("orientation_sigma must be >= 0 and finite (rad)", loc=["sigma"])
    if marker_rotations is None:
        R_tm = np.tile(np.eye(3), (k, 1, 1))
    else:
        R_tm = np.array(marker_rotations, dtype=float)
        if R_tm.shape == (k, 3):
            R_tm = np.stack([pin.exp3(r) for r in R_tm])
        if R_tm.shape != (k, 3, 3) or not np.all(np.isfinite(R_tm)):
            raise InvalidInput(
                f"marker_rotations must be (k, 3, 3) rotations or (k, 3) rotation vectors, k = {k}",
                loc=["marker_rotations"],
            )
    exact = np.einsum("mab,kbc->mkac", R_meas_tool, R_tm)
    m = exact.shape[0]
    noise = rng.standard_normal((m * k, 3)) * sigma
    E = np.stack([pin.exp3(v) for v in noise]).reshape(m, k, 3, 3)
    R_tm.flags.writeable = False
    return R_tm, exact, E @ exact


def _measurements_only(fn: Callable[P, Simulation]) -> Callable[P, MeasurementSet]:
    def measurements_only(*args: P.args, **kwargs: P.kwargs) -> MeasurementSet:
        return fn(*args, **kwargs).measurements

    return measurements_only


#: :func:`simulate`, returning only the measurement set (same arguments).
simulate_measurements = _measurements_only(simulate)

"""A small self-made calibration problem implementing the identifier protocol.

Planar 3-link arm (links in the xy-plane) plus a height: parameters, in delta coordinates,
``t1, t2, t3`` (joint offsets, rad), ``a1, a2, a3`` (link lengths, m), ``tz`` (height of the
base in the measurement frame, m, group "registration") and ``dummy`` (no effect at all:
unidentifiable). Point ``p(q) = Σ_i a_i [cos φ_i, sin φ_i, 0] + [0, 0, tz]``,
``φ_i = Σ_{l ≤ i} (q_l + t_l)``. Residuals, Jacobian and batches are analytic and vectorised.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

NOMINAL = np.array([0.0, 0.0, 0.0, 0.4, 0.3, 0.2, 0.0, 0.0])
NAMES = ("t1", "t2", "t3", "a1", "a2", "a3", "tz", "dummy")
GROUPS = ("dh", "dh", "dh", "dh", "dh", "dh", "registration", "dh")
UNITS = ("rad", "rad", "rad", "m", "m", "m", "m", "m")
SCALES = (np.deg2rad(1.0),) * 3 + (1e-3,) * 5


@dataclass(frozen=True)
class Spec:
    name: str
    group: str
    unit: str
    nominal: float
    scale: float


@dataclass(frozen=True)
class Ident:
    rank: int
    singular_values: np.ndarray
    condition_number: float
    o1: float
    unidentifiable: tuple[str, ...]
    combinations: tuple[str, ...]
    n_parameters: int


@dataclass(frozen=True)
class Meas:
    q: np.ndarray
    points: np.ndarray
    markers: tuple[str, ...]
    pose_ids: tuple[str, ...]
    sigma: np.ndarray | None


def positions(h: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Points for absolute parameters ``h (S, 8)`` and ``q (N, 3)`` -> ``(S, N, 3)``."""
    h = np.atleast_2d(h)
    phi = np.cumsum(q[None, :, :] + h[:, None, 0:3], axis=2)  # (S, N, 3)
    a = h[:, None, 3:6]
    x = np.sum(a * np.cos(phi), axis=2)
    y = np.sum(a * np.sin(phi), axis=2)
    z = np.broadcast_to(h[:, None, 6], x.shape)
    return np.stack([x, y, z], axis=2)


@dataclass(frozen=True)
class ToyProblem:
    measurements: Meas
    validation: Meas | None
    free: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    parameters: tuple[Spec, ...] = field(
        default_factory=lambda: tuple(
            Spec(n, g, u, float(v), float(s))
            for n, g, u, v, s in zip(NAMES, GROUPS, UNITS, NOMINAL, SCALES, strict=True)
        )
    )

    @property
    def names(self) -> tuple[str, ...]:
        return NAMES

    @property
    def x0(self) -> np.ndarray:
        return np.zeros(8)

    @property
    def weights(self) -> np.ndarray:
        m = self.measurements
        if m.sigma is None:
            return np.ones(3 * m.q.shape[0])
        w = np.repeat(1.0 / m.sigma[:, 0], 3)
        return w / np.sqrt(np.mean(w**2))  # ∝ 1/σ, RMS 1 (as build_problem does)

    def residuals_batch(self, X: np.ndarray) -> np.ndarray:
        p = positions(NOMINAL + np.atleast_2d(X), self.measurements.q)
        return (p - self.measurements.points[None, :, 0, :]).reshape(p.shape[0], -1)

    def residuals(self, x: np.ndarray) -> np.ndarray:
        return self.residuals_batch(x[None, :])[0]

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        h = NOMINAL + x
        q = self.measurements.q
        phi = np.cumsum(q + h[0:3], axis=1)  # (N, 3)
        a = h[3:6]
        N = q.shape[0]
        J = np.zeros((N, 3, 8))
        c, s = np.cos(phi), np.sin(phi)
        for l_ in range(3):
            J[:, 0, l_] = -np.sum(a[l_:] * s[:, l_:], axis=1)
            J[:, 1, l_] = np.sum(a[l_:] * c[:, l_:], axis=1)
        J[:, 0, 3:6] = c
        J[:, 1, 3:6] = s
        J[:, 2, 6] = 1.0
        return J.reshape(3 * N, 8)

    def cost_batch(self, X: np.ndarray) -> np.ndarray:
        r = self.residuals_batch(X) * self.weights[None, :]
        return np.einsum("sr,sr->s", r, r) / self.measurements.q.shape[0]

    def cost(self, x: np.ndarray) -> float:
        return float(self.cost_batch(x[None, :])[0])

    def predict(self, x: np.ndarray, q: np.ndarray) -> np.ndarray:
        return positions(NOMINAL + x, q)[0][:, None, :]

    def apply(self, x: np.ndarray) -> dict[str, Any]:
        return {"h": NOMINAL + x}

    def T_tracker_base(self, x: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[2, 3] = x[6]
        return T

    def marker_offsets(self, x: np.ndarray) -> np.ndarray:
        return np.zeros((1, 3))

    @property
    def identifiability(self) -> Ident:
        J = self.jacobian(self.x0)
        Js = J * np.array(SCALES)[None, :]
        sv = np.linalg.svd(Js[:, self.free], compute_uv=False)
        L = sv.size
        return Ident(
            rank=int(np.sum(sv > sv[0] * 1e-9)),
            singular_values=sv,
            condition_number=float(sv[0] / sv[-1]),
            o1=float(np.prod(sv) ** (1 / L) / np.sqrt(self.measurements.q.shape[0])),
            unidentifiable=("dummy",),
            combinations=(),
            n_parameters=8,
        )


TRUTH = np.array(
    [np.deg2rad(0.4), np.deg2rad(-0.3), np.deg2rad(0.5), 1.2e-3, -0.8e-3, 0.6e-3, 2e-3, 0.0]
)


def make_meas(
    truth: np.ndarray,
    m: int,
    rng: np.random.Generator,
    sigma: float | np.ndarray,
    *,
    with_sigma: bool,
    outliers: dict[int, float] | None = None,
) -> Meas:
    q = rng.uniform(-np.pi, np.pi, size=(m, 3))
    p = positions(NOMINAL + truth, q)[0]
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), (m,)).copy()
    p = p + rng.standard_normal(p.shape) * sig[:, None]
    for j, size in (outliers or {}).items():
        p[j] += size * np.array([0.6, 0.8, 0.0])
    return Meas(
        q=q,
        points=p[:, None, :],
        markers=("marker",),
        pose_ids=tuple(f"p{j}" for j in range(m)),
        sigma=sig[:, None] if with_sigma else None,
    )


def make_problem(
    *,
    seed: int = 0,
    m: int = 40,
    sigma: float | np.ndarray = 1e-5,
    with_sigma: bool = True,
    truth: np.ndarray = TRUTH,
    outliers: dict[int, float] | None = None,
    box_scale: float = 1.0,
    validation: int = 15,
) -> ToyProblem:
    rng = np.random.default_rng(seed)
    meas = make_meas(truth, m, rng, sigma, with_sigma=with_sigma, outliers=outliers)
    val = make_meas(truth, validation, rng, float(np.max(sigma)), with_sigma=with_sigma)
    half = np.array([np.deg2rad(1.0)] * 3 + [2e-3] * 3 + [5e-3, 2e-3]) * box_scale
    free = np.ones(8, dtype=bool)
    free[7] = False
    return ToyProblem(meas, val if validation else None, free, -half, half)

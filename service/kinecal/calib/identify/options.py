"""Options of the identifiers: frozen dataclasses with documented defaults.

Every value of the paper (PSO-LM, section 3) is a default here and every one can be overridden,
either by constructing the dataclass or through :func:`options_from_dict` (the CLI / REST path),
which rejects unknown keys with a clear :class:`InvalidInput`.

Notes on the paper's text (kept as defaults anyway, as the issue asks):

- eq 12, ``W = min(100, 20 + 4√n)``, gives ``W ≈ 30`` for n = 6, yet the experiments use
  ``W = 60``; the default is the 60 of the experiments.
- ``c1 + c2 = 3.4`` with an inertia of ``w = 0.9`` lies outside the usual PSO stability region
  (``c1 + c2 < 4(1 + w)`` holds, but the order-2 stability bound ``c1 + c2 < 24(1 − w²)/(7 − 5w)``
  ≈ 1.9 at w = 0.9 does not), so the swarm would oscillate with growing amplitude: a velocity
  clamp (``velocity_clamp``, a fraction of the box width per iteration, not in the paper) is
  needed and on by default.
- The paper stops LM at the error ``δ = 0.5 mm``; here ``delta = 0`` by default, i.e. LM
  converges to the noise using the standard tolerances ``ftol`` / ``xtol`` / ``gtol``.
- The transition factor λ (PSO stops when the error ≤ λδ) has no value in the paper; 1.0 here
  (with ``delta = 0`` the PSO phase always runs its ``pso_iterations``).

Lengths are metres, angles radians (SI) in every option.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import InvalidInput

LOSSES = ("linear", "huber", "soft-l1")
SCALINGS = ("parameter", "jacobi")


def _check(cond: bool, name: str, msg: str) -> None:
    if not cond:
        raise InvalidInput(f"option {name!r}: {msg}", loc=["options", name])


def _check_box(box: tuple[tuple[str, float], ...]) -> None:
    for item in box:
        _check(
            isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str),
            "box",
            "entries are (key, half_width) pairs",
        )
        _check(
            math.isfinite(float(item[1])) and float(item[1]) > 0,
            "box",
            f"half width of {item[0]!r} must be a positive number (m or rad)",
        )


@dataclass(frozen=True)
class RobustMixin:
    """Robust loss applied by IRLS weights inside LM (not in the paper).

    - ``loss``: ``"linear"`` (plain least squares, default), ``"huber"`` or ``"soft-l1"``,
      applied to the weighted error norm ``u`` of each (pose, marker) point (its 3 residuals
      share one weight).
    - ``loss_scale``: the threshold ``c`` of the loss on ``u`` (m when no σ is given,
      σ-units when it is); None (default) = ``loss_k`` × the robust per-axis scale
      ``median(u) / 1.538`` (1.538 = median of a χ₃ variable).
    - ``outlier_k``: a point is flagged an outlier when ``u > outlier_k`` × robust scale
      (default 5: a Gaussian point exceeds it with probability 1.5e-5).
    - ``irls_iterations``: outer reweighting rounds (default 10); ``irls_tol``: stop when no
      weight changes by more than this (default 1e-3).
    """

    loss: str = "linear"
    loss_scale: float | None = None
    loss_k: float = 3.0
    outlier_k: float = 5.0
    irls_iterations: int = 10
    irls_tol: float = 1e-3

    def _check_robust(self) -> None:
        _check(self.loss in LOSSES, "loss", f"must be one of {list(LOSSES)}")
        _check(
            self.loss_scale is None or (math.isfinite(self.loss_scale) and self.loss_scale > 0),
            "loss_scale",
            "must be a positive number or null",
        )
        _check(self.loss_k > 0, "loss_k", "must be > 0")
        _check(self.outlier_k > 0, "outlier_k", "must be > 0")
        _check(self.irls_iterations >= 1, "irls_iterations", "must be >= 1")
        _check(self.irls_tol > 0, "irls_tol", "must be > 0")


@dataclass(frozen=True)
class LSOptions:
    """Classical linearised least squares: undamped Gauss–Newton on the free columns.

    ``max_iterations`` (default 20) Gauss–Newton steps ``Δx = −J⁺ e`` (column-scaled, SVD
    pseudo-inverse with relative cut-off ``rcond``); stops when the relative cost change is below
    ``ftol`` or the scaled step below ``xtol``. ``seed`` is unused (deterministic anyway).
    """

    max_iterations: int = 20
    ftol: float = 1e-8
    xtol: float = 1e-8
    rcond: float = 1e-12
    seed: int = 0

    def __post_init__(self) -> None:
        _check(self.max_iterations >= 1, "max_iterations", "must be >= 1")
        _check(self.ftol >= 0 and self.xtol >= 0, "ftol/xtol", "must be >= 0")
        _check(self.seed >= 0, "seed", "must be >= 0")
        _check(0 < self.rcond < 1, "rcond", "must be in (0, 1)")


@dataclass(frozen=True)
class LMOptions(RobustMixin):
    """Levenberg–Marquardt with the paper's μ schedule (eq 13).

    Step ``Δx = −(JᵀJ + μ I)⁻¹ Jᵀ e`` on column-scaled normal equations: ``scaling`` =
    ``"parameter"`` (default: parameters in their typical size, 1 mm / 1 mrad, residuals in mm,
    the paper's units) or ``"jacobi"`` (unit diagonal); see :mod:`kinecal.calib.identify.lm`.
    ``mu0 = 1`` (paper), ``μ · mu_decrease`` (½) after a step that lowers f,
    ``μ · mu_increase`` (2) and retry after one that does not; every trial counts as an
    iteration. Stops: RMS error ≤ ``delta`` (m; default 0 = converge to the noise), relative cost
    reduction < ``ftol``, scaled step < ``xtol``, scaled gradient < ``gtol``, μ > ``mu_max``
    (no further decrease possible: stalled at the minimum), or ``max_iterations``.
    """

    mu0: float = 1.0
    mu_decrease: float = 0.5
    mu_increase: float = 2.0
    mu_max: float = 1e10
    scaling: str = "parameter"
    max_iterations: int = 100
    delta: float = 0.0
    ftol: float = 1e-8
    xtol: float = 1e-8
    gtol: float = 1e-12
    seed: int = 0

    def __post_init__(self) -> None:
        _check(self.mu0 > 0, "mu0", "must be > 0")
        _check(self.seed >= 0, "seed", "must be >= 0")
        _check(0 < self.mu_decrease < 1, "mu_decrease", "must be in (0, 1)")
        _check(self.mu_increase > 1, "mu_increase", "must be > 1")
        _check(self.mu_max > self.mu0, "mu_max", "must be > mu0")
        _check(self.scaling in SCALINGS, "scaling", f"must be one of {list(SCALINGS)}")
        _check(self.max_iterations >= 1, "max_iterations", "must be >= 1")
        _check(self.delta >= 0, "delta", "must be >= 0 (m)")
        _check(min(self.ftol, self.xtol, self.gtol) >= 0, "ftol/xtol/gtol", "must be >= 0")
        self._check_robust()


@dataclass(frozen=True)
class PSOOptions:
    """Particle swarm optimisation (the paper's PSO phase alone).

    ``particles`` W = 60, ``iterations`` K = 40, inertia ``w_start`` 0.9 → ``w_end`` 0.4 linear,
    ``c1`` = 1.8 (cognitive), ``c2`` = 1.6 (social). Not in the paper: ``velocity_clamp`` (max
    |v| per coordinate as a fraction of the box width, default 0.2; see the module notes),
    ``include_start`` (one particle starts at ``x0``, default True). The box is the problem's
    ``lower/upper``; ``box`` overrides half-widths around ``x0`` by parameter name or by
    ``"<group>.<unit>"`` (e.g. ``("dh.rad", 1.2)`` for ±1.2 rad on every DH angle), SI units.
    Stops early when the RMS error ≤ ``transition`` × ``delta`` (m; default δ = 0: never).
    Particles are evaluated together with ``problem.cost_batch`` (one vectorised call).
    """

    particles: int = 60
    iterations: int = 40
    w_start: float = 0.9
    w_end: float = 0.4
    c1: float = 1.8
    c2: float = 1.6
    velocity_clamp: float = 0.2
    include_start: bool = True
    box: tuple[tuple[str, float], ...] = ()
    delta: float = 0.0
    transition: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        _check(self.particles >= 2, "particles", "must be >= 2")
        _check(self.seed >= 0, "seed", "must be >= 0")
        _check(self.iterations >= 1, "iterations", "must be >= 1")
        _check(0 <= self.w_end <= 1.5 and 0 <= self.w_start <= 1.5, "w_start/w_end", "in [0, 1.5]")
        _check(self.c1 >= 0 and self.c2 >= 0, "c1/c2", "must be >= 0")
        _check(0 < self.velocity_clamp <= 1, "velocity_clamp", "must be in (0, 1]")
        _check(self.delta >= 0, "delta", "must be >= 0 (m)")
        _check(self.transition > 0, "transition", "must be > 0")
        _check_box(self.box)


@dataclass(frozen=True)
class PSOLMOptions(RobustMixin):
    """The paper's hybrid PSO-LM (Algorithm 1).

    A cycle: a PSO phase (``particles`` W = 60, ``pso_iterations`` K_PSO = 40, ``w_start`` 0.9
    → ``w_end`` 0.4, ``c1`` 1.8, ``c2`` 1.6, ``velocity_clamp``) until K_PSO or RMS error ≤
    ``transition`` λ × ``delta`` δ; then LM from the swarm's best (``lm_iterations`` K_LM = 20,
    ``mu0`` = 1, ½ / 2 schedule). If μ exceeds ``mu_ineffective`` (1e3) LM is deemed
    ineffective: back to PSO with the worst ``replace_fraction`` (½) of the particles replaced by
    new ones sampled around the current solution (Gaussian, ``resample_spread`` × box half-width
    per coordinate). If LM reaches K_LM without converging, the cycle restarts from the current
    solution (the swarm is re-seeded around it). At most ``max_cycles`` (5) cycles. Convergence:
    RMS error ≤ δ (default 0: to the noise) or the standard tolerances ``ftol/xtol/gtol``.
    ``box`` as in :class:`PSOOptions`.
    """

    particles: int = 60
    pso_iterations: int = 40
    w_start: float = 0.9
    w_end: float = 0.4
    c1: float = 1.8
    c2: float = 1.6
    velocity_clamp: float = 0.2
    include_start: bool = True
    box: tuple[tuple[str, float], ...] = ()
    lm_iterations: int = 20
    mu0: float = 1.0
    mu_decrease: float = 0.5
    mu_increase: float = 2.0
    mu_ineffective: float = 1e3
    delta: float = 0.0
    transition: float = 1.0
    replace_fraction: float = 0.5
    resample_spread: float = 0.1
    max_cycles: int = 5
    ftol: float = 1e-8
    xtol: float = 1e-8
    gtol: float = 1e-12
    seed: int = 0

    def __post_init__(self) -> None:
        PSOOptions(  # reuse the swarm checks
            particles=self.particles,
            iterations=self.pso_iterations,
            w_start=self.w_start,
            w_end=self.w_end,
            c1=self.c1,
            c2=self.c2,
            velocity_clamp=self.velocity_clamp,
            box=self.box,
            delta=self.delta,
            transition=self.transition,
        )
        LMOptions(
            mu0=self.mu0,
            mu_decrease=self.mu_decrease,
            mu_increase=self.mu_increase,
            mu_max=self.mu_ineffective,
            max_iterations=self.lm_iterations,
            ftol=self.ftol,
            xtol=self.xtol,
            gtol=self.gtol,
        )
        _check(0 < self.replace_fraction <= 1, "replace_fraction", "must be in (0, 1]")
        _check(self.seed >= 0, "seed", "must be >= 0")
        _check(self.resample_spread > 0, "resample_spread", "must be > 0")
        _check(self.max_cycles >= 1, "max_cycles", "must be >= 1")
        self._check_robust()

    def lm(self) -> LMOptions:
        """The LM phase as :class:`LMOptions` (μ cap = ``mu_ineffective``)."""
        return LMOptions(
            mu0=self.mu0,
            mu_decrease=self.mu_decrease,
            mu_increase=self.mu_increase,
            mu_max=self.mu_ineffective,
            max_iterations=self.lm_iterations,
            delta=self.delta,
            ftol=self.ftol,
            xtol=self.xtol,
            gtol=self.gtol,
            loss=self.loss,
            loss_scale=self.loss_scale,
            loss_k=self.loss_k,
            outlier_k=self.outlier_k,
            irls_iterations=self.irls_iterations,
            irls_tol=self.irls_tol,
            seed=self.seed,
        )


Options = LSOptions | LMOptions | PSOOptions | PSOLMOptions


def _coerce(name: str, value: Any, kind: Any) -> Any:
    """Coerce a JSON value to the field type (int, float, bool, str, box, optional float)."""
    text = str(kind)
    try:
        if name == "box":
            items = value.items() if isinstance(value, Mapping) else [tuple(v) for v in value]
            return tuple((str(k), float(v)) for k, v in items)
        if value is None and "None" in text:
            return None
        if text == "bool" or kind is bool:
            if not isinstance(value, bool):
                raise TypeError
            return value
        if text == "int" or kind is int:
            if isinstance(value, bool) or not float(value).is_integer():
                raise TypeError
            return int(value)
        if text.startswith("float") or kind is float:
            if isinstance(value, bool):
                raise TypeError
            v = float(value)
            if math.isnan(v):
                raise ValueError
            return v
        if text == "str" or kind is str:
            if not isinstance(value, str):
                raise TypeError
            return value
    except (TypeError, ValueError):
        raise InvalidInput(
            f"option {name!r}: expected {text}, got {value!r}", loc=["options", name]
        ) from None
    return value


def options_from_dict(cls: type[Options], data: Mapping[str, Any] | None) -> Options:
    """Build ``cls`` from a JSON-like mapping; unknown keys raise :class:`InvalidInput`."""
    if data is None:
        return cls()
    if not isinstance(data, Mapping):
        raise InvalidInput("options must be an object (key -> value)", loc=["options"])
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise InvalidInput(
            f"unknown option(s) {unknown} for {cls.__name__}; valid: {sorted(fields)}",
            errors=[{"loc": ["options", k], "msg": "unknown option"} for k in unknown],
        )
    kwargs = {k: _coerce(k, v, fields[k].type) for k, v in data.items()}
    return cls(**kwargs)


def options_to_dict(options: Options) -> dict[str, Any]:
    """JSON-safe dict of an options object (SI units)."""
    out = dataclasses.asdict(options)
    if "box" in out:
        out["box"] = {k: v for k, v in options.box}  # type: ignore[union-attr]
    return out

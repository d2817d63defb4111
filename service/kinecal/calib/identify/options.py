"""Options of the identifiers: frozen dataclasses, every field declared once with
:func:`kinecal.calib.option.option` (default, doc, unit, bounds, choices).

Every value of the paper (PSO-LM, section 3) is a default here and every one can be overridden,
either by constructing the dataclass or through :func:`options_from_dict` (the CLI / REST path),
which rejects unknown keys, wrong types and values out of bounds with a clear
:class:`InvalidInput` naming the option and the bound. The REST schema and the CLI read the same
declarations (:func:`kinecal.calib.option.declarations`).

:class:`PSOLMOptions` is composed of a PSO part (:class:`PSOOptions`) and an LM part
(:class:`LMOptions`, K_LM = 20 and the "LM ineffective" μ cap of 1e3 as its defaults). The flat
names of earlier versions (``particles``, ``pso_iterations``, ``lm_iterations``,
``mu_ineffective``, ``w_start``, ``loss``, ``delta``, ...) are still read
(:attr:`PSOLMOptions.ALIASES`); the options are written back nested (``{"pso": {...}, "lm":
{...}, ...}``).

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
  (with ``delta = 0`` the PSO phase always runs its ``pso.iterations``).

Bounds are on memory and work, generous for long legitimate runs (2,000 particles × 2,000
iterations is a valid job; the service's time limit ends longer ones): at most
:data:`MAX_PARTICLES` particles, :data:`MAX_PSO_ITERATIONS` PSO iterations,
:data:`MAX_LM_ITERATIONS` LM / LS iterations, :data:`MAX_CYCLES` PSO-LM cycles,
:data:`MAX_IRLS_ITERATIONS` IRLS rounds. Lengths are metres, angles radians (SI) in every option.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from ..errors import InvalidInput
from ..option import check, declarations, option
from ..option_data import from_mapping, to_mapping

LOSSES = ("linear", "huber", "soft-l1")
SCALINGS = ("parameter", "jacobi")

#: Largest swarm (particles), PSO iterations, LM / LS iterations, PSO-LM cycles, IRLS rounds.
MAX_PARTICLES = 10_000
MAX_PSO_ITERATIONS = 1_000_000
MAX_LM_ITERATIONS = 100_000
MAX_CYCLES = 1_000
MAX_IRLS_ITERATIONS = 1_000
#: Largest particles × measured points (poses × markers) of one swarm evaluation: its arrays
#: take about 120 bytes per particle and point, so the bound is about 1.2 GB (2,000 particles
#: on 4,500 poses fit; 10,000 particles on 1,000 poses).
MAX_SWARM_POINTS = 10_000_000
#: Largest number of PSO box overrides.
MAX_BOX_ITEMS = 10_000
#: Largest seed (the random generator takes 32-bit seeds everywhere in kinecal).
MAX_SEED = 2**32 - 1


def _seed() -> Any:
    return option(0, doc="seed of the random generator", ge=0, le=MAX_SEED)


def _tolerance(default: float, what: str) -> Any:
    return option(default, doc=what, ge=0, le=1)


def _fail(name: str, msg: str) -> InvalidInput:
    return InvalidInput(f"option {name!r} {msg}", loc=["options", *name.split(".")])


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

    loss: str = option("linear", doc="robust loss on each point's error norm", choices=LOSSES)
    loss_scale: float | None = option(
        None,
        doc="threshold of the loss (m, or σ-units with σ); null = loss_k robust scales",
        gt=0,
        le=1e6,
    )
    loss_k: float = option(3.0, doc="threshold of the loss in robust scales", gt=0, le=1e3)
    outlier_k: float = option(
        5.0, doc="a point is an outlier above this many robust scales", gt=0, le=1e3
    )
    irls_iterations: int = option(
        10, doc="outer IRLS reweighting rounds", ge=1, le=MAX_IRLS_ITERATIONS
    )
    irls_tol: float = option(
        1e-3, doc="stop IRLS when no weight changes by more than this", gt=0, le=1
    )


@dataclass(frozen=True)
class LSOptions:
    """Classical linearised least squares: undamped Gauss–Newton on the free columns.

    ``max_iterations`` (default 20) Gauss–Newton steps ``Δx = −J⁺ e`` (column-scaled, SVD
    pseudo-inverse with relative cut-off ``rcond``); stops when the relative cost change is below
    ``ftol`` or the scaled step below ``xtol``. ``seed`` is unused (deterministic anyway).
    """

    max_iterations: int = option(20, doc="Gauss-Newton steps", ge=1, le=MAX_LM_ITERATIONS)
    ftol: float = _tolerance(1e-8, "stop when the relative cost change is below this")
    xtol: float = _tolerance(1e-8, "stop when the relative scaled step is below this")
    rcond: float = option(1e-12, doc="relative cut-off of the pseudo-inverse", gt=0, lt=1)
    seed: int = _seed()

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class LMOptions(RobustMixin):
    """Levenberg–Marquardt with the paper's damping schedule: μ halved after a step that
    lowers the cost, doubled after one that does not.

    Step ``Δx = −(JᵀJ + μ I)⁻¹ Jᵀ e`` on column-scaled normal equations: ``scaling`` =
    ``"parameter"`` (default: parameters in their typical size, 1 mm / 1 mrad, residuals in mm,
    the paper's units) or ``"jacobi"`` (unit diagonal); see :mod:`kinecal.calib.identify.lm`.
    ``mu0 = 1`` (paper), ``μ · mu_decrease`` (½) after a step that lowers f,
    ``μ · mu_increase`` (2) and retry after one that does not; every trial counts as an
    iteration. Stops: RMS error ≤ ``delta`` (m; default 0 = converge to the noise), relative cost
    reduction < ``ftol``, scaled step < ``xtol``, scaled gradient < ``gtol``, μ > ``mu_max``
    (no further decrease possible: stalled at the minimum), or ``max_iterations``.
    """

    mu0: float = option(1.0, doc="initial damping μ0 (paper: 1)", gt=0, le=1e12)
    mu_decrease: float = option(0.5, doc="μ factor after a step that lowers f", gt=0, lt=1)
    mu_increase: float = option(2.0, doc="μ factor after a rejected step", gt=1, le=1e6)
    mu_max: float = option(
        1e10, doc="stop when μ exceeds this (no further decrease possible)", gt=0, le=1e300
    )
    scaling: str = option(
        "parameter", doc="column scaling of the normal equations", choices=SCALINGS
    )
    max_iterations: int = option(
        100, doc="LM trials (every trial counts)", ge=1, le=MAX_LM_ITERATIONS
    )
    delta: float = option(
        0.0, doc="stop at this RMS error (0: converge to the noise)", unit="m", ge=0, le=1
    )
    ftol: float = _tolerance(1e-8, "stop when the relative cost reduction is below this")
    xtol: float = _tolerance(1e-8, "stop when the relative scaled step is below this")
    gtol: float = _tolerance(1e-12, "stop when the scaled gradient is below this")
    seed: int = _seed()

    def __post_init__(self) -> None:
        check(self)
        if not self.mu_max > self.mu0:
            raise _fail("mu_max", f"must be > mu0 = {self.mu0:g}, got {self.mu_max:g}")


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

    particles: int = option(60, doc="swarm size W (paper: 60)", ge=2, le=MAX_PARTICLES)
    iterations: int = option(40, doc="PSO iterations K (paper: 40)", ge=1, le=MAX_PSO_ITERATIONS)
    w_start: float = option(0.9, doc="inertia at the first iteration", ge=0, le=1.5)
    w_end: float = option(0.4, doc="inertia at the last iteration", ge=0, le=1.5)
    c1: float = option(1.8, doc="cognitive coefficient", ge=0, le=10)
    c2: float = option(1.6, doc="social coefficient", ge=0, le=10)
    velocity_clamp: float = option(
        0.2, doc="largest |v| per coordinate, a fraction of the box width", gt=0, le=1
    )
    include_start: bool = option(True, doc="one particle starts at x0")
    box: tuple[tuple[str, float], ...] = option(
        (),
        doc="half-widths around x0 by parameter name or '<group>.<unit>' (SI: m or rad)",
        gt=0,
        le=1e6,
        max_items=MAX_BOX_ITEMS,
    )
    delta: float = option(
        0.0, doc="stop at RMS error transition x delta (0: never)", unit="m", ge=0, le=1
    )
    transition: float = option(1.0, doc="transition factor λ", gt=0, le=1e6)
    seed: int = _seed()

    def __post_init__(self) -> None:
        check(self)


def _lm_phase() -> LMOptions:
    """The LM part of PSO-LM: K_LM = 20, LM ineffective when μ > 1e3 (the paper's values)."""
    return LMOptions(max_iterations=20, mu_max=1e3)


def _aliases() -> dict[str, tuple[str, ...]]:
    """The flat option names of earlier versions -> the nested ones of :class:`PSOLMOptions`."""
    out: dict[str, tuple[str, ...]] = {}
    for part, cls in (("pso", PSOOptions), ("lm", LMOptions)):
        for s in declarations(cls):
            if s.key != "seed":
                out[s.key] = (*out.get(s.key, ()), f"{part}.{s.key}")
    out.update(
        pso_iterations=("pso.iterations",),
        lm_iterations=("lm.max_iterations",),
        mu_ineffective=("lm.mu_max",),
    )
    return out


@dataclass(frozen=True)
class PSOLMOptions:
    """The paper's hybrid PSO-LM: a PSO part and an LM part.

    A cycle: the PSO phase (``pso``: W = 60 particles, K_PSO = 40 iterations, ``w_start`` 0.9
    → ``w_end`` 0.4, ``c1`` 1.8, ``c2`` 1.6, ``velocity_clamp``, ``box``) until K_PSO or RMS
    error ≤ ``pso.transition`` λ × ``pso.delta`` δ; then LM from the swarm's best (``lm``:
    K_LM = ``lm.max_iterations`` = 20, ``mu0`` = 1, ½ / 2 schedule, robust loss). If μ exceeds
    ``lm.mu_max`` (1e3) LM is deemed ineffective: back to PSO with the worst
    ``replace_fraction`` (½) of the particles replaced by new ones sampled around the current
    solution (Gaussian, ``resample_spread`` × box half-width per coordinate). If LM reaches K_LM
    without converging, the cycle restarts from the current solution (the swarm is re-seeded
    around it). At most ``max_cycles`` (5) cycles. Convergence: RMS error ≤ ``lm.delta`` (default
    0: to the noise) or the standard tolerances ``lm.ftol/xtol/gtol``. ``seed`` seeds the run
    (the parts' own ``seed`` fields are not used and must stay 0). Not in the paper:
    ``lm_first`` (default True) runs a full LM from the start first and keeps it when its median
    point error is ≤ ``lm_accept`` (m, default 1 mm); only otherwise (a wrong basin, e.g. joint
    offsets of tens of degrees) does the cycle run, so the swarm is paid for only where it is
    needed (bench/README.md, scenario U and basin).

    From a mapping (:func:`options_from_dict`) the parts are objects (``{"pso": {"particles":
    30}}``) or dotted keys (``"pso.particles"``); the flat names of earlier versions are read
    through :attr:`ALIASES` (``delta`` sets both ``pso.delta`` and ``lm.delta``).
    """

    #: Flat names (earlier versions) -> the nested options they set.
    ALIASES: ClassVar[dict[str, tuple[str, ...]]]

    pso: PSOOptions = option(factory=PSOOptions, doc="the PSO phase (K_PSO = pso.iterations)")
    lm: LMOptions = option(
        factory=_lm_phase,
        doc="the LM phase (K_LM = lm.max_iterations = 20; ineffective when μ > lm.mu_max = 1e3)",
    )
    replace_fraction: float = option(
        0.5, doc="fraction of the particles replaced after an ineffective LM", gt=0, le=1
    )
    resample_spread: float = option(
        0.1, doc="spread of the resampled particles, a fraction of the box half-width", gt=0,
        le=10,
    )  # fmt: skip
    max_cycles: int = option(5, doc="largest number of PSO + LM cycles", ge=1, le=MAX_CYCLES)
    lm_first: bool = option(
        True,
        doc="not in the paper: a full LM from the start first, kept when its median point error"
        " is at most lm_accept; only otherwise does the cycle run (false: always the cycle)",
    )
    lm_accept: float = option(
        1e-3, doc="median point error (m) up to which lm_first keeps its LM", gt=0, le=1.0
    )
    seed: int = _seed()

    def __post_init__(self) -> None:
        check(self)
        for part in ("pso", "lm"):
            if getattr(self, part).seed != 0:
                raise _fail(f"{part}.seed", "is not used by pso-lm: give 'seed' instead")


PSOLMOptions.ALIASES = _aliases()

Options = LSOptions | LMOptions | PSOOptions | PSOLMOptions


def loss_options(options: Any) -> RobustMixin | None:
    """The part of ``options`` that carries the robust loss (:class:`LMOptions` itself, the LM
    part of PSO-LM), or None for an identifier without one (``ls``, ``pso``)."""
    if isinstance(options, PSOLMOptions):
        return options.lm
    return options if isinstance(options, RobustMixin) else None


def with_loss(options: Any, **changes: Any) -> Any:
    """``options`` with the robust-loss fields ``changes`` (``loss``, ``loss_k``, ...) set on the
    part that carries them (:func:`loss_options`); ValueError if there is none."""
    if isinstance(options, PSOLMOptions):
        return dataclasses.replace(options, lm=dataclasses.replace(options.lm, **changes))
    if isinstance(options, RobustMixin):
        return dataclasses.replace(options, **changes)
    raise ValueError(f"{type(options).__name__} has no robust loss")


def check_work(options: Any, n_points: int) -> None:
    """Refuse a swarm whose evaluation would exceed :data:`MAX_SWARM_POINTS` (particles ×
    ``n_points`` = poses × markers of the training set): :class:`InvalidInput` at the particles
    option, naming the bound and the largest swarm that fits."""
    pso = options.pso if isinstance(options, PSOLMOptions) else options
    if not isinstance(pso, PSOOptions) or n_points <= 0:
        return
    total = pso.particles * n_points
    if total > MAX_SWARM_POINTS:
        key = "pso.particles" if isinstance(options, PSOLMOptions) else "particles"
        raise _fail(
            key,
            f"x {n_points} measured points = {total} exceeds the memory bound of "
            f"{MAX_SWARM_POINTS} particle-points: use at most "
            f"{max(2, MAX_SWARM_POINTS // n_points)} particles",
        )


def options_from_dict(cls: type[Options], data: Mapping[str, Any] | None) -> Options:
    """Build ``cls`` from a JSON-like mapping; unknown keys, wrong types and values out of
    bounds raise :class:`InvalidInput` naming the option (and the bound)."""
    out: Options = from_mapping(cls, data, loc=("options",))
    return out


def options_to_dict(options: Options) -> dict[str, Any]:
    """JSON-safe dict of an options object (SI units), as :func:`options_from_dict` reads it."""
    return to_mapping(options)

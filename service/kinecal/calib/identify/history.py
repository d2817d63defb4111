"""The calibration history of a robot: its runs in date order and the drift of every identified
parameter between them.

A run is one calibration's stored result (the document of :meth:`CalibrationResult.to_json`, as
``kinecal calibrate --out`` writes it and the job store keeps it) with its date: the job's
finished time or the document's ``finished_at`` (ISO 8601 UTC), read by
:mod:`.history_runs` (:class:`CalibrationRun`). SI inside (m, rad);
:meth:`History.to_json` gives lengths in mm and angles in deg, each value next to its unit.

**Drift.** Between an earlier run ``a`` and a later run ``b`` the change of a parameter is
``Δ = value_b − value_a`` (angles wrapped to (−180°, 180°]) and its standard uncertainty
``σ_Δ = sqrt(σ_a² + σ_b²)``: ``σ_a``, ``σ_b`` are the square roots of the diagonals of the runs'
covariances (the result's ``std``), and the two runs' measurement noises are independent. The
change is **flagged** when ``|Δ| > k σ_Δ`` (``z = Δ / σ_Δ``; ``k`` = 3 by default). With no real
change ``z`` is a standard normal variate, so a comparison of ``n`` parameters flags
``n · 2Φ(−k)`` of them by chance on average (0.27 % of them at k = 3):
:attr:`Comparison.expected_false_flags`. Only parameters identified in both runs are compared;
the ones held at nominal in either run (not identifiable from its poses, or fixed) are named
with the reason. The ``registration`` group (the pose of the robot base in the tracker frame) is
never compared: it changes whenever the tracker is set up again, and says nothing of the arm.

**Comparable runs.** Two runs are compared only when they belong to the same robot (the nominal
model's fingerprint, else the robot's name), use the same error-model kind and have the same
parameter names; a run whose verdict is rejected is compared with nothing (its parameters are
not trusted; :attr:`History.skipped`). Each run is compared with the latest earlier comparable
run (``previous``) and with the first comparable run (``first``); runs passed over on the way
are named with the reason (``passed_over``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import datetime
from typing import Any

from ..errors import InvalidInput
from .history_runs import CalibrationRun, iso_utc, json_unit, json_value
from .history_runs import parse_date as parse_date  # re-exported: callers read dates here
from .result import ParameterResult

#: Default flag threshold, in standard uncertainties of the change.
DEFAULT_K = 3.0
#: Bounds of ``k``.
MIN_K = 0.5
MAX_K = 100.0

#: Parameter groups never compared between runs, with the reason.
EXCLUDED_GROUPS: Mapping[str, str] = {
    "registration": "the pose of the robot base in the tracker frame: it changes whenever the "
    "tracker is set up again and says nothing of the arm",
}

#: Why the rotation parameters of 6-DoF markers (``<marker>.rx/.ry/.rz``) are not compared.
MARKER_ROTATION_REASON = (
    "a 6-DoF marker frame's rotation parameter is a correction of a start estimated from each "
    "run's own orientations, not comparable between runs (the rotations themselves are the "
    "results' marker_rotations)"
)

#: At most this many passed-over runs are named per comparison (the rest are counted).
MAX_PASSED_OVER = 10


@dataclass(frozen=True, slots=True)
class ParameterDrift:
    """The change of one parameter between two runs (SI, ``unit`` ``m`` / ``rad`` / ...):
    ``reference`` its value in the earlier run, ``value`` in the later one, ``change`` the
    difference (angles wrapped), ``sigma`` its standard uncertainty, ``z = change / sigma``,
    ``flagged``: ``|z| > k``."""

    name: str
    group: str
    unit: str
    reference: float
    value: float
    change: float
    sigma: float
    z: float
    flagged: bool

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "group": self.group,
            "unit": json_unit(self.unit),
            "reference": json_value(self.reference, self.unit),
            "value": json_value(self.value, self.unit),
            "change": json_value(self.change, self.unit),
            "sigma": json_value(self.sigma, self.unit),
            "z": self.z,
            "flagged": self.flagged,
        }


@dataclass(frozen=True)
class Comparison:
    """A run compared with an earlier one (``against``: its run id): the drift of every
    parameter identified in both, the parameters not compared and why, the runs passed over on
    the way (not comparable with this run) and why (``passed_over_more`` more not named)."""

    against: str
    against_finished_at: datetime
    k: float
    drifts: tuple[ParameterDrift, ...]
    not_compared: tuple[tuple[str, str], ...] = ()
    passed_over: tuple[tuple[str, str], ...] = ()
    passed_over_more: int = 0

    @property
    def flagged(self) -> tuple[str, ...]:
        """Names of the parameters whose change exceeds ``k`` σ."""
        return tuple(d.name for d in self.drifts if d.flagged)

    @property
    def expected_false_flags(self) -> float:
        """How many of the compared parameters ``k`` σ flags by chance with no real change:
        ``n · 2Φ(−k)`` (``erfc(k / √2)`` per parameter)."""
        return len(self.drifts) * math.erfc(self.k / math.sqrt(2.0))

    def to_json(self) -> dict[str, Any]:
        return {
            "against": self.against,
            "against_finished_at": iso_utc(self.against_finished_at),
            "compared": len(self.drifts),
            "flagged": list(self.flagged),
            "expected_false_flags": self.expected_false_flags,
            "parameters": [d.to_json() for d in self.drifts],
            "not_compared": [{"name": n, "reason": r} for n, r in self.not_compared],
            "passed_over": [{"run_id": i, "reason": r} for i, r in self.passed_over],
            "passed_over_more": self.passed_over_more,
        }


@dataclass(frozen=True)
class RunHistory:
    """One run with its comparisons: ``previous`` (the latest earlier comparable run) and
    ``first`` (the first comparable run); None when there is none (``note`` says why)."""

    run: CalibrationRun
    previous: Comparison | None
    first: Comparison | None
    note: str = ""

    def to_json(self) -> dict[str, Any]:
        return {
            **self.run.to_json(),
            "previous": None if self.previous is None else self.previous.to_json(),
            "first": None if self.first is None else self.first.to_json(),
            "note": self.note,
        }


@dataclass(frozen=True)
class DriftFlag:
    """One flagged change: run ``run_id`` against run ``against`` (``"previous"`` or
    ``"first"``: which comparison)."""

    run_id: str
    comparison: str
    against: str
    drift: ParameterDrift

    def to_json(self) -> dict[str, Any]:
        return {
            "run_id": self.run_id,
            "comparison": self.comparison,
            "against": self.against,
            **self.drift.to_json(),
        }


@dataclass(frozen=True)
class History:
    """A robot's runs oldest first, each with its comparisons; ``k`` the flag threshold;
    ``skipped``: runs compared with nothing, with the reason."""

    runs: tuple[RunHistory, ...]
    k: float
    skipped: tuple[tuple[str, str], ...] = ()
    excluded_groups: Mapping[str, str] = field(default_factory=lambda: dict(EXCLUDED_GROUPS))

    @property
    def flags(self) -> tuple[DriftFlag, ...]:
        """Every flagged change, in run order (previous before first)."""
        out: list[DriftFlag] = []
        for rh in self.runs:
            for label, comp in (("previous", rh.previous), ("first", rh.first)):
                if comp is None:
                    continue
                out += [
                    DriftFlag(rh.run.run_id, label, comp.against, d)
                    for d in comp.drifts
                    if d.flagged
                ]
        return tuple(out)

    def run(self, run_id: str) -> RunHistory:
        for rh in self.runs:
            if rh.run.run_id == run_id:
                return rh
        raise KeyError(run_id)

    def to_json(self, page: Sequence[RunHistory] | None = None) -> dict[str, Any]:
        """The history (lengths mm, angles deg); ``items``: the runs of ``page`` (default:
        every run), ``total`` the number of runs, ``flags`` and ``skipped`` of every run."""
        items = self.runs if page is None else page
        return {
            "k": self.k,
            "length_unit": "mm",
            "angle_unit": "deg",
            "total": len(self.runs),
            "excluded_groups": [{"group": g, "reason": r} for g, r in self.excluded_groups.items()],
            "skipped": [{"run_id": i, "reason": r} for i, r in self.skipped],
            "flags": [f.to_json() for f in self.flags],
            "items": [rh.to_json() for rh in items],
        }


def check_k(k: float) -> float:
    """``k`` as a float within [MIN_K, MAX_K], else :class:`InvalidInput` naming it."""
    if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k):
        raise InvalidInput(f"k must be a finite number, got {k!r}", loc=["k"])
    if not MIN_K <= k <= MAX_K:
        raise InvalidInput(
            f"k must be between {MIN_K:g} and {MAX_K:g} standard uncertainties, got {k:g}",
            loc=["k"],
        )
    return float(k)


def series_key(run: CalibrationRun) -> tuple[str, str, tuple[str, ...]]:
    """What makes runs comparable: the robot (nominal model fingerprint, else its name), the
    error-model kind and the parameter names."""
    return (run.robot_sha256 or run.robot or "", run.error_model, run.names)


def rejected_reason(run: CalibrationRun) -> str | None:
    """Why ``run`` is compared with nothing (None: it is compared)."""
    if not run.rejected:
        return None
    codes = ", ".join(run.verdict_reasons) or "no reason given"
    return f"its verdict is rejected ({codes}): its parameters are not trusted"


def incomparable(a: CalibrationRun, b: CalibrationRun) -> str | None:
    """Why run ``a`` cannot be compared with run ``b`` (None: they can)."""
    why = rejected_reason(a) or rejected_reason(b)
    if why is not None:
        return why
    if (a.robot_sha256 or a.robot) != (b.robot_sha256 or b.robot):
        if a.robot_sha256 and b.robot_sha256:
            return "calibrated on another robot (its nominal model differs)"
        return f"calibrated on another robot ({a.robot!r}, not {b.robot!r})"
    if a.error_model != b.error_model:
        return f"error model {a.error_model!r}, not {b.error_model!r}"
    if a.names != b.names:
        seen_a, seen_b = set(a.names), set(b.names)
        only_b = [n for n in b.names if n not in seen_a]
        only_a = [n for n in a.names if n not in seen_b]
        if not only_a and not only_b:
            return "the same parameters in another order"
        parts = []
        if only_b:
            parts.append(f"{len(only_b)} only in this run ({', '.join(only_b[:3])})")
        if only_a:
            parts.append(f"{len(only_a)} only in that run ({', '.join(only_a[:3])})")
        return "other parameters: " + "; ".join(parts)
    return None


def _held_reason(p: ParameterResult) -> str:
    if not p.identifiable:
        return "not identifiable from its poses"
    return "held at nominal (fixed)"


def compare(a: CalibrationRun, b: CalibrationRun, k: float = DEFAULT_K) -> Comparison:
    """The drift of every parameter identified in both (comparable) runs, ``a`` the earlier.
    Raises :class:`ValueError` when they are not comparable (:func:`incomparable`)."""
    why = incomparable(a, b)
    if why is not None:
        raise ValueError(f"run {a.run_id} cannot be compared with run {b.run_id}: {why}")
    return _compare(a, b, check_k(k))


def _compare(a: CalibrationRun, b: CalibrationRun, k: float) -> Comparison:
    """:func:`compare` of two runs known to be comparable, ``k`` checked."""
    drifts: list[ParameterDrift] = []
    skipped: list[tuple[str, str]] = []
    two_pi = 2.0 * math.pi
    for pa, pb in zip(a.parameters, b.parameters, strict=True):
        if pb.group in EXCLUDED_GROUPS:
            continue
        if pb.group == "marker" and pb.unit in ("rad", "deg"):
            skipped.append((pb.name, MARKER_ROTATION_REASON))
            continue
        sa, sb = pa.std, pb.std
        if pa.identified is None or pb.identified is None:
            held = [
                f"{_held_reason(p)} in {which}"
                for p, which in ((pa, "the earlier run"), (pb, "this run"))
                if p.identified is None
            ]
            skipped.append((pb.name, "; ".join(held)))
            continue
        if sa is None or sb is None:
            skipped.append((pb.name, "no standard uncertainty in one of the runs"))
            continue
        sigma = math.hypot(sa, sb)
        if not sigma > 0:
            skipped.append((pb.name, "zero standard uncertainty in both runs"))
            continue
        va, vb = pa.nominal + pa.delta, pb.nominal + pb.delta
        change = math.remainder(vb - va, two_pi) if pb.unit == "rad" else vb - va
        z = change / sigma
        drifts.append(
            ParameterDrift(pb.name, pb.group, pb.unit, va, vb, change, sigma, z, abs(z) > k)
        )
    return Comparison(
        against=a.run_id,
        against_finished_at=a.finished_at,
        k=k,
        drifts=tuple(drifts),
        not_compared=tuple(skipped),
    )


def calibration_history(runs: Sequence[CalibrationRun], k: float = DEFAULT_K) -> History:
    """The history of ``runs`` (any order; sorted by date, then run id): every run compared
    with the latest earlier comparable run and with the first comparable run (module
    docstring). Run ids must be unique. Work: O(runs × parameters)."""
    k = check_k(k)
    ordered = sorted(runs, key=lambda r: (r.finished_at, r.run_id))
    ids = [r.run_id for r in ordered]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise InvalidInput(f"run ids repeat: {dup}", loc=["runs"])
    out: list[RunHistory] = []
    skipped: list[tuple[str, str]] = []
    first_of: dict[tuple[str, str, tuple[str, ...]], int] = {}
    last_of: dict[tuple[str, str, tuple[str, ...]], int] = {}
    for j, run in enumerate(ordered):
        why = rejected_reason(run)
        if why is not None:
            skipped.append((run.run_id, why))
            out.append(RunHistory(run, None, None, note=f"not compared: {why}"))
            continue
        key = series_key(run)
        i_prev = last_of.get(key)
        start = -1 if i_prev is None else i_prev
        between = range(j - 1, start, -1)  # the runs passed over, nearest first
        passed = tuple(
            (ordered[i].run_id, incomparable(ordered[i], run) or "not comparable")
            for i in between[:MAX_PASSED_OVER]
        )
        more = max(0, len(between) - MAX_PASSED_OVER)
        last_of[key] = j
        if i_prev is None:
            first_of[key] = j
            note = (
                "the first run"
                if j == 0
                else f"the first comparable run: none of the {j} earlier runs has the same "
                "robot, error model and parameters and an accepted or suspect verdict (the "
                f"latest, {passed[0][0]}: {passed[0][1]})"
            )
            out.append(RunHistory(run, None, None, note=note))
            continue
        prev = replace(_compare(ordered[i_prev], run, k), passed_over=passed, passed_over_more=more)
        out.append(RunHistory(run, prev, _compare(ordered[first_of[key]], run, k)))
    return History(runs=tuple(out), k=k, skipped=tuple(skipped))

"""Geometric error models: named parameters, the parametrised chain, and ``apply(x)``.

A calibration parameter vector ``x`` (P,) holds *corrections* to the nominal robot (SI: m, rad);
``x = 0`` is the nominal robot with the initial registration and marker guesses. The parameters
come in four groups (in this order in ``x``: geometry, registration, markers):

``dh`` (DH robots, both conventions; named by table row ``i = 1..n``)
    ``theta<i>, d<i>, a<i>, alpha<i>``: added to the row's values. Where the two joint axes that
    a row connects are (nearly) parallel (|sin alpha| < sin(``parallel_tolerance``)), ``d`` of the
    common normal is ill-conditioned (a tiny tilt moves the normal far away): that row uses
    Hayati's ``beta<i>`` (rotation about y) instead of ``d<i>``, which stays at nominal. Standard
    rows ``i = 1..n-1`` (``alpha_i`` between axes i and i+1) and modified rows ``i = 2..n``
    (``alpha_{i-1}`` between axes i-1 and i) qualify, and so does any row whose nominal ``beta`` is
    not 0; the reason is recorded in the warnings and in :attr:`ParameterSpec.note`
    (``hayati=False`` keeps the plain DH parameters everywhere).
``joint`` (any URDF)
    ``<joint>.tx, .ty, .tz, .rx, .ry, .rz``: a twist δ = (v, ω) (pinocchio's ``[linear;
    angular]`` order) composed on the joint placement, ``T_parent_joint ← T_parent_joint ·
    exp6(δ)`` (:func:`pinocchio.exp6`), exactly what :meth:`ErrorModel.apply` writes back through
    :meth:`RobotModel.with_chain`.
``registration`` (measurements in the tracker frame)
    ``T_tracker_base.tx .. .rz``: ``T_tracker_base = T0 · exp6(δ)``, T0 the closed-form guess.
``marker`` (offsets of each marker in the tool frame)
    ``<marker>.x, .y, .z``: ``p_tool_marker = p0 + δ``, p0 the given or estimated guess.
    A marker whose orientation is measured (6-DoF) adds ``<marker>.rx, .ry, .rz``, a rotation
    vector r in the tool frame: ``R_tool_marker = exp([r]×) · R0``, R0 the given rotation or
    the estimated guess. ``markers=False`` holds offsets and rotations at the given values.

Internally the model is a *chain* of ``n + 1`` slots with the joint motions between them::

    p_meas = P_0(x) · J_1(q_1) · P_1(x) · ... · J_n(q_n) · P_n(x) · p_tool_marker(x)

every ``J_i`` a rotation about / translation along the local z axis, every ``P_i`` a product of
:class:`Block` s (constants, a DH row carrying its (θ, d, a, α, β) parameters, or an
``exp6`` twist carrying six). The registration sits at the front of ``P_0``. This is what
:mod:`kinecal.calib.problem.residuals` evaluates fast, for one x or a whole swarm.
"""

from __future__ import annotations

import fnmatch
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..errors import InvalidInput
from ..robot.dh import DHJoint, DHTable
from ..robot.model import RobotModel
from .chain import Block, Chain, axis_alignment, merge_consts
from .error_model_options import ErrorKind as ErrorKind  # re-exported: the options' home moved
from .error_model_options import ErrorModelOptions as ErrorModelOptions
from .error_model_options import default_kind as default_kind
from .views import Parametrised

Array = NDArray[np.float64]
Group = Literal["dh", "joint", "registration", "marker"]
GROUPS: tuple[str, ...] = ("dh", "joint", "registration", "marker")

#: Column scales (typical size of a parameter): 1 mm for lengths, 1 mrad for angles. A 1 mrad
#: rotation moves a point 1 m away by 1 mm, so at arm size the scaled columns are comparable.
LENGTH_SCALE_M = 1e-3
ANGLE_SCALE_RAD = 1e-3


@dataclass(frozen=True)
class ParameterSpec:
    """One calibration parameter.

    Attributes:
        name: e.g. ``"d2"``, ``"joint_3.rz"``, ``"T_tracker_base.tx"``, ``"tcp.y"``.
        group: ``"dh" | "joint" | "registration" | "marker"``.
        unit: ``"m"`` or ``"rad"`` (of the value, the delta, the scale).
        nominal: value at x = 0, SI (DH value; 0 for twists; the marker guess coordinate).
        scale: typical size for column scaling (1 mm or 1 mrad), SI.
        link: 1-based joint / DH row index, or None (registration, marker).
        note: why the parameter is there or special (e.g. Hayati replacement).
    """

    name: str
    group: Group
    unit: Literal["m", "rad"]
    nominal: float
    scale: float
    link: int | None = None
    note: str = ""


def is_fixed(name: str, group: str, patterns: Sequence[str]) -> bool:
    """Whether ``ErrorModelOptions.fixed`` ``patterns`` hold the parameter ``name`` of
    ``group`` (a group name or a glob of its name)."""
    return any(p == group or fnmatch.fnmatchcase(name, p) for p in patterns)


@dataclass(frozen=True, eq=False)
class ErrorModel(Parametrised):
    """Named parameters + the parametrised chain for one robot and one measurement layout.

    Built by :func:`build_error_model`; ``apply(x)`` gives the corrected :class:`RobotModel`.
    """

    model: RobotModel
    options: ErrorModelOptions
    parameters: tuple[ParameterSpec, ...]
    chain: Chain
    markers: tuple[str, ...]
    T_tracker_base0: Array
    fixed: NDArray[np.bool_]
    warnings: tuple[str, ...] = field(default=())
    _dh_rows: tuple[tuple[int, int, int, int, int], ...] = field(default=(), repr=False)

    def _index(self, prefix: str) -> NDArray[np.int64]:
        return np.array(
            [i for i, p in enumerate(self.parameters) if p.name.startswith(prefix)], dtype=int
        )

    # ------------------------------------------------------------------ corrected pieces
    def T_tracker_base(self, x: Array) -> Array:
        """``T_tracker_base`` (4,4) for parameters x (identity frame when points are in base)."""
        idx = self._index("T_tracker_base.")
        if idx.size == 0:
            return np.array(self.T_tracker_base0)
        return np.asarray(self.T_tracker_base0) @ pin.exp6(np.asarray(x, float)[idx]).homogeneous

    def marker_offsets(self, x: Array) -> Array:
        """(k, 3) marker positions in the tool frame, m."""
        xa = np.asarray(x, dtype=float)
        p = np.array(self.chain.marker_p0, dtype=float)
        mi = self.chain.marker_index
        sel = mi >= 0
        p[sel] += xa[mi[sel]]
        return p

    def marker_rotations(self, x: Array) -> Array:
        """(o, 3, 3) rotations ``R_tool_marker`` of the oriented markers
        (:attr:`Chain.oriented`) for parameters x."""
        xa = np.asarray(x, dtype=float)
        ri = self.chain.marker_rot_index
        out = np.array(self.chain.marker_R0, dtype=float)
        for jo in range(ri.shape[0]):
            r = np.array([xa[i] if i >= 0 else 0.0 for i in ri[jo]])
            out[jo] = pin.exp3(r) @ out[jo]
        return out

    def dh_table(self, x: Array) -> DHTable | None:
        """The corrected DH table (``dh`` error model only)."""
        table = self.model.dh
        if self.options.kind != "dh" or table is None:
            return None
        xa = np.asarray(x, dtype=float)
        rows: list[DHJoint] = []
        for j, (it, id_, ia, ial, ib) in zip(table.joints, self._dh_rows, strict=True):

            def add(v: float, i: int) -> float:
                return float(v + xa[i]) if i >= 0 else float(v)

            rows.append(
                DHJoint(
                    theta=add(j.theta, it),
                    d=add(j.d, id_),
                    a=add(j.a, ia),
                    alpha=add(j.alpha, ial),
                    kind=j.kind,
                    lower=j.lower,
                    upper=j.upper,
                    name=j.name,
                    beta=add(j.beta, ib),
                )
            )
        return table.with_joints(rows)

    def placements(self, x: Array) -> tuple[tuple[Array, ...], Array]:
        """Corrected joint placements ``T_parent_joint_i`` (n × (4,4)) and ``T_last_tool``."""
        xa = np.asarray(x, dtype=float)
        if self.options.kind == "dh":
            table = self.dh_table(xa)
            assert table is not None
            return table.chain()
        out = []
        for j in self.model.joints:
            idx = self._index(f"{j.name}.")
            out.append(np.asarray(j.T_parent_joint) @ pin.exp6(xa[idx]).homogeneous)
        return tuple(out), np.array(self.model.T_last_tool)

    def apply(self, x: Array) -> RobotModel:
        """The corrected robot (URDF with corrected joint origins; DH table attached for ``dh``).

        Registration and marker offsets are not part of the robot (see :meth:`T_tracker_base`,
        :meth:`marker_offsets`).
        """
        placements, T_last_tool = self.placements(x)
        return self.model.with_chain(placements, T_last_tool, dh=self.dh_table(x))


def build_error_model(
    model: RobotModel,
    options: ErrorModelOptions,
    *,
    markers: Sequence[str],
    marker_p0: Array,
    T_tracker_base0: Array | None,
    registration: bool,
    oriented: Sequence[int] = (),
    marker_R0: Array | None = None,
) -> ErrorModel:
    """Parameters and chain of ``options`` for ``model``.

    Args:
        markers: k marker names. marker_p0: (k, 3) guesses in the tool frame, m.
        T_tracker_base0: (4,4) initial registration (None = identity).
        registration: whether the 6 registration parameters exist (free or fixed by name).
        oriented: indices of the markers whose orientation is measured; marker_R0:
            (len(oriented), 3, 3) guesses of their rotations in the tool frame (None =
            identity).
    """
    params = _ParameterList()
    warnings: list[str] = []
    slots: list[list[Block]] = [[] for _ in range(model.n_dof + 1)]
    T0 = np.eye(4) if T_tracker_base0 is None else np.array(T_tracker_base0, dtype=float)
    dh_rows: list[tuple[int, int, int, int, int]] = []
    if options.kind == "dh":
        dh_rows = _dh_blocks(model, options, params, slots, warnings)
    else:
        _joint_blocks(model, params, slots)

    # the registration sits at the front of P_0 (its parameters after the geometry)
    front = [Block("const", T=T0)]
    if registration:
        idx = tuple(
            params.new(f"T_tracker_base.{c}", "registration", "m" if c[0] == "t" else "rad", 0.0)
            for c in ("tx", "ty", "tz", "rx", "ry", "rz")
        )
        front.append(Block("exp6", index=idx))
    slots[0] = front + slots[0]

    p0, mindex, R0, rindex = _marker_parameters(
        params, options, markers, marker_p0, oriented, marker_R0
    )

    fixed = _fixed_mask(params.specs, options)
    chain = Chain(
        slots=tuple(tuple(merge_consts(s)) for s in slots),
        joint_kinds=tuple(model.kinds),
        marker_p0=p0,
        marker_index=mindex,
        oriented=tuple(int(j) for j in oriented),
        marker_R0=R0,
        marker_rot_index=rindex,
    )
    for arr in (R0, rindex):
        arr.flags.writeable = False
    p0.flags.writeable = False
    mindex.flags.writeable = False
    T0.flags.writeable = False
    return ErrorModel(
        model=model,
        options=options,
        parameters=tuple(params.specs),
        chain=chain,
        markers=tuple(markers),
        T_tracker_base0=T0,
        fixed=fixed,
        warnings=tuple(warnings),
        _dh_rows=tuple(dh_rows),
    )


class _ParameterList:
    """The parameters of an error model as they are declared, in order."""

    def __init__(self) -> None:
        self.specs: list[ParameterSpec] = []

    def new(
        self,
        name: str,
        group: Group,
        unit: Literal["m", "rad"],
        nominal: float,
        link: int | None = None,
        note: str = "",
    ) -> int:
        """Declare one parameter (its column scale from its unit); returns its index."""
        scale = LENGTH_SCALE_M if unit == "m" else ANGLE_SCALE_RAD
        self.specs.append(ParameterSpec(name, group, unit, float(nominal), scale, link, note))
        return len(self.specs) - 1


def _dh_blocks(
    model: RobotModel,
    options: ErrorModelOptions,
    params: _ParameterList,
    slots: list[list[Block]],
    warnings: list[str],
) -> list[tuple[int, int, int, int, int]]:
    """The DH error model: (θ, d, a, α) per row, Hayati's β instead of d on near-parallel
    axes; blocks appended to ``slots``. Returns the parameter indices of each row (-1: none)."""
    table = model.dh
    if table is None:
        raise InvalidInput(
            f"robot {model.name!r} has no DH table; use the 'joint-placement' error model",
            loc=["error_model", "kind"],
        )
    _check_dh_matches(model, table)
    new = params.new
    dh_rows: list[tuple[int, int, int, int, int]] = []
    n = table.n_dof
    slots[0].append(Block("const", T=np.asarray(table.T_base_first)))
    sin_tol = math.sin(options.parallel_tolerance)
    for i, j in enumerate(table.joints):
        r = i + 1
        if table.convention == "standard":
            qualifies = i < n - 1
            pair = (r, r + 1)
        else:
            qualifies = i > 0
            pair = (r - 1, r)
        hayati = options.hayati and (
            j.beta != 0.0 or (qualifies and abs(math.sin(j.alpha)) < sin_tol)
        )
        it = new(f"theta{r}", "dh", "rad", j.theta, r)
        if hayati:
            note = (
                f"Hayati beta{r} replaces d{r}: axes {pair[0]} and {pair[1]} are parallel "
                f"within {math.degrees(options.parallel_tolerance):g}° "
                f"(alpha{r} = {math.degrees(j.alpha):.6g}°), d{r} held at nominal"
            )
            ib = new(f"beta{r}", "dh", "rad", j.beta, r, note)
            id_ = -1
            warnings.append(note)
        else:
            id_ = new(f"d{r}", "dh", "m", j.d, r)
            ib = -1
        ia = new(f"a{r}", "dh", "m", j.a, r)
        ial = new(f"alpha{r}", "dh", "rad", j.alpha, r)
        dh_rows.append((it, id_, ia, ial, ib))

        row = Block(
            "dh",
            index=(it, id_, ia, ial, ib),
            value=(j.theta, j.d, j.a, j.alpha, j.beta),
            convention=table.convention,
        )
        # standard: J_i(q) · Row_i (q on theta or d commutes with Rz(θ) Tz(d)): slot i;
        # modified: Row_i · J_i(q) (Rz(q), Tz(q) commute with Rz(θ) Tz(d)): slot i-1.
        slots[r if table.convention == "standard" else i].append(row)
    slots[n].append(Block("const", T=np.asarray(table.T_last_tool)))
    return dh_rows


def _joint_blocks(model: RobotModel, params: _ParameterList, slots: list[list[Block]]) -> None:
    """The joint-placement error model: a 6-parameter twist on every joint placement."""
    prev_CT = np.eye(4)
    for i, cj in enumerate(model.joints):
        C = axis_alignment(cj.axis)
        slots[i].append(Block("const", T=prev_CT @ np.asarray(cj.T_parent_joint)))
        idx = tuple(
            params.new(f"{cj.name}.{c}", "joint", "m" if c[0] == "t" else "rad", 0.0, i + 1)
            for c in ("tx", "ty", "tz", "rx", "ry", "rz")
        )
        slots[i].append(Block("exp6", index=idx))
        slots[i].append(Block("const", T=C))
        prev_CT = C.T.copy()
    slots[model.n_dof].append(Block("const", T=prev_CT @ np.asarray(model.T_last_tool)))


def _fixed_mask(params: Sequence[ParameterSpec], options: ErrorModelOptions) -> NDArray[np.bool_]:
    """(P,) read-only: the parameters ``options.fixed`` holds (by name pattern or group); a
    pattern that matches nothing is an :class:`InvalidInput`."""
    fixed = np.array([is_fixed(p.name, p.group, options.fixed) for p in params], dtype=bool)
    unknown = [
        f
        for f in options.fixed
        if f not in GROUPS and not any(fnmatch.fnmatchcase(p.name, f) for p in params)
    ]
    if unknown:
        raise InvalidInput(
            f"fixed parameter(s) {unknown} match no parameter of this error model "
            f"(parameters: {[p.name for p in params]})",
            loc=["error_model", "fixed"],
        )
    fixed.flags.writeable = False
    return fixed


def _check_dh_matches(model: RobotModel, table: DHTable) -> None:
    """The DH table must describe the model's chain (same placements at nominal)."""
    if table.n_dof != model.n_dof:
        raise InvalidInput(
            f"the DH table has {table.n_dof} rows but the robot has {model.n_dof} joints",
            loc=["error_model", "kind"],
        )
    placements, tool = table.chain()
    ok = np.allclose(tool, model.T_last_tool, atol=1e-9)
    for j, P in zip(model.joints, placements, strict=True):
        ok = ok and np.allclose(j.axis, [0, 0, 1], atol=1e-12)
        ok = ok and np.allclose(P, j.T_parent_joint, atol=1e-9)
    if not ok:
        raise InvalidInput(
            f"robot {model.name!r}: its DH table does not reproduce its joint placements; "
            "use the 'joint-placement' error model",
            loc=["error_model", "kind"],
        )


def _marker_parameters(
    params: _ParameterList,
    options: ErrorModelOptions,
    markers: Sequence[str],
    marker_p0: Array,
    oriented: Sequence[int],
    marker_R0: Array | None,
) -> tuple[Array, NDArray[np.int64], Array, NDArray[np.int64]]:
    """Declare the marker parameters: ``(p0 (k, 3), offset indices (k, 3), R0 (o, 3, 3),
    rotation indices (o, 3))``; offsets and the rotations of the oriented markers only with
    ``options.markers`` (-1: held)."""
    k = len(markers)
    p0 = np.array(marker_p0, dtype=float).reshape(k, 3)
    mindex = np.full((k, 3), -1, dtype=np.int64)
    if options.markers:
        for jm, name in enumerate(markers):
            for a in range(3):
                mindex[jm, a] = params.new(f"{name}.{'xyz'[a]}", "marker", "m", p0[jm, a])
    o = len(oriented)
    R0 = np.tile(np.eye(3), (o, 1, 1)) if marker_R0 is None else np.array(marker_R0, float)
    rindex = np.full((o, 3), -1, dtype=np.int64)
    if options.markers:
        for jo, jm in enumerate(oriented):
            for a, c in enumerate("xyz"):
                rindex[jo, a] = params.new(f"{markers[jm]}.r{c}", "marker", "rad", 0.0)

    return p0, mindex, R0, rindex

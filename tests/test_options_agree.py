"""Every option of the error model, the verdict and the plan is reachable from REST with the
core's default (the schemas restate them; this test keeps them from drifting apart).

Units: a REST field named ``<option>_mm`` / ``_deg`` holds the core's SI option in mm / deg; a
REST default of None means "the core's default" (the route leaves the option out).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest

from kinecal.api.schemas import ErrorModelOptionsCreate, PlanCreate, VerdictCreate
from kinecal.calib.identify.verdict import VerdictOptions
from kinecal.calib.planning.plan import PlanOptions
from kinecal.calib.problem.error_model import ErrorModelOptions

SUFFIXES = {"_mm": 1e-3, "_deg": math.pi / 180.0, "": 1.0}

#: Core options not in the REST schema, and why.
NOT_IN_REST = {
    ErrorModelOptions: {"kind": "the job's error_model"},
    PlanOptions: {
        "ik": "solver internals of the plan's inverse kinematics",
        "markers": "markers in length_unit: a list, not a default to compare",
        "r_min": "in length_unit (default None = the core's)",
        "r_max": "in length_unit (default None = the core's)",
    },
    VerdictOptions: {},
}


def rest_field(schema: Any, name: str) -> tuple[str, float] | None:
    for suffix, scale in SUFFIXES.items():
        if name + suffix in schema.model_fields:
            return name + suffix, scale
    return None


def core_default(cls: Any, f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    return f.default_factory()  # type: ignore[misc]


@pytest.mark.parametrize(
    ("core", "schema"),
    [
        (ErrorModelOptions, ErrorModelOptionsCreate),
        (VerdictOptions, VerdictCreate),
        (PlanOptions, PlanCreate),
    ],
)
def test_rest_schema_has_every_core_option_with_its_default(core, schema):
    problems = []
    for f in dataclasses.fields(core):
        if f.name in NOT_IN_REST[core]:
            continue
        found = rest_field(schema, f.name)
        if found is None:
            problems.append(f"{f.name}: not in {schema.__name__}")
            continue
        key, scale = found
        rest = schema.model_fields[key].get_default(call_default_factory=True)
        want = core_default(core, f)
        if rest is None and want is not None and key.endswith(("_mm", "_deg")) is False:
            problems.append(f"{f.name}: REST default None, core {want!r}")
        elif isinstance(want, float) and isinstance(rest, int | float):
            if not math.isclose(float(rest) * scale, want, rel_tol=1e-12):
                problems.append(f"{f.name}: REST {rest!r} ({key}), core {want!r}")
        elif isinstance(want, tuple) and isinstance(rest, list):
            if tuple(rest) != want:
                problems.append(f"{f.name}: REST {rest!r}, core {want!r}")
        elif rest != want:
            problems.append(f"{f.name}: REST {rest!r}, core {want!r}")
    assert problems == []


def test_a_drifted_default_is_caught():
    class Drifted(ErrorModelOptionsCreate):
        rank_rtol: float = 1e-6

    with pytest.raises(AssertionError):
        test_rest_schema_has_every_core_option_with_its_default(ErrorModelOptions, Drifted)


def _subparser(name: str):
    from kinecal.cli import _build_parser

    parser = _build_parser()
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return action.choices[name]


def test_calibrate_flags_have_every_error_model_option_with_its_default():
    p = _subparser("calibrate")
    defaults = {a.dest: a.default for a in p._actions}
    core = ErrorModelOptions()
    assert defaults["hold_markers"] is (not core.markers)
    assert defaults["registration"] is core.registration
    assert tuple(defaults["fixed"]) == core.fixed
    for name in ("selection", "ridge", "hayati", "rank_rtol"):
        assert defaults[name] == getattr(core, name), name
    assert defaults["parallel_tolerance"] is None  # None: the core's (5°, in --angle-unit)
    missing = [
        f.name
        for f in dataclasses.fields(ErrorModelOptions)
        if f.name not in ("kind", "markers") and f.name not in defaults
    ]
    assert missing == []


def test_plan_criterion_default_is_the_cores_everywhere():
    p = _subparser("plan")
    defaults = {a.dest: a.default for a in p._actions}
    assert defaults.get("criterion", PlanOptions.criterion) == PlanOptions.criterion
    assert PlanCreate.model_fields["criterion"].default == PlanOptions.criterion


def test_residual_model_is_declared_once_for_rest_and_cli():
    """The job's ``residual_model`` object is generated from ResidualModelOptions and the
    calibrate flags from the same declarations (kind, folds, seed, min_improvement)."""
    from kinecal.api.option_schemas import schema_mismatches
    from kinecal.api.schemas import JobCreate, ResidualModelCreate
    from kinecal.calib.identify.residual_model import RESIDUAL_MODELS, ResidualModelOptions
    from kinecal.calib.option import declarations
    from kinecal.commands.calibrate import RESIDUAL_FLAGS
    from kinecal.commands.option_flags import flag_mismatches

    assert schema_mismatches(ResidualModelCreate, ResidualModelOptions) == []
    assert flag_mismatches(_subparser("calibrate"), ResidualModelOptions, RESIDUAL_FLAGS) == []
    assert set(RESIDUAL_FLAGS) == {s.name for s in declarations(ResidualModelOptions)}
    # the short form of the job option: a kind alone
    import typing

    choices = typing.get_args(JobCreate.model_fields["residual_model"].annotation)
    literal = [a for a in choices if typing.get_origin(a) is typing.Literal]
    assert [typing.get_args(a) for a in literal] == [RESIDUAL_MODELS]
    assert ResidualModelCreate in choices
    p = _subparser("calibrate")
    assert {a.dest: a.default for a in p._actions}["residual_model"] is None  # none by default


#: Plan options whose REST field and flag are in the request's length unit: None there means
#: the core's default (SI), filled in after the conversion.
PLAN_UNIT_DEFAULTS = {"r_min", "r_max", "markers"}


def test_every_plan_option_default_is_the_cores_everywhere():
    """Not only the criterion: every PlanOptions field that REST or the plan command takes has
    the core's default there (or None where the value is in the request's length unit)."""
    cli = {a.dest: a.default for a in _subparser("plan")._actions}
    checked = 0
    for f in dataclasses.fields(PlanOptions):
        if f.default is dataclasses.MISSING:
            continue
        for where, defaults in (("REST", PlanCreate.model_fields), ("CLI", cli)):
            if f.name not in defaults:
                continue
            given = defaults[f.name]
            given = getattr(given, "default", given)
            if given is None and f.name in PLAN_UNIT_DEFAULTS:
                continue
            assert given == f.default, (where, f.name, given, f.default)
            checked += 1
    assert checked >= 30

"""Measurement sets: JSON, CSV or tracker-export upload (units given, never guessed); random ids,
deduplicated inside the tenant."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import TYPE_CHECKING, Annotated, Any

from fastapi import APIRouter, Header, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from pydantic import ValidationError

from ...calib.errors import CalibError, InvalidInput, UnitError
from ...catalog import load_robot
from ...settings import Settings
from ...store import Database, JobRepository, MeasurementRepository, MeasurementRow
from ...store.repositories import document_bytes, new_id
from ..auth import Principal, PrincipalDep
from ..convert import located, measurement_public
from ..deps import DatabaseDep, SettingsDep
from ..errors import ApiError, body_errors, conflict, not_found
from ..schemas import AngleUnit, Frame, LengthUnit, MeasurementCreate, MeasurementPublic
from ..tenancy import check_storage, visible_robot

if TYPE_CHECKING:
    from ...calib.data.measurements import MeasurementSet
    from ...calib.robot.model import RobotModel

router = APIRouter(tags=["measurements"])

CSV_EXAMPLE = (
    "pose_id,joint_1,joint_2,joint_3,joint_4,joint_5,joint_6,x,y,z,sigma_mm\n"
    "p1,0,10,20,30,40,50,412.5,-80.25,-300.125,0.01\n"
)


def measurements_from_json(model: RobotModel, body: MeasurementCreate) -> MeasurementSet:
    """Validate a JSON upload against ``model`` and convert it to an SI ``MeasurementSet``."""
    from ...calib.data.readers import read_records

    with located("body"):
        return read_records(
            body.model_dump(), joint_names=model.joint_names, joint_kinds=model.kinds,
            robot=model.name,
        )  # fmt: skip


def measurements_from_csv(
    model: RobotModel,
    raw: bytes,
    angle_unit: str | None,
    length_unit: str | None,
    frame: str | None,
) -> MeasurementSet:
    from ...calib.data.readers import read_kinecal_csv

    given = {"angle_unit": angle_unit, "length_unit": length_unit, "frame": frame}
    allowed = {"angle_unit": "'deg' or 'rad'", "length_unit": "'mm' or 'm'"}
    allowed["frame"] = "'base' or 'tracker'"
    missing = [name for name, value in given.items() if value is None]
    if missing:  # all of them at once: units are never guessed
        raise InvalidInput(
            f"CSV uploads need the query parameters {', '.join(missing)} (units and frame are "
            "never guessed)",
            errors=[
                {
                    "loc": ["query", name],
                    "msg": f"{name} is required: the {name.replace('_', ' ')} ({allowed[name]})",
                }
                for name in missing
            ],
        )
    assert frame is not None  # checked above
    with _csv_located():
        return read_kinecal_csv(
            raw,
            joint_names=model.joint_names,
            angle_unit=angle_unit,
            length_unit=length_unit,
            frame=frame,
            joint_kinds=model.kinds,
        )


@contextmanager
def _csv_located() -> Iterator[None]:
    """Units and frame are query parameters of a CSV upload; lines and columns are the body's."""
    try:
        yield
    except CalibError as exc:
        items = []
        for item in exc.errors or ({"loc": [], "msg": exc.message},):
            loc = list(item.get("loc", []))
            where = "query" if loc and loc[0] in ("angle_unit", "length_unit", "frame") else "body"
            items.append({**item, "loc": [where, *loc]})
        exc.errors = tuple(items)
        raise


#: Form fields of a ``multipart/form-data`` tracker-export upload.
IMPORT_FIELDS = ("format", "points", "joint_log", "angle_unit", "length_unit", "frame", "options")


def measurements_from_import(model: RobotModel, fields: dict[str, Any]) -> MeasurementSet:
    """A tracker export (``points`` file, format ``points`` | ``spatial-analyzer`` | ``csv``)
    joined with the controller's ``joint_log`` file, through the core's readers."""
    from ...calib.data.readers import import_measurements, options_from_json

    unknown = sorted(set(fields) - set(IMPORT_FIELDS))
    if unknown:
        raise InvalidInput(
            f"unknown form fields {unknown}; expected {list(IMPORT_FIELDS)}",
            loc=["body", unknown[0]],
        )
    fmt = fields.get("format")
    if not isinstance(fmt, str) or not fmt:
        raise InvalidInput(
            "form field 'format' is required: 'points', 'spatial-analyzer' or 'csv'",
            loc=["body", "format"],
        )
    points = fields.get("points")
    if not isinstance(points, bytes):
        raise InvalidInput(
            "form field 'points' (the tracker export file) is required", loc=["body", "points"]
        )
    options: dict[str, Any] = {}
    raw_options = fields.get("options")
    if raw_options:
        with located("body"):
            options.update(options_from_json(raw_options, reserved=RESERVED_OPTIONS))
    for key in ("angle_unit", "length_unit", "frame"):
        value = _form_text(fields.get(key))
        if value:
            options[key] = value
    joint_log = fields.get("joint_log")
    if joint_log is not None:
        options["joint_log"] = joint_log
    if fmt == "csv":
        options.setdefault("frame", "base")
    with located("body"):  # the readers' locations are the form's
        return import_measurements(
            fmt, points, joint_names=model.joint_names, joint_kinds=model.kinds, **options
        )


def _form_text(value: Any) -> Any:
    """A form field as text (a file part's bytes decoded)."""
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else value


def plausibility_warnings(
    model: RobotModel, ms: MeasurementSet, angle_unit: str | None = None
) -> list[str]:
    """The verdict's data gates on an upload (joint limits, angle and length units; the joint
    values declared in ``angle_unit``): their messages become the upload's warnings; joint
    values outside the limits in every reading of the angle unit are a 422 naming the pose and
    the joint."""
    from ...calib.identify.verdict import check_measurements

    try:
        ordered = ms.reorder_joints(model.joint_names)
    except CalibError:
        return []
    reasons = check_measurements(model, ordered, role="upload", angle_unit=angle_unit)
    for r in reasons:
        if r.code == "joint-values-impossible":
            pose = ordered.pose_ids[int(r.details["pose_index"])]
            raise InvalidInput(
                r.message.replace(f"pose {int(r.details['pose_index']) + 1}", f"pose {pose!r}"),
                loc=["body", "pose", pose, str(r.details["joints"][0])],
            )
    return [f"{r.severity}: {r.message}" for r in reasons]


#: Import options the form sets itself (the robot's joints, the files, the format).
RESERVED_OPTIONS = ("joint_names", "joint_kinds", "format", "payload", "joint_log", "points")


def _store(
    db: Database, settings: Settings, tenant: str, robot_id: str, ms: MeasurementSet
) -> tuple[MeasurementRow, bool]:
    sha = ms.sha256()
    data = ms.to_dict()
    row = MeasurementRow(
        id=new_id("ms"),
        tenant=tenant,
        robot_id=robot_id,
        sha256=sha,
        frame=ms.frame,
        n_poses=ms.n_poses,
        n_markers=ms.n_markers,
        data=data,
        warnings=list(ms.warnings),
        size_bytes=document_bytes(data),
    )
    with db.session() as session:
        repo = MeasurementRepository(session)
        if repo.same_content(tenant, robot_id, sha) is None:  # new content: within the quota?
            check_storage(session, tenant, row.size_bytes, settings, loc=["body"])
        return repo.add(row)


def _create(
    db: Database,
    settings: Settings,
    principal: Principal,
    robot_id: str,
    content_type: str,
    raw: bytes,
    angle_unit: str | None,
    length_unit: str | None,
    frame: str | None,
    form: dict[str, Any] | None = None,
) -> JSONResponse:
    with db.session() as session:
        model = visible_robot(
            session,
            robot_id,
            principal.tenant,
            loc=["path", "robot_id"],
            robots_dir=settings.robots_dir,
        )
    if content_type in ("application/json", ""):
        if angle_unit or length_unit or frame:
            raise InvalidInput(
                "a JSON upload gives angle_unit, length_unit and frame in the body, not as "
                "query parameters",
                loc=["query"],
            )
        try:
            body = MeasurementCreate.model_validate_json(raw)
        except ValidationError as exc:
            raise RequestValidationError(body_errors(exc)) from None
        ms = measurements_from_json(model, body)
        angle_unit = body.angle_unit
    elif content_type == "text/csv":
        ms = measurements_from_csv(model, raw, angle_unit, length_unit, frame)
    elif content_type == "multipart/form-data" and form is not None:
        if angle_unit or length_unit or frame:
            raise InvalidInput(
                "a form upload gives angle_unit, length_unit and frame as form fields, not as "
                "query parameters",
                loc=["query"],
            )
        ms = measurements_from_import(model, form)
        angle_unit = _form_text(form.get("angle_unit"))
    else:
        raise ApiError(
            415,
            f"unsupported content type {content_type!r}: send application/json, text/csv or"
            " multipart/form-data (tracker export + joint log)",
            code="unsupported-media-type",
            loc=["header", "content-type"],
        )
    extra = plausibility_warnings(model, ms, angle_unit)
    if extra:
        ms = replace(ms, warnings=tuple(dict.fromkeys([*ms.warnings, *extra])))
    row, created = _store(db, settings, principal.tenant, robot_id, ms)
    return JSONResponse(
        measurement_public(row).model_dump(mode="json"),
        status_code=201 if created else 200,
        headers={"Location": f"/v1/measurements/{row.id}"},
    )


@router.post(
    "/v1/robots/{robot_id}/measurements",
    response_model=MeasurementPublic,
    status_code=201,
    responses={
        200: {"model": MeasurementPublic, "description": "The same set was uploaded before."},
        404: {},
        413: {},
        415: {},
        422: {},
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/MeasurementCreate"}},
                "text/csv": {
                    "schema": {"type": "string"},
                    "example": CSV_EXAMPLE,
                },
                "multipart/form-data": {
                    "schema": {
                        "type": "object",
                        "required": ["format", "points"],
                        "properties": {
                            "format": {
                                "type": "string",
                                "enum": ["points", "spatial-analyzer", "csv"],
                                "description": "tracker export format of the 'points' file",
                            },
                            "points": {"type": "string", "format": "binary"},
                            "joint_log": {
                                "type": "string",
                                "format": "binary",
                                "description": "controller log: pose id + joint values"
                                " (required for 'points' and 'spatial-analyzer')",
                            },
                            "angle_unit": {"type": "string", "enum": ["deg", "rad"]},
                            "length_unit": {"type": "string", "enum": ["mm", "m"]},
                            "frame": {"type": "string", "enum": ["tracker", "base"]},
                            "options": {
                                "type": "string",
                                "description": "JSON object of importer options (delimiter,"
                                " decimal, column names, uncertainty columns, ...)",
                            },
                        },
                    }
                },
            },
        }
    },
)
async def create_measurement(
    robot_id: str,
    request: Request,
    db: DatabaseDep,
    settings: SettingsDep,
    principal: PrincipalDep,
    angle_unit: Annotated[AngleUnit | None, Query(description="CSV uploads: rad | deg.")] = None,
    length_unit: Annotated[LengthUnit | None, Query(description="CSV uploads: m | mm.")] = None,
    frame: Annotated[Frame | None, Query(description="CSV uploads: base | tracker.")] = None,
) -> JSONResponse:
    """Upload a measurement set of this robot, as JSON (units in the body), `text/csv`
    (units and frame as query parameters), or `multipart/form-data`: a tracker export
    (`points`: SpatialAnalyzer ASCII or a column-mapped point file) joined with the
    controller's `joint_log`, units and frame as form fields. Immutable; the id is random, and
    the same set uploaded again by the same tenant returns the same id (200).

    6-DoF readings (a tracker probe, motion capture) add each marker frame's orientation: in
    the CSV the columns `qw,qx,qy,qz` (unit quaternion) or `roll_deg,pitch_deg,yaw_deg`
    (`_rad`; URDF convention Rz·Ry·Rx), prefixed `<marker>_` with several markers, and the
    rotation σ `sigma_rot_deg` (degrees; `sigma_mm` is then required too); in JSON a pose's
    `orientations` and `sigma_rot_deg`. The summary's `n_orientations` counts them."""
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    raw = await request.body()
    form: dict[str, Any] | None = None
    if content_type == "multipart/form-data":
        form = await _read_form(request)
    return await run_in_threadpool(
        _create,
        db,
        settings,
        principal,
        robot_id,
        content_type,
        raw,
        angle_unit,
        length_unit,
        frame,
        form,
    )


async def _read_form(request: Request) -> dict[str, Any]:
    """The form fields: files as bytes, plain fields as str; a malformed form is a 422."""
    try:
        data = await request.form()
    except Exception as exc:  # python-multipart raises its own parse errors
        raise InvalidInput(f"malformed multipart form: {exc}", loc=["body"]) from None
    fields: dict[str, Any] = {}
    for key, value in data.multi_items():
        if key in fields:
            raise InvalidInput(f"form field {key!r} given twice", loc=["body", key])
        if isinstance(value, str):
            fields[key] = value
        else:
            fields[key] = await value.read()
    await data.close()
    return fields


@router.get(
    "/v1/measurements/{measurement_id}",
    response_model=MeasurementPublic,
    responses={200: {"content": {"text/csv": {}}}, 404: {}},
)
def get_measurement(
    measurement_id: str,
    db: DatabaseDep,
    principal: PrincipalDep,
    settings: SettingsDep,
    accept: Annotated[str | None, Header()] = None,
    angle_unit: Annotated[AngleUnit | None, Query(description="CSV: rad | deg.")] = None,
    length_unit: Annotated[LengthUnit | None, Query(description="CSV: m | mm.")] = None,
) -> Response:
    """The measurement set (SI data inside the JSON), or its CSV with `Accept: text/csv` in
    the units given as query parameters."""
    with db.session() as session:
        row = MeasurementRepository(session).get(measurement_id, principal.tenant)
        if row is None:
            raise not_found("measurement set", measurement_id, loc=["path", "measurement_id"])
        if accept and "text/csv" in accept:
            if angle_unit is None or length_unit is None:
                raise UnitError(
                    "CSV output needs the angle_unit and length_unit query parameters",
                    loc=["query", "angle_unit" if angle_unit is None else "length_unit"],
                )
            from ...calib.data.measurements import MeasurementSet

            model = load_robot(session, row.robot_id, robots_dir=settings.robots_dir)
            text = MeasurementSet.from_dict(row.data).to_csv(
                length_unit=length_unit, angle_unit=angle_unit, joint_kinds=model.kinds
            )
            return Response(text, media_type="text/csv")
    return JSONResponse(measurement_public(row, with_data=True).model_dump(mode="json"))


@router.delete(
    "/v1/measurements/{measurement_id}",
    status_code=204,
    response_class=Response,
    responses={404: {}, 409: {"description": "Jobs refer to the measurement set."}},
)
def delete_measurement(measurement_id: str, db: DatabaseDep, principal: PrincipalDep) -> Response:
    """Delete a measurement set (admin); refused (409) while jobs refer to it: delete them
    first."""
    with db.session() as session:
        repo = MeasurementRepository(session)
        if repo.get(measurement_id, principal.tenant) is None:
            raise not_found("measurement set", measurement_id, loc=["path", "measurement_id"])
        jobs = JobRepository(session).using(measurement_id=measurement_id)
        if jobs:
            raise conflict(
                f"measurement set {measurement_id!r} is used by jobs {list(jobs)}: delete them "
                "first",
                loc=["path", "measurement_id"],
            )
        repo.delete(measurement_id)
    return Response(status_code=204)

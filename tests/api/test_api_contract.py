"""The OpenAPI document is a correct contract: it validates, every reference resolves, every body
has a schema, and every response a real server gives in the README flow has a declared status,
a declared media type and only declared fields (a strict reading of the schemas: no property
the document does not name)."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import httpx
import jsonschema
import pytest
from openapi_spec_validator import validate

from kinecal.api.contract import dangling_refs
from kinecal.api.openapi import openapi_document
from tests.support.bodies import (
    dh_table,
    measurement_body,
    perturbed_table,
    random_q_deg,
    simulate_points_mm,
)
from tests.support.server import Server, wait_terminal

ROOT = Path(__file__).resolve().parents[2]

#: Fields whose value is free-form by design (echoes of options the client chose, the stored
#: SI measurement set, the runner's own state, field-level error items): "Model.field".
FREE_FORM = {
    "PlanPublic.options",
    "JobPublic.options",
    "CalibrationResultPublic.options",
    "JobCreate.options",
    "RobotCreate.dh",
    "MeasurementPublic.data",
    "HealthPublic.database",
    "HealthPublic.runner",
    "HealthPublic.jobs",
    "JobError.errors",
    "RobustPosePublic.errors_mm",
    "CalibrationResultPublic.residual_model",  # its fitted state: arrays by model kind
    "JobPublic.residual_model",  # the ResidualModelCreate options as stored
    "VerdictReasonPublic.details",  # the numbers behind a verdict reason, units in the keys
    "JobPublic.error_model_options",
    "JobPublic.verdict_options",
    "ErrorModelOptionsCreate.marker_offsets",  # {marker: [x, y, z]}
    "ErrorModelOptionsCreate.marker_rotations_deg",  # {marker: [roll, pitch, yaw]}
    "PSOOptions.box",  # {parameter name or "<group>.<unit>": [low, high]}
    "PSOLMOptions.box",
}


@pytest.fixture(scope="module")
def document() -> dict[str, Any]:
    return openapi_document()


def test_the_document_validates_and_every_reference_resolves(document: dict[str, Any]) -> None:
    validate(copy.deepcopy(document))  # OpenAPI 3.1 (openapi-spec-validator)
    assert dangling_refs(document) == []
    committed = (ROOT / "openapi.yaml").read_text(encoding="utf-8")
    assert "#/components/schemas/MeasurementCreate" in committed
    assert "MeasurementCreate" in document["components"]["schemas"]


def test_every_body_has_a_schema(document: dict[str, Any]) -> None:
    for path, item in document["paths"].items():
        for method, op in item.items():
            for status, response in op["responses"].items():
                for media_type, content in (response.get("content") or {}).items():
                    assert content.get("schema"), (method, path, status, media_type)
                    if media_type in ("application/xml", "text/csv", "text/html"):
                        assert content["schema"] == {"type": "string"}
            if op.get("requestBody"):
                assert "400" in op["responses"] and "413" in op["responses"], (method, path)
    urdf = document["paths"]["/v1/jobs/{job_id}/urdf"]["get"]["responses"]["200"]["content"]
    assert list(urdf) == ["application/xml"]
    plan = document["paths"]["/v1/plans/{plan_id}"]["get"]["responses"]["200"]["content"]
    assert set(plan) == {"application/json", "text/csv"}
    csv = document["paths"]["/v1/plans/{plan_id}/csv"]["get"]["responses"]["200"]["content"]
    assert list(csv) == ["text/csv"]
    job = document["components"]["schemas"]["JobPublic"]["properties"]["result"]
    assert {"$ref": "#/components/schemas/CalibrationResultPublic"} in job["anyOf"]


def _free_form(document: dict[str, Any]) -> set[str]:
    found = set()
    for name, schema in document["components"]["schemas"].items():
        for field, prop in (schema.get("properties") or {}).items():
            for option in prop.get("anyOf", [prop]):
                if option.get("type") == "object" and not option.get("properties"):
                    if option.get("additionalProperties") not in (None, True, {}):
                        extra = option["additionalProperties"]
                        if "$ref" in extra or extra.get("properties"):
                            continue  # a typed map
                    found.add(f"{name}.{field}")
    return found


def test_only_the_listed_fields_are_free_form(document: dict[str, Any]) -> None:
    assert _free_form(document) <= FREE_FORM


def _strict(document: dict[str, Any]) -> dict[str, Any]:
    """The components with ``additionalProperties: false`` on every object with properties."""
    components = copy.deepcopy(document["components"])

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            if node.get("properties") is not None and "additionalProperties" not in node:
                node["additionalProperties"] = False
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(components)
    return components


class Checker:
    """Checks real responses against the operation that produced them."""

    def __init__(self, document: dict[str, Any]) -> None:
        self.document = document
        self.components = _strict(document)
        self.checked: set[tuple[str, str, str]] = set()

    def check(self, op_path: str, method: str, response: httpx.Response) -> httpx.Response:
        op = self.document["paths"][op_path][method]
        status = str(response.status_code)
        assert status in op["responses"], (method, op_path, status, response.text[:300])
        declared = op["responses"][status].get("content") or {}
        media_type = response.headers.get("content-type", "").split(";")[0].strip()
        if not response.content and not declared:
            self.checked.add((method, op_path, status))
            return response
        assert media_type in declared, (method, op_path, status, media_type, list(declared))
        schema = declared[media_type]["schema"]
        body: Any = response.text
        if media_type.endswith("json"):
            body = response.json()
        root = {**schema, "components": self.components}
        errors = sorted(
            jsonschema.Draft202012Validator(root).iter_errors(body), key=lambda e: list(e.path)
        )
        deepest = [
            max(e.context, key=lambda c: len(c.absolute_path)) if e.context else e for e in errors
        ]
        assert not errors, f"{method.upper()} {op_path} {status}: " + "; ".join(
            f"{list(e.absolute_path)}: {e.message[:200]}" for e in deepest[:5]
        )
        self.checked.add((method, op_path, status))
        return response


def test_every_response_of_the_flow_is_declared(tmp_path: Path, document: dict[str, Any]) -> None:
    checker = Checker(document)
    scrape = {"Authorization": "Bearer scrape-token-of-the-contract-test"}
    with (
        Server(
            tmp_path / "kinecal.db",
            workers=1,
            env={"KINECAL_METRICS_TOKEN": scrape["Authorization"].split()[1]},
        ) as server,
        httpx.Client(base_url=server.url, timeout=60.0) as client,
    ):
        c = checker.check
        c("/v1/health", "get", client.get("/v1/health"))
        c("/metrics", "get", httpx.get(f"{server.base_url}/metrics", headers=scrape))
        openmetrics = {**scrape, "Accept": "application/openmetrics-text; version=1.0.0"}
        c("/metrics", "get", httpx.get(f"{server.base_url}/metrics", headers=openmetrics))
        c("/metrics", "get", client.get("/metrics"))  # an API token: 401
        c("/v1/health/live", "get", client.get("/v1/health/live"))
        c("/v1/health/ready", "get", client.get("/v1/health/ready"))
        c("/v1/robots", "get", client.get("/v1/robots"))
        robot = c(
            "/v1/robots",
            "post",
            client.post("/v1/robots", json={"name": "arm", "dh": dh_table()}),
        ).json()["id"]
        c("/v1/robots", "post", client.post("/v1/robots", json={"name": "arm", "dh": dh_table()}))
        c("/v1/robots/{robot_id}", "get", client.get(f"/v1/robots/{robot}"))
        c("/v1/robots/{robot_id}", "get", client.get("/v1/robots/ur5"))
        c("/v1/robots/{robot_id}/urdf", "get", client.get(f"/v1/robots/{robot}/urdf"))
        c("/v1/robots/{robot_id}", "get", client.get("/v1/robots/nope"))
        plan = c(
            "/v1/robots/{robot_id}/plans",
            "post",
            client.post(
                f"/v1/robots/{robot}/plans",
                json={
                    "length_unit": "mm",
                    "angle_unit": "deg",
                    "points": 12,
                    "layers": 2,
                    "validation": 3,
                },
            ),
        ).json()
        assert "id" in plan, plan
        plan_id = plan["id"]
        c("/v1/plans/{plan_id}", "get", client.get(f"/v1/plans/{plan_id}"))
        c(
            "/v1/plans/{plan_id}",
            "get",
            client.get(f"/v1/plans/{plan_id}", headers={"Accept": "text/csv"}),
        )
        c("/v1/plans/{plan_id}/csv", "get", client.get(f"/v1/plans/{plan_id}/csv"))
        truth = perturbed_table(3)
        ids = []
        for seed, n in ((1, 30), (2, 10)):
            q = random_q_deg(n, seed=seed)
            body = measurement_body(q, simulate_points_mm(truth, q, sigma_mm=0.01, seed=seed))
            body["markers"] = ["smr1"]
            r = c(
                "/v1/robots/{robot_id}/measurements",
                "post",
                client.post(f"/v1/robots/{robot}/measurements", json=body),
            )
            ids.append(r.json()["id"])
        c("/v1/measurements/{measurement_id}", "get", client.get(f"/v1/measurements/{ids[0]}"))
        job_body = {
            "robot_id": robot,
            "measurement_id": ids[0],
            "validation_measurement_id": ids[1],
            "method": "lm",
            "robust": True,
            "compliance": {
                "joints": ["joint_2"],
                "payload": {"mass_kg": 3.0, "com_m": [0.0, 0.0, 0.05]},
            },
        }
        created = c("/v1/jobs", "post", client.post("/v1/jobs", json=job_body))
        assert created.status_code == 202, created.text
        job = created.json()["id"]
        c("/v1/jobs/{job_id}/urdf", "get", client.get(f"/v1/jobs/{job}/urdf"))  # 409 or 200
        done = wait_terminal(client, job, timeout=120)
        assert done["status"] == "succeeded", done["error"]
        c("/v1/jobs/{job_id}", "get", client.get(f"/v1/jobs/{job}"))
        c("/v1/jobs", "get", client.get("/v1/jobs"))
        c("/v1/jobs/{job_id}/urdf", "get", client.get(f"/v1/jobs/{job}/urdf"))
        c("/v1/jobs/{job_id}/dh", "get", client.get(f"/v1/jobs/{job}/dh"))
        offsets = "/v1/jobs/{job_id}/joint-offsets"
        c(offsets, "get", client.get(f"/v1/jobs/{job}/joint-offsets"))
        c(offsets, "get", client.get(f"/v1/jobs/{job}/joint-offsets?format=csv"))
        # not a UR arm: 409
        c("/v1/jobs/{job_id}/ur-kinematics", "get", client.get(f"/v1/jobs/{job}/ur-kinematics"))
        c("/v1/jobs/{job_id}/report", "get", client.get(f"/v1/jobs/{job}/report"))
        history = "/v1/robots/{robot_id}/calibrations"
        c(history, "get", client.get(f"/v1/robots/{robot}/calibrations"))
        c(history, "get", client.get(f"/v1/robots/{robot}/calibrations", params={"k": 0}))  # 422
        c(history, "get", client.get("/v1/robots/nope/calibrations"))  # 404
        c("/v1/jobs/{job_id}/cancel", "post", client.post(f"/v1/jobs/{job}/cancel"))  # 409
        c(
            "/v1/jobs",
            "post",
            client.post("/v1/jobs", content=b"\xff{", headers={"Content-Type": "application/json"}),
        )  # 400: not JSON
        c("/v1/jobs", "post", client.post("/v1/jobs", json={"robot_id": robot}))  # 422
        # 405: the Allow header names every method of the path
        r = client.delete("/v1/robots")
        assert r.status_code == 405 and r.headers["allow"] == "GET, POST", r.headers
        assert r.headers["content-type"].startswith("application/problem+json")
        r = client.put("/v1/jobs")
        assert r.status_code == 405 and r.headers["allow"] == "GET, POST", r.headers
        r = client.post(f"/v1/jobs/{job}/compensate", json={})  # an incomplete request
        c("/v1/jobs/{job_id}/compensate", "post", r)
        # tokens, then deletion (the job first: what a job uses is kept while it exists)
        token = c("/v1/tokens", "post", client.post("/v1/tokens", json={"role": "viewer"}))
        c("/v1/tokens", "get", client.get("/v1/tokens"))
        token_id = token.json()["id"]
        c("/v1/tokens/{token_id}", "delete", client.delete(f"/v1/tokens/{token_id}"))
        c("/v1/robots/{robot_id}", "delete", client.delete(f"/v1/robots/{robot}"))  # 409: used
        c("/v1/jobs/{job_id}", "delete", client.delete(f"/v1/jobs/{job}"))
        for measurement in ids:
            r = client.delete(f"/v1/measurements/{measurement}")
            c("/v1/measurements/{measurement_id}", "delete", r)
        c("/v1/plans/{plan_id}", "delete", client.delete(f"/v1/plans/{plan_id}"))
        c("/v1/robots/{robot_id}", "delete", client.delete(f"/v1/robots/{robot}"))
        c("/v1/robots/{robot_id}", "get", client.get(f"/v1/robots/{robot}"))  # 404
        c("/v1/jobs", "get", client.get("/v1/jobs", headers={"Authorization": ""}))  # 401
    exercised = {(m, p) for m, p, _ in checker.checked}
    operations = {(m, p) for p, item in document["paths"].items() for m in item}
    assert operations - exercised == set()  # every operation answered as documented
    assert ("post", "/v1/jobs", "400") in checker.checked

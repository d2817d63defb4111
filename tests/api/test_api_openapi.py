"""``openapi.yaml`` is generated from the app, committed, and kept fresh (drift test)."""

from __future__ import annotations

from pathlib import Path

import yaml

from kinecal.api.openapi import default_path, openapi_document, openapi_yaml

ROOT = Path(__file__).resolve().parents[2]

#: Operation ids are part of the public contract (generated clients use them): keep them stable.
OPERATION_IDS = {
    ("get", "/v1/health"): "get_health",
    ("get", "/v1/robots"): "list_robots",
    ("post", "/v1/robots"): "create_robot",
    ("get", "/v1/robots/{robot_id}"): "get_robot",
    ("get", "/v1/robots/{robot_id}/urdf"): "get_robot_urdf",
    ("post", "/v1/robots/{robot_id}/plans"): "create_plan",
    ("get", "/v1/plans/{plan_id}"): "get_plan",
    ("post", "/v1/robots/{robot_id}/measurements"): "create_measurement",
    ("get", "/v1/measurements/{measurement_id}"): "get_measurement",
    ("post", "/v1/jobs"): "create_job",
    ("get", "/v1/jobs"): "list_jobs",
    ("get", "/v1/jobs/{job_id}"): "get_job",
    ("post", "/v1/jobs/{job_id}/cancel"): "cancel_job",
    ("get", "/v1/jobs/{job_id}/urdf"): "get_job_urdf",
    ("get", "/v1/jobs/{job_id}/dh"): "get_job_dh",
    ("get", "/v1/jobs/{job_id}/ur-kinematics"): "get_job_ur_kinematics",
    ("get", "/v1/jobs/{job_id}/joint-offsets"): "get_job_joint_offsets",
}


def test_committed_openapi_is_fresh() -> None:
    assert default_path() == ROOT / "openapi.yaml"
    committed = (ROOT / "openapi.yaml").read_text(encoding="utf-8")
    assert committed == openapi_yaml(), (
        "openapi.yaml is stale: regenerate it with `kinecal openapi` and commit it"
    )


def test_operation_ids_are_stable_and_unique() -> None:
    document = yaml.safe_load((ROOT / "openapi.yaml").read_text(encoding="utf-8"))
    found = {
        (method, path): op["operationId"]
        for path, item in document["paths"].items()
        for method, op in item.items()
    }
    for key, op_id in OPERATION_IDS.items():
        assert found.get(key) == op_id, key
    assert len(set(found.values())) == len(found)


def test_errors_are_documented_as_problem_json() -> None:
    document = openapi_document()
    assert "Problem" in document["components"]["schemas"]
    for item in document["paths"].values():
        for op in item.values():
            errors = {s: r for s, r in op["responses"].items() if int(s) >= 400}
            assert "500" in errors
            for response in errors.values():
                assert list(response["content"]) == ["application/problem+json"]
    create = document["paths"]["/v1/robots/{robot_id}/measurements"]["post"]
    assert set(create["requestBody"]["content"]) == {
        "application/json",
        "text/csv",
        "multipart/form-data",
    }
    assert "413" in create["responses"]


def test_descriptions_are_user_facing_text() -> None:
    """No internal issue numbers, scenario names, paper equation/section/algorithm numbers or
    reStructuredText/Sphinx markup."""
    import re

    text = yaml.dump(openapi_document(), sort_keys=False, width=10_000)
    patterns = (r"\bissue\b", r"\bscenario\b", r"``", r":(class|func|meth|mod|attr):")
    jargon = (r"\beqs?\.? ?\(?\d", r"\bsection \d", r"\bAlgorithm \d", r"#\d", "§")
    for pattern in patterns + jargon:
        found = re.findall(rf".{{0,40}}{pattern}.{{0,40}}", text, flags=re.I)
        assert not found, (pattern, found[:3])

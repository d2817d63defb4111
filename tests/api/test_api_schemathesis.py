"""Schemathesis against a real server: every operation of the served OpenAPI document, then
sequences of calls that follow its links (stateful), with four checks on every response: no
server error (5xx), a status the operation documents, a media type it documents, a body its
schema accepts.

The run is bounded and reproducible: fixed seeds, deterministic generation, no shrinking, a few
examples per operation (about 450 requests in all, well under a minute and a half). The server is
seeded with a robot, two measurement sets, a plan and a succeeded job, and the generated ids are
replaced by those real ones part of the time (schemathesis dictionaries), so that the cases reach
the routes' logic rather than a 404; DELETE operations keep random ids (the stateful phase deletes
what it created itself).
"""

from __future__ import annotations

import collections
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import hypothesis
import pytest
import schemathesis
from hypothesis import HealthCheck, Phase
from hypothesis.errors import FlakyStrategyDefinition
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from tests.support.bodies import (
    dh_table,
    measurement_body,
    perturbed_table,
    random_q_deg,
    simulate_points_mm,
)
from tests.support.server import Server, wait_plan, wait_terminal

CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]
#: Generated cases per operation and phase (fuzzing; explicit examples come on top).
MAX_EXAMPLES = 10
#: Stateful scenarios and the longest chain of calls in one.
STATEFUL_SCENARIOS = 30
STATEFUL_STEPS = 6
SEED = 20261217
#: Requests made, by operation label ("POST /v1/jobs"); the last test checks the totals.
CALLS: collections.Counter[str] = collections.Counter()
STATEFUL_CALLS: collections.Counter[str] = collections.Counter()
#: Answers of the generated cases by (operation label, status).
ANSWERS: collections.Counter[tuple[str, int]] = collections.Counter()
#: Answers the seeded ids must have reached (the routes' logic, not only their 404s and 422s).
REACHED = [
    ("GET /v1/robots/{robot_id}", 200),
    ("GET /v1/plans/{plan_id}", 200),
    ("GET /v1/measurements/{measurement_id}", 200),
    ("GET /v1/jobs/{job_id}", 200),
    ("GET /v1/jobs/{job_id}/urdf", 200),
    ("GET /v1/jobs/{job_id}/report", 200),
    ("POST /v1/jobs/{job_id}/cancel", 409),
]


@dataclass(frozen=True)
class Seeded:
    """A running server and the ids of what was stored on it before the run."""

    server: Server
    robot_id: str
    measurement_id: str
    validation_id: str
    plan_id: str
    job_id: str


@pytest.fixture(scope="module")
def seeded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Seeded]:
    root: Path = tmp_path_factory.mktemp("schemathesis")
    server = Server(
        root / "kinecal.db",
        workers=1,
        env={
            # plans that are not done at once answer 202 and run (bounded) in the pool
            "KINECAL_PLAN_WAIT_S": "0.5",
            "KINECAL_PLAN_TIME_LIMIT_S": "10",
            "KINECAL_JOB_TIME_LIMIT_S": "20",
            "KINECAL_JOB_KILL_GRACE_S": "1",
        },
    )
    server.start()
    try:
        with server.client(timeout=120.0) as client:
            r = client.post("/v1/robots", json={"name": "arm", "dh": dh_table()})
            assert r.status_code == 201, r.text
            robot = r.json()["id"]
            truth = perturbed_table(3)
            ids = []
            for seed, n in ((1, 30), (2, 10)):
                q = random_q_deg(n, seed=seed)
                body = measurement_body(q, simulate_points_mm(truth, q, sigma_mm=0.01, seed=seed))
                r = client.post(f"/v1/robots/{robot}/measurements", json=body)
                assert r.status_code == 201, r.text
                ids.append(r.json()["id"])
            r = client.post(
                f"/v1/robots/{robot}/plans",
                json={"length_unit": "mm", "angle_unit": "deg", "points": 12, "layers": 2},
            )
            assert r.status_code in (201, 202), r.text
            plan = r.json()["id"]
            assert wait_plan(client, plan)["status"] == "succeeded"
            r = client.post(
                "/v1/jobs",
                json={
                    "robot_id": robot,
                    "measurement_id": ids[0],
                    "validation_measurement_id": ids[1],
                    "method": "lm",
                },
            )
            assert r.status_code == 202, r.text
            job = r.json()["id"]
            done = wait_terminal(client, job, timeout=120)
            assert done["status"] == "succeeded", done["error"]
        yield Seeded(server, robot, ids[0], ids[1], plan, job)
    finally:
        server.stop()
    log = server.log()
    assert "Traceback" not in log, log[-4000:]


def _config(seeded: Seeded) -> schemathesis.Config:
    s = seeded
    token = s.server.token
    assert token is not None
    real = {
        "robots": [s.robot_id, "ur3"],
        "measurements": [s.measurement_id, s.validation_id],
        "plans": [s.plan_id],
        "jobs": [s.job_id],
    }
    bindings = {
        "path.robot_id": "robots",
        "query.robot_id": "robots",
        "body.robot_id": "robots",
        "path.measurement_id": "measurements",
        "body.measurement_id": "measurements",
        "body.validation_measurement_id": "measurements",
        "path.plan_id": "plans",
        "path.job_id": "jobs",
    }
    return schemathesis.Config.from_dict(
        {
            "seed": SEED,
            "headers": {"Authorization": f"Bearer {token}"},
            "request-timeout": 60,
            "suppress-health-check": ["all"],
            "generation": {
                "mode": "all",  # schema-valid and schema-invalid data
                "max-examples": MAX_EXAMPLES,
                "deterministic": True,
                "no-shrink": True,
                "database": "none",
            },
            "phases": {"coverage": {"enabled": False}},
            "dictionaries": {name: {"values": values} for name, values in real.items()},
            "operations": [
                {
                    "exclude-method": "DELETE",
                    "parameters": {
                        key: {"dictionary": name, "probability": 0.7}
                        for key, name in bindings.items()
                    },
                }
            ],
        }
    )


@pytest.fixture(scope="module")
def api_schema(seeded: Seeded) -> Any:
    """The OpenAPI document as the server serves it."""
    return schemathesis.openapi.from_url(
        f"{seeded.server.base_url}/openapi.json", config=_config(seeded)
    )


schema = schemathesis.pytest.from_fixture("api_schema")


@pytest.fixture(autouse=True)
def _node_id_for_schemathesis(request: pytest.FixtureRequest) -> None:
    """Schemathesis' lazy schemas rename the test node per operation through the private
    ``_nodeid`` attribute, which pytest 9.2 no longer has: give it one (reporting only)."""
    if not hasattr(request.node, "_nodeid"):
        request.node._nodeid = request.node.nodeid


@schema.parametrize()
def test_every_operation(case: schemathesis.Case) -> None:
    response = case.call_and_validate(checks=CHECKS)
    CALLS[case.operation.label] += 1
    ANSWERS[case.operation.label, response.status_code] += 1


def test_stateful_sequences(api_schema: Any) -> None:
    """Chains of calls along the document's links: a created robot's id to its plans and
    measurements, a measurement set's id to a job, a job's id to its downloads and deletion.

    The server keeps its state across scenarios, so the same choices can meet another answer
    later (the second upload of a robot is a 200, not a 201) and Hypothesis stops with
    ``FlakyStrategyDefinition``: not a failure of the service (schemathesis' own runner treats it
    so too). The run then goes on under the next seed until the scenario budget is spent; a
    failed check is never absorbed (it is a ``FailureGroup`` or an ``AssertionError``)."""
    base = api_schema.as_state_machine()
    scenarios = [0]

    class Machine(base):  # type: ignore[misc,valid-type]
        def validate_response(self, response: Any, case: schemathesis.Case, **kwargs: Any) -> None:
            STATEFUL_CALLS[case.operation.label] += 1
            case.validate_response(response, checks=CHECKS, **kwargs)

        def teardown(self) -> None:
            scenarios[0] += 1
            super().teardown()

    for attempt in range(4):
        left = STATEFUL_SCENARIOS - scenarios[0]
        if left <= 0:
            break
        try:
            hypothesis.seed(SEED + attempt)(Machine).run(
                settings=hypothesis.settings(
                    max_examples=left,
                    stateful_step_count=STATEFUL_STEPS,
                    deadline=None,
                    database=None,
                    phases=[Phase.explicit, Phase.generate],
                    suppress_health_check=list(HealthCheck),
                )
            )
            break
        except FlakyStrategyDefinition:
            continue
    assert scenarios[0] >= STATEFUL_SCENARIOS // 2, scenarios
    assert sum(STATEFUL_CALLS.values()) >= STATEFUL_SCENARIOS * 2


#: Requests that once answered 500, as schemathesis cases (checked like the generated ones),
#: with the field the 422 must name: ``(operation, path parameters, query, body, loc)``.
FOUND = [
    (
        "POST /v1/robots/{robot_id}/plans",
        {"robot_id": "ur3"},
        None,
        {"length_unit": "mm", "angle_unit": "deg", "points": 12, "markers": [[1e140, 0, 0]]},
        ["body", "markers", 0],
    ),
    (
        "POST /v1/robots/{robot_id}/plans",
        {"robot_id": "ur3"},
        None,
        {"length_unit": "m", "angle_unit": "rad", "points": 12, "markers": [[0, 1e20, 0]]},
        ["body", "markers", 0],
    ),
    (
        "POST /v1/robots/{robot_id}/plans",
        {"robot_id": "ur3"},
        None,
        {"length_unit": "mm", "angle_unit": "deg", "points": 12, "centre": [1e140, 0, 0]},
        ["body", "centre"],
    ),
    ("GET /v1/jobs", {}, {"offset": 2**63}, None, ["query", "offset"]),
]


@pytest.mark.parametrize(("label", "path", "query", "body", "loc"), FOUND)
def test_former_server_errors_are_422_naming_the_field(
    api_schema: Any,
    seeded: Seeded,
    label: str,
    path: dict[str, str],
    query: dict[str, Any] | None,
    body: dict[str, Any] | None,
    loc: list[Any],
) -> None:
    method, route = label.split(" ", 1)
    operation = api_schema[route][method]
    kwargs: dict[str, Any] = {"path_parameters": path}
    if query is not None:
        kwargs["query"] = query
    if body is not None:
        kwargs["body"] = body
        kwargs["media_type"] = "application/json"
    case = operation.Case(**kwargs)
    response = case.call_and_validate(headers=seeded.server.headers, checks=CHECKS)
    assert response.status_code == 422, response.text
    problem = response.json()
    assert loc in [e["loc"] for e in problem["errors"]], problem
    if route.endswith("/plans"):
        assert " m " in problem["detail"] or problem["detail"].endswith(" m"), problem["detail"]


def test_the_run_was_bounded_and_reached_every_operation(api_schema: Any) -> None:
    """Runs last (file order): every operation got generated cases, the total stayed near the
    budget."""
    operations = {result.ok().label for result in api_schema.get_all_operations()}
    assert operations - set(CALLS) == set(), "run the whole module: some operations got no case"
    missing = [answer for answer in REACHED if not ANSWERS[answer]]
    assert not missing, (missing, ANSWERS)
    total = sum(CALLS.values()) + sum(STATEFUL_CALLS.values())
    print("schemathesis cases:", total)
    assert 400 <= total <= 800, (total, CALLS, STATEFUL_CALLS)

"""A Python client generated from ``openapi.yaml`` by a standard generator (openapi-python-client,
offline) runs the README's REST walkthrough against a real server: every response parses into
the generated types, undocumented statuses raise."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from tests.support.bodies import (
    dh_table,
    measurement_body,
    perturbed_table,
    random_q_deg,
    simulate_points_mm,
)
from tests.support.server import Server

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = "kinecal_generated_client"
#: The generator reads XML and YAML as text once told they are text (its documented
#: content_type_overrides); no formatter runs on the output (post_hooks: none).
CONFIG = (
    "content_type_overrides:\n  application/xml: text/plain\n  application/yaml: text/plain\n"
    "post_hooks: []\n"
)


def generate(out: Path) -> Any:
    config = out / "generator.yml"
    config.write_text(CONFIG)
    run = subprocess.run(
        [
            str(Path(sys.executable).with_name("openapi-python-client")),
            "generate",
            "--path",
            str(ROOT / "openapi.yaml"),
            "--meta",
            "none",
            "--output-path",
            str(out / PACKAGE),
            "--config",
            str(config),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    # the only part the generator cannot express: a text/csv request body (the JSON and
    # multipart forms of the same upload are generated)
    output = run.stdout + run.stderr
    warnings = [line for line in output.splitlines() if line.startswith("WARNING")]
    assert (
        "WARNING parsing POST /v1/robots/{robot_id}/measurements within measurements." in warnings
    )
    # every warning is a text/csv request body (the generator has no form for it)
    assert output.count("Unsupported content type text/csv") == len(warnings), output
    _work_around_the_d_field(out / PACKAGE / "models" / "dh_joint_public.py")
    sys.path.insert(0, str(out))
    return importlib.import_module(PACKAGE)


def _work_around_the_d_field(path: Path) -> None:
    """openapi-python-client 0.29 names the dict that ``from_dict`` reads ``d``, so a property
    named ``d`` (the DH link offset) overwrites it mid-parse. Rename that local variable (the
    output is otherwise used as generated); the assertion notices when a release fixes it."""
    text = path.read_text()
    assert 'd = d.pop("d")' in text, "the generator no longer shadows d: drop this work-around"
    text = text.replace("d = dict(src_dict)", "src = dict(src_dict)")
    text = re.sub(r"\bd\.pop\(", "src.pop(", text)
    text = text.replace(".additional_properties = d\n", ".additional_properties = src\n")
    path.write_text(text)


def _upload(api: Any, models: Any, client: Any, robot: str, n: int, seed: int) -> str:
    q = random_q_deg(n, seed=seed)
    body = measurement_body(q, simulate_points_mm(perturbed_table(3), q, sigma_mm=0.01, seed=seed))
    body["markers"] = ["smr1"]
    created = api.create_measurement.sync(
        robot, client=client, body=models.MeasurementCreate.from_dict(body)
    )
    assert isinstance(created, models.MeasurementPublic), created
    assert created.n_poses == n
    return str(created.id)


def test_a_generated_client_runs_the_readme_flow(tmp_path: Path) -> None:
    server = Server(tmp_path / "kinecal.db", workers=2)
    try:
        with ThreadPoolExecutor(1) as pool:
            starting = pool.submit(server.start)  # the server starts while the client is made
            package = generate(tmp_path)
        starting.result()
    except BaseException:
        server.stop()
        raise
    models = importlib.import_module(f"{PACKAGE}.models")
    ops = {
        "health": ["get_health_ready"],
        "robots": ["list_robots", "create_robot", "get_robot_urdf"],
        "plans": ["create_plan", "get_plan", "get_plan_csv"],
        "measurements": ["create_measurement"],
        "jobs": [
            "create_job",
            "get_job",
            "get_job_urdf",
            "get_job_dh",
            "get_job_report",
            "list_jobs",
        ],
    }
    for tag, names in ops.items():
        for name in names:
            importlib.import_module(f"{PACKAGE}.api.{tag}.{name}")
    health, robots, plans, measurements, jobs = (
        importlib.import_module(f"{PACKAGE}.api.{tag}") for tag in ops
    )
    try:
        try:
            assert server.token
            client = package.AuthenticatedClient(
                base_url=server.base_url, token=server.token, raise_on_unexpected_status=True
            ).with_timeout(__import__("httpx").Timeout(60.0))
            ready = health.get_health_ready.sync(client=client)
            assert ready.status == "ready"
            listed = robots.list_robots.sync(client=client)
            assert "space-manipulator" in [r.id for r in listed.items]
            # 1. the robot as a DH table
            robot = robots.create_robot.sync(
                client=client,
                body=models.RobotCreate.from_dict({"name": "my-arm", "dh": dh_table()}),
            )
            assert isinstance(robot, models.RobotPublic), robot
            assert robot.n_dof == 6 and isinstance(robot.dh, models.DHTablePublic)
            assert robot.dh.convention == "modified" and robot.dh.joints[1].d == -128
            urdf = robots.get_robot_urdf.sync(robot.id, client=client)
            assert isinstance(urdf, str) and "<robot" in urdf
            # 2. a plan: JSON and CSV
            plan = plans.create_plan.sync(
                robot.id,
                client=client,
                body=models.PlanCreate.from_dict(
                    {
                        "length_unit": "mm",
                        "angle_unit": "deg",
                        "points": 45,
                        "layers": 4,
                        "r_min": 270,
                        "r_max": 850,
                        "attenuation": 0.7,
                        "validation": 10,
                        "seed": 0,
                    }
                ),
            )
            assert isinstance(plan, models.PlanPublic), plan
            got = plans.get_plan.sync(plan.id, client=client)
            assert len(got.poses) == len(plan.poses) and got.summary.identifiability.rank > 0
            csv = plans.get_plan_csv.sync(plan.id, client=client)
            assert isinstance(csv, str) and csv.startswith("pose_id,joint_1")
            # 3. measurements (JSON; units in the body)
            train = _upload(measurements, models, client, robot.id, 45, seed=1)
            valid = _upload(measurements, models, client, robot.id, 10, seed=2)
            refused = measurements.create_measurement.sync(
                robot.id,
                client=client,
                body=models.MeasurementCreate.from_dict(
                    {
                        "angle_unit": "deg",
                        "length_unit": "mm",
                        "frame": "base",
                        "poses": [{"id": "p1", "q": [0.0] * 5, "points": [[0.0, 0.0, 0.0]]}],
                    }
                ),
            )
            assert isinstance(refused, models.Problem) and refused.status == 422
            # 4. the job, polled until it ends
            job = jobs.create_job.sync(
                client=client,
                body=models.JobCreate.from_dict(
                    {
                        "robot_id": robot.id,
                        "measurement_id": train,
                        "validation_measurement_id": valid,
                        "method": "pso-lm",
                        "seed": 0,
                    }
                ),
            )
            assert isinstance(job, models.JobPublic), job
            deadline = time.monotonic() + 180
            while (doc := jobs.get_job.sync(job.id, client=client)).status not in (
                "succeeded",
                "failed",
                "canceled",
            ):
                assert time.monotonic() < deadline, doc
                time.sleep(0.2)
            assert doc.status == "succeeded", doc.error
            result = doc.result
            assert isinstance(result, models.CalibrationResultPublic)
            after = result.statistics.validation.after.mean_mm
            assert after < result.statistics.validation.before.mean_mm and after < 0.1
            assert result.export_check.passed is True
            assert len(result.parameters) > 0 and result.parameters[0].unit in ("deg", "mm")
            # 5. the corrected robot: URDF, DH table, report
            corrected = jobs.get_job_urdf.sync(job.id, client=client)
            assert isinstance(corrected, str)
            assert pin.buildModelFromXML(corrected).nq == 6
            table = jobs.get_job_dh.sync(job.id, client=client)
            assert isinstance(table, models.DHTablePublic) and len(table.joints) == 6
            assert np.isfinite(table.joints[1].d)
            report = jobs.get_job_report.sync(job.id, client=client)
            assert isinstance(report, str) and "<html" in report.lower()
            listed_jobs = jobs.list_jobs.sync(client=client)
            assert job.id in [j.id for j in listed_jobs.items]
        finally:
            server.stop()
    finally:
        sys.path.remove(str(tmp_path))
        for name in [m for m in sys.modules if m.split(".")[0] == PACKAGE]:
            del sys.modules[name]

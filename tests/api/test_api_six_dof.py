"""6-DoF measurement sets (a point and the orientation of each marker's frame) through the REST
API of a real server process: CSV and JSON uploads keep the orientations (summary, stored set,
CSV download), a job identifies the marker frame's rotation from them, and bad orientation
input is a 422 naming line and column (or the document place) that stores nothing."""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pinocchio as pin
import pytest

from kinecal.calib.data.readers import read_kinecal_csv
from kinecal.calib.robot import registry as robots
from kinecal.calib.robot.transforms import matrix_rpy
from kinecal.evaluation.simulate import perturb_model, simulate
from tests.support.server import Server, wait_terminal

ROBOT = "abb-irb120"
UNITS = {"angle_unit": "deg", "length_unit": "mm", "frame": "base"}
CSV = {"content-type": "text/csv"}


def six_dof_csv(n: int = 24, seed: int = 2) -> str:
    """A perturbed IRB 120 measured by a 6-DoF probe 50 mm off the flange, its frame turned
    (0.1, -0.2, 0.3) rad in the tool frame; mm and degrees."""
    rng = np.random.default_rng(seed)
    model = robots.load(ROBOT)
    truth = perturb_model(model, rng, length_error=0.5e-3, angle_error=math.radians(0.1))
    ms = simulate(
        truth, model.random_configurations(n, rng), rng=rng, sigma=1e-5,
        markers={"probe": [0.0, 0.0, 0.05]}, orientation_sigma=math.radians(0.01),
        marker_rotations=[[0.1, -0.2, 0.3]],
    ).measurements  # fmt: skip
    return ms.to_csv(length_unit="mm", angle_unit="deg")


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Any:
    db = tmp_path_factory.mktemp("six-dof") / "kinecal.db"
    with Server(db, workers=1) as server:
        yield httpx.Client(base_url=server.url, timeout=30), db


def stored_sets(db: Path) -> int:
    with sqlite3.connect(db) as con:
        count: int = con.execute("SELECT count(*) FROM measurements").fetchone()[0]
    return count


def test_csv_upload_keeps_orientations_and_a_job_uses_them(service: Any) -> None:
    client, _db = service
    text = six_dof_csv()
    assert "probe_qw" in text.splitlines()[0]
    r = client.post(f"/v1/robots/{ROBOT}/measurements", params=UNITS, content=text, headers=CSV)
    assert r.status_code == 201, r.text
    summary = r.json()
    assert summary["n_poses"] == 24 and summary["n_orientations"] == 24
    assert summary["sigma_rotation_unit"] == "rad"
    model = robots.load(ROBOT)
    local = read_kinecal_csv(text, joint_names=model.joint_names, **UNITS, joint_kinds=model.kinds)
    assert summary["sha256"] == local.sha256()
    stored = client.get(f"/v1/measurements/{summary['id']}").json()
    assert stored["data"]["sigma_rotation"][0] == [pytest.approx(math.radians(0.01))]
    assert len(stored["data"]["orientations"][0][0]) == 4
    down = client.get(
        f"/v1/measurements/{summary['id']}",
        params={"angle_unit": "deg", "length_unit": "mm"},
        headers={"accept": "text/csv"},
    )
    assert down.status_code == 200 and "probe_qw" in down.text and "sigma_rot_deg" in down.text

    r = client.post(
        "/v1/jobs", json={"robot_id": ROBOT, "measurement_id": summary["id"], "method": "lm"}
    )
    assert r.status_code == 202, r.text
    job = wait_terminal(client, r.json()["id"], timeout=120)
    assert job["status"] == "succeeded", job["error"]
    params = {p["name"]: p for p in job["result"]["parameters"]}
    assert {"probe.rx", "probe.ry", "probe.rz"} <= params.keys()
    assert all(params[f"probe.r{a}"]["estimated"] for a in "xyz")
    assert params["probe.rx"]["unit"] == "deg"
    assert job["result"]["statistics"]["train"]["after"]["mean_mm"] < 0.05
    rot = job["result"]["rotation_statistics"]["train"]
    assert rot["after"]["mean_deg"] < 0.03 < rot["before"]["mean_deg"]

    # the probe's pose on the flange known: held at the given offset and rotation (rpy deg)
    rpy_deg = [math.degrees(v) for v in matrix_rpy(pin.exp3(np.array([0.1, -0.2, 0.3])))]
    options = {
        "markers": False, "marker_offsets": {"probe": [0, 0, 50]}, "length_unit": "mm",
        "marker_rotations_deg": {"probe": rpy_deg},
    }  # fmt: skip
    r = client.post(
        "/v1/jobs",
        json={"robot_id": ROBOT, "measurement_id": summary["id"], "method": "lm",
              "error_model_options": options},
    )  # fmt: skip
    assert r.status_code == 202, r.text
    held = wait_terminal(client, r.json()["id"], timeout=120)
    assert held["status"] == "succeeded", held["error"]
    names = {p["name"] for p in held["result"]["parameters"]}
    assert not names & {"probe.x", "probe.rx"}
    assert held["result"]["verdict"]["status"] == "accepted", held["result"]["verdict"]
    got = held["result"]["marker_rotations"]["probe"]["rpy_deg"]
    np.testing.assert_allclose(got, rpy_deg, atol=1e-9)
    assert held["error_model_options"]["marker_rotations_rpy_rad"]["probe"] == pytest.approx(
        [math.radians(v) for v in rpy_deg]
    )
    bad = {**options, "marker_rotations_deg": {"nosuch": [0, 0, 0]}}
    r = client.post(
        "/v1/jobs",
        json={"robot_id": ROBOT, "measurement_id": summary["id"], "method": "lm",
              "error_model_options": bad},
    )  # fmt: skip
    assert r.status_code == 422 and "nosuch" in r.text, r.text  # checked before it is queued


def test_json_upload_with_orientations(service: Any) -> None:
    client, _db = service
    half = math.sqrt(0.5)
    body = {
        **UNITS,
        "markers": ["A", "B"],
        "poses": [
            {
                "id": f"p{i}",
                "q": [0, 10 + i, 20, 30, 40, 50],
                "points": [[400, -80 + i, 300], [420, -80 + i, 310]],
                "sigma_mm": 0.01,
                "orientations": [{"quaternion": [half, 0, 0, half]}, {"rpy_deg": [0, 0, 90]}]
                if i != 1
                else [None, {"rpy_rad": [0, 0, math.pi / 2]}],
                "sigma_rot_deg": 0.05,
            }
            for i in range(3)
        ],
    }
    r = client.post(f"/v1/robots/{ROBOT}/measurements", json=body)
    assert r.status_code == 201, r.text
    assert r.json()["n_orientations"] == 5 and r.json()["sigma_rotation_unit"] == "rad"
    data = client.get(f"/v1/measurements/{r.json()['id']}").json()["data"]
    assert data["orientations"][1][0] is None
    assert data["orientations"][1][1] == pytest.approx([half, 0, 0, half])
    # a set of points says so
    plain = {**body, "poses": [{k: v for k, v in p.items() if "orient" not in k and
                                "rot" not in k} for p in body["poses"]]}  # fmt: skip
    r = client.post(f"/v1/robots/{ROBOT}/measurements", json=plain)
    assert r.status_code == 201, r.text
    assert r.json()["n_orientations"] == 0 and r.json()["sigma_rotation_unit"] is None


def _problem(r: httpx.Response, loc: list[Any], word: str) -> None:
    assert r.status_code == 422, r.text
    body = r.json()
    assert any(e["loc"] == loc for e in body["errors"]), body
    assert word in body["detail"] + " ".join(e["msg"] for e in body["errors"]), body


def test_bad_orientations_are_422s_naming_the_place_and_store_nothing(service: Any) -> None:
    client, db = service
    before = stored_sets(db)
    url = f"/v1/robots/{ROBOT}/measurements"
    head = (
        "joint_1,joint_2,joint_3,joint_4,joint_5,joint_6,x,y,z,sigma_mm,qw,qx,qy,qz,sigma_rot_deg"
    )
    good = "0,10,20,30,40,50,400,-80,300,0.01,1,0,0,0,0.05"
    cases = [
        (f"{head}\n{good}\n0,10,20,30,40,51,400,-80,300,0.01,0.9,0,0,0,0.05\n",
         ["body", "line", 3, "qw"], "norm"),
        (f"{head}\n{good}\n0,10,20,30,40,51,400,-80,300,0.01,1,0,,0,0.05\n",
         ["body", "line", 3, "qy"], "empty cell"),
        (head.replace(",sigma_rot_deg", "") + "\n" + good.rsplit(",", 1)[0] + "\n",
         ["body", "line", 1, "sigma_rot_deg"], "missing: sigma_rot_deg"),
        (head.replace(",qz", "") + "\n" + good.replace(",0,0.05", ",0.05") + "\n",
         ["body", "line", 1, "qz"], "'qz' missing"),
        (head.replace("qw,qx,qy,qz", "qw,qx,qy,qz,roll_deg,pitch_deg,yaw_deg") + "\n"
         + good.replace(",0.05", ",0,0,0,0.05") + "\n",
         ["body", "line", 1, "roll_deg"], "both quaternion"),
    ]  # fmt: skip
    for text, loc, word in cases:
        _problem(client.post(url, params=UNITS, content=text, headers=CSV), loc, word)
    pose = {"id": "p1", "q": [0, 10, 20, 30, 40, 50], "points": [[400, -80, 300]]}
    both = {"quaternion": [1, 0, 0, 0], "rpy_deg": [0, 0, 0]}
    bodies = [
        ({**pose, "sigma_mm": 0.01, "orientations": [both], "sigma_rot_deg": 0.1},
         ["body", "poses", 0, "orientations", 0], "exactly one"),
        ({**pose, "orientations": [{"quaternion": [1, 0, 0, 0]}], "sigma_rot_deg": 0.1},
         ["body", "poses", 0, "sigma_mm"], "sigma_mm"),
        ({**pose, "sigma_mm": 0.01, "orientations": [{"quaternion": [1, 0, 0, 0]}]},
         ["body", "poses", 0, "sigma_rot_deg"], "sigma_rot_deg"),
    ]  # fmt: skip
    for p, loc, word in bodies:
        _problem(client.post(url, json={**UNITS, "poses": [p]}), loc, word)
    assert stored_sets(db) == before

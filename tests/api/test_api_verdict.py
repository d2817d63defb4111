"""Acceptance through a real server: a corrected model you can hand to a controller.

* marker at tool0, ``markers: false``: the downloaded URDF's tool0 is within 1.5x the oracle
  validation error of the truth (space-manipulator, 45 + 10 poses, sigma 0.01 mm);
* the unit and frame mix-ups (degrees declared as rad, mm declared as m, tracker data declared
  ``frame=base``) end ``succeeded`` with ``verdict: rejected`` and a reason naming the likely
  mistake; their URDF and DH downloads are 409 unless ``accept_suspect=true``; the correct job on
  the same data is accepted;
* error model options: unknown keys and offsets without a unit are 422 naming the key; the final
  progress shows the last iteration and cost.
"""

from __future__ import annotations

import math
from typing import Any

import httpx
import numpy as np
import pytest

from kinecal.calib.data.readers import read_kinecal_csv
from tests.support.scenarios import tool0_errors, verdict_campaign
from tests.support.server import Server, wait_terminal

SIGMA = 1e-5  # m: 0.01 mm
ROBOT = "space-manipulator"


@pytest.fixture(scope="module")
def campaign() -> dict[str, Any]:
    """The paper's truth (Table 3) measured with a reflector at tool0, base and tracker frame."""
    c = verdict_campaign(SIGMA)
    csv = {n: ms.to_csv(length_unit="mm", angle_unit="deg") for n, ms in c["sets"].items()}
    return {**c, "csv": csv}


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Any:
    db = tmp_path_factory.mktemp("verdict") / "kinecal.db"
    with Server(db, workers=2) as srv, httpx.Client(base_url=srv.url, timeout=60) as c:
        yield c


def upload(client: httpx.Client, text: str, *, angle: str, length: str, frame: str) -> dict:
    r = client.post(
        f"/v1/robots/{ROBOT}/measurements",
        params={"angle_unit": angle, "length_unit": length, "frame": frame},
        content=text,
        headers={"Content-Type": "text/csv"},
    )
    assert r.status_code in (200, 201), r.text
    body: dict[str, Any] = r.json()
    return body


def run(client: httpx.Client, train: str, val: str | None, **extra: Any) -> dict[str, Any]:
    body = {"robot_id": ROBOT, "measurement_id": train, "method": "lm", "seed": 0, **extra}
    if val is not None:
        body["validation_measurement_id"] = val
    r = client.post("/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    return wait_terminal(client, r.json()["id"], timeout=120)


def test_marker_at_tool0_held_gives_tool0_within_the_noise(client, campaign, capsys):
    units = {"angle": "deg", "length": "mm", "frame": "base"}
    train = upload(client, campaign["csv"]["train"], **units)["id"]
    val = upload(client, campaign["csv"]["val"], **units)["id"]
    job = run(client, train, val, error_model_options={"markers": False})
    assert job["status"] == "succeeded", job["error"]
    assert job["error_model_options"]["markers"] is False
    assert job["result"]["verdict"] == {"status": "accepted", "reasons": []}
    assert job["result"]["flange"]["undetermined_translations"] == []  # the position is known
    r = client.get(f"/v1/jobs/{job['id']}/urdf")
    assert r.status_code == 200 and r.headers["kinecal-verdict"] == "accepted"
    to_truth, to_measured, oracle = tool0_errors(r.text, campaign)
    with capsys.disabled():
        print(
            f"\nREST markers:false: tool0 vs truth {to_truth * 1e3:.4f} mm, vs validation "
            f"{to_measured * 1e3:.4f} mm, oracle {oracle * 1e3:.4f} mm"
        )
    assert to_truth <= 1.5 * oracle
    assert to_measured <= 1.5 * oracle
    # the final progress is the solver's last iteration and cost, not a reset
    progress = job["progress"]
    assert progress["phase"] == "done" and progress["iteration"] >= 1
    assert progress["cost"] is not None and progress["cost"] >= 0
    # parameters the data cannot determine have no identified value, the used value apart
    theta6 = next(p for p in job["result"]["parameters"] if p["name"] == "theta6")
    assert theta6["identifiable"] is False and theta6["identified"] is None
    assert theta6["value"] == pytest.approx(theta6["nominal"])


@pytest.mark.parametrize(
    ("mistake", "units", "code"),
    [
        ("degrees declared as rad", ("rad", "mm", "base"), "angles-look-like-degrees"),
        ("mm declared as m", ("deg", "m", "base"), "lengths-look-like-millimetres"),
        ("tracker data declared base", ("deg", "mm", "base"), "frame-looks-like-tracker"),
    ],
)
def test_mix_ups_are_rejected_and_not_exported(client, campaign, mistake, units, code):
    angle, length, frame = units
    hint = {"angles": "angle_unit=deg", "lengths": "length_unit=mm", "frame": "frame=tracker"}
    names = ("tracker", "tval") if mistake.startswith("tracker") else ("train", "val")
    up = upload(client, campaign["csv"][names[0]], angle=angle, length=length, frame=frame)
    if code != "frame-looks-like-tracker":  # the upload already says what looks wrong
        assert any(hint[code.split("-")[0]] in w for w in up["warnings"]), up["warnings"]
    val = upload(client, campaign["csv"][names[1]], angle=angle, length=length, frame=frame)
    job = run(client, up["id"], val["id"])
    assert job["status"] == "succeeded", job["error"]  # a verdict, not a failure
    verdict = job["result"]["verdict"]
    assert verdict["status"] == "rejected", verdict
    assert code in [r["code"] for r in verdict["reasons"]]
    assert hint[code.split("-")[0]] in verdict["reasons"][0]["message"]
    for what in ("urdf", "dh"):
        refused = client.get(f"/v1/jobs/{job['id']}/{what}")
        assert refused.status_code == 409, refused.text
        problem = refused.json()
        assert problem["type"].endswith("verdict-rejected")
        assert (
            "accept_suspect" in problem["detail"] and hint[code.split("-")[0]] in problem["detail"]
        )
        assert code in [e.get("code") for e in problem["errors"]]
        forced = client.get(f"/v1/jobs/{job['id']}/{what}", params={"accept_suspect": "true"})
        assert forced.status_code == 200
    assert (
        client.get(f"/v1/jobs/{job['id']}/urdf?accept_suspect=true").headers["kinecal-verdict"]
        == "rejected"
    )
    report = client.get(f"/v1/jobs/{job['id']}/report")
    assert report.status_code == 200 and "id='verdict-status'>rejected<" in report.text


def test_the_same_data_declared_right_is_accepted(client, campaign):
    units = {"angle": "deg", "length": "mm"}
    for names, frame in ((("train", "val"), "base"), (("tracker", "tval"), "tracker")):
        train = upload(client, campaign["csv"][names[0]], frame=frame, **units)
        assert train["warnings"] == []
        val = upload(client, campaign["csv"][names[1]], frame=frame, **units)
        job = run(client, train["id"], val["id"])
        assert job["status"] == "succeeded"
        assert job["result"]["verdict"]["status"] == "accepted", job["result"]["verdict"]
        urdf = client.get(f"/v1/jobs/{job['id']}/urdf")
        assert urdf.status_code == 200
        # markers free (the default): the job says tool0's z is not determined, and why
        flange = job["result"]["flange"]
        assert (
            flange["determined"] is False and [0.0, 0.0, 1.0] in flange["undetermined_translations"]
        )
        assert (
            "marker.z + d6" in flange["combinations"]
            and "markers false" in flange["recommendation"]
        )
        assert "<!-- kinecal: tool0's position along its z axis" in urdf.text
        assert '<link name="marker"/>' in urdf.text  # the measured marker frame beside it
        report = client.get(f"/v1/jobs/{job['id']}/report").text
        assert "id='flange-status'>partly nominal<" in report


def test_error_model_options_are_checked_at_the_door(client, campaign):
    train = upload(client, campaign["csv"]["train"], angle="deg", length="mm", frame="base")
    base = {"robot_id": ROBOT, "measurement_id": train["id"], "method": "lm"}
    r = client.post("/v1/jobs", json={**base, "error_model_options": {"markerz": False}})
    assert r.status_code == 422
    assert ["body", "error_model_options", "markerz"] in [e["loc"] for e in r.json()["errors"]]
    r = client.post(
        "/v1/jobs",
        json={
            **base,
            "error_model_options": {"markers": False, "marker_offsets": {"marker": [0, 0, 1]}},
        },
    )
    assert r.status_code == 422 and "length_unit" in r.text
    r = client.post("/v1/jobs", json={**base, "error_model_options": {"fixed": ["nope*"]}})
    assert r.status_code == 422 and "nope" in r.text
    r = client.post("/v1/jobs", json={**base, "verdict_options": {"residual_suspect": 50}})
    assert r.status_code == 422 and "residual_suspect" in r.text
    r = client.post("/v1/jobs", json={**base, "verdict_options": {"max_correction": 1}})
    assert r.status_code == 422
    # held offsets in the job's unit: a marker 10 mm off tool0 along z, declared in mm
    job = run(
        client,
        train["id"],
        None,
        error_model_options={
            "markers": False,
            "marker_offsets": {"marker": [0, 0, 10]},
            "length_unit": "mm",
            "fixed": ["d1"],
        },
    )
    assert job["status"] == "succeeded"
    assert job["error_model_options"]["marker_offsets"] == {"marker": [0.0, 0.0, 0.01]}
    params = {p["name"]: p for p in job["result"]["parameters"]}
    assert params["d1"]["estimated"] is False and params["d1"]["identified"] is None
    # the 10 mm the data do not have goes into d6 (a wrong known offset): the verdict sees it
    assert abs(params["d6"]["delta"]) == pytest.approx(10.0, abs=0.5)
    assert "correction-too-large" not in [r["code"] for r in job["result"]["verdict"]["reasons"]]


def test_upload_with_impossible_joint_values_is_refused(client, campaign):
    ms = read_kinecal_csv(
        campaign["csv"]["train"],
        joint_names=campaign["nominal"].joint_names,
        angle_unit="deg",
        length_unit="mm",
        frame="base",
    )
    q = np.array(ms.q)

    def upload_with_joint_2(deg: float) -> httpx.Response:
        q[2, 1] = math.radians(deg)
        r = client.post(
            f"/v1/robots/{ROBOT}/measurements",
            params={"angle_unit": "deg", "length_unit": "mm", "frame": "base"},
            content=ms.replaced(q=q).to_csv(length_unit="mm", angle_unit="deg"),
            headers={"Content-Type": "text/csv"},
        )
        assert r.status_code == 422, r.text
        assert r.json()["errors"][0]["loc"] == ["body", "pose", ms.pose_ids[2], "joint_2"]
        return r

    upload_with_joint_2(40000.0)  # 698 rad: outside the limits read as rad and as deg
    # declared deg, 15x outside the limits: not "degrees declared as rad", refused
    r = upload_with_joint_2(2745.0)
    assert "2745°" in r.text and "angle_unit=deg" not in r.text
    # missing units: all named at once
    r = client.post(
        f"/v1/robots/{ROBOT}/measurements",
        content=campaign["csv"]["train"],
        headers={"Content-Type": "text/csv"},
    )
    assert r.status_code == 422
    locs = [e["loc"] for e in r.json()["errors"]]
    assert ["query", "angle_unit"] in locs and ["query", "length_unit"] in locs
    assert ["query", "frame"] in locs


def test_corrected_models_carry_the_uploaded_robots_name(client, campaign):
    from tests.support.bodies import dh_table

    r = client.post("/v1/robots", json={"name": "cell-7-arm", "dh": dh_table()})
    assert r.status_code in (200, 201), r.text
    robot = r.json()["id"]
    ids = []
    for name in ("train", "val"):
        up = client.post(
            f"/v1/robots/{robot}/measurements",
            params={"angle_unit": "deg", "length_unit": "mm", "frame": "base"},
            content=campaign["csv"][name],
            headers={"Content-Type": "text/csv"},
        )
        assert up.status_code in (200, 201), up.text
        ids.append(up.json()["id"])
    body = {"robot_id": robot, "measurement_id": ids[0], "validation_measurement_id": ids[1]}
    r = client.post("/v1/jobs", json={**body, "method": "lm"})
    assert r.status_code == 202, r.text
    job = wait_terminal(client, r.json()["id"], timeout=120)
    assert job["status"] == "succeeded", job["error"]
    assert '<robot name="cell-7-arm"' in client.get(f"/v1/jobs/{job['id']}/urdf").text
    assert client.get(f"/v1/jobs/{job['id']}/dh").json()["name"] == "cell-7-arm"

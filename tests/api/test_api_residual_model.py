"""The learned residual model through the REST API, against a real server process.

Hidden truth: a UR10 whose shoulder and elbow carry a periodic joint error (tests.support
.nongeometric), 200 training and 100 validation poses uploaded as CSV. A job with
``"residual_model"`` fits it after the geometry: used (cross-validation finds it better), stored
with the result (explicit coefficients), reported in ``statistics.validation.compensated``, and
applied by ``POST /v1/jobs/{id}/compensate``: the compensated program lands closer on the true
arm than the geometric compensation. The same option on clean data falls back, saying so; bad
options are 422 naming the field; the corrected URDF stays geometric.
"""

from __future__ import annotations

from typing import Any

import httpx
import numpy as np
import pytest

from kinecal.calib.identify.residual_model import FALLBACK
from tests.support.nongeometric import HOME, campaign
from tests.support.server import Server, wait_terminal

ROBOT = "ur10"
UNITS = "angle_unit=rad&length_unit=m&frame=base"


def _upload(client: httpx.Client, ms: Any) -> str:
    text = ms.to_csv(length_unit="m", angle_unit="rad")
    r = client.post(
        f"/v1/robots/{ROBOT}/measurements?{UNITS}",
        content=text,
        headers={"Content-Type": "text/csv"},
    )
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def _submit(client: httpx.Client, train: str, val: str, **extra: Any) -> str:
    body = {
        "robot_id": ROBOT,
        "measurement_id": train,
        "validation_measurement_id": val,
        "method": "lm",
        "robust": False,
        "compliance": {"joints": []},
        **extra,
    }
    r = client.post("/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    return str(r.json()["id"])


def _succeeded(client: httpx.Client, job_id: str) -> dict[str, Any]:
    job = wait_terminal(client, job_id, timeout=300)
    assert job["status"] == "succeeded", job["error"]
    return job


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Any:
    c = campaign()
    clean = campaign(amplitude_rad=0.0, n_train=120, n_val=40, seed=4)
    with Server(tmp_path_factory.mktemp("residual") / "kinecal.db", workers=2) as server:
        client = httpx.Client(base_url=server.url, timeout=120)
        ids = [_upload(client, ms) for ms in (c.train, c.validation, clean.train, clean.validation)]
        # the three jobs at once: the two workers run them side by side
        jobs = [
            _submit(client, ids[0], ids[1]),
            _submit(client, ids[0], ids[1], residual_model="kernel-ridge"),
            _submit(client, ids[2], ids[3], residual_model={"kind": "gp", "folds": 4, "seed": 2}),
        ]
        geometric, learned, declined = (_succeeded(client, job) for job in jobs)
        yield {
            "client": client,
            "campaign": c,
            "ids": ids,
            "geometric": geometric,
            "learned": learned,
            "declined": declined,
        }
        client.close()


def test_job_reports_the_residual_model_apart(service: dict) -> None:
    job, geo = service["learned"], service["geometric"]
    assert job["residual_model"] == {"kind": "kernel-ridge", "folds": 5, "seed": 0,
                                     "features": "joints", "min_improvement": 0.01}  # fmt: skip
    rm = job["result"]["residual_model"]
    assert rm["used"] is True and "residual model used" in rm["reason"]
    cv = rm["cross_validation"]
    assert cv["model_mean_mm"] < cv["geometric_mean_mm"]
    assert rm["state"]["X"] and len(rm["state"]["dual"]) == len(rm["training_poses"])
    assert "URDF" in rm["note"] and "geometric" in rm["note"]
    val = job["result"]["statistics"]["validation"]
    assert set(val["compensated"]) == set(val["after"])
    assert val["compensated"]["mean_mm"] < 0.5 * val["after"]["mean_mm"]
    # the geometry is the plain job's: the same URDF
    client = service["client"]
    urdf = client.get(f"/v1/jobs/{job['id']}/urdf").text
    assert urdf == client.get(f"/v1/jobs/{geo['id']}/urdf").text
    assert geo["residual_model"] is None and "residual_model" not in geo["result"]


def test_clean_data_falls_back_with_the_reason(service: dict) -> None:
    job = service["declined"]
    assert job["residual_model"]["folds"] == 4
    rm = job["result"]["residual_model"]
    assert rm["used"] is False and rm["reason"].startswith(FALLBACK) and rm["state"] is None
    val = job["result"]["statistics"]["validation"]
    assert val["compensated"] == val["after"]
    r = service["client"].post(
        f"/v1/jobs/{job['id']}/compensate",
        json={"length_unit": "m", "angle_unit": "rad", "orientation": False,
              "targets": [{"joints": HOME.tolist()}]},
    )  # fmt: skip
    assert r.status_code == 200, r.text
    assert r.json()["residual_model"] is None
    assert r.json()["items"][0]["learned_correction"] is None


def test_compensation_accounts_for_the_learned_residual(service: dict) -> None:
    c, client = service["campaign"], service["client"]
    rng = np.random.default_rng(7)
    prog = HOME + rng.uniform(-0.8, 0.8, (60, 6))
    points = np.asarray(c.nominal.positions(prog))
    body = {
        "length_unit": "m",
        "angle_unit": "rad",
        "targets": [
            {"pose_id": f"T{i}", "xyz": p.tolist(), "joints": q.tolist()}
            for i, (p, q) in enumerate(zip(points, prog, strict=True))
        ],
    }
    out = {}
    for name in ("geometric", "learned"):
        r = client.post(f"/v1/jobs/{service[name]['id']}/compensate", json=body)
        assert r.status_code == 200, r.text
        out[name] = r.json()
    assert out["learned"]["residual_model"] == "kernel-ridge"
    assert out["geometric"]["residual_model"] is None
    items = out["learned"]["items"]
    assert all(it["learned_correction"] > 0 for it in items)
    ok = [
        i for i, it in enumerate(items) if it["reached"] and out["geometric"]["items"][i]["reached"]
    ]
    assert len(ok) >= 55

    def miss(doc: dict) -> float:
        q = np.array([doc["items"][i]["joints"] for i in ok])
        return float(np.linalg.norm(c.true_positions(q) - points[ok], axis=1).mean())

    assert miss(out["learned"]) < 0.5 * miss(out["geometric"])
    # CSV in, CSV out: the learned correction as a column
    lines = ["pose_id,x,y,z," + ",".join(c.nominal.joint_names)]
    lines += [f"T{i}," + ",".join(f"{v:.12g}" for v in (*points[i], *prog[i])) for i in range(3)]
    r = client.post(
        f"/v1/jobs/{service['learned']['id']}/compensate?length_unit=m&angle_unit=rad",
        content="\n".join(lines) + "\n",
        headers={"Content-Type": "text/csv"},
    )
    assert r.status_code == 200, r.text
    assert "learned_correction_m" in r.text.splitlines()[0]


@pytest.mark.parametrize(
    ("option", "field"),
    [
        ("forest", "residual_model"),
        ({"kind": "mlp", "folds": 1}, "folds"),
        ({"kind": "gp", "min_improvement": 1.5}, "min_improvement"),
        ({"kind": "gp", "depth": 3}, "depth"),
        ({"folds": 5}, "kind"),
    ],
)
def test_bad_residual_options_are_422_naming_the_field(service: dict, option, field) -> None:
    ids = service["ids"]
    r = service["client"].post(
        "/v1/jobs",
        json={"robot_id": ROBOT, "measurement_id": ids[0], "residual_model": option},
    )
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert field in r.text

"""6-DoF readings on the command line: ``kinecal simulate --orientation-sigma`` (in
--angle-unit) writes the quaternion and rotation σ columns, ``kinecal calibrate`` identifies the
marker frame's rotation from them, and ``kinecal import --format csv`` keeps them."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from kinecal.calib.data.readers import read_kinecal_csv
from kinecal.calib.robot import registry as robots
from kinecal.cli import main

UNITS = ["--angle-unit", "deg", "--length-unit", "mm"]


def _simulate(tmp: Path, *extra: str) -> list[str]:
    return [
        "simulate", "--robot", "abb-irb120", "--points", "20", "--validation", "5", *UNITS,
        "--marker", "0,0,50", "--seed", "4", "--out", str(tmp / "train.csv"),
        "--validation-out", str(tmp / "val.csv"), "--truth-out", str(tmp / "truth.json"), *extra,
    ]  # fmt: skip


def test_simulate_then_calibrate_six_dof(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = _simulate(tmp_path, "--orientation-sigma", "0.01", "--marker-rotation", "5,-10,20")
    assert main(args) == 0
    header = (tmp_path / "train.csv").read_text().splitlines()[0].split(",")
    assert header[-5:] == ["qw", "qx", "qy", "qz", "sigma_rot_deg"] and "sigma_mm" in header
    model = robots.load("abb-irb120")
    train = read_kinecal_csv(
        (tmp_path / "train.csv").read_text(), joint_names=model.joint_names, angle_unit="deg",
        length_unit="mm", frame="base",
    )  # fmt: skip
    assert train.n_orientations == 20 and train.sigma_rotation is not None
    assert train.sigma_rotation[0, 0] == pytest.approx(math.radians(0.01))
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["orientation_sigma_deg"] == 0.01
    assert truth["marker_rotations_rpy_deg"] == [[5.0, -10.0, 20.0]]
    capsys.readouterr()

    out = tmp_path / "result.json"
    cal = [
        "calibrate", "--robot", "abb-irb120", "--measurements", str(tmp_path / "train.csv"),
        "--validation", str(tmp_path / "val.csv"), *UNITS, "--frame", "base", "--method", "lm",
        "--out", str(out),
    ]  # fmt: skip
    assert main(cal) == 0
    doc = json.loads(out.read_text())
    names = {p["name"] for p in doc["parameters"]}
    assert {"marker.rx", "marker.ry", "marker.rz"} <= names
    assert doc["statistics"]["validation"]["after"]["mean_mm"] < 0.1

    # kinecal import of the kinecal CSV keeps the orientations
    imported = tmp_path / "imported.csv"
    argv = [
        "import", "--robot", "abb-irb120", "--format", "csv", "--measurements",
        str(tmp_path / "train.csv"), *UNITS, "-o", str(imported),
    ]  # fmt: skip
    assert main(argv) == 0
    again = read_kinecal_csv(
        imported.read_text(), joint_names=model.joint_names, angle_unit="deg", length_unit="mm",
        frame="base",
    )  # fmt: skip
    assert again.n_orientations == 20
    assert np.allclose(again.orientations, train.orientations, atol=1e-12)


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--marker-rotation", "1,2,3"], "needs --orientation-sigma"),
        (["--orientation-sigma", "-1"], ">= 0"),
        (["--orientation-sigma", "0.1", "--marker-rotation", "1,2"], "three"),
        (
            ["--orientation-sigma", "0.1", "--marker-rotation", "1,2,3",
             "--marker-rotation", "1,2,3"],
            "one per marker",
        ),
    ],
)  # fmt: skip
def test_simulate_orientation_flag_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], words: str
) -> None:
    assert main(_simulate(tmp_path, *extra)) != 0
    assert words in capsys.readouterr().err
    assert not (tmp_path / "train.csv").exists()


def test_a_known_marker_rotation_is_held_and_a_wrong_one_is_caught(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--no-markers --marker NAME=... --marker-rotation NAME=...``: the probe's pose on the
    flange known. Held at the true rotation the fit reaches the noise and the flange is
    determined; held at a rotation 1° off (the geometry takes up part of it), the rotation
    residual gate flags the result."""
    rpy = "5,-10,20"
    assert main(_simulate(tmp_path, "--orientation-sigma", "0.01", "--marker-rotation", rpy)) == 0
    capsys.readouterr()

    def calibrate(rotation: str) -> dict:
        out = tmp_path / "result.json"
        cal = [
            "calibrate", "--robot", "abb-irb120", "--measurements", str(tmp_path / "train.csv"),
            "--validation", str(tmp_path / "val.csv"), *UNITS, "--frame", "base", "--method",
            "lm", "--no-markers", "--marker", "marker=0,0,50", "--marker-rotation",
            f"marker={rotation}", "--accept-suspect", "--out", str(out),
        ]  # fmt: skip
        main(cal)
        return json.loads(out.read_text())

    right = calibrate(rpy)
    assert not {"marker.rx", "marker.ry", "marker.rz"} & {p["name"] for p in right["parameters"]}
    assert right["verdict"]["status"] == "accepted", right["verdict"]
    assert right["statistics"]["validation"]["after"]["mean_mm"] < 0.05
    assert right["flange"]["determined"]
    held = right["marker_rotations"]["marker"]["rpy_deg"]
    np.testing.assert_allclose(held, [5.0, -10.0, 20.0], atol=1e-9)
    wrong = calibrate("6,-10,20")
    codes = [r["code"] for r in wrong["verdict"]["reasons"]]
    assert "rotation-residual-above-noise" in codes and wrong["verdict"]["status"] != "accepted"

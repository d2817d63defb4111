"""The CLI hands out a corrected model only when the verdict allows it.

* marker at tool0, ``--no-markers --urdf-out``: the written URDF's tool0 is within 1.5x the
  oracle validation error of the truth (space-manipulator, 45 + 10 poses, sigma 0.01 mm);
* degrees declared as rad, mm declared as m, tracker data declared ``--frame base``: exit code 3,
  the reasons on stderr, no model written (``--accept-suspect`` writes it);
* ``kinecal export result.json`` writes the same model from the result file alone.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from kinecal.cli import main
from tests.support.scenarios import tool0_errors, verdict_campaign

SIGMA = 1e-5


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    campaign = verdict_campaign(SIGMA)
    tmp = tmp_path_factory.mktemp("cli-verdict")
    paths = {}
    for name in ("train", "val", "tracker"):
        paths[name] = tmp / f"{name}.csv"
        paths[name].write_text(campaign["sets"][name].to_csv(length_unit="mm", angle_unit="deg"))
    return {**campaign, "paths": paths, "tmp": tmp}


def calibrate(files, *extra, train="train", val="val", units=("deg", "mm", "base")):
    p = files["paths"]
    argv = ["calibrate", "--robot", "space-manipulator", "--measurements", str(p[train])]
    if val:
        argv += ["--validation", str(p[val])]
    angle, length, frame = units
    argv += ["--angle-unit", angle, "--length-unit", length, "--frame", frame, "--method", "lm"]
    return main([*argv, *extra])


def test_no_markers_urdf_out_puts_tool0_within_the_noise(files, capsys):
    tmp = files["tmp"]
    out, urdf, dh = tmp / "held.json", tmp / "held.urdf", tmp / "held-dh.json"
    args = ["--no-markers", "--out", str(out), "--urdf-out", str(urdf), "--dh-out", str(dh)]
    assert calibrate(files, *args) == 0
    assert "verdict accepted" in capsys.readouterr().out
    to_truth, to_measured, oracle = tool0_errors(urdf.read_text(), files)
    with capsys.disabled():
        print(
            f"\nCLI --no-markers: tool0 vs truth {to_truth * 1e3:.4f} mm, vs validation "
            f"{to_measured * 1e3:.4f} mm, oracle {oracle * 1e3:.4f} mm"
        )
    assert to_truth <= 1.5 * oracle and to_measured <= 1.5 * oracle
    doc = json.loads(out.read_text())
    assert doc["verdict"]["status"] == "accepted" and doc["export_check"]["passed"]
    assert doc["flange"]["undetermined_translations"] == []
    assert doc["error_model_options"]["markers"] is False
    assert json.loads(dh.read_text())["convention"] == "modified"
    # the same model again from the result file alone
    again = tmp / "again.urdf"
    argv = ["export", str(out), "--robot", "space-manipulator", "--urdf-out", str(again)]
    assert main(argv) == 0
    # the result file keeps mm and degrees, so the numbers come back to within a few ulps
    # (15 significant digits are written); everything but the numbers is identical
    number = re.compile(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?")
    first, second = urdf.read_text(), again.read_text()
    assert number.sub("#", second) == number.sub("#", first)
    a = np.array([float(v) for v in number.findall(first)])
    b = np.array([float(v) for v in number.findall(second)])
    assert a.shape == b.shape and np.allclose(b, a, rtol=1e-12, atol=1e-15)


def test_free_marker_says_tool0_z_is_nominal(files, capsys):
    tmp = files["tmp"]
    out, urdf = tmp / "free.json", tmp / "free.urdf"
    assert calibrate(files, "--out", str(out), "--urdf-out", str(urdf)) == 0
    err = capsys.readouterr().err
    assert "note: tool0's position along its z axis" in err and "markers false" in err
    assert "<!-- kinecal: tool0's position along its z axis" in urdf.read_text()
    theta6 = next(p for p in json.loads(out.read_text())["parameters"] if p["name"] == "theta6")
    assert theta6["identified"] is None and theta6["value"] == theta6["nominal"]


@pytest.mark.parametrize(
    ("units", "train", "val", "code"),
    [
        (("rad", "mm", "base"), "train", "val", "angles-look-like-degrees"),
        (("deg", "m", "base"), "train", "val", "lengths-look-like-millimetres"),
        (("deg", "mm", "base"), "tracker", None, "frame-looks-like-tracker"),
    ],
)
def test_mix_ups_exit_3_and_write_no_model(files, capsys, units, train, val, code):
    tmp = files["tmp"]
    out, urdf = tmp / f"{code}.json", tmp / f"{code}.urdf"
    rc = calibrate(
        files, "--out", str(out), "--urdf-out", str(urdf), train=train, val=val, units=units
    )
    err = capsys.readouterr().err
    assert rc == 3 and f"verdict rejected: {code}" in err and "no model written" in err
    assert not urdf.exists()
    doc = json.loads(out.read_text())  # the result is written: it says what went wrong
    assert doc["verdict"]["status"] == "rejected"
    argv = ["export", str(out), "--robot", "space-manipulator", "--urdf-out", str(urdf)]
    assert main(argv) == 3 and not urdf.exists()
    assert main([*argv, "--accept-suspect"]) == 0 and urdf.exists()


def test_impossible_joint_values_are_an_error_naming_the_pose(files, capsys):
    lines = files["paths"]["train"].read_text().splitlines()
    header, row = lines[0].split(","), lines[3].split(",")
    row[header.index("joint_2")] = "2745"  # deg, 15x outside the limits
    bad = files["tmp"] / "impossible.csv"
    bad.write_text("\n".join([*lines[:3], ",".join(row), *lines[4:]]) + "\n")
    files["paths"]["impossible"] = bad
    assert calibrate(files, train="impossible", val=None) == 2
    err = capsys.readouterr().err
    assert "joint joint_2" in err and f"pose {row[0]!r}" in err and "2745°" in err


def test_accept_suspect_writes_a_rejected_model(files, capsys):
    tmp = files["tmp"]
    urdf = tmp / "forced.urdf"
    rc = calibrate(files, "--urdf-out", str(urdf), "--accept-suspect", units=("deg", "m", "base"))
    assert rc == 0 and urdf.exists()
    assert "verdict rejected" in capsys.readouterr().err


def test_named_marker_offsets_and_fix(files, capsys):
    tmp = files["tmp"]
    out = tmp / "named.json"
    argv = ["--no-markers", "--marker", "marker=0,0,0", "--fix", "d1", "--out", str(out)]
    assert calibrate(files, *argv) == 0
    doc = json.loads(out.read_text())
    params = {p["name"]: p for p in doc["parameters"]}
    assert params["d1"]["estimated"] is False and doc["marker_offsets"]["marker"] == [0, 0, 0]
    assert calibrate(files, "--marker", "smr=0,0,0", "--out", str(out)) == 2
    assert "do not match the measured markers" in capsys.readouterr().err


def test_simulate_measures_exactly_the_planned_poses(tmp_path, capsys):
    plan = tmp_path / "plan.csv"
    argv = [
        "plan",
        "--robot",
        "space-manipulator",
        "--strategy",
        "fibonacci",
        "--points",
        "12",
        "--layers",
        "2",
        "--r-min",
        "400",
        "--r-max",
        "700",
        "--length-unit",
        "mm",
        "--angle-unit",
        "deg",
        "--validation",
        "3",
        "--seed",
        "0",
        "--out",
        str(plan),
    ]
    assert main(argv) == 0
    train, val, truth = tmp_path / "t.csv", tmp_path / "v.csv", tmp_path / "truth.json"
    argv = [
        "simulate",
        "--robot",
        "space-manipulator",
        "--plan",
        str(plan),
        "--angle-unit",
        "deg",
        "--length-unit",
        "mm",
        "--frame",
        "tracker",
        "--out",
        str(train),
        "--validation-out",
        str(val),
        "--truth-out",
        str(truth),
    ]
    assert main(argv) == 0
    planned = [line.split(",") for line in plan.read_text().splitlines()[1:]]
    measured = [line.split(",") for line in train.read_text().splitlines()[1:]]
    measured += [line.split(",") for line in val.read_text().splitlines()[1:]]
    assert [r[0] for r in measured] == [r[0] for r in planned]  # ids kept, T then V
    assert all(
        r[0].startswith("V") for r in [line.split(",") for line in val.read_text().splitlines()[1:]]
    )
    for p, m in zip(planned, measured, strict=True):
        assert np.allclose([float(v) for v in p[1:7]], [float(v) for v in m[1:7]], atol=1e-9)
    T = np.array(json.loads(truth.read_text())["T_tracker_base_mm"])
    assert T[3].tolist() == [0, 0, 0, 1] and abs(T[0, 3]) == pytest.approx(2000)

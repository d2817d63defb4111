"""6-DoF readings in the readers: orientation columns of the kinecal CSV (quaternion, roll-pitch-
yaw in degrees or rad, per marker) and the JSON records' ``orientations``, every error naming its
line and column (or its place in the document), and round trips with the same content hash."""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest

from kinecal.calib.data.readers import read_kinecal_csv, read_records
from kinecal.calib.data.readers.orientations import rad_of_deg
from kinecal.calib.errors import InvalidInput
from kinecal.calib.robot import registry as robots
from kinecal.evaluation import simulate

J = ("j1", "j2", "j3")
CSV_ARGS = {"joint_names": J, "angle_unit": "deg", "length_unit": "mm", "frame": "base"}
KINDS = ("revolute",) * 3
HALF = math.sqrt(0.5)


def _csv(header: str, *rows: str) -> str:
    return "\n".join([header, *rows]) + "\n"


def _loc(exc: pytest.ExceptionInfo[InvalidInput]) -> list[object]:
    return list(exc.value.errors[0]["loc"])


# ------------------------------------------------------------------------------------ CSV


def test_quaternion_columns_of_one_marker() -> None:
    text = _csv(
        "j1,j2,j3,x,y,z,sigma_mm,qw,qx,qy,qz,sigma_rot_deg",
        f"0,0,0,1,2,3,0.01,{HALF},0,0,{HALF},0.05",
        "0,0,1,1,2,4,0.01,,,,,",  # no orientation in this row, its σ may be empty too
        "0,0,2,1,2,5,0.01,nan,nan,nan,nan,0.1",
    )
    ms = read_kinecal_csv(text, **CSV_ARGS)
    assert ms.oriented.tolist() == [[True], [False], [False]] and ms.n_orientations == 1
    assert ms.orientations is not None and ms.sigma_rotation is not None
    assert ms.orientations[0, 0].tolist() == pytest.approx([HALF, 0, 0, HALF])
    assert ms.sigma_rotation[0, 0] == pytest.approx(math.radians(0.05))
    assert ms.sigma_rotation[2, 0] == pytest.approx(math.radians(0.1))
    assert ms.sigma is not None and ms.sigma[0, 0] == pytest.approx(1e-5)


@pytest.mark.parametrize("unit", ["deg", "rad"])
def test_roll_pitch_yaw_columns_urdf_convention(unit: str) -> None:
    rpy_deg = (30.0, -20.0, 75.0)
    given = rpy_deg if unit == "deg" else tuple(math.radians(a) for a in rpy_deg)
    text = _csv(
        f"j1,j2,j3,x,y,z,sigma_mm,roll_{unit},pitch_{unit},yaw_{unit},sigma_rot_deg",
        "0,0,0,1,2,3,0.01," + ",".join(repr(a) for a in given) + ",0.02",
    )
    ms = read_kinecal_csv(text, **CSV_ARGS)
    r, p, y = (math.radians(a) for a in rpy_deg)
    Rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    Rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    assert ms.rotations is not None
    assert np.abs(ms.rotations[0, 0] - Rz @ Ry @ Rx).max() < 1e-12


def test_per_marker_columns_and_mixed_forms() -> None:
    text = _csv(
        "j1,j2,j3,A_x,A_y,A_z,B_x,B_y,B_z,sigma_mm,A_qw,A_qx,A_qy,A_qz,"
        "B_roll_deg,B_pitch_deg,B_yaw_deg,A_sigma_rot_deg,B_sigma_rot_deg",
        "0,0,0,1,2,3,4,5,6,0.01,1,0,0,0,0,0,90,0.05,0.2",
        "0,0,1,1,2,3,,,,0.01,1,0,0,0,,,,0.05,",  # B lost: no point, no orientation
    )
    ms = read_kinecal_csv(text, **CSV_ARGS)
    assert ms.markers == ("A", "B") and ms.oriented.tolist() == [[True, True], [True, False]]
    assert ms.orientations is not None and ms.sigma_rotation is not None
    assert ms.orientations[0, 1].tolist() == pytest.approx([HALF, 0, 0, HALF])
    assert ms.sigma_rotation[0].tolist() == pytest.approx([math.radians(0.05), math.radians(0.2)])


def test_orientation_columns_of_some_markers_only() -> None:
    text = _csv(
        "j1,j2,j3,A_x,A_y,A_z,B_x,B_y,B_z,sigma_mm,B_qw,B_qx,B_qy,B_qz,sigma_rot_deg",
        "0,0,0,1,2,3,4,5,6,0.01,0,1,0,0,0.05",
    )
    ms = read_kinecal_csv(text, **CSV_ARGS)
    assert ms.oriented.tolist() == [[False, True]]


def _error(header: str, *rows: str) -> tuple[list[object], str]:
    with pytest.raises(InvalidInput) as exc:
        read_kinecal_csv(_csv(header, *rows), **CSV_ARGS)
    return _loc(exc), exc.value.message


HEAD = "j1,j2,j3,x,y,z,sigma_mm,qw,qx,qy,qz,sigma_rot_deg"


@pytest.mark.parametrize(
    ("header", "row", "loc", "words"),
    [
        # a component missing from the header
        ("j1,j2,j3,x,y,z,sigma_mm,qw,qx,qy,sigma_rot_deg", "0,0,0,1,2,3,0.01,1,0,0,1",
         ["line", 1, "qz"], "'qz' missing"),
        ("j1,j2,j3,x,y,z,sigma_mm,roll_deg,yaw_deg,sigma_rot_deg", "0,0,0,1,2,3,0.01,0,0,1",
         ["line", 1, "pitch_deg"], "'pitch_deg' missing"),
        ("j1,j2,j3,A_x,A_y,A_z,sigma_mm,A_qw,A_qx,A_qz,A_sigma_rot_deg",
         "0,0,0,1,2,3,0.01,1,0,0,1", ["line", 1, "A_qy"], "'A_qy' missing"),
        # both forms for one marker; mixed units
        ("j1,j2,j3,x,y,z,sigma_mm,qw,qx,qy,qz,roll_deg,pitch_deg,yaw_deg,sigma_rot_deg",
         "0,0,0,1,2,3,0.01,1,0,0,0,0,0,0,1", ["line", 1, "roll_deg"], "both quaternion"),
        ("j1,j2,j3,x,y,z,sigma_mm,roll_deg,pitch_rad,yaw_deg,sigma_rot_deg",
         "0,0,0,1,2,3,0.01,0,0,0,1", ["line", 1, "roll_deg"], "mix degrees and radians"),
        # the σ's an orientation needs
        ("j1,j2,j3,x,y,z,qw,qx,qy,qz", "0,0,0,1,2,3,1,0,0,0", ["line", 1, "sigma_mm"],
         "missing: sigma_mm, sigma_rot_deg"),
        ("j1,j2,j3,x,y,z,sigma_mm,qw,qx,qy,qz", "0,0,0,1,2,3,0.01,1,0,0,0",
         ["line", 1, "sigma_rot_deg"], "missing: sigma_rot_deg"),
        ("j1,j2,j3,x,y,z,qw,qx,qy,qz,sigma_rot_deg", "0,0,0,1,2,3,1,0,0,0,1",
         ["line", 1, "sigma_mm"], "missing: sigma_mm"),
        ("j1,j2,j3,A_x,A_y,A_z,B_x,B_y,B_z,sigma_mm,A_qw,A_qx,A_qy,A_qz,B_sigma_rot_deg",
         "0,0,0,1,2,3,4,5,6,0.01,1,0,0,0,1", ["line", 1, "A_sigma_rot_deg"],
         "missing: A_sigma_rot_deg"),
        ("j1,j2,j3,x,y,z,sigma_mm,sigma_rot_deg", "0,0,0,1,2,3,0.01,1",
         ["line", 1, "sigma_rot_deg"], "no orientation columns"),
        # columns of no marker
        ("j1,j2,j3,A_x,A_y,A_z,sigma_mm,qw,qx,qy,qz,sigma_rot_deg", "0,0,0,1,2,3,0.01,1,0,0,0,1",
         ["line", 1, "qw"], "<marker>_qw"),
        ("j1,j2,j3,A_x,A_y,A_z,sigma_mm,B_qw,B_qx,B_qy,B_qz,sigma_rot_deg",
         "0,0,0,1,2,3,0.01,1,0,0,0,1", ["line", 1, "B_qw"], "unknown marker 'B'"),
        ("j1,j2,j3,x,y,z,sigma_mm,A_qw,A_qx,A_qy,A_qz,sigma_rot_deg",
         "0,0,0,1,2,3,0.01,1,0,0,0,1", ["line", 1, "A_qw"], "no marker prefix"),
        # cells
        (HEAD, "0,0,0,1,2,3,0.01,1,0,,0,0.05", ["line", 2, "qy"], "empty cell"),
        (HEAD, "0,0,0,1,2,3,0.01,1,0,-,0,0.05", ["line", 2, "qy"], "no value"),
        (HEAD, "0,0,0,1,2,3,0.01,1,0,one,0,0.05", ["line", 2, "qy"], "not a number"),
        (HEAD, "0,0,0,1,2,3,0.01,1,0,inf,0,0.05", ["line", 2, "qy"], "not finite"),
        (HEAD, "0,0,0,1,2,3,0.01,1,0.1,0,0,0.05", ["line", 2, "qw"], "norm 1.00499"),
        (HEAD, "0,0,0,1,2,3,0.01,0,0,0,0,0.05", ["line", 2, "qw"], "norm 0"),
        (HEAD, "0,0,0,1,2,3,0.01,1,0,0,0,0", ["line", 2, "sigma_rot_deg"], "must be > 0"),
        (HEAD, "0,0,0,1,2,3,0.01,1,0,0,0,-1", ["line", 2, "sigma_rot_deg"], "must be > 0"),
        (HEAD, "0,0,0,1,2,3,0.01,1,0,0,0,", ["line", 2, "sigma_rot_deg"], "sigma missing"),
        (HEAD, "0,0,0,,,,0.01,1,0,0,0,0.05", ["line", 2, "qw"], "no point"),
        (HEAD, "0,0,0,0,0,0,0.01,1,0,0,0,0.05", ["line", 2, "qw"], "no point"),  # lost beam
        ("j1,j2,j3,x,y,z,sigma_mm,roll_rad,pitch_rad,yaw_rad,sigma_rot_deg",
         "0,0,0,1,2,3,0.01,0,,0,0.05", ["line", 2, "pitch_rad"], "empty cell"),
    ],
)  # fmt: skip
def test_csv_orientation_errors_name_line_and_column(
    header: str, row: str, loc: list[object], words: str
) -> None:
    got, message = _error(header, "0,0,5,1,2,3,0.01" + "," * (header.count(",") - 6), row)
    # the first data row of every case is a pose without orientation, so the faulty row is 3
    if loc[1] == 2:
        loc = ["line", 3, loc[2]]
    assert got == loc and words in message, message


def test_quaternion_close_to_unit_is_normalised() -> None:
    q = np.array([1.0, 0.0004, 0.0, 0.0])
    ms = read_kinecal_csv(
        _csv(HEAD, "0,0,0,1,2,3,0.01," + ",".join(map(str, q)) + ",0.05"), **CSV_ARGS
    )
    assert ms.orientations is not None
    assert ms.orientations[0, 0].tolist() == pytest.approx((q / np.linalg.norm(q)).tolist())


def test_rad_of_deg_inverts_numpy_degrees() -> None:
    """Where ``numpy.degrees`` maps two σ's onto one written value the first cannot come back;
    otherwise it does, and a value read always writes back to the same text."""
    x = np.random.default_rng(0).uniform(1e-7, 1.0, 20000)
    written = np.array([float(format(v, ".17g")) for v in np.degrees(x)])
    back = rad_of_deg(written)
    assert np.array_equal(np.degrees(back), written)
    assert np.mean(back == x) > 0.85
    typed = np.array([0.01, 0.05, 0.1, 0.2, 1.0, 0.0123])
    assert np.array_equal(np.degrees(rad_of_deg(typed)), typed)


@pytest.fixture(scope="module")
def six_dof() -> Any:
    robot = robots.load("abb-irb120")
    rng = np.random.default_rng(3)
    q = robot.random_configurations(8, rng)
    markers = {"A": [0.0, 0.0, 0.05], "B": [0.03, 0.0, 0.02]}
    sim = simulate.simulate(
        robot, q, rng=rng, sigma=[1e-5, 2e-5], markers=markers, drop=[(2, 1)],
        orientation_sigma=0.0012345678901, marker_rotations=[[0.1, 0.2, 0.3], [0.0, 0.5, 0.0]],
    )  # fmt: skip
    return robot, sim.measurements


def test_csv_round_trip_keeps_the_hash(six_dof: Any) -> None:
    robot, ms = six_dof
    assert ms.n_orientations == 15
    text = ms.to_csv(length_unit="m", angle_unit="rad")
    assert "A_qw" in text.splitlines()[0] and "sigma_rot_deg" in text.splitlines()[0]
    back = read_kinecal_csv(
        text, joint_names=robot.joint_names, angle_unit="rad", length_unit="m", frame="base"
    )
    assert back.sha256() == ms.sha256() and back.n_orientations == 15


def test_csv_round_trip_of_one_default_marker() -> None:
    robot = robots.load("abb-irb120")
    rng = np.random.default_rng(5)
    ms = simulate.simulate(
        robot, robot.random_configurations(5, rng), rng=rng, sigma=1e-5,
        orientation_sigma=math.radians(0.03),
    ).measurements  # fmt: skip
    text = ms.to_csv(length_unit="m", angle_unit="rad")
    assert text.splitlines()[0].endswith("x,y,z,sigma_mm,qw,qx,qy,qz,sigma_rot_deg")
    back = read_kinecal_csv(
        text, joint_names=robot.joint_names, angle_unit="rad", length_unit="m", frame="base"
    )
    assert back.sha256() == ms.sha256() and back.n_orientations == 5


# ------------------------------------------------------------------------------------ JSON

DOC: dict[str, Any] = {
    "angle_unit": "deg",
    "length_unit": "mm",
    "frame": "base",
    "markers": ["A", "B"],
    "poses": [
        {
            "id": "p1",
            "q": [1, 2, 3],
            "points": [[1, 2, 3], [4, 5, 6]],
            "sigma_mm": 0.01,
            "orientations": [{"quaternion": [HALF, 0, 0, HALF]}, {"rpy_deg": [0, 0, 90]}],
            "sigma_rot_deg": 0.05,
        },
        {"id": "p2", "q": [1, 2, 4], "points": [[1, 2, 3], None], "sigma_mm": 0.01},
        {
            "id": "p3",
            "q": [1, 2, 5],
            "points": [[1, 2, 3], [4, 5, 6]],
            "sigma_mm": 0.01,
            "orientations": [None, {"rpy_rad": [0, 0, math.pi / 2]}],
            "sigma_rot_deg": 0.2,
        },
    ],
}


def test_records_with_orientations() -> None:
    ms = read_records(DOC, joint_names=J, joint_kinds=KINDS)
    assert ms.oriented.tolist() == [[True, True], [False, False], [False, True]]
    assert ms.orientations is not None and ms.sigma_rotation is not None
    want = [HALF, 0, 0, HALF]
    for i, j in ((0, 0), (0, 1), (2, 1)):
        assert ms.orientations[i, j].tolist() == pytest.approx(want)
    assert ms.sigma_rotation[:, 0].tolist() == pytest.approx(
        [math.radians(0.05), math.radians(0.05), math.radians(0.2)]
    )


def test_records_without_orientations_are_points_only() -> None:
    doc = copy.deepcopy(DOC)
    for p in doc["poses"]:
        p.pop("orientations", None)
        p.pop("sigma_rot_deg", None)
    doc["poses"][0]["orientations"] = None
    ms = read_records(doc, joint_names=J, joint_kinds=KINDS)
    assert ms.orientations is None and ms.n_orientations == 0


def _set(path: list[Any], value: Any) -> Any:
    def change(doc: dict[str, Any]) -> None:
        target: Any = doc
        for key in path[:-1]:
            target = target[key]
        if value is KeyError:
            del target[path[-1]]
        else:
            target[path[-1]] = value

    return change


@pytest.mark.parametrize(
    ("change", "loc", "words"),
    [
        (_set(["poses", 0, "sigma_rot_deg"], KeyError), ["poses", 0, "sigma_rot_deg"],
         "sigma_rot_deg"),
        (_set(["poses", 0, "sigma_rot_deg"], 0), ["poses", 0, "sigma_rot_deg"], "> 0"),
        (_set(["poses", 0, "sigma_rot_deg"], "1"), ["poses", 0, "sigma_rot_deg"], "not a number"),
        (_set(["poses", 1, "sigma_mm"], KeyError), ["poses", 1, "sigma_mm"], "sigma_mm"),
        (_set(["poses", 0, "orientations", 0], {"quaternion": [1, 0, 0, 0], "rpy_deg": [0, 0, 0]}),
         ["poses", 0, "orientations", 0], "exactly one"),
        (_set(["poses", 0, "orientations", 0], {"euler": [0, 0, 0]}),
         ["poses", 0, "orientations", 0, "euler"], "unknown field 'euler'"),
        (_set(["poses", 0, "orientations", 0], {"quaternion": [1, 0.1, 0, 0]}),
         ["poses", 0, "orientations", 0, "quaternion"], "norm 1.00499"),
        (_set(["poses", 0, "orientations", 0], {"quaternion": [1, None, 0, 0]}),
         ["poses", 0, "orientations", 0, "quaternion", 1], "null as a whole"),
        (_set(["poses", 0, "orientations", 0], {"rpy_deg": [0, 0]}),
         ["poses", 0, "orientations", 0, "rpy_deg"], "list of 3"),
        (_set(["poses", 0, "orientations"], [None]), ["poses", 0, "orientations"],
         "1 orientations"),
        (_set(["poses", 1, "orientations"], [None, {"quaternion": [1, 0, 0, 0]}]),
         ["poses", 1, "orientations", 1], "no point"),
    ],
)  # fmt: skip
def test_record_orientation_errors_name_the_place(change: Any, loc: list[Any], words: str) -> None:
    doc = copy.deepcopy(DOC)
    change(doc)
    with pytest.raises(InvalidInput) as exc:
        read_records(doc, joint_names=J, joint_kinds=KINDS)
    assert _loc(exc) == loc and words in exc.value.message, exc.value.message


def test_records_rotation_sigma_without_orientations_is_refused() -> None:
    doc = copy.deepcopy(DOC)
    for p in doc["poses"]:
        p.pop("orientations", None)
    with pytest.raises(InvalidInput, match="no pose has an orientation") as exc:
        read_records(doc, joint_names=J, joint_kinds=KINDS)
    assert _loc(exc) == ["poses", 0, "sigma_rot_deg"]

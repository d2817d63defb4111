"""The README's command-line walkthrough runs as written (plan, simulate at the planned poses,
calibrate with the model outputs, export from the result file); the tracker import, which
needs real exports, is left out."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest

from kinecal.cli import main

README = Path(__file__).resolve().parents[1] / "README.md"


def commands() -> list[list[str]]:
    """The ``kinecal`` commands of the section's first bash block, continuation lines joined."""
    text = README.read_text(encoding="utf-8")
    section = text.split("## Calibrating from the command line", 1)[1]
    block = re.search(r"```bash\n(.*?)```", section, re.S)
    assert block, "the command-line section has no bash block"
    joined = block.group(1).replace("\\\n", " ")
    lines = [line.strip() for line in joined.splitlines()]
    return [shlex.split(line)[1:] for line in lines if line.startswith("kinecal ")]


def test_readme_cli_walkthrough_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    argvs = commands()
    assert [a[0] for a in argvs] == ["plan", "simulate", "calibrate", "export", "import"]
    for argv in argvs[:-1]:
        assert main(argv) == 0, argv
    # one set of poses end to end: the measurements are the planned poses, ids kept
    planned = [line.split(",")[0] for line in Path("plan.csv").read_text().splitlines()[1:]]
    measured = [
        line.split(",")[0]
        for name in ("train.csv", "validation.csv")
        for line in Path(name).read_text().splitlines()[1:]
    ]
    assert measured == planned
    result = json.loads(Path("result.json").read_text())
    assert result["verdict"]["status"] == "accepted"
    assert result["pose_ids"][:2] == planned[:2]
    assert Path("calibrated.urdf").exists() and Path("calibrated-dh.json").exists()


def test_readme_six_dof_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The "6-DoF measurements" example: a probe's orientations measured, its rotation on the
    flange identified, the rotation errors down to the noise (0.01°)."""
    monkeypatch.chdir(tmp_path)
    text = README.read_text(encoding="utf-8").split("### 6-DoF measurements", 1)[1]
    block = re.search(r"```bash\n(.*?)```", text, re.S)
    assert block, "the 6-DoF section has no bash block"
    lines = [line.strip() for line in block.group(1).replace("\\\n", " ").splitlines()]
    argvs = [shlex.split(line)[1:] for line in lines if line.startswith("kinecal ")]
    assert [a[0] for a in argvs] == ["simulate", "calibrate"]
    for argv in argvs:
        assert main(argv) == 0, argv
    result = json.loads(Path("result.json").read_text())
    assert result["verdict"]["status"] == "accepted"
    assert {"marker.rx", "marker.ry", "marker.rz"} <= {p["name"] for p in result["parameters"]}
    after = result["rotation_statistics"]["validation"]["after"]["mean_deg"]
    assert after < 0.03 < result["rotation_statistics"]["validation"]["before"]["mean_deg"]

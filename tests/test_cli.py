"""The command line as a whole: one module per command, one flag vocabulary, plain-text help,
``--version``, and one-line errors for unwritable outputs and bad ports."""

from __future__ import annotations

import argparse
import importlib
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

import kinecal
from kinecal.cli import COMMANDS, _build_parser, main

COMMANDS_DIR = Path(kinecal.__file__).parent / "commands"
RST = re.compile(r"``|:(class|func|meth|mod|attr|data|exc):|::\s*$|`[^`]+`_", re.M)
#: Paper jargon and internal references: equation, section and algorithm numbers, issue numbers.
JARGON = re.compile(
    r"\beqs?\.? ?\(?\d|\bsection \d|\bAlgorithm \d|#\d|§|\bissue\b|\bscenario\b", re.I
)
UNIT_SUFFIX = re.compile(r"-(mm|m|deg|rad)$")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """Every (sub)command parser by its prog name, recursively."""
    out = {parser.prog: parser}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                out.update(_subparsers(child))
    return out


PARSERS = _subparsers(_build_parser())


def test_one_module_per_command_named_after_it():
    parser = _build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) == set(COMMANDS)
    for command, module in COMMANDS.items():
        assert module == (command + "_" if command == "import" else command)
        assert importlib.import_module(f"kinecal.commands.{module}").register
    helpers = {"__init__", "flags", "option_flags", "calibrate_flags"}
    modules = {p.stem for p in COMMANDS_DIR.glob("*.py")} - helpers
    assert modules == set(COMMANDS.values())


@pytest.mark.parametrize("prog", sorted(PARSERS))
def test_help_is_plain_text(prog):
    text = PARSERS[prog].format_help()
    assert not RST.search(text), f"rST markup in `{prog} --help`: {RST.search(text)}"
    assert not JARGON.search(text), f"jargon in `{prog} --help`: {JARGON.search(text)}"


def test_one_flag_vocabulary():
    """Units are named by --length-unit / --angle-unit, never by a flag's suffix; a flag means
    one thing: the same option string takes values of one kind in every command."""
    kinds: dict[str, set[str]] = {}
    for prog, parser in PARSERS.items():
        for action in parser._actions:
            for flag in action.option_strings:
                assert not UNIT_SUFFIX.search(flag), f"{prog} {flag}: use --length/angle-unit"
                kind = "switch" if action.nargs == 0 else "value"
                kinds.setdefault(flag, set()).add(kind)
    assert {f for f, k in kinds.items() if len(k) > 1} == set()
    for prog in ("kinecal plan", "kinecal simulate", "kinecal demo"):
        flags = {f for a in PARSERS[prog]._actions for f in a.option_strings}
        assert {"--points", "--validation", "--marker", "--length-unit", "--angle-unit"} <= flags


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"kinecal {kinecal.__version__}"


def _one_line_error(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


PLAN = ["plan", "--robot", "space-manipulator", "--length-unit", "mm", "--angle-unit", "deg"]


def test_unwritable_outputs_are_one_line_before_any_work(tmp_path, capsys):
    missing = tmp_path / "no" / "such" / "dir" / "plan.csv"
    err = _one_line_error(capsys, [*PLAN, "--out", str(missing)])
    assert f"cannot write --out {missing}" in err and "does not exist" in err
    err = _one_line_error(capsys, [*PLAN, "--out", str(tmp_path)])
    assert "is a directory" in err
    a_file = tmp_path / "file"
    a_file.write_text("")
    err = _one_line_error(
        capsys, ["demo", "--out", str(a_file / "sub"), "--methods", "ls", "--no-nn"]
    )
    assert "not a directory" in err
    table = tmp_path / "missing.json"
    err = _one_line_error(capsys, ["dh2urdf", str(table), "--out", str(a_file / "x.urdf")])
    assert "--out" in err


def test_write_failure_after_the_check_is_one_line(tmp_path, capsys, monkeypatch):
    def refuse(self, *args, **kwargs):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "write_text", refuse)
    out = tmp_path / "plan.csv"
    small = ["--points", "6", "--layers", "1", "--validation", "0", "--strategy", "random"]
    assert main([*PLAN, *small, "--out", str(out)]) == 2
    err = capsys.readouterr().err  # the plan's summary, then the error
    assert "Traceback" not in err and err.endswith(f"\nkinecal: error: {out}: Permission denied\n")


def test_a_length_without_its_unit_is_refused(capsys):
    err = _one_line_error(capsys, ["demo", "--sigma", "0.02"])
    assert "--sigma needs --length-unit" in err


@pytest.mark.parametrize("port", ["99999", "-1", "eighty"])
def test_bad_port_is_one_line(port, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["serve", "--port", port])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--port" in err and "0-65535" in err


def test_port_in_use_and_bad_port_variable_are_one_line(capsys, monkeypatch):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        err = _one_line_error(capsys, ["serve", "--port", str(port)])
    assert f"cannot listen on 127.0.0.1:{port}" in err
    monkeypatch.setenv("KINECAL_PORT", "eighty")
    err = _one_line_error(capsys, ["serve"])
    assert "KINECAL_PORT" in err


def test_console_script_runs():
    kinecal_bin = Path(sys.executable).with_name("kinecal")
    done = subprocess.run(
        [str(kinecal_bin), "--version"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0 and done.stdout.strip() == f"kinecal {kinecal.__version__}"


def test_a_command_builds_only_its_own_parser():
    """``kinecal calibrate`` imports what calibrate needs, not every command's (start-up, issue
    14): the parser built for one command has that command alone, with the same flags as in the
    full parser; ``--help`` before the command and unknown words get the full listing."""
    from kinecal.cli import _wanted

    assert _wanted(["calibrate", "--robot", "ur10"]) == ["calibrate"]
    assert _wanted(["import", "--help"]) == ["import_"]
    assert _wanted(["--help"]) == list(COMMANDS.values())
    assert _wanted(["--help", "calibrate"]) == list(COMMANDS.values())
    assert _wanted(["calibrat"]) == list(COMMANDS.values())
    assert _wanted([]) == list(COMMANDS.values())
    alone = _subparsers(_build_parser(["calibrate"]))
    assert set(alone) == {"kinecal", "kinecal calibrate"}
    flags = {a.dest: a.option_strings for a in alone["kinecal calibrate"]._actions}
    assert flags == {a.dest: a.option_strings for a in PARSERS["kinecal calibrate"]._actions}
    code = (
        "import sys; from kinecal.cli import _build_parser; _build_parser(['calibrate']); "
        "print(sorted(m for m in sys.modules if m.startswith(('kinecal.evaluation.study', "
        "'kinecal.calib.compensation', 'fastapi', 'matplotlib', 'kinecal.report'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"

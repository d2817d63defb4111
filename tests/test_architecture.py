"""The numerical core never imports the web, store or job layers (DESIGN.md, convention 1)."""

from __future__ import annotations

import ast
from pathlib import Path

import kinecal

CORE = Path(kinecal.__file__).parent / "calib"
FORBIDDEN = (
    "fastapi",
    "starlette",
    "pydantic",
    "sqlalchemy",
    "alembic",
    "celery",
    "redis",
    "uvicorn",
    "kinecal.api",
    "kinecal.store",
    "kinecal.jobs",
    "kinecal.report",
    "kinecal.commands",
)


def imported_modules(source: str, package: str) -> list[str]:
    """Absolute names of every module ``source`` (a module of ``package``) imports."""
    names: list[str] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = parts[: len(parts) - node.level + 1]
                names.append(".".join([*base, node.module] if node.module else base))
            else:
                names.append(node.module or "")
    return names


def offenders(source: str, package: str) -> list[str]:
    return [
        n
        for n in imported_modules(source, package)
        if any(n == bad or n.startswith(bad + ".") for bad in FORBIDDEN)
    ]


def test_core_imports_no_web_store_or_jobs() -> None:
    files = sorted(CORE.rglob("*.py"))
    assert len(files) > 5
    found = []
    for f in files:
        rel = f.relative_to(CORE.parent.parent).with_suffix("")
        package = ".".join(rel.parts[:-1])  # a module and an __init__ alike
        found += [f"{f.relative_to(CORE)}: {n}" for n in offenders(f.read_text(), package)]
    assert found == []


def test_the_check_catches_forbidden_imports() -> None:
    pkg = "kinecal.calib.identify"
    assert offenders("from ...api import schemas", pkg) == ["kinecal.api"]
    assert offenders("from ...store.models import Job", pkg) == ["kinecal.store.models"]
    assert offenders("import fastapi", pkg) == ["fastapi"]
    assert offenders("from ..model import RobotModel\nimport numpy", pkg) == []

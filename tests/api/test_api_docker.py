"""The Docker files are not run here (no engine): parse them and check what can be checked by
reading — slim base, non-root user, health check on /v1/health, the database on the volume,
the files the build copies exist, compose and image agree."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"


def instructions(path: Path) -> list[tuple[str, str]]:
    """``(INSTRUCTION, arguments)`` of a Dockerfile, continuation lines joined, comments out."""
    out: list[tuple[str, str]] = []
    pending = ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        line = pending + line
        pending = ""
        word, _, rest = line.partition(" ")
        out.append((word.upper(), rest.strip()))
    assert not pending, "dangling line continuation"
    return out


def stages(items: list[tuple[str, str]]) -> list[list[tuple[str, str]]]:
    result: list[list[tuple[str, str]]] = []
    for item in items:
        if item[0] == "FROM":
            result.append([])
        result[-1].append(item)
    return result


def env_of(stage: list[tuple[str, str]]) -> dict[str, str]:
    env: dict[str, str] = {}
    for word, rest in stage:
        if word == "ENV":
            for token in shlex.split(rest):
                key, _, value = token.partition("=")
                env[key] = value
    return env


def test_dockerfile() -> None:
    items = instructions(DOCKER / "Dockerfile")
    known = {
        "FROM",
        "ENV",
        "WORKDIR",
        "COPY",
        "RUN",
        "USER",
        "VOLUME",
        "EXPOSE",
        "HEALTHCHECK",
        "CMD",
        "STOPSIGNAL",
        "ARG",
        "LABEL",
        "ENTRYPOINT",
    }
    assert {w for w, _ in items} <= known
    build, final = stages(items)
    for stage in (build, final):
        assert "slim" in stage[0][1]
    # every file the build copies from the context exists
    for word, rest in build + final:
        if word == "COPY" and "--from" not in rest:
            *sources, _dest = shlex.split(rest)
            for src in sources:
                assert (ROOT / src).exists(), src
    users = [rest for word, rest in final if word == "USER"]
    assert users and users[-1].split(":")[0] not in ("root", "0")
    env = env_of(final)
    assert env["KINECAL_DATABASE_URL"].startswith("sqlite:////data/")
    assert (ROOT / "robots").is_dir() and env["KINECAL_ROBOTS_DIR"] == "/opt/kinecal/robots"
    assert ("VOLUME", '["/data"]') in final
    assert ("EXPOSE", "8000") in final
    health = next(rest for word, rest in final if word == "HEALTHCHECK")
    assert "/v1/health" in health and "CMD" in health
    cmd = yaml.safe_load(next(rest for word, rest in final if word == "CMD"))
    assert cmd[:2] == ["kinecal", "serve"] and "0.0.0.0" in cmd and "8000" in cmd
    ignore = (DOCKER / "Dockerfile.dockerignore").read_text().split()
    assert ".venv" in ignore and ".git" in ignore


def test_compose() -> None:
    doc: dict[str, Any] = yaml.safe_load((DOCKER / "compose.yml").read_text())
    service = doc["services"]["kinecal"]
    context = (DOCKER / service["build"]["context"]).resolve()
    assert context == ROOT
    assert (context / service["build"]["dockerfile"]).is_file()
    volume, _, target = service["volumes"][0].partition(":")
    assert volume in doc["volumes"] and target == "/data"
    assert service["environment"]["KINECAL_DATABASE_URL"].startswith(f"sqlite:///{target}/")
    assert service["ports"][0].endswith(":8000")
    health = service["healthcheck"]
    assert health["test"][0] == "CMD" and any("/v1/health" in part for part in health["test"])
    assert service["restart"] == "unless-stopped"

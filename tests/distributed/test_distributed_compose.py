"""``docker/compose.distributed.yml`` is not run here (no Docker engine): parse it and check by
reading that it wires the distributed runner the way the code expects."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml
from sqlalchemy.engine import make_url

from kinecal.cli import _build_parser
from kinecal.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker" / "compose.distributed.yml"


def _defaults(value: str) -> str:
    """``${NAME:-default}`` -> ``default`` (what compose substitutes when NAME is unset)."""
    return re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", value)


def _doc() -> dict[str, Any]:
    doc: dict[str, Any] = yaml.safe_load(COMPOSE.read_text())
    return doc


def test_services_health_checks_and_volumes() -> None:
    doc = _doc()
    services = doc["services"]
    assert set(services) == {"postgres", "redis", "api", "worker"}
    for name, service in services.items():
        assert service["healthcheck"]["test"], name
        assert service["restart"] == "unless-stopped", name
    for name, target in (("postgres", "/var/lib/postgresql/data"), ("redis", "/data")):
        volume, _, mount = services[name]["volumes"][0].partition(":")
        assert volume in doc["volumes"] and mount == target
    assert "--appendonly" in services["redis"]["command"]
    for name in ("api", "worker"):
        service = services[name]
        assert (ROOT / "docker" / service["build"]["context"]).resolve() == ROOT
        dockerfile = ROOT / service["build"]["dockerfile"]
        assert '".[distributed]"' in dockerfile.read_text()  # celery, redis, psycopg inside
        for dependency in ("postgres", "redis"):
            assert service["depends_on"][dependency]["condition"] == "service_healthy"
        assert int(service["deploy"]["replicas"]) >= 1
    assert services["worker"]["depends_on"]["api"]["condition"] == "service_healthy"
    assert any("/v1/health" in part for part in services["api"]["healthcheck"]["test"])


def test_environment_matches_settings_and_services() -> None:
    services = _doc()["services"]
    fields = set(Settings.model_fields)
    for name in ("api", "worker"):
        env = {k: _defaults(str(v)) for k, v in services[name]["environment"].items()}
        for key in env:
            assert key.startswith("KINECAL_") and key[8:].lower() in fields, key
        settings = Settings(**{k[8:].lower(): v for k, v in env.items()})
        assert settings.runner == "celery"
        database = make_url(settings.database_url)
        assert database.drivername == "postgresql+psycopg" and database.host == "postgres"
        assert settings.broker_url.startswith("redis://redis:6379/")
        pg_env = services["postgres"]["environment"]
        assert database.username == pg_env["POSTGRES_USER"]
        assert database.database == pg_env["POSTGRES_DB"]
        assert database.password == _defaults(pg_env["POSTGRES_PASSWORD"])
    assert services["api"]["environment"] == services["worker"]["environment"]


def test_commands_are_valid_kinecal_command_lines() -> None:
    services = _doc()["services"]
    parser = _build_parser()
    worker = [_defaults(part) for part in services["worker"]["command"]]
    assert worker[:2] == ["kinecal", "worker"]
    args = parser.parse_args(worker[1:])
    assert args.concurrency >= 1
    ping = services["worker"]["healthcheck"]["test"]
    assert ping[0] == "CMD" and parser.parse_args(ping[2:]).ping is True
    api = services["api"]["command"]
    assert api[:2] == ["kinecal", "serve"]
    assert parser.parse_args(api[1:]).host == "0.0.0.0"

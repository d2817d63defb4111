"""Typed dependencies: the settings, the database and the job runner of the running app."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from ..jobs.runner import JobRunner
from ..settings import Settings
from ..store import Database


async def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


async def get_db(request: Request) -> Database:
    db: Database = request.app.state.db
    return db


async def get_runner(request: Request) -> JobRunner:
    runner: JobRunner = request.app.state.runner
    return runner


SettingsDep = Annotated[Settings, Depends(get_settings)]
DatabaseDep = Annotated[Database, Depends(get_db)]
RunnerDep = Annotated[JobRunner, Depends(get_runner)]

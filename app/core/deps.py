"""FastAPI dependencies: the session (commit on success, jobs after the commit) and the device."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from app.core.config import Settings
from app.core.errors import Unauthorized
from app.core.jobs import commit_and_dispatch, rollback_and_drop
from app.core.runtime import Runtime
from app.devices.models import Device


def get_runtime(request: Request) -> Runtime:
    return request.app.state.runtime


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]


def get_settings_dep(runtime: RuntimeDep) -> Settings:
    return runtime.settings


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]


def get_session(request: Request, runtime: RuntimeDep) -> Iterator[Session]:
    """One session per request: committed when the route returns, rolled back on an
    error; the jobs the route enqueued are sent only after the commit. GET and HEAD only
    read (on SQLite their transactions begin deferred and never wait for a writer)."""
    reads_only = request.method in ("GET", "HEAD") and runtime.read_session_factory is not None
    session = (runtime.read_session_factory if reads_only else runtime.session_factory)()
    try:
        yield session
        commit_and_dispatch(session, runtime.dispatcher)
    except BaseException:
        rollback_and_drop(session)
        raise
    finally:
        session.close()


#: scope="function": the commit (and the jobs after it) happen before the response is sent,
#: so a 202 always means "stored"; FastAPI's default would commit after the response.
SessionDep = Annotated[Session, Depends(get_session, scope="function")]

_bearer = HTTPBearer(auto_error=False, description="The token from POST /v1/devices")


def current_device(
    session: SessionDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> Device:
    """The device whose token is in ``Authorization: Bearer ...`` (401 otherwise)."""
    from app.devices.service import device_for_token

    if credentials is None or credentials.scheme.lower() != "bearer" or not credentials.credentials:
        raise Unauthorized(
            "An Authorization: Bearer token is required (get one from POST /v1/devices)."
        )
    device = device_for_token(session=session, token=credentials.credentials)
    if device is None:
        raise Unauthorized("The bearer token is not valid.")
    # End the lookup's transaction: on SQLite it holds the write lock (BEGIN IMMEDIATE),
    # which must not stay taken while the upload streams in.
    session.commit()
    return device


CurrentDevice = Annotated[Device, Depends(current_device)]

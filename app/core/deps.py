"""FastAPI dependencies: the runtime, its settings, and the session (commit on success, jobs
after the commit). The device of a request is ``app.devices.deps``' dependency."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from app.core.config import Settings
from app.core.jobs import commit_and_dispatch, rollback_and_drop
from app.core.runtime import Runtime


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

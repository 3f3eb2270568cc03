"""Who reads: an agency's ``X-API-Key`` (logged by the key's name, never the key), and the
device whose ``Authorization: Bearer`` token came with a read of the anomalies."""

from __future__ import annotations

import logging
import sys
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials

from app.agencies.service import key_for
from app.core.deps import SessionDep
from app.core.errors import ServiceError, error_response
from app.devices.deps import bearer, current_device
from app.devices.models import Device

#: The header an agency's key goes in. Never in the query string: URLs end up in access
#: logs, browser histories and Referer headers.
API_KEY_HEADER = "X-API-Key"
#: The challenge of a 401 for a wrong agency key (RFC 9110, section 11.6.1).
API_KEY_CHALLENGE = f'ApiKey header="{API_KEY_HEADER}"'
#: Where the request's agency key name is kept for the request log (``request.state``).
STATE_KEY = "agency_key_name"

#: One line per request made with an agency key: the key's name, the request and its status.
request_log = logging.getLogger("pavetrace.agency_requests")

_api_key = APIKeyHeader(
    name=API_KEY_HEADER, auto_error=False, scheme_name="AgencyKey",
    description="An agency's key, from `pavetrace agency-key create NAME`: shows the anomalies "
    "not yet published (seen by fewer than PAVETRACE_PUBLISH_MIN_DEVICES devices)")

#: The challenges a 401 of the anomaly routes carries, as an OpenAPI response header.
_CHALLENGE_HEADER = {"WWW-Authenticate": {
    "description": f"Bearer for a device's token, {API_KEY_CHALLENGE} for an agency's key",
    "required": True, "schema": {"type": "string"}}}
#: The 401 of the routes that read with an optional agency key or device token.
READER_UNAUTHORIZED = {401: error_response(
    f"An {API_KEY_HEADER} that is no agency's key (or a revoked one), an Authorization: Bearer "
    "token that is no device's, or mine=true without a device's token",
    headers=_CHALLENGE_HEADER)}


class UnknownAgencyKey(ServiceError):
    status_code = 401

    def __init__(self) -> None:
        super().__init__(
            f"The {API_KEY_HEADER} header holds no agency's key, or a revoked one; ask the "
            "service's operators for a key (pavetrace agency-key create NAME).",
            field=API_KEY_HEADER, headers={"WWW-Authenticate": API_KEY_CHALLENGE})


def current_agency(
    request: Request, session: SessionDep,
    key: Annotated[str | None, Depends(_api_key)],
) -> str | None:
    """The name of the agency key in ``X-API-Key`` (None without one; 401 for a key that is
    no live agency key). The request log names it (:class:`AgencyRequestLog`)."""
    if key is None:
        return None
    agency_key = key_for(session=session, key=key)
    if agency_key is None:
        request_log.warning("%s %s: refused an unknown %s", request.method, request.url.path,
                            API_KEY_HEADER)
        raise UnknownAgencyKey()
    setattr(request.state, STATE_KEY, agency_key.name)
    return agency_key.name


def optional_device(
    session: SessionDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
) -> Device | None:
    """The device whose token is in ``Authorization: Bearer ...``; None without one (401 for
    a token that is no device's, as :func:`app.devices.deps.current_device`)."""
    if credentials is None:
        return None
    return current_device(session, credentials)


CurrentAgency = Annotated[str | None, Depends(current_agency)]
OptionalDevice = Annotated[Device | None, Depends(optional_device)]


class AgencyRequestLog:
    """ASGI middleware: when a request was made with an agency key, one line on
    ``pavetrace.agency_requests`` with the key's name, the method, the path and query and the
    status, once the answer starts. The key itself is never logged."""

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        state = scope.setdefault("state", {})

        async def logging_send(message) -> None:
            if message["type"] == "http.response.start" and state.get(STATE_KEY):
                # as received, percent-encoded: a decoded path could hold a line break
                path = scope.get("raw_path") or scope.get("path", "").encode("utf-8")
                query = scope.get("query_string", b"")
                target = (path + (b"?" + query if query else b"")).decode("latin-1")
                request_log.info("agency key %r: %s %s %d", state[STATE_KEY], scope["method"],
                                 target, message["status"])
            await send(message)

        await self.app(scope, receive, logging_send)


def show_request_log() -> None:
    """Make sure the agency request lines are written (to stderr, as uvicorn's own) when
    nothing else configured logging: Python's fallback prints only warnings."""
    request_log.setLevel(logging.INFO)
    if not request_log.hasHandlers():
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(levelname)s:     %(message)s"))
        request_log.addHandler(handler)

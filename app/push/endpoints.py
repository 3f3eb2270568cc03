"""The push routes: a device's push URL (its bearer token), and the URL Sensor Logger posts
its messages to (the secret in its path; no other authentication, since the app cannot be
relied on to send a header). The secret never reaches a log: :func:`hide_push_secrets`
takes it out of the access log's lines."""

from __future__ import annotations

import logging
import re
from typing import Annotated

from fastapi import APIRouter, Path, Request, Response
from starlette.routing import Route

from app.core.deps import RuntimeDep, SessionDep, SettingsDep
from app.core.errors import (
    UNAUTHORIZED,
    InvalidInput,
    PayloadTooLarge,
    error_response,
)
from app.devices.deps import CurrentDevice
from app.push import service
from app.push.schemas import PushAccepted, PushUrl
from app.push.writer import writer_of

router = APIRouter(tags=["push"])

_SECRET = re.compile(re.escape(service.PUSH_PATH) + r"[^/?#\s\"']+")
#: What a secret is replaced with in a log line.
HIDDEN = service.PUSH_PATH + "{secret}"


class _HideSecrets(logging.Filter):
    """Replaces the secret of a push URL in a record's message and arguments."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str) and service.PUSH_PATH in record.msg:
            record.msg = _SECRET.sub(HIDDEN, record.msg)
        if isinstance(record.args, tuple) and any(
                isinstance(a, str) and service.PUSH_PATH in a for a in record.args):
            record.args = tuple(_SECRET.sub(HIDDEN, a) if isinstance(a, str) else a
                                for a in record.args)
        return True


#: The loggers that write request paths: uvicorn's, the agency request log, and the log of
#: unhandled errors (``app.core.errors``).
PATH_LOGGERS = ("uvicorn.access", "uvicorn.error", "pavetrace.agency_requests",
                "app.core.errors")


def hide_push_secrets() -> None:
    """Keep push secrets out of the loggers that write request paths (once per process)."""
    for name in PATH_LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, _HideSecrets) for f in logger.filters):
            logger.addFilter(_HideSecrets())


@router.post("/v1/devices/me/push-url", status_code=201, response_model=PushUrl,
             tags=["devices"], responses={**UNAUTHORIZED})
def create_push_url(request: Request, session: SessionDep, settings: SettingsDep,
                    device: CurrentDevice) -> PushUrl:
    """A new push URL for this device, to paste into Sensor Logger (Settings, Data Streaming,
    HTTP Push); shown this once. The URL before stops working. Each recording the app pushes
    to it becomes one of the device's trips."""
    row, path = service.create_push_url(session=session, device=device)
    # The answer goes only to the device that asked, with its token: the address it reached
    # the service at cannot mislead anyone else (links in other answers never use it).
    base = settings.public_base_url or str(request.base_url).rstrip("/")
    return PushUrl(url=base + path, path=path, created_at=row.created_at,
                   quiet_s=settings.push_quiet_s)


@router.delete("/v1/devices/me/push-url", status_code=204, response_class=Response,
               tags=["devices"], responses={**UNAUTHORIZED})
def revoke_push_url(session: SessionDep, device: CurrentDevice) -> Response:
    """Revoke this device's push URL: messages sent to it are refused (404) from now on. A
    recording already pushed still becomes a trip."""
    service.revoke_push_url(session=session, device=device)
    return Response(status_code=204)


Secret = Annotated[str, Path(min_length=1, max_length=200,
                             description="The secret of the device's push URL")]


def _too_large(limit: int) -> PayloadTooLarge:
    return PayloadTooLarge(f"The message is larger than the limit of {limit} bytes "
                           "(PAVETRACE_PUSH_MAX_MESSAGE_BYTES).")


async def _answer(runtime, secret: str, headers: dict[bytes, bytes], receive) -> bytes:
    """The body read (413 over the limit, by its Content-Length or as it streams in), then
    stored by the push threads (``app.push.writer``: no database work on the event loop);
    the answer's JSON, once committed."""
    limit = runtime.settings.push_max_message_bytes
    declared = headers.get(b"content-length", b"")
    if declared.isdigit() and int(declared) > limit:
        raise _too_large(limit)
    body = bytearray()
    while True:
        message = await receive()
        if message["type"] == "http.disconnect":  # nobody reads the answer; nothing stored
            raise InvalidInput("The message ended before its body did (the phone went away); "
                               "nothing was stored.", field="body")
        body += message.get("body", b"")
        if len(body) > limit:
            raise _too_large(limit)
        if not message.get("more_body", False):
            break
    encoding = headers.get(b"content-encoding")
    return await writer_of(runtime).store(
        secret, bytes(body), None if encoding is None else encoding.decode("latin-1"))


class PushLane:
    """``POST /v1/push/sensorlogger/{secret}`` as a plain ASGI app, the route's lane: the
    same answers as :func:`push_message`, without what FastAPI does for every route (the
    match among all routes, the dependencies, the request object and the response model),
    which was a third of a message's time in the API. Errors are raised to the app's
    handlers, as the route's are."""

    async def __call__(self, scope, receive, send) -> None:
        answer = await _answer(scope["app"].state.runtime, scope["path_params"]["secret"],
                               dict(scope["headers"]), receive)
        await send({"type": "http.response.start", "status": 200, "headers": [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(answer)).encode())]})
        await send({"type": "http.response.body", "body": answer})


def install_push_lane(app) -> None:
    """Put :class:`PushLane` before every route of the app (the documented route stays, and
    answers an app that includes only this router)."""
    app.router.routes.insert(0, Route(service.PUSH_PATH + "{secret}", PushLane(),
                                      methods=["POST"], include_in_schema=False))


@router.post(
    "/v1/push/sensorlogger/{secret}", response_model=PushAccepted,
    openapi_extra={"requestBody": {"required": True, "description": "One message of Sensor "
                                   "Logger's HTTP Push (Content-Encoding: gzip is accepted)",
                                   "content": {"application/json": {"schema": {
                                       "type": "object"}}}}},
    responses={
        404: error_response("No live push URL holds this secret"),
        413: error_response("The message is larger than PAVETRACE_PUSH_MAX_MESSAGE_BYTES "
                            "(also after gzip)"),
        415: error_response("A Content-Encoding other than gzip"),
        422: error_response("The message is not Sensor Logger's (the sentence says what, "
                            "field where)"),
    })
async def push_message(request: Request, runtime: RuntimeDep, secret: Secret) -> Response:
    """One message of Sensor Logger's HTTP Push: stored before the 200 (a repeat of a stored
    messageId is answered 200 and kept once). A session's first message makes its trip,
    recording; once no message came for PAVETRACE_PUSH_QUIET_S the trip is queued."""
    answer = await _answer(runtime, secret, dict(request.scope["headers"]), request.receive)
    # already the answer's JSON (PushAccepted's): not validated and serialized again
    return Response(answer, media_type="application/json")

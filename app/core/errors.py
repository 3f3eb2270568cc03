"""Errors of the service and the handlers that turn every error into ``{"detail": ...}`` JSON."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

log = logging.getLogger(__name__)


class ServiceError(Exception):
    """An error meant for the client: HTTP status, one sentence and the field at fault."""

    status_code = 400

    def __init__(self, detail: str, *, field: str | None = None, status_code: int | None = None,
                 headers: dict[str, str] | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.field = field
        self.headers = headers
        if status_code is not None:
            self.status_code = status_code


class NotFound(ServiceError):
    status_code = 404


class Unauthorized(ServiceError):
    status_code = 401

    def __init__(self, detail: str) -> None:
        super().__init__(detail, headers={"WWW-Authenticate": "Bearer"})


class InvalidInput(ServiceError):
    status_code = 422


class PayloadTooLarge(ServiceError):
    status_code = 413


class UnsupportedMediaType(ServiceError):
    status_code = 415


class Conflict(ServiceError):
    status_code = 409


class ServiceUnavailable(ServiceError):
    """503: the service is busy; ``retry_after_s`` goes into the Retry-After header."""

    status_code = 503

    def __init__(self, detail: str, *, retry_after_s: int, field: str | None = None) -> None:
        super().__init__(detail, field=field, headers={"Retry-After": str(int(retry_after_s))})


class FieldError(BaseModel):
    """One thing wrong in a request, when more than one is."""

    model_config = ConfigDict(extra="forbid")

    field: str | None = Field(description="The field, query parameter or header at fault "
                              "(null when the request as a whole is)")
    message: str = Field(description="What is wrong with it")


class ErrorOut(BaseModel):
    """Every error the service answers (4xx and 5xx): one sentence, and the field at fault."""

    model_config = ConfigDict(extra="forbid")

    detail: str = Field(description="One sentence saying what is wrong and what to do")
    field: str | None = Field(default=None, description="The field, query parameter or header "
                              "at fault, when there is one (absent otherwise)")
    errors: list[FieldError] | None = Field(
        default=None, description="Every field at fault, when more than one is (absent "
        "otherwise); detail names the first")


def error_response(description: str, **extra) -> dict:
    """An entry of a route's OpenAPI ``responses``: the error model and what it means."""
    return {"model": ErrorOut, "description": description, **extra}


#: The headers some errors carry, as OpenAPI response headers.
WWW_AUTHENTICATE = {"WWW-Authenticate": {
    "description": "Bearer: the scheme the token must be sent with", "required": True,
    "schema": {"type": "string"}}}
RETRY_AFTER = {"Retry-After": {
    "description": "Seconds to wait before sending the request again", "required": True,
    "schema": {"type": "integer", "minimum": 1}}}

#: 401 of the routes that need a device's token (app.devices.deps.current_device).
UNAUTHORIZED = {401: error_response(
    "No Authorization: Bearer token, or not a valid one", headers=WWW_AUTHENTICATE)}

#: What every route may answer, whatever it does: the middleware (app.core.middleware)
#: refuses a request before any route sees it, and a bug is a 500.
EVERY_ROUTE = {
    400: error_response("The Host header names no host this service answers to "
                        "(PAVETRACE_ALLOWED_HOSTS), or Content-Length is not a number"),
    413: error_response("The request's Content-Length is over PAVETRACE_MAX_BODY_BYTES"),
    500: error_response("A bug in the service; it has been logged"),
}


#: What FastAPI says when a JSON body cannot be parsed for another reason than bad syntax
#: (``json.loads`` raised something other than JSONDecodeError): the cause decides our answer.
_BODY_PARSE_ERRORS: tuple[tuple[type[BaseException], str], ...] = (
    (RecursionError, "The body is not JSON that can be read: its arrays or objects are nested "
     "too deeply."),
    (UnicodeDecodeError, "The body is not UTF-8 text, so it is not JSON."),
)


def _loc(loc: tuple) -> str:
    parts = [str(p) for p in loc if p not in ("body", "query", "path", "header")]
    text = ""
    for p in parts:
        text += f"[{p}]" if p.isdigit() else (f".{p}" if text else p)
    return text


def describe_validation_errors(errors: list[dict]) -> tuple[str, str | None, list[dict]]:
    """One sentence naming the first field at fault, plus the list of all errors."""
    items = []
    for e in errors:
        msg = str(e.get("msg", "is not valid"))
        for prefix in ("Value error, ", "Assertion failed, "):
            if msg.startswith(prefix):
                msg = msg[len(prefix):]
        items.append({"field": _loc(tuple(e.get("loc", ()))) or None, "message": msg})
    if not items:
        return "The request is not valid.", None, []
    first = items[0]
    sentence = first["message"]
    if first["field"] and not sentence.startswith(first["field"]):
        sentence = f"{first['field']}: {sentence}"
    if not sentence.endswith("."):
        sentence += "."
    return sentence, first["field"], items


def _body(detail: str, field: str | None, errors: list[dict] | None = None) -> dict:
    body: dict = {"detail": detail}
    if field:
        body["field"] = field
    if errors and len(errors) > 1:
        body["errors"] = errors
    return body


def install_error_handlers(app: FastAPI) -> None:
    """Every error becomes JSON ``{"detail": sentence, "field": ...}``; bugs are logged and 500."""

    @app.exception_handler(ServiceError)
    async def _service_error(_request: Request, exc: ServiceError) -> JSONResponse:
        return JSONResponse(_body(exc.detail, exc.field), exc.status_code, headers=exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _request_validation(_request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = list(exc.errors())
        if errors and errors[0].get("type") == "json_invalid":
            why = (errors[0].get("ctx") or {}).get("error", errors[0].get("msg", "invalid"))
            return JSONResponse(_body(f"The body is not valid JSON: {why}.", "body"), 422)
        detail, field, items = describe_validation_errors(errors)
        return JSONResponse(_body(detail, field, items), 422)

    @app.exception_handler(ValidationError)
    async def _validation(_request: Request, exc: ValidationError) -> JSONResponse:
        detail, field, items = describe_validation_errors(list(exc.errors()))
        return JSONResponse(_body(detail, field, items), 422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        for cause, sentence in _BODY_PARSE_ERRORS:
            if exc.status_code == 400 and isinstance(exc.__cause__, cause):
                return JSONResponse(_body(sentence, "body"), 422)
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        return JSONResponse({"detail": detail}, exc.status_code, headers=exc.headers)

    @app.exception_handler(Exception)
    async def _bug(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return JSONResponse({"detail": "Internal error; it has been logged."}, 500)

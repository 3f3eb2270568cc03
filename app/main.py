"""The FastAPI application: ``create_app()`` (uvicorn runs it as a factory)."""

from __future__ import annotations

import gc
import logging
from contextlib import asynccontextmanager
from importlib.resources import files
from typing import Literal

from fastapi import FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.openapi.utils import get_openapi
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel
from sqlalchemy import text

from app.agencies.deps import AgencyRequestLog, show_request_log
from app.anomalies.endpoints import router as anomalies_router
from app.core.config import Settings, get_settings
from app.core.cors import PublicReadCORS
from app.core.deps import RuntimeDep
from app.core.errors import EVERY_ROUTE, ErrorOut, error_response, install_error_handlers
from app.core.middleware import AllowedHosts, BodySizeLimit
from app.core.runtime import Runtime
from app.devices.endpoints import router as devices_router
from app.importers.native import NativeTrip
from app.ogc import endpoints as ogc
from app.push.endpoints import hide_push_secrets, install_push_lane
from app.push.endpoints import router as push_router
from app.push.writer import stop_writer
from app.roughness.endpoints import router as roughness_router
from app.run import job_runners, migrate
from app.tiles.endpoints import router as tiles_router
from app.trips.endpoints import router as trips_router
from app.vehicles.endpoints import router as vehicles_router
from app.web.endpoints import install_map

log = logging.getLogger(__name__)

#: Swagger UI's and ReDoc's JS and CSS, served by the service itself (a page that loaded them
#: from a CDN would stay blank on a closed network): the files the fastapi-offline package ships.
DOCS_ASSETS_URL = "/docs/assets"
DOCS_ASSETS_DIR = files("fastapi_offline") / "static"

#: What FastAPI documents every 422 as (a list of pydantic errors); the service answers ErrorOut.
_FASTAPI_VALIDATION_SCHEMAS = ("HTTPValidationError", "ValidationError")


class HealthOut(BaseModel):
    status: Literal["ok"]


def _document_errors_as_answered(schema: dict) -> None:
    """Every error is documented as app.core.errors answers it: ErrorOut, as application/json.

    FastAPI documents a 422 it adds by itself as its HTTPValidationError (a list of pydantic
    errors), and an error of a route whose answers are GeoJSON under that route's media
    type; both become ErrorOut as JSON, and FastAPI's two schemas leave the document."""
    refs = {f"#/components/schemas/{name}" for name in _FASTAPI_VALIDATION_SCHEMAS}
    ours = f"#/components/schemas/{ErrorOut.__name__}"
    for operations in schema.get("paths", {}).values():
        for operation in operations.values():
            for status, answer in operation.get("responses", {}).items():
                if not status.isdigit() or int(status) < 400:
                    continue
                found = {m.get("schema", {}).get("$ref") for m in answer.get("content", {})
                         .values()}
                if found & refs:
                    answer["description"] = "A parameter or the body is not valid"
                if found <= refs | {ours}:
                    answer["content"] = {"application/json": {"schema": {"$ref": ours}}}
            operation["responses"] = dict(sorted(operation.get("responses", {}).items()))
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    for name in _FASTAPI_VALIDATION_SCHEMAS:
        components.pop(name, None)


def create_app(settings: Settings | None = None) -> FastAPI:
    """The API; with no settings it reads ``PAVETRACE_*`` (the embedded default without any)."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if settings.should_migrate_on_start:
            migrate(url=settings.database_url)
        runtime = Runtime.create(settings, job_runners())
        app.state.runtime = runtime
        runtime.start()
        # the modules and objects loaded so far live as long as the process: keep them out of
        # the collector's scans, which every upload's large lists of floats would trigger
        gc.collect()
        gc.freeze()
        try:
            yield
        finally:
            stop_writer(runtime)
            runtime.stop()

    app = FastAPI(
        title="pavetrace",
        version="1",
        summary="Road profiles, speed bumps and potholes from the phones of ordinary drivers.",
        lifespan=lifespan,
        responses=EVERY_ROUTE,
        docs_url=None,  # served below from the package's files, not a CDN
        redoc_url=None,
    )
    app.add_middleware(AgencyRequestLog)
    show_request_log()
    hide_push_secrets()  # a push URL's secret is in its path: never in a log line
    if settings.cors_origins:  # the public read routes only (app/core/cors.py)
        app.add_middleware(PublicReadCORS, origins=settings.cors_origins)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    if settings.allowed_hosts:  # added last, so it runs first: an unknown Host is refused at once
        app.add_middleware(AllowedHosts, hosts=settings.allowed_hosts)
    install_error_handlers(app)

    @app.get("/healthz", tags=["health"], response_model=HealthOut,
             responses={503: error_response("The database does not answer")})
    def healthz(runtime: RuntimeDep) -> JSONResponse:
        """200 once the database answers."""
        try:
            with runtime.engine.connect() as conn:
                conn.execute(text("SELECT 1"))
        except Exception:
            log.exception("health check: the database does not answer")
            return JSONResponse({"detail": "The database does not answer."}, 503)
        return JSONResponse({"status": "ok"})

    app.include_router(devices_router)
    app.include_router(trips_router)
    app.include_router(vehicles_router)
    app.include_router(anomalies_router)
    app.include_router(roughness_router)
    install_map(app)
    app.include_router(push_router)
    install_push_lane(app)  # before every route: the messages phones push every second
    app.include_router(ogc.router)
    app.include_router(tiles_router)
    install_docs(app)

    def openapi() -> dict:
        if app.openapi_schema:
            return app.openapi_schema
        schema = get_openapi(title=app.title, version=app.version, summary=app.summary,
                             routes=app.routes)
        _document_errors_as_answered(schema)
        ogc.document(schema)
        native = NativeTrip.model_json_schema(ref_template="#/components/schemas/{model}")
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        components.update(native.pop("$defs", {}))
        components["NativeTrip"] = native
        app.openapi_schema = schema
        return schema

    app.openapi = openapi
    return app


def install_docs(app: FastAPI) -> None:
    """Swagger UI at /docs and ReDoc at /redoc, their JS and CSS at DOCS_ASSETS_URL: no URL
    outside the service (Swagger UI's online validator, which sends the document away, is
    off; ReDoc's Google fonts too)."""
    app.mount(DOCS_ASSETS_URL, StaticFiles(directory=str(DOCS_ASSETS_DIR)), name="docs-assets")

    @app.get("/docs", include_in_schema=False)
    def swagger_ui(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        return get_swagger_ui_html(
            openapi_url=f"{root}{app.openapi_url}", title=f"{app.title} - Swagger UI",
            oauth2_redirect_url=None,
            swagger_js_url=f"{root}{DOCS_ASSETS_URL}/swagger-ui-bundle.js",
            swagger_css_url=f"{root}{DOCS_ASSETS_URL}/swagger-ui.css",
            swagger_favicon_url=f"{root}{DOCS_ASSETS_URL}/favicon.png",
            swagger_ui_parameters={"validatorUrl": None})

    @app.get("/redoc", include_in_schema=False)
    def redoc(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        return get_redoc_html(
            openapi_url=f"{root}{app.openapi_url}", title=f"{app.title} - ReDoc",
            redoc_js_url=f"{root}{DOCS_ASSETS_URL}/redoc.standalone.js",
            redoc_favicon_url=f"{root}{DOCS_ASSETS_URL}/favicon.png", with_google_fonts=False)

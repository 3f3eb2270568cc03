"""OGC API Features routes under ``/ogc``: the landing page, conformance, the collections,
their items by ``bbox``, ``datetime``, ``limit`` and ``offset``, one item by id.

Every error of these routes is OGC API's exception JSON (:class:`OGCException`): 400 for a
parameter that is wrong or unknown, 404 for an unknown collection or feature, 401 for an
X-API-Key that is no agency's. Anyone sees what ``GET /v1/anomalies`` and ``/v1/roughness``
publish; an agency's X-API-Key sees everything (the repaired anomalies, as there, only when
``status`` asks for them)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Literal

from fastapi import APIRouter, Path, Query, Request
from fastapi.dependencies.models import Dependant
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute

from app.agencies.deps import API_KEY_CHALLENGE, CurrentAgency
from app.anomalies.endpoints import GEOMETRY_QUERY
from app.anomalies.listing import GeoJSONResponse
from app.anomalies.schemas import GeometryKind, StatusQuery
from app.core.deps import SessionDep, SettingsDep
from app.core.errors import ErrorOut, ServiceError, describe_validation_errors
from app.maplayers import Query as LayerQuery
from app.ogc import service
from app.ogc.schemas import (
    CONFORMANCE,
    Collection,
    Collections,
    Conformance,
    LandingPage,
    OGCException,
    OGCFeature,
    OGCFeatureCollection,
)
from app.ogc.service import DEFAULT_LIMIT, MAX_LIMIT, MAX_OFFSET

PREFIX = "/ogc"
#: The ``code`` of OGC API's exception for each status these routes answer.
CODES = {400: "InvalidParameterValue", 401: "Unauthorized", 404: "NotFound"}


def ogc_error(status: int, detail: str, field: str | None = None,
              headers: dict[str, str] | None = None) -> JSONResponse:
    body = {"code": CODES.get(status, "ServerError"), "description": detail, "detail": detail}
    if field:
        body["field"] = field
    return JSONResponse(body, status, headers=headers)


def _query_names(dependant: Dependant) -> set[str]:
    """The query parameters of a route, its dependencies' too."""
    names = {p.alias for p in dependant.query_params}
    for sub in dependant.dependencies:
        names |= _query_names(sub)
    return names


class OGCRoute(APIRoute):
    """A route whose errors are OGC API exceptions: a query parameter the route does not
    define (OGC API Features /req/core/query-param-unknown) or one that is not valid is 400
    (where the service's other routes say 422), and the service's errors keep their status
    and sentence."""

    def get_route_handler(self) -> Callable:
        handler = super().get_route_handler()
        known = _query_names(self.dependant)

        async def ogc_handler(request: Request) -> Response:
            unknown = sorted(set(request.query_params) - known)
            if unknown:
                allowed = ", ".join(sorted(known)) or "none"
                return ogc_error(400, f"Unknown query parameter {unknown[0]!r}; this route "
                                 f"takes {allowed}.", unknown[0])
            try:
                return await handler(request)
            except RequestValidationError as exc:
                detail, field, _items = describe_validation_errors(list(exc.errors()))
                return ogc_error(400, detail, field)
            except ServiceError as exc:
                status = 400 if exc.status_code == 422 else exc.status_code
                return ogc_error(status, exc.detail, exc.field, exc.headers)

        return ogc_handler


router = APIRouter(prefix=PREFIX, tags=["OGC API Features"], route_class=OGCRoute)

#: Both a bad parameter (an OGC exception) and, before any route, an unknown Host (the
#: service's error: app.core.middleware) are 400.
_BAD_REQUEST = {400: {"model": OGCException | ErrorOut, "description":
                      "A query parameter is wrong or unknown (an OGC exception), or the Host "
                      "header names no host this service answers to"}}
_UNAUTHORIZED = {401: {"model": OGCException, "description": "An X-API-Key that is no "
                       "agency's key (or a revoked one)",
                       "headers": {"WWW-Authenticate": {
                           "description": API_KEY_CHALLENGE, "required": True,
                           "schema": {"type": "string"}}}}}
_NO_COLLECTION = {404: {"model": OGCException, "description": "There is no such collection"}}
_NO_FEATURE = {404: {"model": OGCException, "description": "There is no such collection, "
                     "or no such feature in it that the reader may see"}}
#: No credential is needed (OpenAPI says so with an empty requirement): anyone reads the
#: published features, an agency's X-API-Key everything.
_ANONYMOUS_TOO = {"security": [{}]}

Format = Annotated[Literal["json"] | None, Query(
    description="The encoding: json (GeoJSON for features), the only one")]
CollectionId = Annotated[str, Path(alias="collectionId", max_length=100,
                                   description="anomalies or roughness")]
Geometry = Annotated[GeometryKind, GEOMETRY_QUERY]


@router.get("", response_model=LandingPage, responses=_BAD_REQUEST,
            summary="Landing page")
def landing(request: Request, settings: SettingsDep, f: Format = None) -> JSONResponse:
    """What the service offers: links to its API definition, conformance and collections."""
    return JSONResponse(service.landing_page(request, settings))


@router.get("/conformance", response_model=Conformance, responses=_BAD_REQUEST,
            summary="Conformance classes")
def conformance(f: Format = None) -> JSONResponse:
    """The conformance classes of OGC API Features Part 1 implemented: Core and GeoJSON."""
    return JSONResponse({"conformsTo": list(CONFORMANCE)})


@router.get("/collections", response_model=Collections, openapi_extra=_ANONYMOUS_TOO,
            responses={**_BAD_REQUEST, **_UNAUTHORIZED}, summary="The collections")
def list_collections(request: Request, session: SessionDep, settings: SettingsDep,
                     agency: CurrentAgency, f: Format = None) -> JSONResponse:
    """Every collection, with its extent (that of what the reader may see)."""
    return JSONResponse(service.collections(request, settings, session,
                                            everything=agency is not None))


@router.get("/collections/{collectionId}", response_model=Collection,
            openapi_extra=_ANONYMOUS_TOO,
            responses={**_BAD_REQUEST, **_UNAUTHORIZED, **_NO_COLLECTION},
            summary="One collection")
def read_collection(request: Request, session: SessionDep, settings: SettingsDep,
                    agency: CurrentAgency, collection_id: CollectionId,
                    f: Format = None) -> JSONResponse:
    """A collection: its title, extent (box and days) and links to its items."""
    layer = service.layer_or_404(collection_id)
    return JSONResponse(service.collection(request, settings, session, layer,
                                           everything=agency is not None))


@router.get("/collections/{collectionId}/items", response_model=OGCFeatureCollection,
            response_class=GeoJSONResponse, openapi_extra=_ANONYMOUS_TOO,
            responses={**_BAD_REQUEST, **_UNAUTHORIZED, **_NO_COLLECTION},
            summary="A collection's features")
def read_items(
    request: Request, session: SessionDep, settings: SettingsDep, agency: CurrentAgency,
    collection_id: CollectionId,
    bbox: Annotated[str | None, Query(
        max_length=200, description="minLon,minLat,maxLon,maxLat (CRS84; six numbers with "
        "heights, which are ignored)")] = None,
    datetime: Annotated[str | None, Query(  # noqa: A002  (OGC API's name)
        max_length=100, description="An RFC 3339 instant or interval (../end, start/..): "
        "the features a trip saw at some time of it. Public times are days (UTC), so any "
        "time of a day matches what was seen that day")] = None,
    limit: Annotated[int, Query(ge=1, le=MAX_LIMIT)] = DEFAULT_LIMIT,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
    geometry: Geometry = "line",
    status: Annotated[StatusQuery | None, Query(
        description="anomalies: current (the default: active and possibly_repaired), all, or "
        "one status; the repaired are left out unless asked for. Other collections have "
        "none")] = None,
    f: Format = None,
) -> GeoJSONResponse:
    """One page of the collection's features in id order, with numberMatched and the next
    and prev links."""
    layer = service.layer_or_404(collection_id)
    box = service.parse_bbox(bbox) if bbox is not None else None
    start, end = (service.public_interval(*service.parse_datetime(datetime))
                  if datetime is not None else (None, None))
    query = LayerQuery(bbox=box, start=start, end=end, limit=limit, offset=offset,
                       everything=agency is not None, geometry=geometry, status=status)
    return GeoJSONResponse(service.items(request, settings, session, layer, query))


@router.get("/collections/{collectionId}/items/{featureId}", response_model=OGCFeature,
            response_class=GeoJSONResponse, openapi_extra=_ANONYMOUS_TOO,
            responses={**_BAD_REQUEST, **_UNAUTHORIZED, **_NO_FEATURE},
            summary="One feature")
def read_item(
    request: Request, session: SessionDep, settings: SettingsDep, agency: CurrentAgency,
    collection_id: CollectionId,
    feature_id: Annotated[str, Path(alias="featureId", max_length=100)],
    geometry: Geometry = "line",
    f: Format = None,
) -> GeoJSONResponse:
    """One feature by its id (404 for one the reader may not see, as for one that does not
    exist)."""
    layer = service.layer_or_404(collection_id)
    return GeoJSONResponse(service.item(request, settings, session, layer, feature_id,
                                        everything=agency is not None, geometry=geometry))


def document(schema: dict) -> None:
    """In the OpenAPI document, the /ogc routes answer no 422 (FastAPI adds one to every
    route with parameters): a parameter that is not valid is 400 there; and their errors
    are JSON, as answered, also where the route's features are GeoJSON."""
    for path, operations in schema.get("paths", {}).items():
        if path == PREFIX or path.startswith(PREFIX + "/"):
            for operation in operations.values():
                answers = operation.get("responses", {})
                answers.pop("422", None)
                for status, answer in answers.items():
                    if status.isdigit() and int(status) >= 400:  # JSON, not the route's GeoJSON
                        answer["content"] = {"application/json": next(
                            iter(answer.get("content", {}).values()))}

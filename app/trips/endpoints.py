from __future__ import annotations

import time
from typing import Annotated

from fastapi import APIRouter, Path, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from app.anomalies.endpoints import own_url
from app.core.deps import RuntimeDep, SessionDep, SettingsDep
from app.core.errors import RETRY_AFTER, UNAUTHORIZED, error_response
from app.core.ratelimit import UPLOADS_LIMITED, RateLimitsDep, count_upload
from app.core.responses import PNG_ANSWER, PNGResponse
from app.devices.deps import CurrentDevice, RateLimitedDevice
from app.trips import service, transport
from app.trips.schemas import ProfileOut, TripAccepted, TripOut, TripPage

router = APIRouter(prefix="/v1/trips", tags=["trips"])

TripId = Annotated[str, Path(min_length=1, max_length=64)]

# The body is read by hand (to dispatch on Content-Type); its schema is published anyway
# (NativeTrip is added to the components by app.main).
_UPLOAD_BODY = {
    "requestBody": {
        "required": True,
        "description": "The project's JSON (below); or, when app.importers is installed, a "
        "Sensor Logger JSON array or a Sensor Logger / phyphox zip. Content-Encoding: gzip "
        "is accepted.",
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/NativeTrip"}},
            "application/zip": {"schema": {"type": "string", "format": "binary"}},
        },
    }
}

#: Where the trip can be read (GET /v1/trips/{trip_id}).
_LOCATION = {"Location": {"description": "The trip's URL: /v1/trips/{trip_id}", "required": True,
                          "schema": {"type": "string"}}}

_UPLOAD_RESPONSES = {
    202: {"description": "Stored raw; it is processed in the background", "headers": _LOCATION},
    200: {"model": TripAccepted, "headers": _LOCATION,
          "description": "A retry: this client_trip_id was stored before with the same body"},
    **UNAUTHORIZED,
    409: error_response("This client_trip_id was stored before with a different body"),
    413: error_response("The body is larger than PAVETRACE_MAX_BODY_BYTES (also after gzip), "
                        "or a file inside a zip expands to too much"),
    415: error_response("A kind of file pavetrace does not read, a Content-Type it does not "
                        "accept, or a Content-Encoding other than gzip"),
    422: error_response("Something in the trip or the query is wrong (the sentence says what, "
                        "field where)"),
    **UPLOADS_LIMITED,
    503: error_response(
        "The process is decoding as many uploads as it may at once "
        "(PAVETRACE_MAX_CONCURRENT_DECODES); send it again after Retry-After seconds",
        headers=RETRY_AFTER),
}

_NOT_YOURS = {404: error_response("This device has no such trip")}
_BAD_TRIP_ID = {422: error_response("trip_id is longer than 64 characters")}


@router.post("", status_code=202, response_model=TripAccepted, openapi_extra=_UPLOAD_BODY,
             responses=_UPLOAD_RESPONSES)
async def upload_trip(
    request: Request,
    session: SessionDep,
    device: RateLimitedDevice,
    runtime: RuntimeDep,
    limits: RateLimitsDep,
    vehicle_id: Annotated[str | None, Query(min_length=1, max_length=100)] = None,
    wheelbase_m: Annotated[float | None, Query(ge=1.0, le=8.0)] = None,
    client_trip_id: Annotated[str | None, Query(min_length=1, max_length=200)] = None,
    filename: Annotated[str | None, Query(min_length=1, max_length=255)] = None,
) -> JSONResponse:
    """Upload a trip: stored raw before the 202, processed in the background. The same
    client_trip_id with the same body is a retry (200, the same trip); with another body it is
    refused (409). At most PAVETRACE_UPLOAD_RATE_LIMIT (120 an hour) from one device."""
    body = await request.body()
    # Decoding is CPU-bound: in a worker thread (the event loop keeps answering), and no more
    # of them at once than the process's decoding slots.
    async with runtime.decode_slots.slot():
        upload = await run_in_threadpool(
            transport.decode_request, body, content_encoding=request.headers.get(
                "content-encoding"), content_type=request.headers.get("content-type"),
            filename=filename, client_trip_id=client_trip_id, vehicle_id=vehicle_id,
            wheelbase_m=wheelbase_m, received_at=time.time(), settings=runtime.settings)
    trip, created = await run_in_threadpool(
        service.create_trip, session=session, device=device, upload=upload)
    if created:  # a retry of a stored trip, or a refused body, costs nothing of the limit
        count_upload(limits, device.id)
    return JSONResponse(
        {"trip_id": trip.id, "status": trip.status},
        status_code=202 if created else 200,
        headers={"Location": f"/v1/trips/{trip.id}"},
    )


@router.get("", response_model=TripPage,
            responses={**UNAUTHORIZED, 422: error_response("limit or offset is out of range")})
def list_trips(
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    device: CurrentDevice,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 100,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
) -> TripPage:
    """The device's trips, newest first, paged as GET /v1/anomalies is (limit, offset,
    numberMatched, numberReturned, a next link while there are more)."""
    rows, matched = service.list_trips(session=session, device=device, limit=limit,
                                       offset=offset)
    here = own_url(request, settings)
    links = [{"href": str(here), "rel": "self", "type": "application/json"}]
    if offset + len(rows) < matched:
        nxt = here.include_query_params(offset=offset + len(rows), limit=limit)
        links.append({"href": str(nxt), "rel": "next", "type": "application/json"})
    return TripPage(trips=rows, numberMatched=matched, numberReturned=len(rows), links=links)


@router.get("/{trip_id}", response_model=TripOut,
            responses={**UNAUTHORIZED, **_NOT_YOURS, **_BAD_TRIP_ID})
def read_trip(session: SessionDep, device: CurrentDevice, trip_id: TripId) -> TripOut:
    """The trip's status and, once done, its vehicle, anomalies and roughness."""
    return service.read_trip(session=session, device=device, trip_id=trip_id)


@router.get("/{trip_id}/profile", response_model=ProfileOut,
            responses={**UNAUTHORIZED, **_NOT_YOURS, **_BAD_TRIP_ID,
                       409: error_response("The trip is not done (queued, processing or "
                                           "failed), so it has no profile")})
def read_profile(session: SessionDep, device: CurrentDevice, trip_id: TripId) -> ProfileOut:
    """The trip's estimated road profile on its distance grid."""
    return service.read_profile(session=session, device=device, trip_id=trip_id)


@router.get("/{trip_id}/profile.png", response_class=PNGResponse,
            responses={200: {"description": "The trip's figure (PNG)", **PNG_ANSWER},
                       **UNAUTHORIZED, **_NOT_YOURS, **_BAD_TRIP_ID,
                       409: error_response("The trip is not done (queued, processing or "
                                           "failed), so it has no figure")})
def read_profile_png(session: SessionDep, device: CurrentDevice, trip_id: TripId) -> PNGResponse:
    """The trip's figure, as ``pavetrace process --plot`` draws it: the double integration
    and the road profile with the anomalies marked, the IRI of each stretch, a close-up of the
    strongest anomaly and the stabilization diagram."""
    return PNGResponse(service.profile_png(session=session, device=device, trip_id=trip_id),
                       headers={"Cache-Control": "private, max-age=300"})


@router.delete("/{trip_id}", status_code=204, response_class=Response,
               responses={**UNAUTHORIZED, **_NOT_YOURS, **_BAD_TRIP_ID})
def delete_trip(session: SessionDep, settings: SettingsDep, device: CurrentDevice,
                trip_id: TripId) -> Response:
    """Delete the trip: its upload, profile and result, and its detections, the anomalies
    they fed recomputed without them (one left with none disappears). A trip being processed
    is deleted too; its worker then stores nothing."""
    service.delete_trip(session=session, settings=settings, device=device, trip_id=trip_id)
    return Response(status_code=204)

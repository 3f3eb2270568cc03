from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query, Request

from app.agencies.deps import READER_UNAUTHORIZED, CurrentAgency, OptionalDevice
from app.anomalies import service
from app.anomalies.listing import (
    ANONYMOUS_TOO,
    CSV_ANSWER,
    GEOJSON,
    GEOMETRY_QUERY,
    GeoJSONResponse,
    PageDep,
    collection,
    own_url,
    reader_scope,
)
from app.anomalies.schemas import CSV_COLUMNS as ANOMALY_COLUMNS
from app.anomalies.schemas import (
    AnomalyCollection,
    AnomalyFeature,
    AnomalyType,
    GeometryKind,
    StatusQuery,
    feature,
    row,
)
from app.core.deps import SessionDep, SettingsDep
from app.core.errors import error_response

__all__ = ["GEOJSON", "GeoJSONResponse", "own_url", "router"]


router = APIRouter(prefix="/v1/anomalies", tags=["anomalies"])


@router.get("", response_model=AnomalyCollection, response_class=GeoJSONResponse,
            openapi_extra=ANONYMOUS_TOO,
            responses={200: CSV_ANSWER, **READER_UNAUTHORIZED,
                       422: error_response("A query parameter is wrong (bbox, type, limit, "
                                           "offset, min_observations, mine, geometry, status, f)")})
def list_anomalies(
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    agency: CurrentAgency,
    device: OptionalDevice,
    page: PageDep,
    type: Annotated[AnomalyType | None, Query()] = None,  # noqa: A002
    status: Annotated[StatusQuery, Query(
        description="current (the default): active and possibly_repaired; all: any, the "
        "repaired included; or one status")] = "current",
):
    """The road anomalies in a bounding box, as a GeoJSON FeatureCollection (or CSV: ``f=csv``
    or ``Accept: text/csv``, one row a feature).

    Anyone sees the published ones: seen by trips of at least PAVETRACE_PUBLISH_MIN_DEVICES
    distinct devices (2). An agency's X-API-Key shows every anomaly, however few devices
    saw it (``min_observations`` still applies); ``mine=true`` with a device's token shows
    only those that device's trips fed, however few devices saw them."""
    min_devices, fed_by = reader_scope(settings, agency=agency, device=device, mine=page.mine,
                                       what="anomalies")
    rows, matched = service.query_anomalies(session=session, bbox=page.bbox, type_=type,
                                            min_observations=page.min_observations,
                                            min_devices=min_devices, fed_by=fed_by,
                                            statuses=service.statuses_for(status),
                                            limit=page.limit, offset=page.offset)
    return collection(request, settings, page, rows, matched=matched, to_feature=feature,
                      to_row=row, columns=ANOMALY_COLUMNS)


@router.get("/{anomaly_id}", response_model=AnomalyFeature, response_class=GeoJSONResponse,
            openapi_extra=ANONYMOUS_TOO,
            responses={**READER_UNAUTHORIZED,
                       404: error_response("There is no such anomaly, or it is not published "
                                           "and neither an agency key nor a device whose trips "
                                           "fed it asks"),
                       422: error_response("anomaly_id is not a whole number from 1 to 2^62, or "
                                           "geometry is neither line nor point")})
def read_anomaly(
    session: SessionDep, settings: SettingsDep, agency: CurrentAgency, device: OptionalDevice,
    anomaly_id: Annotated[int, Path(ge=1, le=2**62)],
    geometry: Annotated[GeometryKind, GEOMETRY_QUERY] = "line",
) -> GeoJSONResponse:
    """One anomaly as a GeoJSON Feature: a published one to anyone, any to an agency's
    X-API-Key, and one its trips fed to a device's Authorization: Bearer token."""
    anomaly = service.get_anomaly(
        session=session, anomaly_id=anomaly_id,
        min_devices=None if agency else service.publish_floor(settings),
        device_id=device.id if device is not None else None)
    return GeoJSONResponse(feature(anomaly, geometry))

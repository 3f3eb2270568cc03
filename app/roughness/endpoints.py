"""Roughness: the IRI of stretches of road merged across trips, queried by bounding box as the
anomalies are (the same publishing rule, paging and geometry)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Request

from app.agencies.deps import READER_UNAUTHORIZED, CurrentAgency, OptionalDevice
from app.anomalies.listing import (
    ANONYMOUS_TOO,
    CSV_ANSWER,
    GEOMETRY_QUERY,
    GeoJSONResponse,
    PageDep,
    collection,
    reader_scope,
)
from app.anomalies.schemas import GeometryKind
from app.anomalies.service import publish_floor
from app.core.deps import SessionDep, SettingsDep
from app.core.errors import error_response
from app.roughness import service
from app.roughness.schemas import (
    CSV_COLUMNS,
    RoughnessCollection,
    RoughnessFeature,
    feature,
    row,
)

router = APIRouter(prefix="/v1/roughness", tags=["roughness"])


@router.get("", response_model=RoughnessCollection, response_class=GeoJSONResponse,
            openapi_extra=ANONYMOUS_TOO,
            responses={200: CSV_ANSWER, **READER_UNAUTHORIZED,
                       422: error_response("A query parameter is wrong (bbox, limit, offset, "
                                           "min_observations, mine, geometry, f)")})
def list_roughness(
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    agency: CurrentAgency,
    device: OptionalDevice,
    page: PageDep,
):
    """The roughness of the stretches of road in a bounding box, as a GeoJSON
    FeatureCollection of LineStrings, each with its IRI (the median of its trips'), the
    number of trips and their spread (or CSV: ``f=csv`` or ``Accept: text/csv``, one row a
    stretch).

    Published as the anomalies are: to anyone the stretches covered by trips of at least
    PAVETRACE_PUBLISH_MIN_DEVICES distinct devices (2); to an agency's X-API-Key every
    stretch; with ``mine=true`` and a device's token only those its trips fed."""
    min_devices, fed_by = reader_scope(settings, agency=agency, device=device, mine=page.mine,
                                       what="roughness stretches")
    rows, matched = service.query_stretches(session=session, bbox=page.bbox,
                                            min_observations=page.min_observations,
                                            min_devices=min_devices, fed_by=fed_by,
                                            limit=page.limit, offset=page.offset)
    return collection(request, settings, page, rows, matched=matched, to_feature=feature,
                      to_row=row, columns=CSV_COLUMNS)


@router.get("/{stretch_id}", response_model=RoughnessFeature, response_class=GeoJSONResponse,
            openapi_extra=ANONYMOUS_TOO,
            responses={**READER_UNAUTHORIZED,
                       404: error_response("There is no such stretch, or it is not published "
                                           "and neither an agency key nor a device whose trips "
                                           "fed it asks"),
                       422: error_response("stretch_id is not a whole number from 1 to 2^62, "
                                           "or geometry is neither line nor point")})
def read_stretch(
    session: SessionDep, settings: SettingsDep, agency: CurrentAgency, device: OptionalDevice,
    stretch_id: Annotated[int, Path(ge=1, le=2**62)],
    geometry: Annotated[GeometryKind, GEOMETRY_QUERY] = "line",
) -> GeoJSONResponse:
    """One stretch of road as a GeoJSON Feature: a published one to anyone, any to an
    agency's X-API-Key, and one its trips fed to a device's Authorization: Bearer token."""
    stretch = service.get_stretch(
        session=session, stretch_id=stretch_id,
        min_devices=None if agency else publish_floor(settings),
        device_id=device.id if device is not None else None)
    return GeoJSONResponse(feature(stretch, geometry))

"""The parameters of OGC API Features (``bbox``, ``datetime``) read and checked, and its
documents built: the collections from app/maplayers, links under PAVETRACE_PUBLIC_BASE_URL."""

from __future__ import annotations

import re
from datetime import UTC, date, datetime, time, timedelta

from fastapi import Request
from sqlalchemy.orm import Session

from app.anomalies.listing import GEOJSON, own_url
from app.anomalies.service import read_bbox
from app.core.config import Settings
from app.core.errors import InvalidInput, NotFound
from app.maplayers import LAYERS, MapLayer, Query
from app.maplayers.base import BBox
from app.ogc.schemas import CRS84, GREGORIAN

#: Features in a page when ``limit`` is not given: OGC API Features' own example value.
DEFAULT_LIMIT = 10
#: The most features in one page: as ``GET /v1/anomalies`` allows.
MAX_LIMIT = 10_000
#: The deepest ``offset``: as ``GET /v1/anomalies`` allows.
MAX_OFFSET = 10_000_000
JSON = "application/json"
#: The media type of the OpenAPI document FastAPI makes (OpenAPI 3.1).
OPENAPI_JSON = "application/vnd.oai.openapi+json;version=3.1"

_RFC3339 = re.compile(
    r"\d{4}-\d{2}-\d{2}(?:[Tt]\d{2}:\d{2}:\d{2}(?:\.\d+)?(?:[Zz]|[+-]\d{2}:\d{2}))?")
_DATETIME_FORMS = ("an instant (2026-01-02T03:04:05Z or a day, 2026-01-02), or an interval "
                   "of two, either end '..' when open (2026-01-01/.., ../2026-02-01)")


def layer_or_404(collection_id: str) -> MapLayer:
    layer = LAYERS.get(collection_id)
    if layer is None:
        names = ", ".join(LAYERS)
        raise NotFound(f"There is no collection {collection_id!r}; the collections are {names}.",
                       field="collectionId")
    return layer


def parse_bbox(text_: str) -> BBox:
    """``minLon,minLat,maxLon,maxLat`` (or with heights, six numbers: the heights are
    ignored), in CRS84, any size."""
    parts = text_.split(",")
    if len(parts) == 6:
        parts = [parts[0], parts[1], parts[3], parts[4]]
    return read_bbox(",".join(parts))


def _moment(text_: str, *, end: bool) -> datetime | None:
    """One end of ``datetime``: None when open; a day means that day (UTC), from its start
    or to its end."""
    if text_ in ("..", ""):
        return None
    if not _RFC3339.fullmatch(text_):
        raise InvalidInput(f"datetime holds {text_!r}, which is not an RFC 3339 date-time "
                           f"with its time zone nor a day; give {_DATETIME_FORMS}.",
                           field="datetime")
    try:
        if len(text_) == 10:
            day = date.fromisoformat(text_)
            moment = datetime.combine(day, time(0), tzinfo=UTC)
            return moment + timedelta(days=1) - timedelta(microseconds=1) if end else moment
        return datetime.fromisoformat(text_.upper()).astimezone(UTC)
    except ValueError:
        raise InvalidInput(f"datetime holds {text_!r}, which is no date of the calendar.",
                           field="datetime") from None


def parse_datetime(text_: str) -> tuple[datetime | None, datetime | None]:
    """An instant or an interval, as (start, end), either None when open."""
    parts = text_.split("/")
    if len(parts) == 1:
        if text_ in ("..", ""):
            raise InvalidInput(f"datetime is {text_!r}; give {_DATETIME_FORMS}.",
                               field="datetime")
        return _moment(text_, end=False), _moment(text_, end=True)
    if len(parts) != 2:
        raise InvalidInput(f"datetime must be {_DATETIME_FORMS}.", field="datetime")
    start, end = _moment(parts[0], end=False), _moment(parts[1], end=True)
    if start is None and end is None:
        raise InvalidInput("datetime is open at both ends, which bounds nothing; leave it out "
                           "for any time.", field="datetime")
    if start is not None and end is not None and start > end:
        raise InvalidInput("datetime's interval ends before it starts.", field="datetime")
    return start, end


def public_interval(start: datetime | None, end: datetime | None
                    ) -> tuple[datetime | None, datetime | None]:
    """The interval widened to whole days (UTC): public times are days, so a feature matches
    when one of its days meets the interval, and a finer time never tells more."""
    if start is not None:
        start = datetime.combine(start.astimezone(UTC).date(), time(0), tzinfo=UTC)
    if end is not None:
        end = (datetime.combine(end.astimezone(UTC).date(), time(0), tzinfo=UTC)
               + timedelta(days=1) - timedelta(microseconds=1))
    return start, end


def href(request: Request, settings: Settings, path: str) -> str:
    """The URL of the service's ``path`` for a link: under PAVETRACE_PUBLIC_BASE_URL when it
    is set, else relative; never from the request's Host header (as :func:`own_url`)."""
    if settings.public_base_url is None:
        return request.scope.get("root_path", "") + path
    return settings.public_base_url + path


def landing_page(request: Request, settings: Settings) -> dict:
    openapi_url = request.app.openapi_url or "/openapi.json"
    return {
        "title": "pavetrace",
        "description": "Road anomalies found by the phones of ordinary drivers, as OGC API "
        "Features.",
        "links": [
            {"href": href(request, settings, "/ogc"), "rel": "self", "type": JSON,
             "title": "This document"},
            {"href": href(request, settings, openapi_url), "rel": "service-desc",
             "type": OPENAPI_JSON, "title": "The API's definition (OpenAPI)"},
            {"href": href(request, settings, "/docs"), "rel": "service-doc",
             "type": "text/html", "title": "The API's documentation"},
            {"href": href(request, settings, "/ogc/conformance"), "rel": "conformance",
             "type": JSON, "title": "The conformance classes implemented"},
            {"href": href(request, settings, "/ogc/collections"), "rel": "data",
             "type": JSON, "title": "The collections"},
        ],
    }


def _day_start(day: date) -> str:
    return f"{day.isoformat()}T00:00:00Z"


def _day_end(day: date) -> str:
    return f"{day.isoformat()}T23:59:59Z"


def collection(request: Request, settings: Settings, session: Session, layer: MapLayer,
               *, everything: bool) -> dict:
    base = f"/ogc/collections/{layer.id}"
    doc = {
        "id": layer.id, "title": layer.title, "description": layer.description,
        "links": [
            {"href": href(request, settings, base), "rel": "self", "type": JSON,
             "title": "This collection"},
            {"href": href(request, settings, base + "/items"), "rel": "items",
             "type": GEOJSON, "title": "Its features"},
        ],
        "itemType": "feature", "crs": [CRS84],
    }
    extent = layer.extent(session, settings, everything)
    if extent is not None:
        doc["extent"] = {
            "spatial": {"bbox": [list(extent.bbox)], "crs": CRS84},
            "temporal": {"interval": [[_day_start(extent.first_day),
                                       _day_end(extent.last_day)]], "trs": GREGORIAN},
        }
    return doc


def collections(request: Request, settings: Settings, session: Session, *,
                everything: bool) -> dict:
    return {
        "links": [{"href": href(request, settings, "/ogc/collections"), "rel": "self",
                   "type": JSON, "title": "This document"}],
        "collections": [collection(request, settings, session, layer, everything=everything)
                        for layer in LAYERS.values()],
    }


def _now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def items(request: Request, settings: Settings, session: Session, layer: MapLayer,
          query: Query) -> dict:
    features, matched = layer.page(session, settings, query)
    here = own_url(request, settings)
    links = [{"href": str(here), "rel": "self", "type": GEOJSON, "title": "This page"},
             {"href": href(request, settings, f"/ogc/collections/{layer.id}"),
              "rel": "collection", "type": JSON, "title": "The collection"}]
    if query.offset + len(features) < matched:
        nxt = here.include_query_params(offset=query.offset + len(features), limit=query.limit)
        links.append({"href": str(nxt), "rel": "next", "type": GEOJSON, "title": "Next page"})
    if query.offset > 0:
        prev = here.include_query_params(offset=max(0, query.offset - query.limit),
                                         limit=query.limit)
        links.append({"href": str(prev), "rel": "prev", "type": GEOJSON,
                      "title": "Previous page"})
    return {"type": "FeatureCollection", "features": features, "links": links,
            "numberMatched": matched, "numberReturned": len(features), "timeStamp": _now()}


def item(request: Request, settings: Settings, session: Session, layer: MapLayer,
         feature_id: str, *, everything: bool, geometry: str = "line") -> dict:
    """One feature; 404 for an id that is no whole number, a feature that does not exist,
    and one the reader may not see (not told apart)."""
    found = None
    if feature_id.isascii() and feature_id.isdigit() and len(feature_id) <= 18:
        found = layer.one(session, settings, int(feature_id), everything, geometry)
    if found is None:
        raise NotFound(f"The collection {layer.id!r} has no feature {feature_id!r}.",
                       field="featureId")
    base = f"/ogc/collections/{layer.id}"
    return {**found, "links": [
        {"href": href(request, settings, f"{base}/items/{feature_id}"), "rel": "self",
         "type": GEOJSON, "title": "This feature"},
        {"href": href(request, settings, base), "rel": "collection", "type": JSON,
         "title": "The collection"}]}

"""What the public layers' routes share (the anomalies', the roughness's): who may see
what (the publishing rule), the answer as GeoJSON or CSV (``f=csv`` or ``Accept:
text/csv``) and its paging links."""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Annotated, Literal

from fastapi import Depends, Query, Request
from fastapi.responses import JSONResponse, Response
from starlette.datastructures import URL

from app.anomalies.repository import BBox
from app.anomalies.schemas import GeometryKind
from app.anomalies.service import parse_bbox, publish_floor
from app.core.config import Settings
from app.core.deps import SettingsDep
from app.core.errors import Unauthorized

GEOJSON = "application/geo+json"
CSV = "text/csv"
#: The ``f`` parameter of the listings: the answer's format whatever ``Accept`` says.
Format = Literal["json", "csv"]
FORMAT_QUERY = Query(description="csv: the page as CSV (RFC 4180), one row a feature with "
                     "lon and lat columns (the centre) and the start and end; json: GeoJSON. "
                     "Without it, Accept: text/csv asks for CSV, anything else GeoJSON")
#: Both credentials are optional on the layers' routes (OpenAPI says so with an empty
#: requirement): without either, the published features.
ANONYMOUS_TOO = {"security": [{}]}
#: The ``geometry`` parameter of every listing.
GEOMETRY_QUERY = Query(description="line (the default): each feature is the LineString of "
                       "its segment of road from start to end, in its direction of travel; "
                       "point: its centre")
#: How the CSV answer is documented: its media type and the headers that page it.
CSV_ANSWER = {
    "content": {CSV: {"schema": {"type": "string"}}},
    "headers": {
        "Link": {"description": "The CSV page's self and, when more match, next links "
                 "(RFC 8288), as the GeoJSON's links", "required": False,
                 "schema": {"type": "string"}},
        "X-Total-Count": {"description": "How many features match (the GeoJSON's "
                          "numberMatched); on the CSV answer", "required": False,
                          "schema": {"type": "integer"}},
    },
}


class GeoJSONResponse(JSONResponse):
    """JSON as GeoJSON (RFC 7946): the answers and the OpenAPI document say application/geo+json."""

    media_type = GEOJSON


def own_url(request: Request, settings: Settings) -> URL:
    """The request's URL for links in the answer: under PAVETRACE_PUBLIC_BASE_URL when it is
    set, else relative (``/v1/anomalies?...``); never from the request's Host header, which
    the client chooses."""
    path = request.url.path
    query = request.url.query
    if settings.public_base_url is None:
        return URL(path=path, query=query)
    root = request.scope.get("root_path", "")
    if root and path.startswith(root):
        path = path[len(root):]
    return URL(settings.public_base_url + path + (f"?{query}" if query else ""))


@dataclass(frozen=True)
class Page:
    """What every layer's listing is asked: the box, the features' least trips, whether only
    the device's own, the page, the geometry and the format."""

    bbox: BBox
    min_observations: int | None
    mine: bool
    limit: int
    offset: int
    geometry: str
    f: Format | None


def page_query(
    settings: SettingsDep,
    bbox: Annotated[str, Query(description="minLon,minLat,maxLon,maxLat (WGS 84)",
                               max_length=200)],
    min_observations: Annotated[int | None, Query(ge=1, le=1_000_000)] = None,
    mine: Annotated[bool, Query(
        description="Only the features this device's trips fed, published or not (needs "
        "the device's Authorization: Bearer token)")] = False,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 100,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
    geometry: Annotated[GeometryKind, GEOMETRY_QUERY] = "line",
    f: Annotated[Format | None, FORMAT_QUERY] = None,
) -> Page:
    """The listing's parameters, the box checked (:func:`app.anomalies.service.parse_bbox`)."""
    return Page(bbox=parse_bbox(bbox, settings), min_observations=min_observations, mine=mine,
                limit=limit, offset=offset, geometry=geometry, f=f)


PageDep = Annotated[Page, Depends(page_query)]


def reader_scope(settings: Settings, *, agency: str | None, device, mine: bool,
                 what: str) -> tuple[int | None, str | None]:
    """The publishing rule of a listing: ``(min_devices, fed_by)``. Anyone sees the features
    seen by PAVETRACE_PUBLISH_MIN_DEVICES devices; an agency's key every feature (no floor);
    ``mine=true`` only those the device's trips fed (401 without the device's token).
    ``what`` names the features in the 401's sentence."""
    if mine and device is None:
        raise Unauthorized(f"mine=true shows the {what} your device's trips fed: send the "
                           "device's token as Authorization: Bearer.")
    min_devices = None if (mine or agency) else publish_floor(settings)
    return min_devices, device.id if mine else None


def page_links(request: Request, settings: Settings, *, offset: int, limit: int,
               returned: int, matched: int, media_type: str = GEOJSON) -> list[dict]:
    """The ``self`` link of a page and, when more match, the ``next`` one."""
    here = own_url(request, settings)
    links = [{"href": str(here), "rel": "self", "type": media_type}]
    if offset + returned < matched:
        nxt = here.include_query_params(offset=offset + returned, limit=limit)
        links.append({"href": str(nxt), "rel": "next", "type": media_type})
    return links


def _quality(accept: str, offer: str) -> float:
    """The q-value ``accept`` (an Accept header) gives the media type ``offer``: that of its
    most specific range that matches (type/subtype, type/*, */*), 0 when none does."""
    kind = offer.split("/")[0]
    best, best_rank = 0.0, -1
    for part in accept.split(","):
        media, *params = (p.strip() for p in part.split(";"))
        media = media.lower()
        rank = 2 if media == offer else 1 if media == f"{kind}/*" else 0 if media == "*/*" else -1
        if rank < 0 or rank < best_rank:
            continue
        q = 1.0
        for p in params:
            name, _, value = p.partition("=")
            if name.strip().lower() == "q":
                try:
                    q = min(1.0, max(0.0, float(value)))
                except ValueError:
                    q = 0.0
        if rank > best_rank or q > best:
            best, best_rank = q, rank
    return best


def prefers_csv(accept: str) -> bool:
    """Whether an Accept header prefers text/csv to GeoJSON and JSON (RFC 9110, section
    12.5.1: each offer's q-value is its most specific matching range's; ties go to
    GeoJSON, and an empty header asks for nothing in particular)."""
    if not accept.strip():
        return False
    csv_q = _quality(accept, CSV)
    return csv_q > 0 and csv_q > max(_quality(accept, GEOJSON),
                                     _quality(accept, "application/json"))


def wants_csv(request: Request, f: Format | None) -> bool:
    """Whether to answer CSV: ``f`` says so, or, without ``f``, the Accept header prefers it."""
    if f is not None:
        return f == "csv"
    return prefers_csv(request.headers.get("accept", ""))


def csv_text(columns: Sequence[str], rows: Iterable[dict]) -> str:
    """Rows as CSV with a header line (RFC 4180: CRLF line ends, quoted where needed);
    None is an empty field, booleans are true and false."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(columns), extrasaction="ignore")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: ("true" if v else "false") if isinstance(v, bool) else v
                         for k, v in r.items()})
    return out.getvalue()


def collection(request: Request, settings: Settings, page: Page, objects: Sequence, *,
               matched: int, to_feature: Callable[[object, str], dict],
               to_row: Callable[[object], dict], columns: Sequence[str]) -> Response:
    """A page of features as a GeoJSON FeatureCollection with OGC API Features' paging
    (``to_feature`` of each and the page's geometry), or, when the page asks for CSV
    (:func:`wants_csv`), as CSV (one row a feature, ``columns``) with the same links in a Link
    header and numberMatched in X-Total-Count."""
    as_csv = wants_csv(request, page.f)
    media = CSV if as_csv else GEOJSON
    links = page_links(request, settings, offset=page.offset, limit=page.limit,
                       returned=len(objects), matched=matched, media_type=media)
    vary = {"Vary": "Accept"}
    if as_csv:
        link = ", ".join(f'<{x["href"]}>; rel="{x["rel"]}"; type="{CSV}"' for x in links)
        return Response(csv_text(columns, (to_row(o) for o in objects)),
                        media_type=f"{CSV}; charset=utf-8",
                        headers={**vary, "Link": link, "X-Total-Count": str(matched)})
    features = [to_feature(o, page.geometry) for o in objects]
    return GeoJSONResponse({"type": "FeatureCollection", "features": features,
                            "numberMatched": matched, "numberReturned": len(features),
                            "links": links}, headers=vary)

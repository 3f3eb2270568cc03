"""The documents of OGC API Features Part 1 (landing page, conformance, collections, features)
and its exception, as the OpenAPI document describes them."""

from __future__ import annotations

import operator
from functools import reduce
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.maplayers import LAYERS

#: The coordinate reference system of every geometry: WGS 84 longitude, latitude.
CRS84 = "http://www.opengis.net/def/crs/OGC/1.3/CRS84"
#: The temporal reference system of the extents: the Gregorian calendar (UTC).
GREGORIAN = "http://www.opengis.net/def/uom/ISO-8601/0/Gregorian"
#: The conformance classes of OGC API Features Part 1 (OGC 17-069r4) this service implements.
#: Not "oas30": the API definition (``service-desc``) is the OpenAPI 3.1 document FastAPI
#: makes, and the class asks for OpenAPI 3.0.
CONFORMANCE = (
    "http://www.opengis.net/spec/ogcapi-features-1/1.0/conf/core",
    "http://www.opengis.net/spec/ogcapi-features-1/1.0/conf/geojson",
)


class OGCLink(BaseModel):
    href: str
    rel: str
    type: str | None = None
    title: str | None = None


class LandingPage(BaseModel):
    title: str
    description: str
    links: list[OGCLink] = Field(description="self, service-desc (the OpenAPI document), "
                              "service-doc, conformance and data (the collections)")


class Conformance(BaseModel):
    conformsTo: list[str]  # noqa: N815  (OGC API names)


class SpatialExtent(BaseModel):
    bbox: list[list[float]] = Field(description="[[minLon, minLat, maxLon, maxLat]]")
    crs: Literal[CRS84] = CRS84


class TemporalExtent(BaseModel):
    interval: list[list[str | None]] = Field(
        description="[[start, end]]: the first day a trip saw a feature (from its midnight, "
        "UTC) to the last (to its end); public times are days")
    trs: Literal[GREGORIAN] = GREGORIAN


class CollectionExtent(BaseModel):
    spatial: SpatialExtent
    temporal: TemporalExtent


class Collection(BaseModel):
    id: str
    title: str
    description: str
    links: list[OGCLink]
    extent: CollectionExtent | None = Field(
        default=None, description="Absent while the collection shows nothing to the reader")
    itemType: Literal["feature"] = "feature"  # noqa: N815
    crs: list[str] = [CRS84]


class Collections(BaseModel):
    links: list[OGCLink]
    collections: list[Collection]


class OGCGeometry(BaseModel):
    type: str = Field(description="Point or LineString (GeoJSON, RFC 7946)")
    coordinates: list[Any] = Field(description="[longitude, latitude] positions (WGS 84)")


#: The properties of a feature of any collection (AnomalyProperties, RoughnessProperties).
LayerProperties = reduce(operator.or_, (layer.properties for layer in LAYERS.values()))


class OGCFeature(BaseModel):
    type: Literal["Feature"] = "Feature"
    id: int
    geometry: OGCGeometry
    properties: LayerProperties = Field(
        description="As GET /v1/anomalies shows them (AnomalyProperties) for the anomalies, "
        "as GET /v1/roughness (RoughnessProperties) for the roughness")
    links: list[OGCLink] | None = Field(default=None, description="self and collection, when "
                                     "the feature is read on its own")


class OGCFeatureCollection(BaseModel):
    type: Literal["FeatureCollection"] = "FeatureCollection"
    features: list[OGCFeature]
    links: list[OGCLink] = Field(description="self, collection, and next and prev when there "
                              "are more pages on that side")
    numberMatched: int  # noqa: N815
    numberReturned: int  # noqa: N815
    timeStamp: str = Field(description="When the answer was made (UTC, RFC 3339)")  # noqa: N815


class OGCException(BaseModel):
    """An error of the /ogc routes: OGC API's exception (``code``, ``description``) with the
    service's own members (``detail``, the same sentence; ``field``)."""

    model_config = ConfigDict(extra="forbid")

    code: str = Field(description="InvalidParameterValue, NotFound or Unauthorized")
    description: str = Field(description="One sentence saying what is wrong and what to do")
    detail: str = Field(description="The same sentence, as every error of the service has it")
    field: str | None = Field(default=None, description="The query parameter or header at "
                              "fault, when there is one (absent otherwise)")

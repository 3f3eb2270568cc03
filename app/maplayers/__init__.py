"""The published map layers (the anomalies, the roughness), each described
once by a :class:`~app.maplayers.base.MapLayer`: how to read a page of it by box and time, one
feature by id, its extent, and its rows for a vector tile. OGC API Features (app/ogc) serves
each as a collection, the vector tiles (app/tiles) as a layer; a new layer is one descriptor
in :data:`LAYERS`."""

from __future__ import annotations

from app.maplayers.anomalies import ANOMALIES
from app.maplayers.base import Extent, MapLayer, Query
from app.maplayers.roughness import ROUGHNESS

#: Every layer, by id, in the order the collections list them.
LAYERS: dict[str, MapLayer] = {layer.id: layer for layer in (ANOMALIES, ROUGHNESS)}

__all__ = ["LAYERS", "Extent", "MapLayer", "Query"]

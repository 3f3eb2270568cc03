"""Mapbox vector tiles of the map layers (``GET /v1/tiles/{layer}/{z}/{x}/{y}.pbf``): PostGIS's
``ST_AsMVT`` on PostgreSQL, the ``mapbox-vector-tile`` package on the embedded SQLite."""
